"""(4) Checkpoints and pickling round-trip bit for bit: a restored filter has the same state
and continues exactly as the original would have (particle filters included: the generator's
position is part of the state)."""

import copy
import pickle

import numpy as np
import pytest

import haptic


def steps_grid(f):
    m = f.num_objects
    f.predict([1, 0], noise=[[0, 0.1, 0], [0.1, 0.6, 0.1], [0, 0.1, 0]])
    f.update(contacts=[True] + [None] * (m - 1) if m else None, walls=[False, None, True, None])
    f.predict([-1, 0])
    f.update(contacts=[False] * m, walls=[None, False, None, None])


def steps_pmf(f):
    f.predict([0.7, 0.2])
    f.update_log_likelihood(-np.arange(12.0).reshape(3, 4) / 5)


def steps_particle(f):
    d = 3 if f.state != "r2" else 2
    f.predict([0.3] * d)
    f.update_log_likelihood(lambda s: -((s[:, 0] - 1.0) ** 2))
    f.predict([-0.2] * d)
    f.update_likelihood(lambda s: 0.1 + (s[:, 1] > 1.0))


CASES = [
    (lambda: haptic.HistogramFilter((4, 3), sensor=haptic.ContactSensor(0, 0.9, 0.1)), steps_grid),
    (lambda: haptic.JointHistogram((4, 3), objects=["uniform", "uniform"], sensor=haptic.ContactSensor(0, 0.9, 0.1)), steps_grid),
    (lambda: haptic.MeasurementMemoryFilter((4, 3), objects=["uniform"], sensor=haptic.ContactSensor(1, 0.8, 0.1)), steps_grid),
    (lambda: haptic.PointMassFilter((4, 3), sigma0=0.2, k=0.05), steps_pmf),
    (lambda: haptic.ParticleFilter((4, 3), particles=400, seed=7, motion_sigma=0.05, ess_fraction=0.9), steps_particle),
    (lambda: haptic.ParticleFilter((4, 3, 2), particles=400, seed=7, motion_sigma=0.05, regularise=True, ess_fraction=0.9), steps_particle),
    (lambda: haptic.ParticleFilter((4, 3), state="se2", particles=400, seed=7, motion_sigma=0.05, heading_sigma=0.1, ess_fraction=0.9), steps_particle),
]
IDS = ["histogram", "joint", "mlmf", "pmf", "particle-r2", "particle-r3", "particle-se2"]


def same(a, b):
    assert type(a) is type(b)
    np.testing.assert_array_equal(a.marginal(), b.marginal())
    assert a.log_evidence() == b.log_evidence()
    assert a.entropy() == b.entropy()
    assert a.map_estimate() == b.map_estimate()
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize("make, steps", CASES, ids=IDS)
def test_checkpoint_and_pickle_round_trip(make, steps):
    f = make()
    steps(f)
    for restore in [
        lambda f: type(f).from_json(f.to_json()),
        lambda f: pickle.loads(pickle.dumps(f)),
        lambda f: pickle.loads(pickle.dumps(f, protocol=0)),
        copy.deepcopy,
        copy.copy,
    ]:
        g = restore(f)
        assert g is not f
        same(f, g)
        # Both continue identically (bit for bit), and independently.
        steps(f)
        steps(g)
        same(f, g)
    if isinstance(f, haptic.ParticleFilter):
        assert f.resamplings > 0  # the generator was used: its state round-tripped too


@pytest.mark.parametrize("make, steps", CASES, ids=IDS)
def test_the_state_changes_with_steps(make, steps):
    # The round trip is not trivially true: a filter that took more steps differs.
    f, g = make(), make()
    steps(f)
    steps(g)
    steps(g)
    assert f.to_json() != g.to_json()
    assert f.log_evidence() != g.log_evidence()


def test_object_marginals_survive_pickling():
    f = haptic.JointHistogram((3, 2), objects=["uniform", np.array([[0, 0, 1], [1, 0, 0]])])
    f.update(contacts=[True, None])
    g = pickle.loads(pickle.dumps(f))
    for i in range(2):
        np.testing.assert_array_equal(f.object_marginal(i), g.object_marginal(i))
    assert g.num_objects == 2 and g.grid == [3, 2]


def test_sensor_pickles():
    s = haptic.ContactSensor(2, 0.7, 0.2)
    t = pickle.loads(pickle.dumps(s))
    assert t == s and (t.radius, t.p_detect, t.p_false) == (2, 0.7, 0.2)
    assert t != haptic.ContactSensor(2, 0.7, 0.3)


def test_one_and_three_dimensional_grids_round_trip():
    for grid, delta in [((6,), [1]), ((3, 2, 4), [0, 0, -1])]:
        for f in [haptic.HistogramFilter(grid), haptic.PointMassFilter(grid), haptic.MeasurementMemoryFilter(grid, objects=["uniform"])]:
            if isinstance(f, haptic.PointMassFilter):
                f.predict([float(d) for d in delta])
            else:
                f.predict(delta)
            g = pickle.loads(pickle.dumps(f))
            assert g.grid == list(grid)
            assert g.marginal().shape == tuple(reversed(grid))
            same(f, g)
