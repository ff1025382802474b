"""Side-by-side tables of haptic's bench report and the Python peers from the same run.

Usage:
    python3 benches/compare.py REPORT.jsonl PEERS_RESULTS_DIR > tables.md

REPORT.jsonl is the output of `cargo run --release --example bench_report -- --json`;
PEERS_RESULTS_DIR is the `results/` folder written by the peers' `run_all.sh` (t1.json, t2.json,
t3.json, t5.json and limits.json). Standard library only. Every ratio is peer time / haptic time
(above 1: haptic is faster), or haptic time / bound (at least 1).
"""
import json
import math
import os
import sys


def fmt(s):
    if s is None:
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1:
        return f"{s * 1e3:.3f} ms"
    return f"{s:.2f} s"


def table(header, rows):
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def main(report_path, results):
    rust = {}
    for line in open(report_path):
        line = line.strip()
        if line.startswith("{"):
            r = json.loads(line)
            rust[(r["task"], r["size"], r["threads"])] = r

    def load(name):
        p = os.path.join(results, f"{name}.json")
        return json.load(open(p)) if os.path.exists(p) else None

    def peer(data, name, size):
        for r in (data or {}).get("rows", []):
            if r["peer"].strip() == name and r["size"] == size:
                return r["t_median"]
        return None

    lim = load("limits")
    stream = lim["stream_1t"] if lim else []
    peak = lim["flops"]["fma256_gflops_best"] * 1e9 if lim else None

    def bandwidth(kernels, numpy_ops, n):
        """The best single-thread rate (B/s) for a traffic pattern at the sweep size nearest n."""
        sizes = {r["n"] for r in stream}
        near = min(sizes, key=lambda m: abs(math.log2(m) - math.log2(max(n, 1))))
        best = max((r["gbs_best"] for r in stream if r["kernel"] in kernels and r["n"] == near),
                   default=0.0)
        for r in lim.get("numpy_bw", []):
            if r["op"] in numpy_ops and abs(math.log2(r["n"]) - math.log2(near)) < 0.5:
                best = max(best, r["gbs_best"])
        return best * 1e9

    def rrw(n):
        return bandwidth(("mul", "triad", "add", "mul_nt"), ("np.multiply(out=)",), n)

    def rw(n):
        return bandwidth(("copy", "scale", "copy_nt"), ("np.copyto", "c *= s (in place)"), n)

    out = []
    t1 = load("t1")
    rows = []
    for n in (256, 512, 1024):
        h = rust.get(("t1_hist_update", n, 1))
        if not h:
            continue
        cells = n * n
        lb1 = 24 * cells / rrw(cells) if lim else None
        lb2 = lb1 + 16 * cells / rw(cells) if lim else None
        numba = peer(t1, "numba fused 2-pass loop (compiled ref)", f"{n}x{n}")
        numpy = peer(t1, "numpy preallocated (multiply out=; *=1/sum)", f"{n}x{n}")
        rows.append([f"{n}^2", fmt(h["median_s"]), fmt(h["min_s"]), fmt(numpy), fmt(numba),
                     f"{numba / h['median_s']:.2f}x" if numba else "-",
                     fmt(lb1), fmt(lb2),
                     f"{h['median_s'] / lb1:.2f}" if lb1 else "-",
                     f"{h['median_s'] / lb2:.2f}" if lb2 else "-"])
    out.append("### Grid measurement update\n")
    out.append(table(["grid", "haptic median", "haptic min", "numpy (prealloc.)", "numba 2-pass",
                      "numba / haptic", "bound, 1 pass (LB1)", "bound, 2 passes (LB2)",
                      "haptic / LB1", "haptic / LB2"], rows))

    t2 = load("t2")
    rows = []
    for n in (256, 512, 1024):
        h = rust.get(("t2_pmf_motion", n, 1))
        if not h:
            continue
        size = f"{n}x{n}"
        c = [peer(t2, f"C gcc -O3 separable shifted kernel, {v} (compiled ref)", size)
             for v in ("twopass", "fused")]
        c = min((x for x in c if x), default=None)
        scipy = peer(t2, "scipy.ndimage.shift(order=1)+gaussian_filter", size)
        numba = peer(t2, "numba separable shifted-kernel conv (compiled ref)", size)
        lb = max(16 * n * n / rw(n * n), 52 * n * n / peak) if lim else None
        rows.append([f"{n}^2", fmt(h["median_s"]), fmt(h["min_s"]), fmt(c), fmt(scipy), fmt(numba),
                     f"{h['median_s'] / c:.2f}" if c else "-",
                     f"{scipy / h['median_s']:.1f}x" if scipy else "-", fmt(lb)])
    out.append("\n### Point-mass motion, 2D\n")
    out.append(table(["grid", "haptic median", "haptic min", "C -O3 -march=native (faster variant)",
                      "scipy shift + gaussian_filter", "numba", "haptic / C", "scipy / haptic",
                      "bound (flops)"], rows))

    t3 = load("t3")
    rows = []
    for m, label in ((10_000, "1e4"), (100_000, "1e5"), (1_000_000, "1e6")):
        h1 = rust.get(("t3_particle_step", m, 1))
        h2 = rust.get(("t3_particle_step", m, 2))
        if not h1:
            continue
        numba = peer(t3, "step: numpy bulk randn + numba fused loop (compiled ref)", label)
        numpy = peer(t3, "step: numpy + particles.resampling.systematic", label)
        rows.append([label, fmt(h1["median_s"]), fmt(h2["median_s"]) if h2 else "-", fmt(numpy),
                     fmt(numba), f"{numba / h1['median_s']:.2f}x" if numba else "-",
                     f"{h1['median_s'] / h2['median_s']:.2f}x" if h2 else "-"])
    out.append("\n### Particle step\n")
    out.append(table(["particles", "haptic 1 thread", "haptic 2 threads", "numpy + particles",
                      "numba fused", "numba / haptic (1 thread)", "2-thread speed-up"], rows))

    t5 = load("t5")
    rows = []
    for n in (50, 100):
        h = rust.get(("t5_pmf_motion_3d", n, 1))
        if not h:
            continue
        scipy = peer(t5, "scipy.ndimage.shift(order=1)+gaussian_filter", f"{n}^3")
        conv = peer(t5, "scipy.ndimage.convolve1d x3 (shift folded into kernel)", f"{n}^3")
        rows.append([f"{n}^3", fmt(h["median_s"]), fmt(h["min_s"]), fmt(scipy), fmt(conv),
                     f"{scipy / h['median_s']:.1f}x" if scipy else "-"])
    out.append("\n### Point-mass motion, 3D\n")
    out.append(table(["grid", "haptic median", "haptic min", "scipy shift + gaussian_filter",
                      "scipy convolve1d x3", "scipy / haptic"], rows))

    rows = []
    for task in ("mlmf_step", "mlmf_object_marginals", "control_loop"):
        for (t, size, threads), h in sorted(rust.items()):
            if t == task:
                rate = f"{1 / h['median_s']:.0f} Hz" if task == "control_loop" else "-"
                rows.append([task, size, fmt(h["median_s"]), fmt(h["min_s"]), rate])
    out.append("\n### No peer: the MLMF and the control loop\n")
    out.append(table(["task", "size", "median", "min", "rate"], rows))
    print("\n".join(out))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
