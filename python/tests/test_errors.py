"""(3) Bad input raises the right exception with a clear message and leaves the belief exactly
as it was (compared through the checkpoint JSON, which holds the whole state, generator
included); dtypes are converted or rejected, non-contiguous arrays work, nothing crashes."""

import numpy as np
import pytest

import haptic


def grid_filters():
    s = haptic.ContactSensor(0, 0.9, 0.1)
    return [
        haptic.HistogramFilter((4, 3), sensor=s),
        haptic.JointHistogram((4, 3), objects=["uniform"], sensor=s),
        haptic.MeasurementMemoryFilter((4, 3), objects=["uniform"], sensor=s),
    ]


def all_filters():
    return grid_filters() + [
        haptic.PointMassFilter((4, 3)),
        haptic.ParticleFilter((4, 3), particles=300, seed=1),
        haptic.ParticleFilter((4, 3), state="se2", particles=300, seed=1),
        haptic.ParticleFilter((4, 3, 2), particles=300, seed=1),
    ]


def ids(fs):
    return [f"{type(f).__name__}-{getattr(f, 'state', '')}" for f in fs]


def unchanged(f, call, exc, match=None):
    """`call(f)` raises `exc` (matching `match`) and the filter's state is as before."""
    before = f.to_json()
    marginal = f.marginal().copy()
    with pytest.raises(exc, match=match):
        call(f)
    assert f.to_json() == before
    np.testing.assert_array_equal(f.marginal(), marginal)


def moved(f):
    """A filter that has seen a step (so that a rolled-back state is not the prior)."""
    if isinstance(f, (haptic.PointMassFilter,)):
        f.predict([1.0, 0.0])
    elif isinstance(f, haptic.ParticleFilter):
        f.predict([0.1] * (3 if f.state != "r2" else 2))
        f.update_log_likelihood(lambda s: -s[:, 0])
    else:
        f.predict([1, 0])
        f.update(contacts=[False] * f.num_objects, walls=[False, None, None, None])
    return f


def test_zero_evidence_is_a_value_error():
    assert issubclass(haptic.ZeroEvidence, ValueError)
    assert haptic.ZeroEvidence.__module__ == "haptic"


@pytest.mark.parametrize("f", grid_filters(), ids=ids(grid_filters()))
def test_grid_backends_reject_bad_steps(f):
    f = moved(f)
    unchanged(f, lambda f: f.predict([1]), ValueError, "expected 2 integer")
    unchanged(f, lambda f: f.predict([1, 0, 0]), ValueError, "expected 2 integer")
    unchanged(f, lambda f: f.predict([1, 0], noise=np.ones((3, 3))), ValueError, "sum to 1")
    unchanged(f, lambda f: f.predict([1, 0], noise=np.ones((2, 2)) / 4), ValueError, r"shape \(3, 3\)")
    k = np.full((3, 3), 1 / 9)
    k[0, 0] = np.nan
    unchanged(f, lambda f: f.predict([0, 0], noise=k), ValueError)
    # Every hypothesis would leave the grid: contradictory evidence.
    unchanged(f, lambda f: f.predict([9, 0]), haptic.ZeroEvidence, "no possible hypothesis")
    unchanged(f, lambda f: f.update(walls=[True, None]), ValueError, "wall readings")
    unchanged(f, lambda f: f.update(walls=[2, None, None, None]), ValueError, "walls")
    unchanged(f, lambda f: f.update(walls="abcd"), ValueError, "walls")
    unchanged(f, lambda f: f.update(contacts=[True, True]), ValueError, "contact readings")
    # A step whose move succeeds but whose reading is refused leaves the move undone too.
    unchanged(f, lambda f: f.apply_step([1, 0], walls=[1, 1]), ValueError)
    unchanged(f, lambda f: f.object_marginal(5) and None, ValueError, "out of range")


def test_contradictory_readings_leave_the_belief_unchanged():
    perfect = haptic.ContactSensor(0, 1.0, 0.0)
    for f in [
        haptic.HistogramFilter((4, 3), sensor=perfect),
        haptic.JointHistogram((4, 3), objects=["uniform"], sensor=perfect),
        haptic.MeasurementMemoryFilter((4, 3), objects=["uniform"], sensor=perfect),
    ]:
        f.update(walls=[True, False, None, None])  # at the left wall
        contacts = [None] * f.num_objects
        unchanged(f, lambda f: f.update(contacts=contacts, walls=[False, True, None, None]), haptic.ZeroEvidence)
        # The move is allowed, the reading contradicts it: apply_step is atomic.
        unchanged(f, lambda f: f.apply_step([1, 0], contacts=contacts, walls=[True, None, None, None]), haptic.ZeroEvidence)
        # The filter still works afterwards.
        f.apply_step([1, 0], contacts=contacts, walls=[False, None, None, None])
        assert f.marginal()[:, 1].sum() == pytest.approx(1.0)


GRID_LIKELIHOOD_FILTERS = grid_filters() + [haptic.PointMassFilter((4, 3))]


@pytest.mark.parametrize("f", GRID_LIKELIHOOD_FILTERS, ids=ids(GRID_LIKELIHOOD_FILTERS))
def test_grid_likelihoods_are_checked(f):
    f = moved(f)
    good = np.ones((3, 4))
    unchanged(f, lambda f: f.update_likelihood(np.ones((4, 3))), ValueError, r"shape \(3, 4\), got shape \(4, 3\)")
    unchanged(f, lambda f: f.update_likelihood(np.ones(12)), ValueError, "shape")
    bad = good.copy()
    bad[1, 2] = np.nan
    unchanged(f, lambda f: f.update_likelihood(bad), ValueError, "NaN|nan")
    unchanged(f, lambda f: f.update_log_likelihood(bad), ValueError, "NaN|nan")
    bad[1, 2] = -1.0
    unchanged(f, lambda f: f.update_likelihood(bad), ValueError, "-1")
    bad[1, 2] = np.inf
    unchanged(f, lambda f: f.update_likelihood(bad), ValueError, "inf")
    unchanged(f, lambda f: f.update_log_likelihood(bad), ValueError, "inf")
    unchanged(f, lambda f: f.update_likelihood(np.zeros((3, 4))), haptic.ZeroEvidence)
    unchanged(f, lambda f: f.update_log_likelihood(np.full((3, 4), -np.inf)), haptic.ZeroEvidence)
    unchanged(f, lambda f: f.update_likelihood(good.astype(complex)), ValueError, "complex")
    unchanged(f, lambda f: f.update_likelihood(np.full((3, 4), "a")), ValueError, "dtype")
    unchanged(f, lambda f: f.update_likelihood([[1, 2], [3]]), ValueError)
    unchanged(f, lambda f: f.update_likelihood(None), ValueError)


@pytest.mark.parametrize("cls", [haptic.HistogramFilter, haptic.JointHistogram, haptic.PointMassFilter])
def test_dtypes_are_converted_and_layouts_copied(cls):
    rng = np.random.default_rng(0)
    lik = rng.random((3, 4))
    ints = rng.integers(0, 5, (3, 4))
    ints[0, 0] = 1

    def after(x):
        f = cls((4, 3))
        f.update_likelihood(x)
        return f.marginal()

    reference = after(lik)
    np.testing.assert_array_equal(after(lik.astype(np.float32)), after(lik.astype(np.float32).astype(np.float64)))
    np.testing.assert_array_equal(after(ints), after(ints.astype(float)))
    np.testing.assert_array_equal(after(ints > 1), after((ints > 1).astype(float)))
    np.testing.assert_array_equal(after(lik.tolist()), reference)
    # Non-contiguous views: a transposed array and a strided slice.
    np.testing.assert_array_equal(after(np.asfortranarray(lik)), reference)
    np.testing.assert_array_equal(after(lik.T.copy().T), reference)
    big = np.zeros((6, 8))
    big[::2, ::2] = lik
    assert not big[::2, ::2].flags.c_contiguous
    np.testing.assert_array_equal(after(big[::2, ::2]), reference)
    # The marginal is the Bayes posterior of the given likelihood.
    np.testing.assert_allclose(reference, lik / lik.sum(), rtol=0, atol=1e-15)


def test_constructors_reject_bad_arguments():
    with pytest.raises(ValueError, match="1 to 3 sizes"):
        haptic.HistogramFilter((2, 2, 2, 2))
    with pytest.raises(ValueError, match="1 to 3 sizes"):
        haptic.HistogramFilter(())
    with pytest.raises(ValueError):
        haptic.HistogramFilter((0, 3))
    with pytest.raises(ValueError, match=r"prior: expected an array of shape \(3, 4\)"):
        haptic.HistogramFilter((4, 3), prior=np.ones((4, 3)))
    with pytest.raises(ValueError, match="prior"):
        haptic.HistogramFilter((4, 3), prior=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not finite"):
        haptic.HistogramFilter((4, 3), prior=np.full((3, 4), np.nan))
    with pytest.raises(ValueError, match="prior"):
        haptic.HistogramFilter((4, 3), prior=-np.ones((3, 4)))
    with pytest.raises(ValueError, match="uniform"):
        haptic.HistogramFilter((4, 3), prior="everywhere")
    with pytest.raises(ValueError, match="p_detect"):
        haptic.ContactSensor(0, 1.5, 0.0)
    with pytest.raises(ValueError, match="p_false"):
        haptic.ContactSensor(0, 0.5, float("nan"))
    with pytest.raises(ValueError, match=r"objects\[1\]"):
        haptic.JointHistogram((4, 3), objects=["uniform", np.ones((2, 2))])
    with pytest.raises(ValueError, match="sequence of priors"):
        haptic.JointHistogram((4, 3), objects="uniform")
    with pytest.raises(ValueError, match="budget"):
        haptic.JointHistogram((40, 30), objects=["uniform"] * 3)
    with pytest.raises(ValueError, match="corner"):
        haptic.HistogramFilter((4, 3), boxes=[[0, 0, 1]])
    with pytest.raises(ValueError):
        haptic.HistogramFilter((4, 3), boxes=[[0, 0, 9, 9]])
    with pytest.raises(ValueError, match="needs a 3D grid"):
        haptic.ParticleFilter((4, 3), state="r3")
    with pytest.raises(ValueError, match="state"):
        haptic.ParticleFilter((4, 3), state="se3")
    with pytest.raises(ValueError, match="scheme"):
        haptic.ParticleFilter((4, 3), scheme="best")
    with pytest.raises(ValueError):
        haptic.ParticleFilter((4, 3), particles=0)
    with pytest.raises(ValueError):
        haptic.PointMassFilter((4, 3), cell_size=-1.0)
    with pytest.raises(ValueError, match="sigma0"):
        haptic.PointMassFilter((4, 3), sigma0=float("nan"))
    with pytest.raises(ValueError, match="boundary"):
        haptic.PointMassFilter((4, 3), boundary="wrap")
    with pytest.raises(ValueError, match="origin"):
        haptic.PointMassFilter((4, 3), origin=[0.0])


def test_point_mass_moves_are_checked():
    f = moved(haptic.PointMassFilter((4, 3), sigma0=0.3))
    unchanged(f, lambda f: f.predict([float("nan"), 0.0]), ValueError, "not finite")
    unchanged(f, lambda f: f.predict([1.0]), ValueError, "2 coordinates")
    unchanged(f, lambda f: f.predict([100.0, 0.0]), haptic.ZeroEvidence)
    unchanged(f, lambda f: f.apply_step([0, 0], walls=[True, True, None, None]), haptic.ZeroEvidence)


PARTICLES = [f for f in all_filters() if isinstance(f, haptic.ParticleFilter)]


@pytest.mark.parametrize("f", PARTICLES, ids=ids(PARTICLES))
def test_particle_likelihoods_are_checked(f):
    f = moved(f)
    n = f.particles.shape[0]
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: np.zeros(n + 1)), ValueError, rf"shape \({n},\)")
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: np.zeros((n, 1))), ValueError, "shape")
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: 0.0), ValueError, "shape")
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: np.where(s[:, 0] > 1, np.nan, 0.0)), ValueError, "NaN")
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: np.full(len(s), np.inf)), ValueError)
    unchanged(f, lambda f: f.update_likelihood(lambda s: -np.ones(len(s))), ValueError, "invalid likelihood")
    unchanged(f, lambda f: f.update_likelihood(lambda s: np.zeros(len(s))), haptic.ZeroEvidence)
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: np.full(len(s), -np.inf)), haptic.ZeroEvidence)
    unchanged(f, lambda f: f.update_log_likelihood(lambda s: s.astype(complex)[:, 0]), ValueError, "complex")
    unchanged(f, lambda f: f.update_likelihood(np.ones(n)), ValueError, "callable")

    def boom(s):
        raise RuntimeError("from the callable")

    unchanged(f, lambda f: f.update_log_likelihood(boom), RuntimeError, "from the callable")
    unchanged(f, lambda f: f.predict([0.0]), ValueError)
    unchanged(f, lambda f: f.predict([float("inf")] * (3 if f.state != "r2" else 2)), ValueError)


def test_particle_callable_is_called_once_with_every_state():
    f = haptic.ParticleFilter((4, 3), particles=500, seed=2, motion_sigma=0.1)
    f.predict([0.5, 0.0])
    calls = []

    def lik(states):
        calls.append(states.copy())
        return np.exp(-((states[:, 0] - 2.0) ** 2))

    particles = f.particles
    weights = f.weights
    f.update_likelihood(lik)
    assert len(calls) == 1
    assert calls[0].shape == (500, 2) and calls[0].dtype == np.float64
    np.testing.assert_array_equal(calls[0], particles)
    # Each particle got its own value: the new weights are w * l / sum(w * l) (no resampling
    # at this effective sample size).
    expected = weights * lik(particles)
    if f.resamplings == 0:
        np.testing.assert_allclose(f.weights, expected / expected.sum(), rtol=1e-12, atol=0)
    # The same update through log-likelihoods gives the same weights.
    g = haptic.ParticleFilter((4, 3), particles=500, seed=2, motion_sigma=0.1)
    g.predict([0.5, 0.0])
    g.update_log_likelihood(lambda s: -((s[:, 0] - 2.0) ** 2))
    np.testing.assert_allclose(g.weights, f.weights, rtol=1e-12, atol=1e-300)


def test_se2_states_are_x_y_theta():
    f = haptic.ParticleFilter((4, 3), state="se2", particles=200, seed=5, headings=(0.5, 0.5))
    p = f.particles
    assert p.shape == (200, 3)
    np.testing.assert_allclose(p[:, 2], 0.5)
    f.predict([1.0, 0.0, 0.25])  # one metre along the heading 0.5, then a quarter turn
    q = f.particles
    alive = f.weights > 0
    np.testing.assert_allclose(q[alive, 0], p[alive, 0] + np.cos(0.5), atol=1e-12)
    np.testing.assert_allclose(q[alive, 1], p[alive, 1] + np.sin(0.5), atol=1e-12)
    np.testing.assert_allclose(q[alive, 2], 0.75, atol=1e-12)
    unchanged(f, lambda f: f.apply_step([1, 0]), ValueError, "point states")


def test_corrupt_checkpoints_are_rejected():
    for f in all_filters():
        s = f.to_json()
        cls = type(f)
        for bad in [s[: len(s) // 2], "{}", "[1, 2]", "not json", s.replace('"version":1', '"version":99')]:
            with pytest.raises(ValueError):
                cls.from_json(bad)
    h = haptic.HistogramFilter((4, 3)).to_json()
    with pytest.raises(ValueError, match="kind|histogram|joint"):
        haptic.JointHistogram.from_json(h)
