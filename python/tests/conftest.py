"""Shared helpers: the repository's scenario files, a driver that runs a scenario through the
Python classes step by step, and the `haptic` command-line binary (from $HAPTIC_CLI)."""

import importlib
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

import haptic

REPO = pathlib.Path(__file__).resolve().parents[2]


def optional(module):
    """An optional test dependency (Ray, SciPy): the tests that need it are skipped without
    it, unless HAPTIC_REQUIRE_OPTIONAL is set (as CI sets it), where its absence fails them."""
    if os.environ.get("HAPTIC_REQUIRE_OPTIONAL"):
        return importlib.import_module(module)
    return pytest.importorskip(module)
DATA = REPO / "tests" / "data"

# Every scenario file of tests/data (the studies' files are not scenarios).
SCENARIOS = sorted(
    p
    for d in ("golden", "golden-3d", "golden-v3")
    for p in (DATA / d).glob("*.json")
    if not p.name.endswith(".expected.json")
)


def load(path):
    with open(path) as f:
        return json.load(f)


def dims(sc):
    """The grid's sizes, x first."""
    g = sc["grid"]
    return tuple(g[k] for k in ("width", "height", "depth") if k in g)


def prior_array(spec, grid):
    """A scenario prior as weights of the grid's numpy shape (or "uniform")."""
    if spec == "uniform":
        return "uniform"
    shape = tuple(reversed(grid))
    if isinstance(spec, dict):
        b = spec["box"]
        d = len(grid)
        lo, hi = b[:d], b[d:]
        w = np.zeros(shape)
        w[tuple(slice(lo[k], hi[k] + 1) for k in reversed(range(d)))] = 1.0
        return w
    return np.asarray(spec, dtype=float)


def sensor_of(sc):
    return haptic.ContactSensor(**sc["sensor"])


def objects_of(sc):
    return len(sc.get("objects", []))


def build(backend, sc, particles=2000, seed=3, proposal="motion"):
    """The Python filter `haptic replay --backend BACKEND` would run on the scenario."""
    grid = dims(sc)
    prior = prior_array(sc["agent_prior"], grid)
    objects = [prior_array(o, grid) for o in sc.get("objects", [])]
    boxes = sc.get("map", {}).get("boxes")
    sensor = sensor_of(sc)
    if backend == "joint":
        return haptic.JointHistogram(grid, prior, objects, sensor, boxes)
    if backend == "mlmf":
        return haptic.MeasurementMemoryFilter(grid, prior, objects, sensor, boxes)
    if backend == "histogram":
        return haptic.HistogramFilter(grid, prior, sensor, boxes)
    if backend == "pmf":
        return haptic.PointMassFilter(grid, prior, boxes=boxes)
    if backend == "particle":
        return haptic.ParticleFilter(
            grid, prior, particles=particles, seed=seed, proposal=proposal, boxes=boxes
        )
    raise AssertionError(backend)


def run(backend, sc, f=None, **kw):
    """Runs every step of the scenario through a new (or the given) filter; returns it."""
    f = build(backend, sc, **kw) if f is None else f
    commanded = sc.get("motion") == "commanded"
    sensor = sensor_of(sc)
    for st in sc["steps"]:
        if backend in ("pmf", "particle"):
            f.apply_step(
                st["move"],
                walls=st.get("walls"),
                noise=st.get("noise"),
                commanded=commanded,
                sensor=sensor,
            )
        else:
            f.predict(st["move"], noise=st.get("noise"), commanded=commanded)
            f.update(contacts=st.get("contacts"), walls=st.get("walls"))
    return f


def backends_for(sc):
    """The backends that can replay the scenario (the agent-only ones need no objects; the
    joint table must fit its default budget)."""
    n = int(np.prod(dims(sc)))
    m = objects_of(sc)
    out = ["mlmf"]
    if n ** (m + 1) <= 2**27:
        out.append("joint")
    if m == 0:
        out += ["histogram", "pmf", "particle"]
    return out


def cli_path():
    """The `haptic` binary named by $HAPTIC_CLI, or None."""
    p = os.environ.get("HAPTIC_CLI")
    if p and os.path.isfile(p) and os.access(p, os.X_OK):
        return p
    return None


def cli_replay(path, backend, *args):
    """Runs the binary; returns (exit status, parsed stdout or None, stderr)."""
    exe = cli_path()
    if exe is None:
        pytest.skip("the haptic binary is not available (set HAPTIC_CLI to its path)")
    r = subprocess.run(
        [exe, "replay", "--backend", backend, *args, str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    out = json.loads(r.stdout) if r.returncode == 0 else None
    return r.returncode, out, r.stderr


def assert_close(a, b, tol=1e-12):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    assert np.max(np.abs(a - b), initial=0.0) <= tol, np.max(np.abs(a - b))
