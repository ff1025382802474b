"""Bayes filters for localisation and mapping by touch (Python bindings of haptic).

Backends (Rust, every step run with the GIL released):

- ``HistogramFilter``: the agent alone on a grid, exact.
- ``JointHistogram``: the exact joint over the agent and static objects (small grids).
- ``MeasurementMemoryFilter``: exact agent and object marginals in space linear in the objects.
- ``PointMassFilter``: a grid belief on a frame in world units, continuous displacements.
- ``ParticleFilter``: particles in R^2, R^3 or SE(2) (``state="r2" | "r3" | "se2"``).

Search policies (the policy crate, thesis chapters 3 and 4):

- ``Gmm``: Gaussian mixtures fitted by weighted EM, sized by BIC, conditioned (eq. 3.10) and
  regressed (eq. 3.11); ``Generator``, the seeded stream every random draw can read.
- ``SpeedLaw`` (eq. 3.14), ``Greedy``, ``GmmPolicy`` (section 3.5.3), ``Hybrid`` (section 3.6):
  ``velocity(map, entropy, direction)`` and ``reset()``.
- ``Lwr``, ``Transitions``, ``FittedPolicyEvaluation``, ``td_errors``, ``rescale_unit``,
  ``q_em``, ``ActorCritic``: the critic and the Q-EM actor update (section 4.5).
- ``Lookahead``, ``expected_entropies``, ``Plan``: one-step expected-entropy (information
  gain) action selection over a weighted, discrete hypothesis set, the environment a callable;
  ``RangeLikelihood`` (a range sensor's beam model) and ``ln_normal_cdf``.

Conventions (those of the scenario format): grid sizes, cells and moves are x first
(``(width, height, depth)``, ``(x, y, z)``); arrays over a grid (priors, likelihoods, marginals)
have the numpy shape ``(depth, height, width)`` in C order, ``m[z, y, x]``. Wall readings are
``[x_min, x_max, y_min, y_max, z_min, z_max]`` (the first ``2 D``), each True, False or None.

Errors are ``ValueError`` with the Rust message, or its subclass ``ZeroEvidence`` when the
evidence leaves no possible hypothesis; a failed step leaves the belief as it was.
"""

import json as _json
import os as _os
from typing import Any, Dict, Union

import numpy as _np

from ._haptic import (
    ActorCritic,
    ContactSensor,
    FittedPolicyEvaluation,
    Generator,
    Gmm,
    GmmPolicy,
    Greedy,
    HistogramFilter,
    Hybrid,
    JointHistogram,
    Lookahead,
    Lwr,
    MeasurementMemoryFilter,
    ParticleFilter,
    Plan,
    PointMassFilter,
    RangeLikelihood,
    SocketStudy,
    SpeedLaw,
    StudyPart,
    TableStudy,
    Transitions,
    ZeroEvidence,
    expected_entropies,
    ln_normal_cdf,
    q_em,
    rescale_unit,
    td_errors,
)
from ._haptic import replay_json as _replay_json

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

ZeroEvidence.__module__ = "haptic"


def _arrays(snapshot: Dict[str, Any]) -> Dict[str, Any]:
    """A snapshot of the replay output with its marginals as float64 ndarrays."""
    out = dict(snapshot)
    out["agent"] = _np.asarray(snapshot["agent"], dtype=_np.float64)
    out["objects"] = [_np.asarray(o, dtype=_np.float64) for o in snapshot.get("objects", [])]
    return out


def replay(
    scenario: Union[str, "_os.PathLike[str]", Dict[str, Any]],
    backend: str = "joint",
    every_step: bool = False,
    *,
    particles: Union[int, None] = None,
    seed: int = 0,
    proposal: str = "motion",
    max_branches: Union[int, None] = None,
    cell_budget: Union[int, None] = None,
    threads: int = 1,
) -> Dict[str, Any]:
    """Replays a scenario through a backend, as ``haptic replay`` does, in-process.

    ``scenario`` is the path of a scenario file or the scenario itself as a dict (the JSON
    object of docs/scenario-format.md). ``backend`` is ``"joint"``, ``"histogram"``,
    ``"pmf"``, ``"particle"`` or ``"mlmf"``; the keyword options are the tool's
    (``--particles`` default 100000, ``--seed``, ``--proposal``, ``--max-branches``,
    ``--cell-budget``, ``--threads``; the output is the same at any thread count).

    Returns what the tool prints, with the marginals as ndarrays: ``{"agent": array,
    "objects": [array, ...], "log_evidence": float}``, arrays shaped ``(height, width)`` or
    ``(depth, height, width)``; with ``every_step=True`` also ``"steps"``, the same after each
    step. Raises ``ZeroEvidence`` for a contradictory scenario, ``ValueError`` for any other
    error (the tool's message).
    """
    if isinstance(scenario, dict):
        source, is_path = _json.dumps(scenario, allow_nan=False), False
    elif isinstance(scenario, (str, _os.PathLike)):
        source, is_path = _os.fspath(scenario), True
    else:
        raise TypeError(
            f"scenario: expected a path or a dict, got {type(scenario).__name__}"
        )
    text = _replay_json(
        source,
        is_path,
        backend=backend,
        every_step=every_step,
        particles=particles,
        seed=seed,
        proposal=proposal,
        max_branches=max_branches,
        cell_budget=cell_budget,
        threads=threads,
    )
    out = _json.loads(text)
    result = _arrays(out)
    if "steps" in out and out["steps"] is not None:
        result["steps"] = [_arrays(s) for s in out["steps"]]
    return result


def table_study(seed: int = 3, quick: bool = False, **settings: Any) -> Dict[str, Any]:
    """The table-search study (chapter 3; docs/policies.md), whole, in this process.

    ``settings`` are those of ``TableStudy`` (``uniform_runs``, ``runs``, ``demos``,
    ``particles``, ``max_steps``, ``beta``). Returns the report as a dict: the numbers
    ``table_search --json`` prints for the same settings. The full study takes minutes.
    """
    return TableStudy(seed=seed, quick=quick, **settings).run()


def socket_study(seed: int = 7, quick: bool = False, **settings: Any) -> Dict[str, Any]:
    """The socket-search study (chapter 4; docs/policies.md), whole, in this process.

    ``settings`` are those of ``SocketStudy`` (``runs``, ``demos``, ``explore``, ``rounds``,
    ``max_steps``, ``grid``). Returns the report as a dict: the numbers
    ``socket_search --json`` prints for the same settings. The full study takes minutes.
    """
    return SocketStudy(seed=seed, quick=quick, **settings).run()
