"""The one-step look-ahead (``expected_entropies``, ``Lookahead``, ``Plan``), the range sensor's
likelihood (``RangeLikelihood``) and ``ln_normal_cdf``, against NumPy / SciPy references: the
implementations that ``python/examples/ap_gym_agent.py`` held before they moved into the
library."""

import importlib.util
import math
import pathlib
import sys

import haptic
import numpy as np
import pytest

from conftest import optional

scipy_special = optional("scipy.special")
log_ndtr = scipy_special.log_ndtr

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "ap_gym_agent.py"


# ----------------------------------------------------------------------------------------------
# The NumPy references (the example's code before the move)
# ----------------------------------------------------------------------------------------------


def ref_range_log_likelihood(sigma, outlier, max_range, z, at_max, expected):
    """``RangeNoise.log_likelihood`` of the example, as it was."""
    s = sigma
    e = np.minimum(expected, max_range + 10.0 * s)
    lp = -0.5 * ((z - e) / s) ** 2 - math.log(s * math.sqrt(2.0 * math.pi))
    if np.any(at_max):
        lp = np.where(at_max, log_ndtr((e - max_range) / s), lp)
    return np.logaddexp(math.log1p(-outlier) + lp, math.log(outlier / max_range)).sum(-1)


def ref_entropy(p, axis=-1):
    p = p / p.sum(axis=axis, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log(p), 0.0)
    return terms.sum(axis=axis)


def ref_log_normalise(logw, axis=-1):
    logw = logw - logw.max(axis=axis, keepdims=True)
    w = np.exp(logw)
    return w / w.sum(axis=axis, keepdims=True)


def ref_expected_entropies(p, truths, actions, simulate):
    """The expected-entropy loop of the example's planners, as it was."""
    logw = np.log(p)
    h_now = float(ref_entropy(p))
    out = []
    for a in actions:
        res = simulate(a, truths)
        ll, update = res if isinstance(res, tuple) else (res, np.ones(len(truths), bool))
        h = ref_entropy(ref_log_normalise(logw[None, :] + ll))
        h[~update] = h_now
        out.append(h.mean())
    return h_now, np.array(out)


# ----------------------------------------------------------------------------------------------
# ln_normal_cdf
# ----------------------------------------------------------------------------------------------


def test_ln_normal_cdf_matches_scipy_everywhere():
    x = np.concatenate([np.linspace(-1e3, 40.0, 20001), [-1e6, -38.5, -20.0, -6.0, 0.0, 6.0, 8.0]])
    got = haptic.ln_normal_cdf(x)
    assert isinstance(got, np.ndarray) and got.shape == x.shape
    # SciPy takes the log of a number near 1 for 0 < x < 6 (absolute accuracy only there).
    np.testing.assert_allclose(got, log_ndtr(x), rtol=2e-14, atol=1e-16)


def test_ln_normal_cdf_tails_and_shapes():
    # Reference values from the Mills-ratio continued fraction in 60-digit decimal arithmetic.
    assert haptic.ln_normal_cdf(-10.0) == pytest.approx(-53.231285150512471, rel=1e-15)
    assert haptic.ln_normal_cdf(-30.0) == pytest.approx(-454.32124395634320, rel=1e-15)
    assert haptic.ln_normal_cdf(10.0) == pytest.approx(-7.6198530241605261e-24, rel=1e-14)
    assert isinstance(haptic.ln_normal_cdf(0.0), float)
    assert haptic.ln_normal_cdf(np.zeros((2, 3))).shape == (2, 3)
    assert haptic.ln_normal_cdf(-np.inf) == -np.inf and haptic.ln_normal_cdf(np.inf) == 0.0
    with pytest.raises(ValueError):
        haptic.ln_normal_cdf("x")


# ----------------------------------------------------------------------------------------------
# RangeLikelihood
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("sigma,outlier,max_range", [(0.1, 0.02, 5.0), (0.5, 1e-9, 3.0), (0.03, 0.3, 8.0)])
def test_range_likelihood_matches_the_numpy_reference(sigma, outlier, max_range):
    rng = np.random.default_rng(4)
    k, n, b = 7, 50, 8
    expected = rng.uniform(0.0, max_range * 1.2, size=(k, n, b))
    expected[rng.random(expected.shape) < 0.2] = np.inf
    z = np.minimum(rng.uniform(0.0, max_range * 1.1, size=(k, 1, b)), max_range)
    at_max = z >= max_range - 0.2
    z[at_max] = max_range
    m = haptic.RangeLikelihood(sigma, outlier, max_range)
    got = m.log_likelihood(z, at_max, expected)
    want = ref_range_log_likelihood(sigma, outlier, max_range, z, at_max, expected)
    assert got.shape == (k, n)
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    # The belief-update form: one reading of B beams against a grid of expectations.
    got = m.log_likelihood(z[0, 0], at_max[0, 0], expected[0])
    want = ref_range_log_likelihood(sigma, outlier, max_range, z[0, 0], at_max[0, 0], expected[0])
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


def test_range_likelihood_one_beam_parameters_and_errors():
    m = haptic.RangeLikelihood(0.1, 0.02, 5.0)
    assert (m.sigma, m.outlier, m.max_range) == (0.1, 0.02, 5.0)
    one = m.log_likelihood(2.0, False, 2.0)
    assert isinstance(one, float)
    assert one == pytest.approx(math.log(0.98 / (0.1 * math.sqrt(2 * math.pi)) + 0.004), abs=1e-14)
    assert m.log_likelihood([2.0], [False], [2.0]) == pytest.approx(one, abs=0)
    assert m == haptic.RangeLikelihood(0.1, 0.02, 5.0)
    import pickle

    assert pickle.loads(pickle.dumps(m)) == m
    for args in [(0.0, 0.02, 5.0), (0.1, -0.1, 5.0), (0.1, 1.1, 5.0), (0.1, 0.02, np.inf), (np.nan, 0.0, 1.0)]:
        with pytest.raises(ValueError):
            haptic.RangeLikelihood(*args)
    with pytest.raises(ValueError, match="broadcast"):
        m.log_likelihood(np.zeros(3), np.zeros(2, bool), np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        m.log_likelihood(np.nan, False, 1.0)


# ----------------------------------------------------------------------------------------------
# expected_entropies, Lookahead
# ----------------------------------------------------------------------------------------------


def _range_world(seed=0, n=300, k=24, b=8):
    """Hypotheses with expected ranges, a range model and a simulator in the LIDAR planner's
    manner: action a shifts every expected range by a per-action offset, blocked rows where the
    truth's first beam is short."""
    rng = np.random.default_rng(seed)
    w = rng.random(n) ** 3
    p = w / w.sum()
    base = rng.uniform(0.0, 6.0, size=(n, b))
    truths = rng.choice(n, size=k, p=p)
    model = haptic.RangeLikelihood(0.1, 0.02, 5.0)
    offsets = np.linspace(-1.0, 1.0, 9)

    def simulate(a, t):
        e = np.maximum(base + offsets[a], 0.0)  # (N, B)
        z = e[t]  # the truth's noise-free reading (K, B)
        at_max = z >= 5.0
        z = np.minimum(z, 5.0)
        ll = model.log_likelihood(z[:, None, :], at_max[:, None, :], e[None, :, :])
        return ll, base[t, 0] + offsets[a] > 0.5

    return p, truths, range(len(offsets)), simulate


def test_expected_entropies_match_the_numpy_reference():
    p, truths, actions, simulate = _range_world()
    plan = haptic.expected_entropies(np.log(p), truths, actions, simulate)
    h_now, want = ref_expected_entropies(p, truths, actions, simulate)
    assert plan.current == pytest.approx(h_now, abs=1e-12)
    np.testing.assert_allclose(plan.expected, want, rtol=0.0, atol=1e-12)
    assert plan.best == int(np.argmin(want))
    np.testing.assert_array_equal(plan.truths, truths)
    np.testing.assert_allclose(plan.gains, plan.current - plan.expected, rtol=0, atol=0)
    # Unnormalised log-weights give the same plan.
    again = haptic.expected_entropies(np.log(p) + 7.5, truths, actions, simulate)
    np.testing.assert_allclose(again.expected, plan.expected, rtol=0.0, atol=1e-12)


def test_expected_entropies_of_plain_arrays_and_closed_forms():
    # Two hypotheses 1/4, 3/4: action 0 tells them apart, action 1 reads nothing.
    lw = np.log([0.25, 0.75])
    prior = -(0.25 * math.log(0.25) + 0.75 * math.log(0.75))

    def simulate(a, t):
        ll = np.zeros((len(t), 2))
        if a == 0:
            ll[np.arange(len(t)), 1 - t] = -np.inf
        return ll

    calls = []
    plan = haptic.expected_entropies(lw, [0, 1, 1, 1], [0, 1], lambda a, t: calls.append(a) or simulate(a, t))
    assert calls == [0, 1]  # one call per action, with the whole batch
    assert plan.expected[0] == 0.0 and plan.expected[1] == pytest.approx(prior, abs=1e-15)
    assert plan.current == pytest.approx(prior, abs=1e-15) and plan.best == 0
    # The rows of an array are actions too.
    dirs = np.array([[1.0, 0.0], [0.0, 1.0]])
    seen = []
    haptic.expected_entropies(lw, [0], dirs, lambda d, t: seen.append(d.copy()) or np.zeros((1, 2)))
    np.testing.assert_array_equal(np.array(seen), dirs)


def test_lookahead_draws_truths_by_weight_and_is_reproducible():
    p, _, actions, simulate = _range_world(seed=3)
    la = haptic.Lookahead(500)
    assert la.samples == 500 and haptic.Lookahead().samples == 24
    a = la.plan(np.log(p), actions, simulate, seed=7)
    b = la.plan(np.log(p), actions, simulate, seed=7)
    np.testing.assert_array_equal(a.truths, b.truths)
    np.testing.assert_array_equal(a.expected, b.expected)
    # A Generator's stream continues: two plans in a row draw different truths.
    g = haptic.Generator(7)
    first, second = la.plan(np.log(p), actions, simulate, seed=g), la.plan(np.log(p), actions, simulate, seed=g)
    np.testing.assert_array_equal(first.truths, a.truths)
    assert not np.array_equal(first.truths, second.truths)
    # The draws follow the weights.
    two = haptic.Lookahead(20000).plan([0.0, math.log(3.0), -np.inf], [0], lambda _a, t: np.zeros((len(t), 3)), seed=1)
    counts = np.bincount(two.truths, minlength=3)
    assert counts[2] == 0 and abs(counts[1] / 20000 - 0.75) < 0.015
    # Same truths, same numbers as expected_entropies.
    same = haptic.expected_entropies(np.log(p), a.truths, actions, simulate)
    np.testing.assert_array_equal(same.expected, a.expected)


def test_bad_input_is_a_value_error_and_simulate_errors_propagate():
    ok = lambda _a, t: np.zeros((len(t), 3))  # noqa: E731
    lw = np.zeros(3)
    for bad_w in [[], [0.0, np.nan], [0.0, np.inf], [-np.inf, -np.inf]]:
        with pytest.raises(ValueError):
            haptic.expected_entropies(bad_w, [0], [0], ok)
    for bad_t in [[], [3], [-1], [0.5]]:
        with pytest.raises(ValueError):
            haptic.expected_entropies(lw, bad_t, [0], ok)
    with pytest.raises(ValueError, match="no actions"):
        haptic.expected_entropies(lw, [0], [], ok)
    with pytest.raises(ValueError):
        haptic.expected_entropies(lw, [0], [0], "not callable")
    with pytest.raises(ValueError, match="shape"):
        haptic.expected_entropies(lw, [0, 1], [0], lambda _a, t: np.zeros((len(t), 2)))
    with pytest.raises(ValueError, match="update"):
        haptic.expected_entropies(lw, [0, 1], [0], lambda _a, t: (np.zeros((2, 3)), np.ones(3, bool)))
    with pytest.raises(ValueError):
        haptic.expected_entropies(lw, [0], [0], lambda _a, t: np.full((1, 3), np.nan))
    with pytest.raises(ValueError, match="rules out every hypothesis"):
        haptic.expected_entropies(lw, [0], [0], lambda _a, t: np.full((1, 3), -np.inf))
    # A blocked row is not read, whatever it holds.
    plan = haptic.expected_entropies(lw, [0], [0], lambda _a, t: (np.full((1, 3), np.nan), np.zeros(1, bool)))
    assert plan.expected[0] == pytest.approx(math.log(3), abs=1e-15)

    class Boom(RuntimeError):
        pass

    def boom(_a, _t):
        raise Boom("from simulate")

    with pytest.raises(Boom, match="from simulate"):
        haptic.expected_entropies(lw, [0], [0], boom)
    with pytest.raises(ValueError):
        haptic.Lookahead(0)


# ----------------------------------------------------------------------------------------------
# The ap_gym example's planner against its former NumPy implementation
# ----------------------------------------------------------------------------------------------


def _example():
    spec = importlib.util.spec_from_file_location("ap_gym_agent", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # the dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def _old_lidar_expected_entropies(belief, rng, steps, support=256, samples=24):
    """The example's ``lidar_expected_entropies`` before the move, on the NumPy references."""
    m = belief.marginal().ravel()
    nz = np.flatnonzero(m > 0)
    p = m[nz] / m[nz].sum()
    if len(nz) > support:
        pick = rng.choice(len(nz), size=support, replace=False, p=p)
        nz, p = nz[pick], p[pick] / p[pick].sum()
    _hs, ws = belief.marginal().shape
    cells = np.stack([nz % ws, nz // ws], axis=-1).astype(np.float64)
    pos = belief.cell_positions(cells)
    truth = rng.choice(len(nz), size=samples, p=p)
    ranges_now = belief.ranges_at(pos[truth])
    logw = np.log(p)
    h_now = float(ref_entropy(p))
    noise = belief.noise
    dirs = belief.directions
    out = np.empty((len(steps), len(dirs)))
    for si, step in enumerate(steps):
        for b, d in enumerate(dirs):
            run = np.minimum(step, ranges_now[:, b])
            disp = run[:, None] * d[None, :]
            z = belief.ranges_at(pos[truth] + disp)
            at_max = z >= noise.max_range
            z = np.minimum(z, noise.max_range)
            e = belief.ranges_at(pos[None, :, :] + disp[:, None, :])
            ll = ref_range_log_likelihood(noise.sigma, noise.outlier, noise.max_range, z[:, None, :], at_max[:, None, :], e)
            h = ref_entropy(ref_log_normalise(logw[None, :] + ll))
            h[run < 1e-6] = h_now
            out[si, b] = h.mean()
    return h_now, out


def test_the_example_planner_matches_its_former_numpy_implementation():
    ex = _example()
    occupied = np.zeros((12, 14), dtype=bool)
    occupied[0, :] = occupied[-1, :] = occupied[:, 0] = occupied[:, -1] = True
    occupied[5, 3:9] = True
    occupied[7:11, 10] = True
    belief = ex.LidarBelief(occupied)
    belief.move(np.zeros(2))
    truth = np.array([[4.5, 3.5]])
    lidar = np.minimum(belief.ranges_at(truth)[0], ex.LIDAR_RANGE) / ex.LIDAR_RANGE
    belief.measure(lidar)
    for steps in ([1.0], [2.0, 4.0, 8.0]):
        h_new, new = ex.lidar_expected_entropies(belief, np.random.default_rng(5), steps)
        h_old, old = _old_lidar_expected_entropies(belief, np.random.default_rng(5), steps)
        assert h_new == pytest.approx(h_old, abs=1e-12)
        np.testing.assert_allclose(new, old, rtol=0.0, atol=1e-12)
        assert np.argmin(new) == np.argmin(old)
