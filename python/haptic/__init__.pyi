"""Type stubs of haptic (the Rust extension haptic._haptic, re-exported here)."""

import os
from typing import Any, Callable, Dict, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__all__ = [
    "ContactSensor",
    "HistogramFilter",
    "JointHistogram",
    "MeasurementMemoryFilter",
    "ParticleFilter",
    "PointMassFilter",
    "ZeroEvidence",
    "replay",
]

# A grid's sizes, x first: (width,), (width, height) or (width, height, depth).
Grid = Sequence[int]
# An array over a grid, numpy shape (depth, height, width), C order.
GridArray = npt.ArrayLike
# "uniform", None (uniform) or non-negative weights of the grid's shape.
Prior = Union[None, Literal["uniform"], GridArray]
# One reading: True / False (or 1 / 0), None for no reading.
ReadingValue = Optional[Union[bool, int]]
Readings = Optional[Sequence[ReadingValue]]
# Boxes of occupied cells: [x0, y0, x1, y1] (2D), [x0, x1] (1D), [x0, y0, z0, x1, y1, z1] (3D).
Boxes = Optional[Sequence[Sequence[int]]]
# A 3^D motion-noise kernel of shape (3,) * D.
Noise = Optional[npt.ArrayLike]
Marginal = npt.NDArray[np.float64]

class ZeroEvidence(ValueError):
    """The evidence leaves no possible hypothesis; the belief is unchanged."""

class ContactSensor:
    """Contact and wall readings: P(1 | contact) = p_detect, P(1 | no contact) = p_false."""

    def __init__(self, radius: int = 0, p_detect: float = 1.0, p_false: float = 0.0) -> None: ...
    @property
    def radius(self) -> int: ...
    @property
    def p_detect(self) -> float: ...
    @property
    def p_false(self) -> float: ...

class _GridBackend:
    def predict(self, delta: Sequence[int], noise: Noise = None, commanded: bool = False) -> None: ...
    def update(self, contacts: Readings = None, walls: Readings = None) -> None: ...
    def apply_step(
        self,
        delta: Sequence[int],
        contacts: Readings = None,
        walls: Readings = None,
        noise: Noise = None,
        commanded: bool = False,
    ) -> None: ...
    def update_likelihood(self, likelihood: GridArray) -> None: ...
    def update_log_likelihood(self, log_likelihood: GridArray) -> None: ...
    def marginal(self) -> Marginal: ...
    def object_marginal(self, index: int) -> Marginal: ...
    def object_marginals(self) -> List[Marginal]: ...
    def map_estimate(self) -> List[int]: ...
    def entropy(self) -> float: ...
    def log_evidence(self) -> float: ...
    @property
    def num_objects(self) -> int: ...
    @property
    def grid(self) -> List[int]: ...
    def to_json(self) -> str: ...

class HistogramFilter(_GridBackend):
    """The agent alone on a grid, exact."""

    def __init__(
        self,
        grid: Grid,
        prior: Prior = None,
        sensor: Optional[ContactSensor] = None,
        boxes: Boxes = None,
    ) -> None: ...
    @staticmethod
    def from_json(json: str) -> "HistogramFilter": ...

class JointHistogram(_GridBackend):
    """The exact joint over the agent and static objects."""

    def __init__(
        self,
        grid: Grid,
        prior: Prior = None,
        objects: Optional[Sequence[Prior]] = None,
        sensor: Optional[ContactSensor] = None,
        boxes: Boxes = None,
        cell_budget: Optional[int] = None,
    ) -> None: ...
    def table(self) -> Marginal: ...
    @staticmethod
    def from_json(json: str) -> "JointHistogram": ...

class MeasurementMemoryFilter(_GridBackend):
    """Exact SLAM marginals in space linear in the number of objects."""

    def __init__(
        self,
        grid: Grid,
        prior: Prior = None,
        objects: Optional[Sequence[Prior]] = None,
        sensor: Optional[ContactSensor] = None,
        boxes: Boxes = None,
        max_branches: Optional[int] = None,
    ) -> None: ...
    @property
    def pruned_mass(self) -> float: ...
    @property
    def num_branches(self) -> int: ...
    @staticmethod
    def from_json(json: str) -> "MeasurementMemoryFilter": ...

class PointMassFilter:
    """A grid belief on a frame in world units, moved by continuous displacements."""

    def __init__(
        self,
        grid: Grid,
        prior: Prior = None,
        cell_size: float = 1.0,
        origin: Optional[Sequence[float]] = None,
        sigma0: float = 0.0,
        k: float = 0.0,
        truncate: float = 4.0,
        boundary: Literal["drop", "clamp"] = "drop",
        prune_below: Optional[float] = None,
        boxes: Boxes = None,
    ) -> None: ...
    def predict(self, displacement: Sequence[float]) -> None: ...
    def apply_step(
        self,
        delta: Sequence[int],
        walls: Readings = None,
        noise: Noise = None,
        commanded: bool = False,
        sensor: Optional[ContactSensor] = None,
    ) -> None: ...
    def update_likelihood(self, likelihood: GridArray) -> None: ...
    def update_log_likelihood(self, log_likelihood: GridArray) -> None: ...
    def marginal(self) -> Marginal: ...
    def map_estimate(self) -> List[float]: ...
    def mean_position(self) -> List[float]: ...
    def entropy(self) -> float: ...
    def log_evidence(self) -> float: ...
    @property
    def grid(self) -> List[int]: ...
    @property
    def cell_size(self) -> float: ...
    @property
    def origin(self) -> List[float]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(json: str) -> "PointMassFilter": ...

# A vectorised likelihood: the (n, d) float64 array of states in, n values out.
Likelihood = Callable[[npt.NDArray[np.float64]], npt.ArrayLike]

class ParticleFilter:
    """Particles in R^2 ("r2"), R^3 ("r3") or SE(2) ("se2", states (x, y, theta))."""

    def __init__(
        self,
        grid: Grid,
        prior: Prior = None,
        state: Optional[Literal["r2", "r3", "se2"]] = None,
        particles: int = 10000,
        seed: int = 0,
        cell_size: float = 1.0,
        origin: Optional[Sequence[float]] = None,
        motion_sigma: float = 0.0,
        heading_sigma: float = 0.0,
        ess_fraction: float = 0.5,
        scheme: Literal["multinomial", "stratified", "systematic", "residual"] = "systematic",
        regularise: bool = False,
        bandwidth: Optional[float] = None,
        bounded: bool = True,
        proposal: Literal["motion", "manifold"] = "motion",
        headings: Optional[Tuple[float, float]] = None,
        boxes: Boxes = None,
    ) -> None: ...
    def predict(self, motion: Sequence[float]) -> None: ...
    def update_likelihood(self, likelihood: Likelihood) -> None: ...
    def update_log_likelihood(self, log_likelihood: Likelihood) -> None: ...
    def apply_step(
        self,
        delta: Sequence[int],
        walls: Readings = None,
        noise: Noise = None,
        commanded: bool = False,
        sensor: Optional[ContactSensor] = None,
    ) -> None: ...
    def resample(self) -> None: ...
    def marginal(self) -> Marginal: ...
    def map_estimate(self) -> List[float]: ...
    def mean_position(self) -> List[float]: ...
    def entropy(self) -> float: ...
    def log_evidence(self) -> float: ...
    def effective_sample_size(self) -> float: ...
    @property
    def particles(self) -> npt.NDArray[np.float64]: ...
    @property
    def weights(self) -> npt.NDArray[np.float64]: ...
    @property
    def resamplings(self) -> int: ...
    @property
    def state(self) -> str: ...
    @property
    def grid(self) -> List[int]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(json: str) -> "ParticleFilter": ...

def replay(
    scenario: Union[str, "os.PathLike[str]", Dict[str, Any]],
    backend: Literal["joint", "histogram", "pmf", "particle", "mlmf"] = "joint",
    every_step: bool = False,
    *,
    particles: Optional[int] = None,
    seed: int = 0,
    proposal: Literal["motion", "manifold"] = "motion",
    max_branches: Optional[int] = None,
    cell_budget: Optional[int] = None,
    threads: int = 1,
) -> Dict[str, Any]: ...
