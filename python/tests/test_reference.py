"""(2) The exact backends (HistogramFilter, JointHistogram, and the MLMF, exact under
deterministic moves) equal a brute-force Bayes filter written here in numpy, on random
scenarios in 1D, 2D and 3D: moves with motion noise, contact and wall readings, per-cell
likelihoods. The reference keeps the full joint over (agent, object_1, ..., object_M) as a
numpy array over flat cell indices (x fastest) and applies the scenario semantics literally."""

import copy
import itertools

import numpy as np
import pytest

import haptic


class BruteForce:
    """The joint table P[a, o_1, ..., o_M] over flat cell indices, and the log evidence."""

    def __init__(self, grid, prior, objects, radius, p_detect, p_false):
        self.grid = tuple(grid)
        self.cells = list(itertools.product(*[range(n) for n in reversed(grid)]))
        # cells[i] is (z, y, x) in C order: flat index i = x + w * (y + h * z).
        self.coords = [tuple(reversed(c)) for c in self.cells]
        self.n = len(self.cells)
        table = prior.reshape(-1) / prior.sum()
        for o in objects:
            table = np.multiply.outer(table, o.reshape(-1) / o.sum())
        self.table = table
        self.m = len(objects)
        self.radius, self.pd, self.pf = radius, p_detect, p_false
        self.log_evidence = 0.0

    def _index(self, c):
        if any(not (0 <= c[k] < self.grid[k]) for k in range(len(c))):
            return None
        i, stride = 0, 1
        for k, n in enumerate(self.grid):
            i += c[k] * stride
            stride *= n
        return i

    def _commit(self, table):
        z = table.sum()
        if z == 0:
            raise haptic.ZeroEvidence("reference: zero evidence")
        self.table = table / z
        self.log_evidence += np.log(z)

    def predict(self, delta, noise=None):
        d = len(self.grid)
        T = np.zeros((self.n, self.n))  # T[dest, src]
        taps = [((0,) * d, 1.0)]
        if noise is not None:
            k = np.asarray(noise, dtype=float)
            taps = [
                (tuple(reversed(tuple(i - 1 for i in idx))), k[idx])
                for idx in itertools.product(range(3), repeat=d)
                if k[idx] != 0
            ]
        for src, c in enumerate(self.coords):
            mid = tuple(c[k] + delta[k] for k in range(d))
            if self._index(mid) is None:
                continue
            for off, w in taps:
                dest = self._index(tuple(mid[k] + off[k] for k in range(d)))
                if dest is not None:
                    T[dest, src] += w
        self._commit(np.tensordot(T, self.table, axes=(1, 0)))

    def _like(self, reading, touching):
        if reading is None:
            return 1.0
        p = self.pd if touching else self.pf
        return p if reading else 1.0 - p

    def update(self, contacts=(), walls=None):
        table = self.table.copy()
        for i, r in enumerate(contacts):
            if r is None:
                continue
            C = np.array(
                [
                    [
                        self._like(r, max(abs(a[k] - o[k]) for k in range(len(a))) <= self.radius)
                        for o in self.coords
                    ]
                    for a in self.coords
                ]
            )
            shape = [1] * (self.m + 1)
            shape[0], shape[i + 1] = self.n, self.n
            table = table * C.reshape(shape)
        if walls is not None:
            W = np.ones(self.n)
            for a, c in enumerate(self.coords):
                for k in range(len(self.grid)):
                    W[a] *= self._like(walls[2 * k], c[k] == 0)
                    W[a] *= self._like(walls[2 * k + 1], c[k] == self.grid[k] - 1)
            table = table * W.reshape([self.n] + [1] * self.m)
        self._commit(table)

    def update_likelihood(self, lik):
        self._commit(self.table * lik.reshape(-1).reshape([self.n] + [1] * self.m))

    def agent(self):
        return self.table.reshape(self.n, -1).sum(axis=1).reshape(tuple(reversed(self.grid)))

    def obj(self, i):
        axes = tuple(k for k in range(self.m + 1) if k != i + 1)
        return self.table.sum(axis=axes).reshape(tuple(reversed(self.grid)))


def random_weights(rng, grid):
    w = rng.random(tuple(reversed(grid)))
    w[w < 0.3] = 0.0  # some impossible cells
    w.reshape(-1)[rng.integers(w.size)] = 1.0
    return w


def random_noise(rng, d):
    k = rng.random((3,) * d) * (rng.random((3,) * d) < 0.5)
    k[(1,) * d] += 2.0
    return k / k.sum()


GRIDS = [(7,), (4, 3), (5, 1), (3, 3, 2), (2, 3, 2)]


def sample_cell(rng, w):
    """A cell (x first) drawn from weights of the grid's numpy shape."""
    flat = w.reshape(-1) / w.sum()
    zyx = np.unravel_index(rng.choice(flat.size, p=flat), w.shape)
    return [int(c) for c in reversed(zyx)]


def scenario(rng, grid, prior, objects, sensor, steps=8, noisy=True):
    """Steps simulated from a true agent and true objects drawn from the priors, so that most
    runs never contradict themselves: moves that keep the agent inside, sampled noise offsets
    (the centre when the offset would leave the grid), readings drawn from the sensor (30% of
    them missing)."""
    radius, pd, pf = sensor
    d = len(grid)
    agent = sample_cell(rng, prior)
    objs = [sample_cell(rng, o) for o in objects]

    def read(touching):
        if rng.random() < 0.3:
            return None
        return bool(rng.random() < (pd if touching else pf))

    out = []
    for _ in range(steps):
        delta = [int(rng.integers(-1, 2)) for _ in range(d)]
        delta = [delta[k] if 0 <= agent[k] + delta[k] < grid[k] else 0 for k in range(d)]
        agent = [agent[k] + delta[k] for k in range(d)]
        noise = random_noise(rng, d) if noisy and rng.random() < 0.4 else None
        if noise is not None:
            idx = np.unravel_index(rng.choice(noise.size, p=noise.reshape(-1)), noise.shape)
            moved = [agent[k] + int(idx[d - 1 - k]) - 1 for k in range(d)]
            if all(0 <= moved[k] < grid[k] for k in range(d)):
                agent = moved
        contacts = [read(max(abs(agent[k] - o[k]) for k in range(d)) <= radius) for o in objs]
        walls = []
        for k in range(d):
            walls += [read(agent[k] == 0), read(agent[k] == grid[k] - 1)]
        out.append((delta, noise, contacts, walls))
    return out


def sensors():
    return [(0, 0.9, 0.1), (1, 0.8, 0.05), (0, 1.0, 0.0)]


def run_both(f, ref, steps):
    """Steps both; at a contradiction, checks that the filter raises ZeroEvidence and is left
    as before the step (the reference is rolled back to compare)."""
    for delta, noise, contacts, walls in steps:
        saved = copy.deepcopy(ref.__dict__)
        try:
            ref.predict(delta, noise)
            ref.update(contacts, walls)
        except haptic.ZeroEvidence:
            ref.__dict__ = saved
            with pytest.raises(haptic.ZeroEvidence):
                f.apply_step(delta, contacts=contacts, walls=walls, noise=noise)
            return False
        f.apply_step(delta, contacts=contacts, walls=walls, noise=noise)
    return True


def check(f, ref, objects=0):
    np.testing.assert_allclose(f.marginal(), ref.agent(), rtol=0, atol=1e-12)
    for i in range(objects):
        np.testing.assert_allclose(f.object_marginal(i), ref.obj(i), rtol=0, atol=1e-12)
    assert abs(f.log_evidence() - ref.log_evidence) <= 1e-12 * max(1.0, abs(ref.log_evidence))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("grid", GRIDS, ids=str)
def test_histogram_equals_brute_force(grid, seed):
    rng = np.random.default_rng(seed)
    radius, pd, pf = sensors()[seed % 3]
    prior = random_weights(rng, grid)
    f = haptic.HistogramFilter(grid, prior, haptic.ContactSensor(radius, pd, pf))
    ref = BruteForce(grid, prior, [], radius, pd, pf)
    steps = scenario(rng, grid, prior, [], (radius, pd, pf))
    completed = run_both(f, ref, steps)
    assert completed  # the simulated readings are consistent with the simulated truth
    check(f, ref)
    if completed:
        lik = rng.random(tuple(reversed(grid)))
        f.update_likelihood(lik)
        ref.update_likelihood(lik)
        check(f, ref)
        logs = np.log(rng.random(tuple(reversed(grid))))
        f.update_log_likelihood(logs)
        ref.update_likelihood(np.exp(logs))
        check(f, ref)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("m", [1, 2])
@pytest.mark.parametrize("grid", GRIDS, ids=str)
def test_joint_equals_brute_force(grid, m, seed):
    rng = np.random.default_rng(100 + seed)
    radius, pd, pf = sensors()[seed % 3]
    prior = random_weights(rng, grid)
    objects = [random_weights(rng, grid) for _ in range(m)]
    sensor = haptic.ContactSensor(radius, pd, pf)
    f = haptic.JointHistogram(grid, prior, objects, sensor)
    ref = BruteForce(grid, prior, objects, radius, pd, pf)
    steps = scenario(rng, grid, prior, objects, (radius, pd, pf))
    completed = run_both(f, ref, steps)
    assert completed  # the simulated readings are consistent with the simulated truth
    check(f, ref, m)
    # The full table too: table[o_M, ..., o_1, a] is the reference's P[a, o_1, ..., o_M]
    # with its axes reversed.
    np.testing.assert_allclose(f.table(), ref.table.transpose(), rtol=0, atol=1e-12)
    if completed:
        lik = rng.random(tuple(reversed(grid)))
        f.update_likelihood(lik)
        ref.update_likelihood(lik)
        check(f, ref, m)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("grid", GRIDS, ids=str)
def test_mlmf_equals_brute_force_under_deterministic_moves(grid, seed):
    rng = np.random.default_rng(200 + seed)
    radius, pd, pf = sensors()[seed % 3]
    m = 2
    prior = random_weights(rng, grid)
    objects = [random_weights(rng, grid) for _ in range(m)]
    f = haptic.MeasurementMemoryFilter(grid, prior, objects, haptic.ContactSensor(radius, pd, pf))
    ref = BruteForce(grid, prior, objects, radius, pd, pf)
    completed = run_both(
        f, ref, scenario(rng, grid, prior, objects, (radius, pd, pf), noisy=False)
    )
    check(f, ref, m)
    assert completed
    assert f.pruned_mass == 0.0


def test_the_reference_is_not_trivial():
    # A known answer (the README's corridor): touching the object, then one cell right.
    grid = (3, 1)
    u = np.ones((1, 3))
    ref = BruteForce(grid, u, [u], 0, 1.0, 0.0)
    ref.update([True])
    ref.predict([1, 0])
    np.testing.assert_allclose(ref.agent(), [[0, 0.5, 0.5]])
    np.testing.assert_allclose(ref.obj(0), [[0.5, 0.5, 0]])
    assert abs(ref.log_evidence - np.log(2 / 9)) < 1e-15
    f = haptic.JointHistogram(grid, objects=["uniform"], sensor=haptic.ContactSensor(0, 1.0, 0.0))
    f.update(contacts=[True])
    f.predict([1, 0])
    check(f, ref, 1)
