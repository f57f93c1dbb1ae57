"""Type stubs of the ``geotask`` extension module (crates/python; src/*.rs are the truth).

Images are NumPy uint8 arrays: (H, W) grey, or (H, W, 3) RGB / (H, W, 4) RGBA converted to
grey by the conversion training used (Rec. 601 luma). Pixel positions are (x, y) = (column,
row). Constraint errors take points in normalised image coordinates (``normalise``).
Library errors raise ``GeotaskError``; wrong shapes ``ValueError``; wrong dtypes or types
``TypeError``.
"""

import os
import pathlib
from typing import Any, Literal, Optional, Sequence, Tuple, TypedDict, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Image = npt.NDArray[np.uint8]
Point = Union[Tuple[float, float], Sequence[float], npt.NDArray[np.float64]]

class GeotaskError(Exception):
    """An error of the geotask library (its message is the Rust crate's error message)."""

class OrbResult(TypedDict):
    xy: npt.NDArray[np.float32]
    """(N, 2) keypoint positions in pixels, strongest first."""
    angle_rad: npt.NDArray[np.float32]
    response: npt.NDArray[np.float32]
    size_px: npt.NDArray[np.float32]
    octave: npt.NDArray[np.uint32]
    descriptors: npt.NDArray[np.uint8]
    """(N, 32) rotated-BRIEF descriptors (256 bits)."""

class LsdResult(TypedDict):
    segments: npt.NDArray[np.float32]
    """(N, 4) segments [x0, y0, x1, y1] in pixels, longest first."""
    width_px: npt.NDArray[np.float32]
    significance: npt.NDArray[np.float32]

class KltResult(TypedDict):
    xy: npt.NDArray[np.float32]
    """(N, 2) new positions (the old one where lost)."""
    tracked: npt.NDArray[np.bool_]
    status: list[
        Literal[
            "tracked",
            "out_of_image",
            "low_texture",
            "diverged",
            "large_residual",
            "forward_backward",
        ]
    ]
    fb_error_px: npt.NDArray[np.float32]
    mean_residual: npt.NDArray[np.float32]

class Candidates(TypedDict):
    keypoints: npt.NDArray[np.float32]
    """(M, 2) candidate keypoints in pixels."""
    segments: npt.NDArray[np.float32]
    """(S, 4) candidate segments [x0, y0, x1, y1] in pixels."""

class RankedInstance(TypedDict):
    rank: int
    """0 = best."""
    instance: int
    """Index in the frame's admissible space."""
    pair: Tuple[int, int]
    """Keypoints (PP), keypoint and segment (PL) or segments (LL), into ``candidates``."""
    b: float
    """Task-relevance factor; the ranking sorts by it, descending."""
    g: float
    """Softmax weight."""
    error_norm: float
    """Geometric error norm of the instance (normalised units)."""
    selected: bool
    """Among the run's top-p."""
    points: list[Tuple[float, float]]
    """The instance's image points in pixels (PP: 2, PL: point + line ends, LL: 4 ends)."""
    nodes: list[int]
    """Candidate indices of ``points``: keypoints first, then segment ends ``M + 2 s + e``."""

class Command(TypedDict):
    q_dot: npt.NDArray[np.float64]
    """Joint velocities of the whole arm (rad/s), to apply for ``dt_secs``."""
    mode: Literal["exploring", "servoing", "stopped"]
    telemetry: dict[str, Any]
    """The controller's per-step record (step, mode, value, value_norm,
    commanded_rad_per_sec, applied_rad_per_sec, condition_number, events)."""

def default_params(name: Literal["orb", "lsd", "klt", "uvs"]) -> dict[str, Any]:
    """The defaults of a parameter set; the ``params`` arguments accept these keys."""

def to_gray(image: Image) -> npt.NDArray[np.uint8]:
    """The image in grey, (H, W) uint8, by the conversion training used."""

def load_image(path: Union[str, os.PathLike[str]]) -> npt.NDArray[np.uint8]:
    """A PNG or JPEG file as an (H, W, 3) RGB uint8 array."""

def orb(image: Image, params: Optional[dict[str, Any]] = None) -> OrbResult:
    """ORB keypoints and descriptors (OpenCV's ``ORB_create()`` defaults)."""

def lsd(image: Image, params: Optional[dict[str, Any]] = None) -> LsdResult:
    """LSD-style line segments, longest first."""

def klt(
    prev: Image,
    next: Image,
    points: ArrayLike,
    params: Optional[dict[str, Any]] = None,
) -> KltResult:
    """Pyramidal Lucas-Kanade tracking of (N, 2) pixel ``points`` from ``prev`` to ``next``."""

def pp_error(y1: Point, y2: Point) -> Tuple[float, float]:
    """Point-to-point error ``y2 - y1``."""

def pl_error(
    y1: Point,
    y2: Point,
    y3: Point,
    form: Literal["normalised", "unnormalised"] = "normalised",
) -> float:
    """Point-to-line error of ``y1`` against the line through ``y2``, ``y3``."""

def ll_error(y1: Point, y2: Point, y3: Point, y4: Point) -> float:
    """Line-to-line (parallel) error: sine of the angle between the two lines."""

def normalise(uv: Point, width: int, height: int) -> Tuple[float, float]:
    """Pixels to normalised coordinates (-1 .. 1 across the image)."""

def to_pixels(xy: Point, width: int, height: int) -> Tuple[float, float]:
    """Normalised coordinates to pixels."""

class TaskFunction:
    """A trained run directory (run.json, config.json, model.bpk), ready to rank frames."""

    def __init__(self, run: Union[str, os.PathLike[str]]) -> None: ...
    @property
    def run(self) -> pathlib.Path: ...
    @property
    def kind(self) -> Literal["pp", "pl", "ll"]: ...
    @property
    def settings(self) -> dict[str, Any]: ...
    def candidates(self, frame: Image) -> Candidates:
        """The frame's candidates as the run detects them."""
    def rank(self, frame: Image, limit: Optional[int] = None) -> list[RankedInstance]:
        """The frame's candidate constraints, best first (the first ``limit``)."""

class UvsController:
    """Uncalibrated visual servoing of the ``joints`` of an arm."""

    def __init__(
        self,
        joints: Sequence[int],
        position_limits: Sequence[Optional[Tuple[float, float]]],
        speed_limits: Sequence[float],
        params: Optional[dict[str, Any]] = None,
    ) -> None: ...
    def step(self, q: ArrayLike, error: Optional[ArrayLike] = None) -> Command:
        """One control period; ``error=None`` when the features are lost."""
    def step_calibrated(self, q: ArrayLike, error: ArrayLike, jacobian: ArrayLike) -> Command:
        """One period of the calibrated reference with a given Jacobian."""
    def set_jacobian(self, jacobian: ArrayLike) -> None: ...
    @property
    def jacobian(self) -> Optional[npt.NDArray[np.float64]]: ...
    @property
    def mode(self) -> Literal["exploring", "servoing", "stopped"]: ...
    @property
    def stop_reason(self) -> Optional[str]: ...
    @property
    def reestimations(self) -> int: ...
    @property
    def params(self) -> dict[str, Any]: ...
