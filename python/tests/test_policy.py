"""The policy crate from Python: Gaussian mixtures (EM, BIC, densities, conditioning,
regression, files), the speed law and the greedy, GMM and hybrid policies, the critic (LWR,
fitted policy evaluation, TD errors, Q-EM, the actor-critic iteration), checked against closed
forms computed here in numpy, and their errors."""

import json
import pathlib
import pickle
import re
import threading
import time

import numpy as np
import pytest

import haptic

# A known 2-component mixture in 2D, well separated.
TRUE_W = np.array([0.3, 0.7])
TRUE_MU = np.array([[0.0, 0.0], [5.0, 3.0]])
TRUE_S = np.array([[[1.0, 0.3], [0.3, 0.5]], [[0.8, 0.0], [0.0, 0.8]]])


def draw(n, seed=0):
    """n samples of the known mixture (numpy's own generator, independent of the Rust one)."""
    rng = np.random.default_rng(seed)
    k = rng.choice(2, size=n, p=TRUE_W)
    out = np.empty((n, 2))
    for c in range(2):
        idx = k == c
        out[idx] = rng.multivariate_normal(TRUE_MU[c], TRUE_S[c], size=idx.sum())
    return out


@pytest.fixture(scope="module")
def data():
    return draw(4000)


def by_first_coordinate(g):
    """The components ordered by their mean's first coordinate."""
    order = np.argsort(g.means[:, 0])
    return g.weights[order], g.means[order], g.covariances[order]


def gauss_logpdf(x, mu, s):
    """ln N(x; mu, s) for the rows of x, in numpy."""
    d = len(mu)
    diff = x - mu
    sol = np.linalg.solve(s, diff.T).T
    _, logdet = np.linalg.slogdet(s)
    return -0.5 * (d * np.log(2 * np.pi) + logdet + np.sum(diff * sol, axis=1))


def test_the_readme_policy_example_runs():
    text = (pathlib.Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    code = next(b for b in blocks if "SpeedLaw" in b)
    exec(compile(code, "README.md", "exec"), {})


# ---- Gmm: fitting and selection ----


def test_em_recovers_the_means_weights_and_covariances_of_a_known_mixture(data):
    g, report = haptic.Gmm.fit(data, components=2, seed=1)
    assert len(g) == 2 and g.dim == 2
    w, mu, s = by_first_coordinate(g)
    # 4000 samples: the standard errors are about 0.01 (weights) and 0.03 (means); the
    # tolerances are 3 to 4 times those.
    np.testing.assert_allclose(w, TRUE_W, atol=0.03)
    np.testing.assert_allclose(mu, TRUE_MU, atol=0.1)
    np.testing.assert_allclose(s, TRUE_S, atol=0.15)
    assert abs(w.sum() - 1.0) < 1e-12
    assert report["converged"] and report["components"] == 2
    ll = report["log_likelihood"]
    assert isinstance(ll, np.ndarray) and len(ll) == report["iterations"] + 1
    # EM's trace ends at the returned mixture's log-likelihood.
    assert abs(ll[-1] - g.log_likelihood(data)) < 1e-6 * abs(ll[-1])


def test_weighted_em_equals_em_on_repeated_data(data):
    x = data[:300]
    reps = np.arange(300) % 3 + 1
    repeated = np.repeat(x, reps, axis=0)
    init = x[[0, 1]]
    a, _ = haptic.Gmm.fit_from_means(x, init, weights=reps.astype(float), tolerance=0.0,
                                     max_iterations=50)
    b, _ = haptic.Gmm.fit_from_means(repeated, init, tolerance=0.0, max_iterations=50)
    np.testing.assert_allclose(a.means, b.means, atol=1e-9)
    np.testing.assert_allclose(a.covariances, b.covariances, atol=1e-9)
    np.testing.assert_allclose(a.weights, b.weights, atol=1e-12)


def test_bic_chooses_two_components_from_one_to_four(data):
    g, report = haptic.Gmm.select_by_bic(data, [1, 2, 3, 4], seed=2)
    assert report["chosen"] == 2 and len(g) == 2
    assert [k for k, _ in report["scores"]] == [1, 2, 3, 4]
    scores = dict(report["scores"])
    assert scores[2] == min(scores.values())
    assert report["skipped"] == [] and report["at_edge"] is None
    # The score is -2 ln L + p ln n of the chosen fit.
    p = haptic.Gmm.free_parameters(2, 2)
    assert p == g.parameters() == 11
    want = -2 * g.log_likelihood(data) + p * np.log(len(data))
    assert abs(scores[2] - want) < 1e-6 * abs(want)


def test_bic_skips_candidates_the_data_cannot_support():
    x = draw(20, seed=4)  # 20 samples: one 2D component has 5 parameters, two have 11, four 23
    g, report = haptic.Gmm.select_by_bic(x, [1, 4, 2], seed=0)
    assert [k for k, _ in report["scores"]] == [1, 2]
    assert [k for k, _ in report["skipped"]] == [4]
    assert "not fewer than the 20 samples" in report["skipped"][0][1]
    g2, r2 = haptic.Gmm.select_by_bic_bracketed(x, [1], seed=0, restarts=2)
    assert r2["scores"][0][0] == 1 and len(r2["scores"]) >= 2


def test_a_fit_releases_the_gil():
    x = draw(200_000, seed=1)
    done = threading.Event()

    def fit():
        haptic.Gmm.fit(x, components=4, seed=0, max_iterations=40, tolerance=0.0)
        done.set()

    worker = threading.Thread(target=fit)
    worker.start()
    ticks = 0
    while not done.is_set():
        ticks += 1  # Python runs here only while the fit does not hold the GIL
        time.sleep(0.001)
    worker.join()
    assert ticks >= 5, ticks


def test_a_fit_is_reproducible_for_a_seed(data):
    a, ra = haptic.Gmm.fit(data, components=3, seed=7)
    b, rb = haptic.Gmm.fit(data, components=3, seed=7)
    assert a == b and np.array_equal(ra["log_likelihood"], rb["log_likelihood"])
    # An integer seed is a fresh Generator of that seed.
    c, _ = haptic.Gmm.fit(data, components=3, seed=haptic.Generator(7))
    assert c == a
    # A Generator's stream continues: two fits from one differ, and are those of a replay.
    gen = haptic.Generator(7)
    first, _ = haptic.Gmm.fit(data, components=3, seed=gen)
    second, _ = haptic.Gmm.fit(data, components=3, seed=gen)
    assert first == a and second != a
    gen2 = haptic.Generator(7)
    haptic.Gmm.fit(data, components=3, seed=gen2)
    again, _ = haptic.Gmm.fit(data, components=3, seed=gen2)
    assert again == second
    # A generator restored from JSON continues where it was.
    g3 = haptic.Generator(3)
    g3.random()
    copy = haptic.Generator.from_json(g3.to_json())
    assert copy.random() == g3.random()
    assert pickle.loads(pickle.dumps(g3)).random() == g3.random()


# ---- Gmm: densities, sampling, files ----


def known_mixture():
    return haptic.Gmm(TRUE_W, TRUE_MU, TRUE_S)


def test_log_pdf_and_responsibilities_match_numpy():
    g = known_mixture()
    x = np.array([[0.0, 0.0], [5.0, 3.0], [2.5, 1.0], [-3.0, 7.0]])
    comp = np.stack([gauss_logpdf(x, TRUE_MU[c], TRUE_S[c]) for c in range(2)], axis=1)
    joint = comp + np.log(TRUE_W)
    want = np.logaddexp(joint[:, 0], joint[:, 1])
    np.testing.assert_allclose(g.log_pdf(x), want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(g.component_log_pdf(1, x), comp[:, 1], rtol=1e-12)
    np.testing.assert_allclose(g.responsibilities(x), np.exp(joint - want[:, None]), atol=1e-12)
    np.testing.assert_allclose(
        g.log_determinants, [np.linalg.slogdet(s)[1] for s in TRUE_S], atol=1e-12
    )
    w = np.array([1.0, 2.0, 0.5, 0.0])
    assert abs(g.log_likelihood(x, w) - float(w @ want)) < 1e-10


def test_samples_follow_the_mixture_and_are_seeded():
    g = known_mixture()
    x = g.sample(20000, seed=5)
    assert x.shape == (20000, 2)
    mean = TRUE_W @ TRUE_MU
    np.testing.assert_allclose(x.mean(axis=0), mean, atol=0.05)
    assert np.array_equal(g.sample(10, seed=5), x[:10])
    assert not np.array_equal(g.sample(10, seed=6), x[:10])


def test_the_json_format_round_trips(tmp_path):
    g, _ = haptic.Gmm.fit(draw(500), components=2, seed=3)
    obj = json.loads(g.to_json())
    assert set(obj) == {"weights", "means", "covariances"}
    np.testing.assert_array_equal(np.array(obj["means"]), g.means)
    assert haptic.Gmm.from_json(g.to_json()) == g
    path = tmp_path / "gmm.json"
    g.save(path)
    h = haptic.Gmm.load(str(path))
    assert h == g
    np.testing.assert_array_equal(h.covariances, g.covariances)
    assert pickle.loads(pickle.dumps(g)) == g


# ---- Gmm: conditioning and regression ----


def test_conditioning_a_gaussian_gives_the_closed_form():
    mu = np.array([1.0, -2.0])
    s = np.array([[2.0, 0.6], [0.6, 1.0]])
    g = haptic.Gmm([1.0], [mu], [s])
    for given, other in ((0, 1), (1, 0)):
        x = 3.0
        m = mu[other] + s[other, given] / s[given, given] * (x - mu[given])
        v = s[other, other] - s[other, given] ** 2 / s[given, given]
        c = g.condition([given], [x])
        assert len(c) == 1 and c.dim == 1
        assert abs(c.means[0, 0] - m) < 1e-12
        assert abs(c.covariances[0, 0, 0] - v) < 1e-12
        assert abs(c.weights[0] - 1.0) < 1e-12
        assert abs(g.regress([given], [x])[0] - m) < 1e-12
        mean, cov = g.regress_with_covariance([given], [x])
        assert abs(mean[0] - m) < 1e-12 and abs(cov[0, 0] - v) < 1e-12


def test_conditioning_a_mixture_weighs_the_components_by_the_given_density():
    g = known_mixture()
    x0 = np.array([2.0, 3.5, -1.0])
    # p(k | x_0) ~ pi_k N(x_0; mu_k0, S_k00); mu_k|0 = mu_k1 + S_k10 / S_k00 (x_0 - mu_k0).
    lw = np.log(TRUE_W)[None, :] + np.stack(
        [gauss_logpdf(x0[:, None], TRUE_MU[c, :1], TRUE_S[c, :1, :1]) for c in range(2)],
        axis=1,
    )
    w = np.exp(lw - np.logaddexp(lw[:, 0], lw[:, 1])[:, None])
    mk = TRUE_MU[None, :, 1] + TRUE_S[None, :, 1, 0] / TRUE_S[None, :, 0, 0] * (
        x0[:, None] - TRUE_MU[None, :, 0]
    )
    want = np.sum(w * mk, axis=1)
    for i, x in enumerate(x0):
        c = g.condition([0], [x])
        np.testing.assert_allclose(c.weights, w[i], atol=1e-12)
        np.testing.assert_allclose(c.means[:, 0], mk[i], atol=1e-12)
    # Batch regression: one row per row of values.
    out = g.regress([0], x0[:, None])
    assert out.shape == (3, 1)
    np.testing.assert_allclose(out[:, 0], want, atol=1e-12)


# ---- Policies ----


def greedy_closed_form(goal, gain, lo, hi, x):
    d = np.asarray(goal) - np.asarray(x)
    n = np.linalg.norm(d)
    return d / n * np.clip(gain * n, lo, hi)


def test_greedy_goes_to_the_goal_at_the_speed_law():
    goal, gain, lo, hi = [1.0, 0.5, 0.75], 0.2, 0.005, 0.02
    law = haptic.SpeedLaw(goal, gain, lo, hi)
    g = haptic.Greedy(law)
    # Far (capped), 6 cm (proportional), 1 cm (floored), off-axis.
    for x in ([0.0, 0.5, 0.75], [0.94, 0.5, 0.75], [1.0, 0.49, 0.75], [0.3, -0.2, 1.1]):
        v = g.velocity(x, -3.0)
        assert isinstance(v, np.ndarray) and v.shape == (3,)
        np.testing.assert_allclose(v, greedy_closed_form(goal, gain, lo, hi, x), rtol=1e-14,
                                   atol=1e-16)
        assert abs(law.speed(x) - np.linalg.norm(v)) < 1e-15
    # At the believed goal it keeps the current direction, at the least speed.
    np.testing.assert_allclose(g.velocity(goal, 0.0, [0.0, 0.0, 2.0]), [0.0, 0.0, lo])
    np.testing.assert_array_equal(g.velocity(goal, 0.0), [0.0, 0.0, 0.0])
    np.testing.assert_allclose(g.direction([0.0, 0.5, 0.75]), [1.0, 0.0, 0.0])
    # 2D, and the law's own velocity.
    law2 = haptic.SpeedLaw([1.0, 0.0], 0.5, 0.01, 0.05)
    np.testing.assert_allclose(
        haptic.Greedy(law2).velocity([0.94, 0.0], 0.0), [0.03, 0.0], atol=1e-15
    )
    np.testing.assert_allclose(law2.velocity([0.0, 3.0], [0.94, 0.0]), [0.0, 0.03], atol=1e-15)
    assert law2.goal == [1.0, 0.0] and law2.max_speed == 0.05 and law2.dim == 2


def one_component_policy_data(d, p, seed=0):
    """A random mean and a random full covariance over [direction (d), position (p), U]."""
    rng = np.random.default_rng(seed)
    n = d + p + 1
    mu = rng.normal(size=n)
    mu[:d] += 2.0  # a direction away from zero
    a = rng.normal(size=(n, n))
    s = a @ a.T / n + 0.5 * np.eye(n)
    return mu, s


@pytest.mark.parametrize("d,p", [(3, 3), (2, 2), (2, 3), (1, 2)])
def test_a_one_component_gmm_policy_follows_the_conditional_mean(d, p):
    mu, s = one_component_policy_data(d, p, seed=d * 10 + p)
    goal = np.linspace(0.5, 1.5, p)
    law = haptic.SpeedLaw(goal, 0.3, 0.001, 0.05)
    policy = haptic.GmmPolicy(haptic.Gmm([1.0], [mu], [s]), law)
    assert policy.dims == (d, p)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, u = rng.normal(size=p), rng.normal()
        given = np.append(x, u)
        # eq. 3.10: mu_o + S_og S_gg^-1 (x_g - mu_g); one component: that is the direction.
        m = mu[:d] + s[:d, d:] @ np.linalg.solve(s[d:, d:], given - mu[d:])
        want = m / np.linalg.norm(m) * np.clip(0.3 * np.linalg.norm(goal - x), 0.001, 0.05)
        policy.reset()
        v = policy.velocity(x, u)
        np.testing.assert_allclose(v, want, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(policy.direction(x, u, v), m / np.linalg.norm(m), atol=1e-12)
        assert policy.mode == 0


def opposite_policy():
    """Directions +x and -x of equal weight at the origin: [dx, dy, x, y, U]."""
    cov = np.diag([0.01, 0.01, 1.0, 1.0, 1.0])
    means = [[1.0, 0.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0, 0.0]]
    g = haptic.Gmm([0.5, 0.5], means, [cov, cov])
    return haptic.GmmPolicy(g, haptic.SpeedLaw([10.0, 10.0], 1.0, 0.01, 0.01))


def test_the_gmm_policy_keeps_its_mode_and_samples_at_the_start():
    p = opposite_policy()
    for sign, mode in ((1.0, 0), (-1.0, 1)):
        p.reset()
        d = [sign, 0.0]
        for _ in range(10):
            v = p.velocity([0.0, 0.0], 0.0, d)
            assert abs(np.linalg.norm(v) - 0.01) < 1e-12
            assert v[0] * sign > 0.0099
            d = v / np.linalg.norm(v)
        assert p.mode == mode
    # The start draws a mode by its conditional weight (one half each).
    gen = haptic.Generator(1)
    plus = 0
    for _ in range(400):
        p.reset()
        plus += p.velocity([0.0, 0.0], 0.0, seed=gen)[0] > 0
    assert 160 < plus < 240
    # Seeded draws are reproducible; the policy's own generator too.
    a, b = opposite_policy(), opposite_policy()
    starts = []
    for pol in (a, b):
        out = []
        for _ in range(20):
            pol.reset()
            out.append(pol.velocity([0.0, 0.0], 0.0)[0])
        starts.append(out)
    assert starts[0] == starts[1] and len(set(np.sign(starts[0]))) == 2
    modes = p.modes([0.0, 0.0], 0.0, 2)
    assert len(modes) == 2 and abs(modes[0][1] - 0.5) < 1e-9
    assert {round(m[0][0]) for m in modes} == {-1, 1}


def test_the_hybrid_switches_once_and_reset_rearms_it():
    away = haptic.Greedy(haptic.SpeedLaw([-1.0, 0.0], 1.0, 0.0, 1.0))
    home = haptic.Greedy(haptic.SpeedLaw([1.0, 0.0], 0.5, 0.01, 0.05))
    h = haptic.Hybrid(away, home, 0.0)
    x = [0.2, 0.1]
    np.testing.assert_allclose(
        h.velocity(x, 1.0), greedy_closed_form([-1.0, 0.0], 1.0, 0.0, 1.0, x), atol=1e-15
    )
    assert not h.switched
    want_home = greedy_closed_form([1.0, 0.0], 0.5, 0.01, 0.05, x)
    np.testing.assert_allclose(h.velocity(x, -1.0), want_home, atol=1e-15)
    assert h.switched
    np.testing.assert_allclose(h.velocity(x, 5.0), want_home, atol=1e-15)  # the switch holds
    h.reset()
    assert not h.switched and h.velocity(x, 5.0)[0] < 0
    # A GMM policy first, then Greedy: the thesis's hybrid; nested hybrids work too.
    gmm_first = haptic.Hybrid(opposite_policy(), home, 0.5)
    assert abs(gmm_first.velocity([0.0, 0.0], 1.0, [-1.0, 0.0])[0] + 0.01) < 1e-9
    np.testing.assert_allclose(
        gmm_first.velocity([0.0, 0.0], 0.0), greedy_closed_form([1.0, 0.0], 0.5, 0.01, 0.05,
                                                                [0.0, 0.0]), atol=1e-15
    )
    nested = haptic.Hybrid(h, away, -10.0)
    assert nested.velocity(x, 1.0)[0] < 0 and not nested.switched


def test_a_fitted_gmm_policy_reproduces_a_direction_field():
    # Left half: go +x; right half: go +y (3 degrees of noise).
    rng = np.random.default_rng(4)
    n = 1500
    maps = rng.random((n, 2))
    u = rng.random(n)
    angle = np.where(maps[:, 0] < 0.5, 0.0, np.pi / 2) + 0.05 * rng.normal(size=n)
    dirs = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    law = haptic.SpeedLaw([10.0, 10.0], 1.0, 0.01, 0.01)
    policy, report = haptic.GmmPolicy.fit(dirs, maps, u, [1, 2, 4], law, seed=4, tolerance=1e-6,
                                          max_iterations=100)
    assert report["chosen"] >= 2 and len(report["scores"]) == 3
    for x, want in (((0.15, 0.3), (1.0, 0.0)), ((0.85, 0.7), (0.0, 1.0))):
        policy.reset()
        v = policy.velocity(x, 0.5)
        assert np.dot(v, want) / np.linalg.norm(v) > np.cos(0.2)
    again, _ = haptic.GmmPolicy.fit(dirs, maps, u, [1, 2, 4], law, seed=4, tolerance=1e-6,
                                    max_iterations=100)
    assert again.gmm == policy.gmm


# ---- Critic ----


def test_lwr_reproduces_a_linear_function():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, size=(300, 2))
    f = lambda p: 3.0 + 2.0 * p[..., 0] - 0.5 * p[..., 1]  # noqa: E731
    lwr = haptic.Lwr(x, f(x), [0.3, 0.3], 12)
    q = rng.uniform(-0.9, 0.9, size=(50, 2))
    np.testing.assert_allclose(lwr.predict(q), f(q), atol=1e-8)
    assert abs(lwr.predict(q[0]) - f(q[0])) < 1e-8
    # With sample weights (still exact on a linear function), and outside the data.
    w = rng.uniform(0.1, 2.0, size=300)
    weighted = haptic.Lwr(x, f(x), [0.3, 0.3], 12, weights=w)
    np.testing.assert_allclose(weighted.predict(q), f(q), atol=1e-8)
    np.testing.assert_array_equal(weighted.weights, w)
    assert abs(lwr.predict([1.5, -1.5]) - f(np.array([1.5, -1.5]))) < 1e-6
    # Not a global fit: a quadratic is only approximated, and better with narrower kernels.
    lwr.set_targets(x[:, 0] ** 2)
    assert 0 < abs(lwr.predict([0.0, 0.0])) < 0.05
    assert len(lwr) == 300 and lwr.dim == 2


def chain():
    """States 0..5, the goal at 0: every step moves one state toward it, -1 per step."""
    b = np.arange(6.0)[:, None]
    nxt = np.maximum(b - 1, 0)
    r = np.where(b[:, 0] == 0, 0.0, -1.0)
    return haptic.Transitions(b, r, nxt, terminal=b[:, 0] == 0)


def test_fitted_policy_evaluation_finds_the_value_of_a_chain():
    t = chain()
    fpe = haptic.FittedPolicyEvaluation(1.0, 1e-9, 100, [0.1], 3)
    fit = fpe.evaluate(t)
    assert fit["converged"] and fit["residual"] < 1e-9
    np.testing.assert_allclose(fit["value"].predict(np.arange(6.0)[:, None]), -np.arange(6.0),
                               atol=1e-6)
    # Under the exact value every temporal-difference error is zero.
    np.testing.assert_allclose(haptic.td_errors(fit["value"], t, 1.0), 0.0, atol=1e-6)
    # Weighted with all ones: exactly the unweighted evaluation.
    w = fpe.evaluate_weighted(t, np.ones(6))
    np.testing.assert_array_equal(w["value"].targets, fit["value"].targets)
    assert len(t) == 6 and t.dim == 1 and t.terminal.tolist() == [True] + [False] * 5


def test_rescale_unit_and_q_em():
    v = np.array([-2.0, 0.0, 1.0, 3.0])
    np.testing.assert_allclose(haptic.rescale_unit(v), (v + 2.0) / 5.0, atol=1e-15)
    np.testing.assert_array_equal(haptic.rescale_unit([4.0, 4.0]), [1.0, 1.0])
    # Q-EM of one component: the weighted mean and covariance (plus the floor), eq. 4.19-4.21.
    x = draw(400, seed=9)
    q = haptic.rescale_unit(x[:, 0])
    init, _ = haptic.Gmm.fit(x, components=1)
    g, report = haptic.q_em(x, q, init, covariance_floor=1e-6)
    mean = q @ x / q.sum()
    diff = x - mean
    cov = (q[:, None] * diff).T @ diff / q.sum() + 1e-6 * np.eye(2)
    np.testing.assert_allclose(g.means[0], mean, atol=1e-10)
    np.testing.assert_allclose(g.covariances[0], cov, atol=1e-10)
    assert report["components"] == 1
    # Q-EM is EM from the mixture with the weights.
    h, _ = haptic.Gmm.fit_from_mixture(x, init, q)
    assert h == g


def test_one_actor_critic_round_is_evaluation_td_errors_and_q_em():
    rng = np.random.default_rng(3)
    m = 300
    b = rng.uniform(0.5, 5.0, size=m)
    u = np.where(rng.random(m) < 0.7, -1.0, 1.0) + 0.1 * rng.normal(size=m)
    nxt = b + 0.5 * u
    terminal = nxt <= 0.5
    t = haptic.Transitions(b[:, None], np.where(terminal, 0.0, -1.0), nxt[:, None], terminal)
    samples = np.stack([u, b], axis=1)
    init, _ = haptic.Gmm.fit(samples, components=2, seed=1)
    fpe = haptic.FittedPolicyEvaluation(0.95, 1e-6, 500, [0.5], 10)
    ac = haptic.ActorCritic(fpe, 1, [0], [1], 10.0)
    out = ac.improve(t, samples, init)
    value = fpe.evaluate(t)["value"]
    q = haptic.rescale_unit(haptic.td_errors(value, t, 0.95))
    want, _ = haptic.q_em(samples, q, init)
    assert out["policy"] == want
    np.testing.assert_array_equal(out["value"].targets, value.targets)
    (r,) = out["rounds"]
    assert r["effective_sample_size"] <= m + 1e-9
    two = haptic.ActorCritic(fpe, 2, [0], [1], 10.0).improve(t, samples, init)
    assert len(two["rounds"]) == 2 and two["policy"] != want


# ---- Errors ----


def test_bad_input_is_a_value_error_with_the_rust_message():
    x = draw(50)
    with pytest.raises(ValueError, match=r"data: expected an \(n, d\) array, got shape \(50,\)"):
        haptic.Gmm.fit(x[:, 0])
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="invalid data for samples: value 1 of sample 3 is NaN"):
        haptic.Gmm.fit(bad)
    with pytest.raises(ValueError, match="the total sample weight is -?0"):
        haptic.Gmm.fit(np.empty((0, 2)))
    with pytest.raises(ValueError, match="3 samples of positive weight for 5 components"):
        haptic.Gmm.fit(x[:3], components=5)
    with pytest.raises(ValueError, match="no candidate can be fitted"):
        haptic.Gmm.select_by_bic(x[:4], [2, 3])
    with pytest.raises(ValueError, match="2 weights for 50 samples"):
        haptic.Gmm.fit(x, weights=[1.0, 2.0])
    with pytest.raises(ValueError, match="invalid parameter components"):
        haptic.Gmm.fit(x, components=0)
    with pytest.raises(ValueError, match="tolerance"):
        haptic.Gmm.fit(x, tolerance=-1.0)
    with pytest.raises(ValueError, match="seed"):
        haptic.Gmm.fit(x, seed="one")
    g = known_mixture()
    with pytest.raises(ValueError, match=r"points: expected an \(n, 2\) array"):
        g.log_pdf(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="non-finite point"):
        g.log_pdf([[np.inf, 0.0]])
    with pytest.raises(ValueError, match="must be distinct dimensions below 2"):
        g.condition([2], [0.0])
    with pytest.raises(ValueError, match="both be non-empty"):
        g.condition([0, 1], [0.0, 0.0])
    with pytest.raises(ValueError, match="1 values for 1 given|2 values for 1 given"):
        g.regress([0], [0.0, 1.0])
    with pytest.raises(ValueError, match="the weights sum to 0.5, not 1"):
        haptic.Gmm([0.5], [[0.0]], [[[1.0]]])
    with pytest.raises(ValueError, match="not positive definite"):
        haptic.Gmm([1.0], [[0.0, 0.0]], [[[1.0, 2.0], [2.0, 1.0]]])
    with pytest.raises(ValueError, match=r"covariances: expected an array of shape \(1, 2, 2\)"):
        haptic.Gmm([1.0], [[0.0, 0.0]], [[1.0, 0.0]])
    with pytest.raises(ValueError, match="model format"):
        haptic.Gmm.from_json('{"weights": [1.0]}')
    with pytest.raises(ValueError, match="model file"):
        haptic.Gmm.load("/nonexistent/gmm.json")


def test_bad_policy_and_critic_input_is_a_value_error():
    with pytest.raises(ValueError, match="invalid parameter gain"):
        haptic.SpeedLaw([0.0, 0.0], 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="speed limits"):
        haptic.SpeedLaw([0.0, 0.0], 1.0, 0.2, 0.1)
    with pytest.raises(ValueError, match="goal: expected 1 to 3 coordinates, got 4"):
        haptic.SpeedLaw([0.0] * 4, 1.0, 0.0, 1.0)
    law = haptic.SpeedLaw([1.0, 0.0], 1.0, 0.0, 1.0)
    g = haptic.Greedy(law)
    with pytest.raises(ValueError, match="map: expected 2 coordinates, got 3"):
        g.velocity([0.0, 0.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="not finite"):
        g.velocity([np.nan, 0.0], 0.0)
    p = opposite_policy()
    with pytest.raises(ValueError, match="non-finite belief"):
        p.velocity([np.nan, 0.0], 0.0)
    with pytest.raises(ValueError, match="non-finite direction"):
        p.velocity([0.0, 0.0], 0.0, [np.inf, 0.0])
    with pytest.raises(ValueError, match="needs a mixture of dimension"):
        haptic.GmmPolicy(known_mixture(), law)
    with pytest.raises(ValueError, match="vanish_threshold"):
        haptic.GmmPolicy(opposite_policy().gmm, law, vanish_threshold=1.0)
    with pytest.raises(ValueError, match="direction 0 is"):
        haptic.GmmPolicy.fit(np.zeros((30, 2)), np.zeros((30, 2)), np.zeros(30), [1], law)
    with pytest.raises(ValueError, match="same dimension"):
        haptic.Hybrid(g, haptic.Greedy(haptic.SpeedLaw([1.0], 1.0, 0.0, 1.0)), 0.0)
    with pytest.raises(ValueError, match="threshold"):
        haptic.Hybrid(g, g, np.nan)
    with pytest.raises(ValueError, match="expected a Greedy, GmmPolicy or Hybrid"):
        haptic.Hybrid(g, law, 0.0)
    with pytest.raises(ValueError, match="bandwidths"):
        haptic.Lwr(np.zeros((3, 1)), np.zeros(3), [0.0], 2)
    with pytest.raises(ValueError, match="2 targets for 3 inputs"):
        haptic.Lwr(np.zeros((3, 1)), np.zeros(2), [1.0], 2)
    with pytest.raises(ValueError, match="a query of dimension 2 for inputs of 1"):
        haptic.Lwr(np.zeros((3, 1)), np.zeros(3), [1.0], 2).predict([0.0, 0.0])
    with pytest.raises(ValueError, match="gamma"):
        haptic.FittedPolicyEvaluation(0.0, 1e-3, 10, [1.0], 2)
    with pytest.raises(ValueError, match="3 beliefs, 3 next beliefs, 2 rewards"):
        haptic.Transitions(np.zeros((3, 1)), np.zeros(2), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="reward 1 is NaN"):
        haptic.Transitions(np.zeros((2, 1)), [0.0, np.nan], np.zeros((2, 1)))
    with pytest.raises(ValueError, match="max_ratio"):
        haptic.ActorCritic(haptic.FittedPolicyEvaluation(0.9, 1e-3, 10, [1.0], 2), 1, [0], [1],
                           1.0)
    with pytest.raises(ValueError, match="samples of dimension 1 for a mixture of 2"):
        haptic.q_em(np.zeros((3, 1)), np.ones(3), known_mixture())
