"""The operator of a simulated cell: what a person does at a real one (`targo.protocols.terminal_operator`),
done from the simulator's ground truth."""

from __future__ import annotations

from targo.core.errors import ConfigError
from targo.drivers.cell import Cell
from targo.drivers.sim.truth import SimTruth
from targo.models.perception.segmentation import Prompt, operator_click
from targo.protocols.scenes import draw_scene
from targo.protocols.trial import Judgement, Operator, SceneInfo


class SimOperator(Operator):
    """Sets packed scenes at the asked level, clicks the visible target, and judges by the container: what it
    knows, it asks the simulator's ground truth (`SimTruth`, the frame's `truth`)."""

    def __init__(self, objects: dict):
        self.objects = objects
        self.target_uid: int | None = None
        self.touched: set[int] = set()

    @staticmethod
    def check_cell(cell: Cell) -> None:
        """The simulated operator clicks the target and judges from the sim's ground truth: a sim cell whose
        camera is another driver (a replay of recorded frames) has none to give it."""
        if not cell.camera.ground_truth:
            raise ConfigError(
                f"a simulated cell's operator clicks the target from the sim camera's ground truth, and this "
                f'cell\'s camera ({cell.camera.name}) has none: use [camera] type = "sim", or real arm and '
                "gripper drivers for a real cell"
            )

    def begin(self, cell, seed):
        """The world reset to the trial's seed (its own stream for the depth noise): a sim trial depends on
        its seed alone."""
        cell.sim.reset(seed=[seed, 1])

    def set_up_scene(self, cell, level, rng):
        self.check_cell(cell)
        setup = draw_scene(cell.sim, self.objects, rng, level or (0.0, 0.9))
        self.target_uid = setup.target_uid
        self.touched = set()
        return SceneInfo(setup.object_names, setup.target_name, setup.occlusion_level, "sim-exact")

    def prompt(self, cell, frame):
        return Prompt(point=operator_click(frame.truth.visible(self.target_uid)))

    def after_close(self, cell, grasp_state):
        self.touched = SimTruth(cell.sim).finger_contacts()

    def judge(self, cell, grasp_state):
        truth = SimTruth(cell.sim)
        truth.settle(max_time=1.5)
        inside = truth.inside(cell.container)
        if self.target_uid in inside:
            return Judgement(True)
        if inside:
            return Judgement(False, "wrong object")
        if grasp_state is not None and grasp_state.object_detected:
            if self.target_uid not in self.touched:
                return Judgement(False, "grasped another object")
            return Judgement(False, "dropped")
        return Judgement(False, "empty grasp")

    def truth(self, cell):
        return SimTruth(cell.sim).boxes()

    def mask_iou(self, frame, mask):
        truth = frame.truth.visible(self.target_uid)
        union = (truth | mask).sum()
        return float((truth & mask).sum() / union) if union else None
