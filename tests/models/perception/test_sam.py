"""The SAM adapter: checkpoint loading and its errors, and the real segment_anything predictor driven through
our prompts with a vit_b model of random weights (saved and reloaded as a checkpoint: no real weights here,
so the masks mean nothing; what is tested is the loading and the prompt handling)."""

import numpy as np
import pytest
import torch

from targo.core.errors import ConfigError, TargoError
from targo.drivers.base import Intrinsics, RGBDFrame
from targo.models.perception.registry import make_segmenter
from targo.models.perception.segmentation import Prompt, SegmentationError


@pytest.fixture(scope="module")
def random_vit_b(tmp_path_factory):
    from targo.models.perception.sam import _torchvision_shim

    _torchvision_shim()
    from segment_anything import sam_model_registry

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("sam") / "random_vit_b.pth"
    torch.save(sam_model_registry["vit_b"](checkpoint=None).state_dict(), path)
    return path


class NotWeights:  # in a checkpoint, a pickle that is not plain tensors: weights_only refuses to build it
    pass


def _frame():
    rgb = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    return RGBDFrame(rgb, np.ones((480, 640), np.float32), Intrinsics(640, 480, 540.0, 540.0, 320.0, 240.0), 1.0)


def test_checkpoint_errors_name_the_expected_file(tmp_path):
    from targo.models.perception.sam import load_sam

    with pytest.raises(ConfigError, match="does not exist .*sam_vit_b_01ec64.pth"):
        load_sam("vit_b", tmp_path / "nothing.pth")
    with pytest.raises(TargoError, match="needs a local checkpoint"):
        make_segmenter("sam")
    torch.save({"image_encoder.pos_embed": torch.zeros(1, 64, 64, 1024)}, tmp_path / "large.pth")
    with pytest.raises(
        ConfigError, match="holds a vit_l model, not vit_b: .*expects sam_vit_b_01ec64.pth.*--sam-model vit_l"
    ):
        load_sam("vit_b", tmp_path / "large.pth")
    torch.save({"something": torch.zeros(3)}, tmp_path / "other.pth")
    with pytest.raises(ConfigError, match="not a Segment Anything checkpoint"):
        load_sam("vit_h", tmp_path / "other.pth")
    with pytest.raises(ConfigError, match="unknown SAM model 'vit_x'"):
        load_sam("vit_x", tmp_path / "other.pth")

    torch.save({"image_encoder.pos_embed": NotWeights()}, tmp_path / "code.pth")
    with pytest.raises(ConfigError, match="cannot be read as weights"):
        load_sam("vit_b", tmp_path / "code.pth")
    torch.save({"image_encoder.pos_embed": torch.zeros(1, 64, 64, 768), "extra": torch.zeros(1)}, tmp_path / "bad.pth")
    with pytest.raises(ConfigError, match="does not match the vit_b architecture"):
        load_sam("vit_b", tmp_path / "bad.pth")


@pytest.mark.slow  # a vit_b image embedding on the CPU; loading and refusals stay in the default suite
def test_prompts_through_the_real_predictor(random_vit_b):
    seg = make_segmenter("sam", checkpoint=random_vit_b, model="vit_b", max_fraction=1.0)
    frame = _frame()
    calls = []
    encode = seg.predictor.set_image
    seg.predictor.set_image = lambda *a, **k: (calls.append(1), encode(*a, **k))[1]
    with pytest.raises(SegmentationError, match="outside the 640x480 image"):
        seg.segment(frame, Prompt(point=(640, 10)))
    allowed = np.zeros((480, 640), bool)
    with pytest.raises(SegmentationError, match="on the table or background"):
        seg.segment(frame, Prompt(point=(10, 10)), allowed)
    assert calls == []  # refused before the encoder ran
    got = seg.segment(frame, Prompt(point=(320, 240)))
    masks, scores, _ = seg.predictor.predict(
        point_coords=np.array([[320.0, 240.0]]), point_labels=np.array([1]), multimask_output=True
    )
    assert masks.shape == (3, 480, 640) and got.mask.shape == (480, 640) and got.mask.dtype == bool
    assert np.array_equal(got.mask, masks[int(np.argmax(scores))]) and got.score == pytest.approx(scores.max())
    assert got.method == "sam-vit_b"
    boxed = seg.segment(frame, Prompt(box=(100, 120, 300, 330)))
    bmasks, bscores, _ = seg.predictor.predict(box=np.array([100.0, 120, 300, 330]), multimask_output=True)
    assert np.array_equal(boxed.mask, bmasks[int(np.argmax(bscores))])
    assert calls == [1]  # one image embedding for every prompt on the same frame
    seg.max_fraction = 1e-6  # any mask is now "table-sized": refused, not returned
    with pytest.raises(SegmentationError, match="table-sized"):
        seg.segment(frame, Prompt(point=(320, 240)))
