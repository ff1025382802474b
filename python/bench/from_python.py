"""The bench report's grid update, point-mass motion and particle step timed from Python, beside
the Rust figures (the bench report, run in the same invocation) and the numpy peers of
`benches/peers/`, on the same workloads.

    python python/bench/from_python.py            # a table; --json for one JSON object per line

Needs the `haptic` package (`pip install ./python`), numpy, scipy and filterpy (the peers'
imports), and `cargo` for the Rust side. Every figure is the median time per call over the
peers' sampling (`benches/peers/common.py`: 7 samples of at least 50 ms after two warm-up
calls), on one thread. The call overhead is the time of a method call that does no work.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benches" / "peers"))

import haptic  # noqa: E402
from common import bench  # noqa: E402
from t1_hist_update import make_grids, numpy_naive  # noqa: E402
from t2_motion import peer_shift_then_blur  # noqa: E402
from t3_particle import NumpyPF, likelihood  # noqa: E402

GRID_SIZES = [256, 512, 1024]
PARTICLES = [10_000, 100_000, 1_000_000]


def rust_medians():
    """The bench report's medians on one thread, by (task, size)."""
    cmd = [
        "cargo", "run", "--quiet", "--release", "--example", "bench_report", "--",
        "--tasks", "t1_hist_update,t2_pmf_motion,t3_particle_step", "--threads", "1", "--json",
    ]
    out = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
    medians = {}
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            medians[(r["task"], r["size"])] = r["median_s"]
    return medians


def hist_update(n):
    """`HistogramFilter.update_likelihood` with a numpy likelihood, alternating it and its
    inverse (the bench report's `t1_hist_update`)."""
    prior, lik = make_grids(n)
    inverse = 1.0 / lik
    f = haptic.HistogramFilter((n, n), prior=prior)
    flip = [False]

    def call():
        flip[0] = not flip[0]
        f.update_likelihood(lik if flip[0] else inverse)

    return bench(call)["median"], bench(lambda: numpy_naive(prior, lik))["median"]


def pmf_motion(n):
    """`PointMassFilter.predict` by (-0.6, 1.35) cells and back, sigma 1.5 cells
    (`t2_pmf_motion`)."""
    prior, _ = make_grids(n)
    f = haptic.PointMassFilter((n, n), prior=prior, sigma0=1.5)
    flip = [False]

    def call():
        flip[0] = not flip[0]
        f.predict([-0.6, 1.35] if flip[0] else [0.6, -1.35])

    return bench(call)["median"], bench(lambda: peer_shift_then_blur(prior, 1))["median"]


def particle_step(m):
    """A SIR step: predict by (0.01, 0.005) with 0.02 noise, weigh by the vectorised numpy
    likelihood of the boundary of [0, 4] x [0, 3], resample every step (`t3_particle_step`)."""
    f = haptic.ParticleFilter(
        (60, 50), particles=m, seed=20240601, cell_size=0.1, origin=[-1.0, -1.0],
        motion_sigma=0.02, ess_fraction=1.0, scheme="systematic", bounded=False,
    )

    def call():
        f.predict([0.01, 0.005])
        f.update_likelihood(likelihood)

    peer = NumpyPF(m)
    return bench(call)["median"], bench(peer.step)["median"]


def overhead():
    """The time of a call into the extension that does no work (a 1-cell filter's
    `log_evidence`)."""
    f = haptic.HistogramFilter((1, 1))
    return bench(f.log_evidence)["median"]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument("--quick", action="store_true", help="the smallest size of each task only")
    args = p.parse_args()
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    rust = rust_medians()
    grids = GRID_SIZES[:1] if args.quick else GRID_SIZES
    parts = PARTICLES[:1] if args.quick else PARTICLES
    rows = []
    for task, sizes, run in [
        ("t1_hist_update", grids, hist_update),
        ("t2_pmf_motion", grids, pmf_motion),
        ("t3_particle_step", parts, particle_step),
    ]:
        for size in sizes:
            py, peer = run(size)
            rs = rust.get((task, size))
            rows.append({
                "task": task, "size": size, "python_s": py, "rust_s": rs,
                "ratio": py / rs if rs else None, "numpy_peer_s": peer,
            })
    call = overhead()
    if args.json:
        for r in rows:
            print(json.dumps(r))
        print(json.dumps({"call_overhead_s": call}))
        return
    print(f"{'task':<18}{'size':>9}{'from Python':>14}{'Rust':>12}{'ratio':>8}{'numpy peer':>13}")
    for r in rows:
        ratio = f"{r['ratio']:.2f}" if r["ratio"] else "-"
        rs = f"{r['rust_s'] * 1e3:.3f} ms" if r["rust_s"] else "-"
        print(f"{r['task']:<18}{r['size']:>9}{r['python_s'] * 1e3:>11.3f} ms{rs:>12}{ratio:>8}"
              f"{r['numpy_peer_s'] * 1e3:>10.3f} ms")
    print(f"call overhead (a method that does no work): {call * 1e9:.0f} ns")


if __name__ == "__main__":
    main()
