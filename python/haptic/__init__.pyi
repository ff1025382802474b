"""Type stubs of haptic (the Rust extension haptic._haptic, re-exported here)."""

import os
from typing import Any, Callable, Dict, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__all__ = [
    "ActorCritic",
    "ContactSensor",
    "FittedPolicyEvaluation",
    "Generator",
    "Gmm",
    "GmmPolicy",
    "Greedy",
    "HistogramFilter",
    "Hybrid",
    "JointHistogram",
    "Lookahead",
    "Lwr",
    "MeasurementMemoryFilter",
    "ParticleFilter",
    "Plan",
    "PointMassFilter",
    "RangeLikelihood",
    "SocketStudy",
    "SpeedLaw",
    "StudyPart",
    "TableStudy",
    "Transitions",
    "ZeroEvidence",
    "expected_entropies",
    "ln_normal_cdf",
    "q_em",
    "replay",
    "rescale_unit",
    "socket_study",
    "table_study",
    "td_errors",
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

# ---- Search policies (the policy crate) ----

Array = npt.NDArray[np.float64]
# A seed: a non-negative integer (a fresh ChaCha8 generator) or a Generator (its stream continues).
Seed = Optional[Union[int, "Generator"]]
# A fit's report: iterations, log_likelihood (ndarray), converged, components.
FitReport = Dict[str, Any]
# A BIC report: chosen, scores [(K, BIC)], skipped [(K, reason)], at_edge (None or a string).
BicReport = Dict[str, Any]

class Generator:
    """A seeded ChaCha8 generator whose stream continues from call to call."""

    def __init__(self, seed: int = 0) -> None: ...
    def random(self) -> float: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(json: str) -> "Generator": ...

class Gmm:
    """A Gaussian mixture of K full-covariance components of dimension d (immutable)."""

    def __init__(
        self, weights: npt.ArrayLike, means: npt.ArrayLike, covariances: npt.ArrayLike
    ) -> None: ...
    @staticmethod
    def fit(
        data: npt.ArrayLike,
        weights: Optional[npt.ArrayLike] = None,
        *,
        components: int = 1,
        seed: Seed = None,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["Gmm", FitReport]: ...
    @staticmethod
    def fit_from_means(
        data: npt.ArrayLike,
        initial_means: npt.ArrayLike,
        weights: Optional[npt.ArrayLike] = None,
        *,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["Gmm", FitReport]: ...
    @staticmethod
    def fit_from_mixture(
        data: npt.ArrayLike,
        initial: "Gmm",
        weights: Optional[npt.ArrayLike] = None,
        *,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["Gmm", FitReport]: ...
    @staticmethod
    def select_by_bic(
        data: npt.ArrayLike,
        candidates: Sequence[int],
        weights: Optional[npt.ArrayLike] = None,
        *,
        seed: Seed = None,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["Gmm", BicReport]: ...
    @staticmethod
    def select_by_bic_bracketed(
        data: npt.ArrayLike,
        candidates: Sequence[int],
        weights: Optional[npt.ArrayLike] = None,
        *,
        restarts: int = 1,
        seed: Seed = None,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["Gmm", BicReport]: ...
    @staticmethod
    def free_parameters(k: int, d: int) -> int: ...
    @property
    def dim(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def weights(self) -> Array: ...
    @property
    def means(self) -> Array: ...
    @property
    def covariances(self) -> Array: ...
    @property
    def log_determinants(self) -> Array: ...
    def parameters(self) -> int: ...
    def log_pdf(self, points: npt.ArrayLike) -> Array: ...
    def component_log_pdf(self, k: int, points: npt.ArrayLike) -> Array: ...
    def responsibilities(self, points: npt.ArrayLike) -> Array: ...
    def log_likelihood(
        self, data: npt.ArrayLike, weights: Optional[npt.ArrayLike] = None
    ) -> float: ...
    def sample(self, n: int, seed: Seed = None) -> Array: ...
    def condition(self, given: Sequence[int], values: npt.ArrayLike) -> "Gmm": ...
    def regress(self, given: Sequence[int], values: npt.ArrayLike) -> Array: ...
    def regress_with_covariance(
        self, given: Sequence[int], values: npt.ArrayLike
    ) -> Tuple[Array, Array]: ...
    def to_json(self) -> str: ...
    @staticmethod
    def from_json(json: str) -> "Gmm": ...
    def save(self, path: Union[str, "os.PathLike[str]"]) -> None: ...
    @staticmethod
    def load(path: Union[str, "os.PathLike[str]"]) -> "Gmm": ...

class SpeedLaw:
    """The speed law eq. 3.14: clamp(gain * |goal - map|, min, max)."""

    def __init__(self, goal: Sequence[float], gain: float, min: float, max: float) -> None: ...
    @property
    def goal(self) -> List[float]: ...
    @property
    def gain(self) -> float: ...
    @property
    def min(self) -> float: ...
    @property
    def max_speed(self) -> float: ...
    @property
    def dim(self) -> int: ...
    def speed(self, map: Sequence[float]) -> float: ...
    def velocity(self, direction: Sequence[float], map: Sequence[float]) -> Array: ...

# A policy of the Python classes that can be part of a Hybrid.
AnyPolicy = Union["Greedy", "GmmPolicy", "Hybrid"]

class Greedy:
    """Straight from the believed position to the goal at the speed law's speed."""

    def __init__(self, speed: SpeedLaw, seed: int = 0) -> None: ...
    def velocity(
        self,
        map: Sequence[float],
        entropy: float,
        direction: Optional[Sequence[float]] = None,
        seed: Seed = None,
    ) -> Array: ...
    def direction(self, map: Sequence[float]) -> Array: ...
    def reset(self) -> None: ...
    @property
    def speed(self) -> SpeedLaw: ...

class GmmPolicy:
    """The GMM policy of section 3.5.3 over [direction (D), position (P), U]."""

    def __init__(
        self, gmm: Gmm, speed: SpeedLaw, vanish_threshold: float = 0.01, seed: int = 0
    ) -> None: ...
    @staticmethod
    def fit(
        directions: npt.ArrayLike,
        maps: npt.ArrayLike,
        entropies: npt.ArrayLike,
        candidates: Sequence[int],
        speed: SpeedLaw,
        weights: Optional[npt.ArrayLike] = None,
        *,
        seed: Seed = None,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["GmmPolicy", BicReport]: ...
    @staticmethod
    def fit_bracketed(
        directions: npt.ArrayLike,
        maps: npt.ArrayLike,
        entropies: npt.ArrayLike,
        candidates: Sequence[int],
        speed: SpeedLaw,
        weights: Optional[npt.ArrayLike] = None,
        *,
        restarts: int = 1,
        seed: Seed = None,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> Tuple["GmmPolicy", BicReport]: ...
    def velocity(
        self,
        map: Sequence[float],
        entropy: float,
        direction: Optional[Sequence[float]] = None,
        seed: Seed = None,
    ) -> Array: ...
    def direction(
        self,
        map: Sequence[float],
        entropy: float,
        direction: Optional[Sequence[float]] = None,
        seed: Seed = None,
    ) -> Array: ...
    def modes(
        self, map: Sequence[float], entropy: float, count: int = 3
    ) -> List[Tuple[Array, float]]: ...
    def reset(self) -> None: ...
    @property
    def mode(self) -> Optional[int]: ...
    @property
    def gmm(self) -> Gmm: ...
    @property
    def speed(self) -> SpeedLaw: ...
    @property
    def vanish_threshold(self) -> float: ...
    @property
    def dims(self) -> Tuple[int, int]: ...

class Hybrid:
    """first until the entropy falls below threshold, then `then` for the rest of the run."""

    def __init__(
        self, first: AnyPolicy, then: AnyPolicy, threshold: float, seed: int = 0
    ) -> None: ...
    def velocity(
        self,
        map: Sequence[float],
        entropy: float,
        direction: Optional[Sequence[float]] = None,
        seed: Seed = None,
    ) -> Array: ...
    def reset(self) -> None: ...
    @property
    def switched(self) -> bool: ...
    @property
    def threshold(self) -> float: ...

class Lwr:
    """Locally weighted regression (eq. 4.3-4.4) of a scalar function."""

    def __init__(
        self,
        inputs: npt.ArrayLike,
        targets: npt.ArrayLike,
        bandwidths: Sequence[float],
        neighbours: int,
        weights: Optional[npt.ArrayLike] = None,
    ) -> None: ...
    def predict(self, x: npt.ArrayLike) -> Union[float, Array]: ...
    def set_targets(self, targets: npt.ArrayLike) -> None: ...
    @property
    def targets(self) -> Array: ...
    @property
    def weights(self) -> Optional[Array]: ...
    @property
    def dim(self) -> int: ...
    def __len__(self) -> int: ...

class Transitions:
    """A batch of transitions (b_t, r_{t+1}, b_{t+1}, terminal)."""

    def __init__(
        self,
        beliefs: npt.ArrayLike,
        rewards: npt.ArrayLike,
        next_beliefs: npt.ArrayLike,
        terminal: Optional[npt.ArrayLike] = None,
    ) -> None: ...
    @property
    def dim(self) -> int: ...
    def __len__(self) -> int: ...
    @property
    def beliefs(self) -> Array: ...
    @property
    def next_beliefs(self) -> Array: ...
    @property
    def rewards(self) -> Array: ...
    @property
    def terminal(self) -> npt.NDArray[np.bool_]: ...

# An evaluation: value (Lwr), sweeps, residual, converged.
ValueFit = Dict[str, Any]

class FittedPolicyEvaluation:
    """Fitted policy evaluation (algorithm 4.1) with an Lwr regressor."""

    def __init__(
        self,
        gamma: float,
        epsilon: float,
        max_sweeps: int,
        bandwidths: Sequence[float],
        neighbours: int,
    ) -> None: ...
    def evaluate(self, transitions: Transitions) -> ValueFit: ...
    def evaluate_weighted(self, transitions: Transitions, weights: npt.ArrayLike) -> ValueFit: ...
    @property
    def gamma(self) -> float: ...
    @property
    def bandwidths(self) -> List[float]: ...
    @property
    def neighbours(self) -> int: ...

class ActorCritic:
    """The offline actor-critic iteration: evaluation, TD errors, Q-EM, per round."""

    def __init__(
        self,
        evaluation: FittedPolicyEvaluation,
        rounds: int,
        action: Sequence[int],
        belief: Sequence[int],
        max_ratio: float,
        *,
        max_iterations: int = 200,
        tolerance: float = 1e-6,
        covariance_floor: float = 1e-6,
    ) -> None: ...
    def improve(
        self, transitions: Transitions, samples: npt.ArrayLike, initial: Gmm
    ) -> Dict[str, Any]: ...
    @property
    def rounds(self) -> int: ...
    @property
    def action_dims(self) -> List[int]: ...
    @property
    def belief_dims(self) -> List[int]: ...
    @property
    def max_ratio(self) -> float: ...

def td_errors(value: Lwr, transitions: Transitions, gamma: float) -> Array: ...
def rescale_unit(values: npt.ArrayLike) -> Array: ...
def q_em(
    samples: npt.ArrayLike,
    td_weights: npt.ArrayLike,
    initial: Gmm,
    *,
    max_iterations: int = 200,
    tolerance: float = 1e-6,
    covariance_floor: float = 1e-6,
) -> Tuple[Gmm, FitReport]: ...

_Parts = Union["StudyPart", Sequence["StudyPart"]]
_Format = Literal["dict", "json", "text"]


def ln_normal_cdf(x: npt.ArrayLike) -> Any:
    """ln Phi(x), accurate far into both tails: a float for a number, an array otherwise."""

class RangeLikelihood:
    """A range beam: Gaussian of sigma around the expected range, uniform outlier floor over
    [0, max_range], censored Gaussian for max-range readings."""

    def __init__(self, sigma: float, outlier: float, max_range: float) -> None: ...
    @property
    def sigma(self) -> float: ...
    @property
    def outlier(self) -> float: ...
    @property
    def max_range(self) -> float: ...
    def log_likelihood(
        self, z: npt.ArrayLike, at_max: npt.ArrayLike, expected: npt.ArrayLike
    ) -> Any:
        """Summed over the last (beam) axis of the broadcast shape; a float for one beam."""

class Plan:
    """The scores of a look-ahead."""

    @property
    def current(self) -> float: ...
    @property
    def expected(self) -> Array: ...
    @property
    def best(self) -> int: ...
    @property
    def truths(self) -> npt.NDArray[np.int64]: ...
    @property
    def gains(self) -> Array: ...

# simulate(action, truths) -> (K, N) log-likelihoods, or ((K, N) log-likelihoods, (K,) update).
Simulate = Callable[[Any, npt.NDArray[np.int64]], Any]

class Lookahead:
    """One-step expected-entropy look-ahead with ``samples`` truths drawn by weight."""

    def __init__(self, samples: int = 24) -> None: ...
    @property
    def samples(self) -> int: ...
    def plan(
        self,
        log_weights: npt.ArrayLike,
        actions: Sequence[Any],
        simulate: Simulate,
        seed: Seed = None,
    ) -> Plan: ...

def expected_entropies(
    log_weights: npt.ArrayLike,
    truths: npt.ArrayLike,
    actions: Sequence[Any],
    simulate: Simulate,
) -> Plan: ...

class StudyPart:
    """What one phase of a study made; pickles, for other processes."""
    @property
    def kind(self) -> str: ...
    @property
    def study(self) -> str: ...
    def __len__(self) -> int: ...
    def to_bytes(self) -> bytes: ...
    @staticmethod
    def from_bytes(data: bytes) -> "StudyPart": ...

class TableStudy:
    """The table-search study, whole (``run``) or in phases."""
    def __init__(
        self,
        seed: int = 3,
        quick: bool = False,
        uniform_runs: Optional[int] = None,
        runs: Optional[int] = None,
        demos: Optional[int] = None,
        particles: Optional[int] = None,
        max_steps: Optional[int] = None,
        beta: Optional[float] = None,
    ) -> None: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    @property
    def demonstration_count(self) -> int: ...
    @property
    def search_count(self) -> int: ...
    def demonstrate(self, start: int = 0, stop: Optional[int] = None) -> StudyPart: ...
    def learn(self, demonstrations: _Parts) -> StudyPart: ...
    def search(self, learned: StudyPart, start: int = 0, stop: Optional[int] = None) -> StudyPart: ...
    def report(
        self, demonstrations: _Parts, learned: StudyPart, runs: _Parts, format: _Format = "dict"
    ) -> Any: ...
    def run(self, format: _Format = "dict") -> Any: ...

class SocketStudy:
    """The socket-search study, whole (``run``) or in phases."""
    def __init__(
        self,
        seed: int = 7,
        quick: bool = False,
        runs: Optional[int] = None,
        demos: Optional[int] = None,
        explore: Optional[int] = None,
        rounds: Optional[int] = None,
        max_steps: Optional[int] = None,
        grid: Optional[Tuple[int, int, int]] = None,
    ) -> None: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    @property
    def demonstration_count(self) -> int: ...
    @property
    def search_count(self) -> int: ...
    def demonstrate(self, start: int = 0, stop: Optional[int] = None) -> StudyPart: ...
    def learn(self, demonstrations: _Parts) -> StudyPart: ...
    def search(self, learned: StudyPart, start: int = 0, stop: Optional[int] = None) -> StudyPart: ...
    def report(
        self, demonstrations: _Parts, learned: StudyPart, runs: _Parts, format: _Format = "dict"
    ) -> Any: ...
    def run(self, format: _Format = "dict") -> Any: ...

def table_study(seed: int = 3, quick: bool = False, **settings: Any) -> Dict[str, Any]: ...
def socket_study(seed: int = 7, quick: bool = False, **settings: Any) -> Dict[str, Any]: ...
