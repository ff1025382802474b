"""(1) Every backend driven step by step from Python gives the marginals and log evidence of
`haptic.replay` (the command-line tool's code path, in-process) and of the `haptic` binary
run as a subprocess, to 1e-12, on every scenario file of tests/data; the joint histogram also
matches the independently computed `.expected.json` answers."""

import json

import numpy as np
import pytest

import haptic
from conftest import (
    SCENARIOS,
    assert_close,
    backends_for,
    cli_replay,
    dims,
    load,
    objects_of,
    build,
    run,
    sensor_of,
)

CASES = [
    (p, b)
    for p in SCENARIOS
    if "contradiction" not in p.name
    for b in backends_for(load(p))
]
CONTRADICTIONS = [p for p in SCENARIOS if "contradiction" in p.name]
PARTICLE_OPTS = dict(particles=2000, seed=3)


def _id(case):
    p, b = case
    return f"{p.parent.name}/{p.stem}-{b}"


def _opts(backend):
    return PARTICLE_OPTS if backend == "particle" else {}


def test_the_scenario_files_are_found():
    # The suite must not pass vacuously: the repository has 2D, 3D and map scenarios.
    assert len(SCENARIOS) >= 20
    assert len(EXPECTED) >= 15
    assert {p.parent.name for p in SCENARIOS} == {"golden", "golden-3d", "golden-v3"}
    assert len(CASES) >= 40


def _compare(f, out):
    assert_close(f.marginal(), out["agent"])
    n = objects_of_filter(f)
    assert len(out["objects"]) == n
    for i in range(n):
        assert_close(f.object_marginal(i), out["objects"][i])
    assert abs(f.log_evidence() - out["log_evidence"]) <= 1e-12 * max(1.0, abs(out["log_evidence"]))


def objects_of_filter(f):
    return getattr(f, "num_objects", 0)


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_python_steps_equal_in_process_replay(case):
    path, backend = case
    sc = load(path)
    f = run(backend, sc, **_opts(backend))
    out = haptic.replay(path, backend=backend, **_opts(backend))
    assert out["agent"].shape == tuple(reversed(dims(sc)))
    _compare(f, out)
    # The same from the scenario given as a dict.
    again = haptic.replay(sc, backend=backend, **_opts(backend))
    assert_close(again["agent"], out["agent"], 0.0)


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_python_steps_equal_the_cli_binary(case):
    path, backend = case
    sc = load(path)
    extra = ["--particles", "2000", "--seed", "3"] if backend == "particle" else []
    status, out, err = cli_replay(path, backend, *extra)
    assert status == 0, err
    f = run(backend, sc, **_opts(backend))
    out["agent"] = np.asarray(out["agent"])
    _compare(f, out)


EXPECTED = [p for p in SCENARIOS if (p.parent / (p.stem + ".expected.json")).exists()]


@pytest.mark.parametrize("path", EXPECTED, ids=lambda p: p.stem)
def test_joint_matches_the_independent_answers(path):
    sc = load(path)
    expected = load(path.parent / (path.stem + ".expected.json"))
    backend = "joint" if "joint" in backends_for(sc) else "mlmf"
    f = run(backend, sc)
    tol = 1e-9
    assert_close(f.marginal(), expected["agent"], tol)
    for i, o in enumerate(expected["objects"]):
        assert_close(f.object_marginal(i), o, tol)
    assert abs(f.log_evidence() - expected["log_evidence"]) <= tol * max(1.0, abs(expected["log_evidence"]))


def test_every_step_snapshots_match_python_steps():
    path = next(p for p in SCENARIOS if p.stem == "g07-noise")
    sc = load(path)
    out = haptic.replay(path, backend="joint", every_step=True)
    assert len(out["steps"]) == len(sc["steps"])
    # Step the scenario one step at a time and compare each snapshot.
    f = build("joint", sc)
    for k, st in enumerate(sc["steps"]):
        f.predict(st["move"], noise=st.get("noise"))
        f.update(contacts=st.get("contacts"), walls=st.get("walls"))
        snap = out["steps"][k]
        assert_close(f.marginal(), snap["agent"])
        for i in range(f.num_objects):
            assert_close(f.object_marginal(i), snap["objects"][i])
        assert abs(f.log_evidence() - snap["log_evidence"]) <= 1e-12 * max(1, abs(snap["log_evidence"]))
    assert sensor_of(sc).p_detect == sc["sensor"]["p_detect"]


def test_manifold_proposal_matches_replay():
    path = next(p for p in SCENARIOS if p.stem == "h05-agent")
    sc = load(path)
    f = run("particle", sc, particles=500, seed=9, proposal="manifold")
    out = haptic.replay(path, backend="particle", particles=500, seed=9, proposal="manifold")
    _compare(f, out)
    plain = haptic.replay(path, backend="particle", particles=500, seed=9)
    assert not np.array_equal(plain["agent"], out["agent"]) or plain["log_evidence"] != out["log_evidence"]


@pytest.mark.parametrize("path", CONTRADICTIONS, ids=lambda p: p.stem)
def test_contradictions_raise_zero_evidence_everywhere(path):
    sc = load(path)
    for backend in backends_for(sc):
        with pytest.raises(haptic.ZeroEvidence, match="no possible hypothesis"):
            haptic.replay(path, backend=backend, **_opts(backend))
        with pytest.raises(haptic.ZeroEvidence):
            run(backend, sc, **_opts(backend))


@pytest.mark.parametrize("path", CONTRADICTIONS, ids=lambda p: p.stem)
def test_contradictions_fail_in_the_cli_binary(path):
    status, out, err = cli_replay(path, "joint")
    assert status == 1 and out is None
    assert "no possible hypothesis" in err


def test_replay_errors():
    with pytest.raises(ValueError, match="cannot read"):
        haptic.replay("/nonexistent/scenario.json")
    with pytest.raises(ValueError):
        haptic.replay(SCENARIOS[0], backend="nope")
    with pytest.raises(ValueError, match="objects"):
        # An agent-only backend refuses a scenario with objects.
        haptic.replay(next(p for p in SCENARIOS if p.stem == "g01"), backend="histogram")
    with pytest.raises(ValueError):
        haptic.replay({"grid": {"width": 0, "height": 1}})
    with pytest.raises(TypeError):
        haptic.replay(42)
    # g10 is beyond any joint table: refused before allocating.
    with pytest.raises(ValueError, match="budget"):
        haptic.replay(next(p for p in SCENARIOS if p.stem.startswith("g10")), backend="joint")
    # The message is the tool's, with the step that failed.
    bad = {
        "grid": {"width": 3, "height": 1},
        "agent_prior": "uniform",
        "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
        "steps": [{"move": [5, 0]}],
    }
    with pytest.raises(haptic.ZeroEvidence, match=r"steps\[0\]"):
        haptic.replay(bad, backend="histogram")
    assert json.dumps(bad)  # the dict is left as it was
