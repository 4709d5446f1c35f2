"""The ChArUco calibration board: its spec, the OpenCV board, printable images, and detection with the
current aruco API (CharucoDetector, matchImagePoints, solvePnP; OpenCV 4.x shapes).

Board frame (OpenCV's): origin at the top-left corner of the chessboard area, x to the right, y down the
printed page, z into the board (away from a camera that sees the printed side).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from targo.core.errors import TargoError, UnknownNameError
from targo.core.geometry import pose


class BoardError(TargoError):
    """The board is not visible, or too little of it was detected."""


@dataclass(frozen=True)
class BoardSpec:
    dictionary: str = "DICT_4X4_50"
    squares_x: int = 5
    squares_y: int = 7
    square_length: float = 0.030  # metres
    marker_length: float = 0.022  # metres
    margin: float = 0.010  # white border around the squares, metres

    @property
    def width(self) -> float:
        """Printed width, margins included (metres)."""
        return self.squares_x * self.square_length + 2 * self.margin

    @property
    def height(self) -> float:
        return self.squares_y * self.square_length + 2 * self.margin

    @property
    def centre(self) -> np.ndarray:
        """The chessboard area's centre in the board frame."""
        return np.array([self.squares_x * self.square_length / 2, self.squares_y * self.square_length / 2, 0.0])

    @property
    def n_corners(self) -> int:
        return (self.squares_x - 1) * (self.squares_y - 1)

    def to_dict(self) -> dict:
        return asdict(self)

    def check(self) -> None:
        import cv2

        if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
            known = [n for n in dir(cv2.aruco) if n.startswith("DICT_") and n.upper() == n]
            raise UnknownNameError("ArUco dictionary", self.dictionary, known)
        if self.marker_length >= self.square_length or min(self.squares_x, self.squares_y) < 3:
            raise TargoError("board: markers must be smaller than squares, and at least 3 x 3 squares")

    def board(self):
        import cv2

        self.check()
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.squares_x, self.squares_y), self.square_length, self.marker_length, d)

    def image(self, px_per_m: float = 5000.0) -> np.ndarray:
        """The board as a grey image, margins included, at `px_per_m` (5000 px/m = 127 dpi)."""
        w, h = int(round(self.width * px_per_m)), int(round(self.height * px_per_m))
        margin = int(round(self.margin * px_per_m))
        return self.board().generateImage((w, h), marginSize=margin, borderBits=1)


@dataclass
class Detection:
    """Corners found in one image and the board pose they give (T_cam_board)."""

    ids: np.ndarray  # (N,)
    image_points: np.ndarray  # (N, 2)
    object_points: np.ndarray  # (N, 3) board frame
    T_cam_board: np.ndarray
    reprojection_px: float  # RMS


def detect(
    gray: np.ndarray, spec: BoardSpec, K: np.ndarray, dist: np.ndarray | None = None, min_corners: int = 8
) -> Detection:
    """Find the ChArUco corners in a grey image and solve the board pose; BoardError if too few corners."""
    import cv2

    board = spec.board()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    n = 0 if ids is None else len(ids)
    if n < min_corners:
        raise BoardError(f"board not visible: {n} of {spec.n_corners} corners found (need {min_corners})")
    obj, img = board.matchImagePoints(corners, ids)
    dist = np.zeros(5) if dist is None else dist
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise BoardError("solvePnP failed on the detected corners")
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    R, _ = cv2.Rodrigues(rvec)
    return Detection(ids.reshape(-1), img.reshape(-1, 2), obj.reshape(-1, 3), pose(R, tvec.reshape(3)), rms)
