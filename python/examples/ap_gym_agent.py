#!/usr/bin/env python3
"""A haptic belief agent for the 2D localisation tasks of the Active Perception Gym.

ap_gym (Schneider et al., "Tactile MNIST: Benchmarking Active Tactile Perception", 2025) asks an
agent to predict its own position at every step; the reward is 0.1 (LIDAR) or 1.0 (LightDark)
minus an action cost of 1e-3 |a|^2 minus the prediction loss, a normalised mean squared error.

This script keeps a haptic Bayes filter over the position and acts on the observation alone:

* ``LIDARLocRooms-v0`` / ``LIDARLocMaze-v0``: a ``haptic.HistogramFilter`` on a grid ``--subdiv``
  times finer than the map's pixels, uniform over the free space of the map the observation
  carries. The odometry (exact, in the observation) moves it by whole cells; the sub-cell rest
  of the displacement is kept aside and added to every cell's position. The 8 LIDAR ranges
  weigh it through one ``update_log_likelihood`` per step, from a table of the expected range
  of every beam from every point of a lattice finer still, ray-marched once per episode.
* ``LightDark-v0``: a ``haptic.PointMassFilter`` on ``[-1, 1]^2``, moved by the commanded
  displacement (sub-cell, interpolated) and weighed by the Gaussian whose standard deviation
  the environment's brightness sets at each cell.

The prediction is the belief's mean (the MSE loss is minimised by the posterior mean). The
``info`` agent picks, among the 8 compass directions at full step and staying, the action whose
expected posterior entropy after one step is lowest, estimated from a few hypotheses sampled
from the belief; the ``random`` agent moves at random with the same belief and prediction; the
``centre`` agent moves at random and predicts the centre of the map.

The agents never read ``info["prediction"]["target"]``; the script reads it only to draw the
truth in the ``--plot`` figure, after the episode has been played.

What is the library's and what is this script's: the range sensor's likelihood (a Gaussian
around the expected range, a uniform outlier floor, a censored Gaussian for max-range readings)
is ``haptic.RangeLikelihood``, the log normal CDF of LightDark's clipped readings is
``haptic.ln_normal_cdf``, and the one-step expected-entropy planner (posterior entropies per
action and truth, their mean, the best action) is ``haptic.expected_entropies``, which calls
back into this script once per action with the batch of sampled truths. What stays here is a
model of these particular environments, not a library algorithm: the ray marcher that mimics
ap_gym's shapely corner semantics and its range table, the LightDark brightness law and its
censored Gaussian, the envs' constants, the odometry quirk of the first step, how an action
moves a hypothesis (stopped at walls; out of bounds), and the draws of the hypotheses and
truths (from numpy's generator, so a seed gives the same runs as before).

    python ap_gym_agent.py --env LIDARLocRooms-v0 --episodes 100 --seed 0 --json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import haptic
import numpy as np

# The environments' constants (ap_gym 0.7, envs/lidar_localization2d.py and envs/light_dark.py).
LIDAR_RANGE = 5.0  # LIDARLocalization2DEnv's default lidar_range, in map pixels
LIDAR_EPS = 1e-3  # the env subtracts this from every hit distance
RANGE_SIGMA = 0.1  # the range model's noise, map pixels (covers the lattice rounding)
RANGE_OUTLIER = 0.02  # the range model's uniform floor
LIGHT_POS = np.array([0.0, -0.7])
LIGHT_HEIGHT = 0.2
LIGHT_NOISE = 0.3  # std = LIGHT_NOISE * (1 - brightness)
LIGHT_STEP = 0.15  # a unit action moves the LightDark agent this far


# ----------------------------------------------------------------------------------------------
# Small helpers
# ----------------------------------------------------------------------------------------------


def entropy(p: np.ndarray, axis: int = -1) -> np.ndarray:
    """Shannon entropy in nats of (unnormalised, non-negative) weights along ``axis`` (for the
    plot's titles)."""
    p = p / p.sum(axis=axis, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log(p), 0.0)
    return terms.sum(axis=axis)


def compass_directions(n: int = 8) -> np.ndarray:
    """The ``n`` unit beam directions of the env, angles ``linspace(-pi, pi, n)``, as (x, y).

    Components below 1e-9 are set to zero, so that axis-aligned beams stay on their axis.
    """
    angles = np.linspace(-np.pi, np.pi, n, endpoint=False)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    d[np.abs(d) < 1e-9] = 0.0
    return d


def ray_distances(
    occupied: np.ndarray, origins: np.ndarray, directions: np.ndarray, max_range: float
) -> np.ndarray:
    """Distance from every origin to the first occupied pixel along every direction.

    Vectorised ray marching pixel by pixel (the DDA traversal of Amanatides and Woo): every
    ray steps to the nearer of its next vertical and horizontal pixel boundary, so the
    distance is exact for the pixel map, not quantised to a marching step. Pixels outside the
    map count as occupied.

    A ray through a pixel corner (diagonal beams from pixel centres) hits there if the pixel
    it enters diagonally is occupied. If only a pixel beside the corner is, the ray merely
    touches the walls at a point, and the env (shapely's intersection of the beam with the
    walls) then reports a range of 0 if that touch is all it meets, the nearest touch if it
    meets several, and the full range if it also hits a wall further on; this mimics that.

    occupied: (H, W) bool, ``occupied[y, x]``; origins: (P, 2) points (x, y) in pixels;
    directions: (B, 2) unit vectors. Returns (P, B) float64, ``inf`` where nothing is hit
    within ``max_range``.
    """
    h, w = occupied.shape

    def occ(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        return ~inside | occupied[np.clip(iy, 0, h - 1), np.clip(ix, 0, w - 1)]

    ox, oy = origins[:, 0:1], origins[:, 1:2]
    dx, dy = directions[None, :, 0], directions[None, :, 1]
    shape = (origins.shape[0], directions.shape[0])
    ix = np.broadcast_to(np.floor(ox).astype(np.int64), shape).copy()
    iy = np.broadcast_to(np.floor(oy).astype(np.int64), shape).copy()
    sx = np.broadcast_to(np.sign(dx).astype(np.int64), shape)
    sy = np.broadcast_to(np.sign(dy).astype(np.int64), shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        tdx = np.broadcast_to(np.where(dx != 0, 1.0 / np.abs(dx), np.inf), shape)
        tdy = np.broadcast_to(np.where(dy != 0, 1.0 / np.abs(dy), np.inf), shape)
        tmx = np.where(dx > 0, (ix + 1 - ox) / dx, np.where(dx < 0, (ix - ox) / dx, np.inf))
        tmy = np.where(dy > 0, (iy + 1 - oy) / dy, np.where(dy < 0, (iy - oy) / dy, np.inf))
    dist = np.full(shape, np.inf)
    dist[occ(ix, iy)] = 0.0
    touches = np.zeros(shape, dtype=np.int64)
    first_touch = np.full(shape, np.inf)
    active = np.isinf(dist)
    while active.any():
        a = np.nonzero(active)
        cx, cy, mx_, my_ = ix[a], iy[a], tmx[a], tmy[a]
        t = np.minimum(mx_, my_)
        tie = np.abs(mx_ - my_) <= 1e-9
        step_x = (mx_ < my_) | tie
        step_y = (my_ < mx_) | tie
        nx, ny = cx + sx[a] * step_x, cy + sy[a] * step_y
        hit = occ(nx, ny)
        within = t <= max_range
        touch = tie & ~hit & (occ(cx + sx[a], cy) | occ(cx, cy + sy[a])) & within
        first_touch[a] = np.where(touch & (touches[a] == 0), t, first_touch[a])
        touches[a] += touch
        ix[a], iy[a] = nx, ny
        tmx[a] = np.where(step_x, mx_ + tdx[a], mx_)
        tmy[a] = np.where(step_y, my_ + tdy[a], my_)
        got = hit & within
        dist[a[0][got], a[1][got]] = t[got]
        active[a] = ~hit & within
    touched = touches > 0
    dist[touched & np.isfinite(dist)] = max_range + LIDAR_EPS  # a touch and a hit: full range
    dist[touched & np.isinf(dist) & (touches == 1)] = LIDAR_EPS  # one touch alone: 0
    several = touched & np.isinf(dist) & (touches > 1)
    dist[several] = first_touch[several]  # several touches: the nearest
    return dist


# ----------------------------------------------------------------------------------------------
# The LIDAR localisation belief
# ----------------------------------------------------------------------------------------------


def range_model(sigma: float = RANGE_SIGMA) -> haptic.RangeLikelihood:
    """The range model: ``haptic.RangeLikelihood``, a Gaussian of ``sigma`` pixels around the
    expected range mixed with a uniform floor of weight ``RANGE_OUTLIER`` over
    ``[0, LIDAR_RANGE]``; a max-range reading has the probability that the Gaussian reaches
    past the range (a censored Gaussian)."""
    return haptic.RangeLikelihood(sigma, RANGE_OUTLIER, LIDAR_RANGE)


@dataclass
class LidarBelief:
    """A HistogramFilter over the agent's position in a LIDAR localisation map.

    The grid has ``subdiv`` (odd) cells per map pixel, so that the pixel centres, where the env
    starts the agent, are cell centres; every hypothesis sits at its cell's centre plus the
    sub-cell rest ``resid`` (in cells) of the odometry, so the truth is always exactly one of
    them. ``table`` holds the expected range of every beam from the points of a lattice
    ``lattice`` times finer than the grid (``lattice`` odd: it contains the cell centres).
    """

    occupied: np.ndarray
    subdiv: int = 3
    lattice: int = 3
    noise: haptic.RangeLikelihood = field(default_factory=range_model)
    directions: np.ndarray = field(default_factory=compass_directions)
    filter: haptic.HistogramFilter = field(init=False)
    table: np.ndarray = field(init=False)
    shift: np.ndarray = field(init=False)
    resid: np.ndarray = field(init=False)
    last_odometry: np.ndarray | None = field(init=False, default=None)
    prior: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if self.subdiv % 2 == 0 or self.lattice % 2 == 0:
            raise ValueError("subdiv and lattice must be odd (pixel centres must be lattice points)")
        h, w = self.occupied.shape
        s = self.subdiv
        self.size = np.array([w, h], dtype=np.float64)
        free_px = ~self.occupied
        self.prior = np.repeat(np.repeat(free_px, s, axis=0), s, axis=1).astype(np.float64)
        self.filter = haptic.HistogramFilter((w * s, h * s), prior=self.prior)
        self.table = self._range_table()
        self.shift = np.zeros(2, dtype=np.int64)
        self.resid = np.zeros(2)
        gx, gy = np.meshgrid(np.arange(w * s), np.arange(h * s))
        self.cell_xy = np.stack([gx, gy], axis=-1).astype(np.float64)  # (h s, w s, 2), x first

    def _range_table(self) -> np.ndarray:
        """Expected ranges (pixels, ``inf`` = no hit) of every beam from every lattice point."""
        h, w = self.occupied.shape
        n = self.subdiv * self.lattice
        ux, uy = np.meshgrid((np.arange(w * n) + 0.5) / n, (np.arange(h * n) + 0.5) / n)
        pts = np.stack([ux.ravel(), uy.ravel()], axis=-1)
        d = ray_distances(self.occupied, pts, self.directions, self.noise.max_range)
        d = np.maximum(d - LIDAR_EPS, 0.0)
        return d.reshape(h * n, w * n, -1).astype(np.float32)

    def ranges_at(self, xy: np.ndarray) -> np.ndarray:
        """Expected ranges at points ``xy`` (..., 2) in pixels: the nearest lattice point's."""
        n = self.subdiv * self.lattice
        hn, wn = self.table.shape[:2]
        u = np.clip(np.floor(xy[..., 0] * n).astype(np.int64), 0, wn - 1)
        v = np.clip(np.floor(xy[..., 1] * n).astype(np.int64), 0, hn - 1)
        return self.table[v, u].astype(np.float64)

    def cell_positions(self, cells: np.ndarray) -> np.ndarray:
        """World positions (pixels) of the hypotheses of ``cells`` (..., 2) (x, y cell indices)."""
        return (cells + 0.5 + self.resid) / self.subdiv

    def move(self, odometry_px: np.ndarray) -> bool:
        """Moves the belief to the odometry ``odometry_px`` (displacement from the start, pixels).

        Whole cells go to ``HistogramFilter.predict``; the rest stays in ``resid``. Returns
        whether the agent moved since the last call.
        """
        u = odometry_px * self.subdiv
        k = np.rint(u).astype(np.int64)
        delta = k - self.shift
        if np.any(delta != 0):
            try:
                self.filter.predict([int(delta[0]), int(delta[1])])
            except haptic.ZeroEvidence:
                self._restart()
                self.filter.predict([int(delta[0]), int(delta[1])])
        self.shift = k
        moved = self.last_odometry is None or bool(np.any(np.abs(odometry_px - self.last_odometry) > 1e-6))
        self.last_odometry = odometry_px.copy()
        self.resid = u - k
        return moved

    def measure(self, lidar: np.ndarray) -> None:
        """Weighs the belief by the LIDAR readings (normalised to [0, 1] as the env gives them)."""
        z = lidar.astype(np.float64) * self.noise.max_range
        at_max = lidar >= 1.0 - 1e-6
        expected = self.ranges_at(self.cell_positions(self.cell_xy))
        ll = self.noise.log_likelihood(z, at_max, expected)
        try:
            self.filter.update_log_likelihood(ll)
        except haptic.ZeroEvidence:
            self._restart()
            self.filter.update_log_likelihood(ll)

    def _restart(self) -> None:
        """Starts again from the free-space prior (when the evidence ruled everything out)."""
        self.filter = haptic.HistogramFilter(self.filter.grid, prior=self.prior)

    def marginal(self) -> np.ndarray:
        """The belief, numpy shape (H subdiv, W subdiv)."""
        return self.filter.marginal()

    def mean(self) -> np.ndarray:
        """The posterior mean position in pixels (x, y)."""
        m = self.marginal()
        return (m[..., None] * self.cell_positions(self.cell_xy)).sum(axis=(0, 1)) / m.sum()

    def prediction(self) -> np.ndarray:
        """The env's prediction: the mean position normalised to [-1, 1]."""
        return (self.mean() / self.size * 2.0 - 1.0).astype(np.float32)


def lidar_expected_entropies(
    belief: LidarBelief,
    rng: np.random.Generator,
    steps: Sequence[float],
    support: int = 256,
    samples: int = 24,
) -> tuple[float, np.ndarray]:
    """Expected posterior entropy after moving along each beam direction ``steps`` pixels.

    The hypothesis set is up to ``support`` cells drawn from the belief (all of them if fewer
    have mass), weighted by their belief; ``samples`` of them, drawn by weight, play the truth.
    For a truth i and a direction b, the agent would move ``min(step, range_ib)`` (stopped by
    the wall, as the env does), read the lattice's ranges there, and every hypothesis j would
    be moved by the same measured displacement and weighed by the range model. A move that is
    blocked at once brings no update (a repeated reading from the same pose is not independent
    evidence for this noise-free sensor). The entropies are ``haptic.expected_entropies``'s;
    this function is the environment (the hypotheses, the moves, the readings). Returns the
    current entropy of the hypothesis set and an array (len(steps), B) of expected entropies.
    """
    m = belief.marginal().ravel()
    nz = np.flatnonzero(m > 0)
    p = m[nz] / m[nz].sum()
    if len(nz) > support:
        pick = rng.choice(len(nz), size=support, replace=False, p=p)
        nz, p = nz[pick], p[pick] / p[pick].sum()
    _hs, ws = belief.marginal().shape
    cells = np.stack([nz % ws, nz // ws], axis=-1).astype(np.float64)
    pos = belief.cell_positions(cells)  # (N, 2)
    truth = rng.choice(len(nz), size=samples, p=p)
    ranges_now = belief.ranges_at(pos[truth])  # (K, B)
    dirs = belief.directions
    noise = belief.noise

    def simulate(action: tuple[float, int], truths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (K, N) log-likelihoods of the hypotheses given each truth's reading after the
        move, and which truths moved at all (a move blocked at once brings no update)."""
        step, b = action
        run = np.minimum(step, ranges_now[:, b])  # (K,)
        disp = run[:, None] * dirs[b][None, :]  # (K, 2)
        z = belief.ranges_at(pos[truths] + disp)  # (K, B)
        at_max = z >= noise.max_range
        z = np.minimum(z, noise.max_range)
        e = belief.ranges_at(pos[None, :, :] + disp[:, None, :])  # (K, N, B)
        return noise.log_likelihood(z[:, None, :], at_max[:, None, :], e), run >= 1e-6

    actions = [(step, b) for step in steps for b in range(len(dirs))]
    plan = haptic.expected_entropies(np.log(p), truth, actions, simulate)
    return plan.current, plan.expected.reshape(len(steps), len(dirs))


# ----------------------------------------------------------------------------------------------
# The LightDark belief
# ----------------------------------------------------------------------------------------------


def light_dark_std(xy: np.ndarray) -> np.ndarray:
    """The env's observation noise standard deviation at positions ``xy`` (..., 2)."""
    d2 = np.sum((xy - LIGHT_POS) ** 2, axis=-1) + LIGHT_HEIGHT**2
    return LIGHT_NOISE * (1.0 - LIGHT_HEIGHT**2 / d2)


@dataclass
class LightDarkBelief:
    """A PointMassFilter over the LightDark agent's position in [-1, 1]^2.

    The likelihood of a noisy position z at a cell centre x is the env's Gaussian
    N(z; x, s(x)^2 I), with s(x)^2 widened by half a cell squared (the cell's own extent and
    the interpolation spread of sub-cell moves), and censored at the env's clip of +-2.
    """

    cells: int = 128
    filter: haptic.PointMassFilter = field(init=False)

    def __post_init__(self) -> None:
        self.cell = 2.0 / self.cells
        self.filter = haptic.PointMassFilter(
            (self.cells, self.cells), prior="uniform", cell_size=self.cell, origin=[-1.0, -1.0]
        )
        c = -1.0 + (np.arange(self.cells) + 0.5) * self.cell
        gx, gy = np.meshgrid(c, c)
        self.xy = np.stack([gx, gy], axis=-1)  # (cells, cells, 2), x first

    def log_likelihood(self, z: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """log p(z | positions xy (..., 2)) of the env's noisy position reading z (2,)."""
        s = np.sqrt(light_dark_std(xy) ** 2 + (0.5 * self.cell) ** 2)[..., None]
        lp = -0.5 * ((z - xy) / s) ** 2 - np.log(s * math.sqrt(2.0 * math.pi))
        hi, lo = z >= 2.0 - 1e-6, z <= -2.0 + 1e-6
        if np.any(hi) or np.any(lo):  # a clipped reading: the probability of the clip
            lp = np.where(hi, haptic.ln_normal_cdf((xy - 2.0) / s), lp)
            lp = np.where(lo, haptic.ln_normal_cdf((-2.0 - xy) / s), lp)
        return lp.sum(-1)

    def measure(self, z: np.ndarray) -> None:
        """Weighs the belief by the noisy position ``z``."""
        self.filter.update_log_likelihood(self.log_likelihood(z.astype(np.float64), self.xy))

    def move(self, action: np.ndarray) -> None:
        """Moves the belief by the commanded displacement (the env's, exact)."""
        a = np.asarray(action, dtype=np.float64)
        n = np.linalg.norm(a)
        if n > 1.0:
            a = a / n
        d = a * LIGHT_STEP
        if np.any(d != 0):
            self.filter.predict([float(d[0]), float(d[1])])

    def marginal(self) -> np.ndarray:
        """The belief, numpy shape (cells, cells)."""
        return self.filter.marginal()

    def prediction(self) -> np.ndarray:
        """The posterior mean position, already in the env's [-1, 1] coordinates."""
        return np.asarray(self.filter.mean_position(), dtype=np.float32)


def light_dark_expected_entropies(
    belief: LightDarkBelief,
    rng: np.random.Generator,
    directions: np.ndarray,
    support: int = 512,
    samples: int = 48,
) -> tuple[float, np.ndarray, np.ndarray]:
    """Expected posterior entropy after one move along each of ``directions`` (unit vectors).

    Hypotheses and truths are drawn from the belief as in ``lidar_expected_entropies``; each
    truth's reading is drawn from the env's noise at its new position (the same draws for every
    direction; the entropies are ``haptic.expected_entropies``'s). Returns the entropy of the
    hypothesis set now, the expected entropies (D,) and the belief's probability (D,) that the
    move takes the agent out of bounds (which ends the episode), summed over the whole grid.
    """
    full = belief.marginal()
    p_out = np.array(
        [
            full[np.any(np.abs(belief.xy + d * LIGHT_STEP) >= 1.0, axis=-1)].sum() / full.sum()
            for d in directions
        ]
    )
    m = full.ravel()
    nz = np.flatnonzero(m > 0)
    p = m[nz] / m[nz].sum()
    if len(nz) > support:
        pick = rng.choice(len(nz), size=support, replace=False, p=p)
        nz, p = nz[pick], p[pick] / p[pick].sum()
    pos = belief.xy.reshape(-1, 2)[nz]
    truth = rng.choice(len(nz), size=samples, p=p)
    noise = rng.standard_normal((samples, 2))

    def simulate(d: np.ndarray, truths: np.ndarray) -> np.ndarray:
        """The (K, N) log-likelihoods of the hypotheses given each truth's noisy reading after
        the move (the same noise draws for every direction)."""
        disp = d * LIGHT_STEP
        x_true = pos[truths] + disp
        z = np.clip(x_true + noise * light_dark_std(x_true)[:, None], -2.0, 2.0)
        return belief.log_likelihood(z[:, None, :], (pos + disp)[None, :, :])

    plan = haptic.expected_entropies(np.log(p), truth, directions, simulate)
    return plan.current, plan.expected, p_out


# ----------------------------------------------------------------------------------------------
# Agents
# ----------------------------------------------------------------------------------------------


@dataclass
class Agent:
    """One agent: a belief (``None`` for ``centre``), an action rule and a prediction rule."""

    kind: str  # "info", "random" or "centre"
    env_kind: str  # "lidar" or "lightdark"
    rng: np.random.Generator
    subdiv: int = 3
    lattice: int = 3
    sigma: float = RANGE_SIGMA
    stop_entropy: float = 0.05
    belief: object = None
    size: np.ndarray = field(default_factory=lambda: np.ones(2))
    steps: int = 0
    seed: int = 0

    def reset(self, obs: dict[str, np.ndarray]) -> None:
        """Starts a new episode from its first observation (the LIDAR map comes with it)."""
        self.steps = 0
        if self.env_kind == "lidar":
            if "map" not in obs:
                raise ValueError("this agent needs the map in the observation (a non-static env)")
            occupied = obs["map"][..., 0] > 0.5
            self.belief = (
                LidarBelief(occupied, self.subdiv, self.lattice, range_model(self.sigma))
                if self.kind != "centre"
                else None
            )
            self.size = np.array(occupied.shape[::-1], dtype=np.float64)
        else:
            self.belief = LightDarkBelief() if self.kind != "centre" else None

    def observe(self, obs: dict[str, np.ndarray]) -> None:
        """Folds one observation into the belief (the LIDAR odometry first, then the readings)."""
        if self.belief is None:
            return
        if self.env_kind == "lidar":
            moved = self.belief.move(obs["odometry"].astype(np.float64) * self.size)
            if moved:
                self.belief.measure(obs["lidar"])
        else:
            self.belief.measure(obs["noisy_position"])

    def after_step(self, action: np.ndarray) -> None:
        """The motion update that the observation does not carry (LightDark has no odometry)."""
        if self.belief is not None and self.env_kind == "lightdark":
            self.belief.move(action)

    def prediction(self) -> np.ndarray:
        """The mean of the belief, or the map's centre for the ``centre`` agent."""
        if self.belief is None:
            return np.zeros(2, dtype=np.float32)
        return self.belief.prediction()

    def random_action(self) -> np.ndarray:
        """A uniform action in the env's box [-1, 1]^2."""
        return self.rng.uniform(-1.0, 1.0, size=2).astype(np.float32)

    def act(self) -> np.ndarray:
        """The next action: random for the baselines, the best expected entropy for ``info``.

        Every agent stays still at the first step of a LIDAR episode: ap_gym 0.7.1's reset
        makes the start position and the position one array, so the first move shifts the
        odometry's origin with it and never shows in the odometry.
        """
        self.steps += 1
        if self.env_kind == "lidar" and self.steps == 1:
            return np.zeros(2, dtype=np.float32)
        if self.kind != "info":
            return self.random_action()
        if self.env_kind == "lidar":
            return self._act_lidar()
        return self._act_lightdark()

    def _act_lidar(self) -> np.ndarray:
        """One-step information gain over the 8 beam directions at a full step and staying;
        when no single step gains anything (open space: every hypothesis would read max range
        again), the same directions are scored for straight runs of 2, 4 and 8 pixels."""
        b = self.belief
        if b.filter.entropy() < self.stop_entropy:
            return np.zeros(2, dtype=np.float32)
        h_now, h1 = lidar_expected_entropies(b, self.rng, [1.0])
        best = int(np.argmin(h1[0]))
        if h_now - h1[0, best] > 1e-3:
            return b.directions[best].astype(np.float32)
        _, hl = lidar_expected_entropies(b, self.rng, [2.0, 4.0, 8.0])
        si, bi = np.unravel_index(np.argmin(hl), hl.shape)
        if h_now - hl[si, bi] > 1e-3:
            return b.directions[bi].astype(np.float32)
        free = np.flatnonzero(b.ranges_at(b.mean())[: len(b.directions)] >= 1.0)
        pick = self.rng.choice(free) if len(free) else self.rng.integers(len(b.directions))
        return b.directions[pick].astype(np.float32)

    def _act_lightdark(self) -> np.ndarray:
        """One-step information gain over the 8 directions at a full step and staying; moves
        whose chance of leaving [-1, 1]^2 (which ends the episode) exceeds 0.5% are excluded."""
        dirs = np.concatenate([compass_directions(8), np.zeros((1, 2))])
        h_now, h, p_out = light_dark_expected_entropies(self.belief, self.rng, dirs)
        h = np.where(p_out > 0.005, np.inf, h)
        best = int(np.argmin(h))
        if not np.isfinite(h[best]) or h_now - h[best] < 1e-3:
            best = len(dirs) - 1  # nothing to gain: stay (no action cost)
        return dirs[best].astype(np.float32)


# ----------------------------------------------------------------------------------------------
# Episodes
# ----------------------------------------------------------------------------------------------


@dataclass
class EpisodeRecord:
    """What one episode gave: its return, the loss at every step, and timings."""

    ret: float = 0.0
    losses: list[float] = field(default_factory=list)
    agent_seconds: float = 0.0
    env_seconds: float = 0.0
    frames: list[dict] = field(default_factory=list)


def env_kind(env_id: str) -> str:
    """``lidar`` for the LIDAR localisation envs, ``lightdark`` for LightDark."""
    if env_id.startswith("LIDARLoc"):
        return "lidar"
    if env_id.startswith("LightDark"):
        return "lightdark"
    raise ValueError(f"unsupported env {env_id!r}: LIDARLoc*-v0 or LightDark-v0")


def run_episode(env, agent: Agent, seed: int | None, record_frames: bool = False) -> EpisodeRecord:
    """Plays one episode; ``record_frames`` keeps the belief and prediction of every step (and,
    for the picture only, the truth the env reports afterwards)."""
    rec = EpisodeRecord()
    obs, _ = env.reset(seed=seed)
    t0 = time.perf_counter()
    agent.reset(obs)
    rec.agent_seconds += time.perf_counter() - t0
    done = False
    while not done:
        t0 = time.perf_counter()
        agent.observe(obs)
        pred = agent.prediction()
        action = agent.act()
        t1 = time.perf_counter()
        if record_frames:
            frame = {"pred": pred.copy(), "action": action.copy()}
            if agent.belief is not None:
                frame["belief"] = agent.belief.marginal().copy()
                frame["resid"] = getattr(agent.belief, "resid", np.zeros(2)).copy()
            if agent.env_kind == "lidar":
                frame["map"] = obs["map"][..., 0] > 0.5
        obs, reward, terminated, truncated, info = env.step({"action": action, "prediction": pred})
        t2 = time.perf_counter()
        agent.after_step(action)
        rec.agent_seconds += (t1 - t0) + (time.perf_counter() - t2)
        rec.env_seconds += t2 - t1
        rec.ret += float(reward)
        rec.losses.append(float(info["prediction"]["loss"]))
        if record_frames:
            frame["truth"] = np.asarray(info["prediction"]["target"]).copy()  # picture only
            frame["loss"] = rec.losses[-1]
            rec.frames.append(frame)
        done = bool(terminated or truncated)
    return rec


def plot_episode(rec: EpisodeRecord, env_id: str, agent: Agent, path: str, steps: Sequence[int]) -> None:
    """Draws the belief, truth and prediction of a LIDAR episode at a few steps into ``path``.

    The belief is summed over the subdiv x subdiv cells of each map pixel for legibility and
    drawn where its hypotheses are (shifted by the odometry's sub-cell rest).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    frames = rec.frames
    steps = [s for s in steps if s < len(frames)]
    occ = frames[0]["map"]
    h, w = occ.shape
    size = np.array([w, h], dtype=np.float64)
    to_px = lambda v: (np.asarray(v, dtype=np.float64) + 1.0) / 2.0 * size
    truth = np.array([to_px(f["truth"]) for f in frames])
    preds = np.array([to_px(f["pred"]) for f in frames])
    s = agent.subdiv
    cols = 3
    rows = math.ceil(len(steps) / cols)
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(4.0 * cols + 1.2, 4.1 * rows),
        squeeze=False,
        sharex=True,
        sharey=True,
        constrained_layout=True,
    )
    walls = np.ma.masked_where(~occ, occ.astype(float))
    im = None
    for ax, t in zip(axes.ravel(), steps):
        f = frames[t]
        per_px = f["belief"].reshape(h, s, w, s).sum(axis=(1, 3))
        off = f["resid"] / s
        im = ax.imshow(
            np.log10(np.maximum(per_px, 1e-8)),
            extent=(off[0], w + off[0], h + off[1], off[1]),
            cmap="viridis",
            vmin=-5,
            vmax=0,
            interpolation="nearest",
        )
        ax.imshow(walls, extent=(0, w, h, 0), cmap=ListedColormap(["#7f7f7f"]), interpolation="nearest")
        ax.plot(truth[: t + 1, 0], truth[: t + 1, 1], "-", color="white", lw=1.2, label="true path")
        ax.plot(truth[t, 0], truth[t, 1], "x", color="red", ms=10, mew=2.5, label="truth")
        ax.plot(
            preds[t, 0], preds[t, 1], "o", mfc="none", mec="orange", ms=12, mew=2, label="prediction (mean)"
        )
        ax.set_title(
            f"step {t}: loss {f['loss']:.2g}, H = {entropy(f['belief'].ravel()):.2f} nats", fontsize=10
        )
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
    for ax in axes[-1, :]:
        ax.set_xlabel("x (map pixels)")
    for ax in axes[:, 0]:
        ax.set_ylabel("y (map pixels)")
    for ax in axes.ravel()[len(steps) :]:
        ax.axis("off")
    axes[0, 0].legend(loc="lower left", fontsize=8, framealpha=0.9)
    fig.suptitle(
        f"{agent.kind} agent on {env_id}, first episode of seed {agent.seed}\n"
        f"haptic HistogramFilter belief ({s}x{s} cells per pixel, summed per pixel); grey: walls; "
        f"H: belief entropy"
    )
    fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.7, label="log10 belief mass per map pixel")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The command line."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--env", default="LIDARLocRooms-v0", help="LIDARLocRooms-v0, LIDARLocMaze-v0 or LightDark-v0"
    )
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--agent", choices=["info", "random", "centre"], default="info")
    p.add_argument("--json", action="store_true", help="print one JSON line of results")
    p.add_argument("--verbose", action="store_true", help="a progress line per episode on stderr")
    p.add_argument("--subdiv", type=int, default=3, help="belief cells per map pixel (odd)")
    p.add_argument("--lattice", type=int, default=3, help="range-table points per belief cell (odd)")
    p.add_argument("--sigma", type=float, default=0.1, help="range noise sigma, map pixels")
    p.add_argument("--plot", default=None, help="draw the first episode into this PNG (LIDAR only)")
    p.add_argument("--plot-steps", default="0,1,2,4,8,99", help="steps to draw")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the episodes and prints the summary."""
    args = parse_args(argv)
    # gymnasium's passive checker warns that the envs reuse observation arrays; we copy.
    warnings.filterwarnings("ignore", category=UserWarning, module="gymnasium")
    import ap_gym

    kind = env_kind(args.env)
    env = ap_gym.make(args.env)
    rng = np.random.default_rng(args.seed)
    agent = Agent(
        args.agent, kind, rng, subdiv=args.subdiv, lattice=args.lattice, sigma=args.sigma, seed=args.seed
    )
    returns, finals, means, steps = [], [], [], 0
    agent_s = env_s = 0.0
    for ep in range(args.episodes):
        rec = run_episode(
            env, agent, args.seed if ep == 0 else None, record_frames=(ep == 0 and bool(args.plot))
        )
        returns.append(rec.ret)
        finals.append(rec.losses[-1])
        means.append(float(np.mean(rec.losses)))
        steps += len(rec.losses)
        agent_s += rec.agent_seconds
        env_s += rec.env_seconds
        if args.verbose:
            print(
                f"[{args.env} {args.agent}] episode {ep + 1}/{args.episodes}: return {rec.ret:.3f}, "
                f"final loss {rec.losses[-1]:.4g}, mean loss {means[-1]:.4g}, {len(rec.losses)} steps, "
                f"agent {1e3 * rec.agent_seconds / len(rec.losses):.1f} ms/step, "
                f"env {1e3 * rec.env_seconds / len(rec.losses):.1f} ms/step",
                file=sys.stderr,
                flush=True,
            )
        if ep == 0 and args.plot:
            if kind != "lidar":
                print("--plot draws LIDAR episodes only; skipped", file=sys.stderr)
            else:
                plot_episode(rec, args.env, agent, args.plot, [int(s) for s in args.plot_steps.split(",")])
    env.close()
    result = {
        "env": args.env,
        "agent": args.agent,
        "episodes": args.episodes,
        "mean_return": float(np.mean(returns)),
        "mean_final_loss": float(np.mean(finals)),
        "mean_loss": float(np.mean(means)),
    }
    if args.verbose:
        print(
            f"[{args.env} {args.agent}] {steps} steps: agent {1e3 * agent_s / steps:.2f} ms/step, "
            f"env {1e3 * env_s / steps:.2f} ms/step",
            file=sys.stderr,
        )
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
