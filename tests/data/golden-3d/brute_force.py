#!/usr/bin/env python3
"""Golden 3D scenarios: a seeded generator of true runs, and an independent brute-force
enumerator of the joint over (agent, objects) written from the scenario format,
`docs/scenario-format.md` (version 2).

    python3 brute_force.py            # (re)writes every NAME.json and its expected answer
    python3 brute_force.py FILE.json  # prints the answer for one scenario file

The enumerator keeps a dict from full states (agent cell, object cells) to probability and
applies each step literally: shift, drop what leaves the grid, spread by the noise kernel, drop
again, normalise; then multiply by every wall and contact likelihood, normalise. The log
evidence is the sum of the logs of the normalisers.
"""

import json
import math
import os
import random
import sys


def cells(dims):
    w, h, d = dims
    for z in range(d):
        for y in range(h):
            for x in range(w):
                yield (x, y, z)


def inside(c, dims):
    return all(0 <= c[k] < dims[k] for k in range(3))


def prior(spec, dims):
    """A dict cell -> probability."""
    if spec == "uniform":
        ws = {c: 1.0 for c in cells(dims)}
    elif isinstance(spec, dict):
        x0, y0, z0, x1, y1, z1 = spec["box"]
        ws = {c: 1.0 for c in cells(dims)
              if x0 <= c[0] <= x1 and y0 <= c[1] <= y1 and z0 <= c[2] <= z1}
    else:
        ws = {c: float(spec[c[2]][c[1]][c[0]]) for c in cells(dims)}
    total = math.fsum(ws.values())
    return {c: v / total for c, v in ws.items() if v > 0}


class Contradiction(Exception):
    pass


def normalise(joint):
    z = math.fsum(joint.values())
    if z <= 0:
        raise Contradiction()
    return {s: v / z for s, v in joint.items()}, math.log(z)


def likelihood(reading, touching, pd, pf):
    if reading is None:
        return 1.0
    reading = bool(reading)
    if touching:
        return pd if reading else 1.0 - pd
    return pf if reading else 1.0 - pf


def run(sc):
    g = sc["grid"]
    dims = (g["width"], g["height"], g.get("depth", 1))
    s = sc["sensor"]
    pd, pf, radius = s["p_detect"], s["p_false"], s["radius"]
    priors = [prior(sc["agent_prior"], dims)] + [prior(p, dims) for p in sc.get("objects", [])]
    m = len(priors) - 1
    joint = {(): 1.0}
    for p in priors:
        joint = {st + (c,): v * w for st, v in joint.items() for c, w in p.items()}
    log_ev = 0.0
    for k, step in enumerate(sc["steps"]):
        dx, dy, dz = step["move"]
        if "noise" in step and step["noise"] is not None:
            kern = step["noise"]
            offsets = [((i - 1, j - 1, l - 1), kern[l][j][i])
                       for l in range(3) for j in range(3) for i in range(3)
                       if kern[l][j][i] != 0]
        else:
            offsets = [((0, 0, 0), 1.0)]
        moved = {}
        for st, v in joint.items():
            a = st[0]
            sh = (a[0] + dx, a[1] + dy, a[2] + dz)
            if not inside(sh, dims):
                continue
            for (ox, oy, oz), w in offsets:
                t = (sh[0] + ox, sh[1] + oy, sh[2] + oz)
                if not inside(t, dims):
                    continue
                key = (t,) + st[1:]
                moved[key] = moved.get(key, 0.0) + v * w
        try:
            joint, l1 = normalise(moved)
            walls = step.get("walls") or [None] * 6
            contacts = step.get("contacts") or [None] * m
            measured = {}
            for st, v in joint.items():
                a = st[0]
                f = 1.0
                for axis in range(3):
                    f *= likelihood(walls[2 * axis], a[axis] == 0, pd, pf)
                    f *= likelihood(walls[2 * axis + 1], a[axis] == dims[axis] - 1, pd, pf)
                for i, r in enumerate(contacts):
                    o = st[i + 1]
                    contact = max(abs(a[0] - o[0]), abs(a[1] - o[1]), abs(a[2] - o[2])) <= radius
                    f *= likelihood(r, contact, pd, pf)
                measured[st] = v * f
            joint, l2 = normalise(measured)
        except Contradiction:
            return k
        log_ev += l1 + l2

    def nested(comp):
        marg = {c: 0.0 for c in cells(dims)}
        acc = {c: [] for c in cells(dims)}
        for st, v in joint.items():
            acc[st[comp]].append(v)
        for c in acc:
            marg[c] = math.fsum(acc[c])
        w, h, d = dims
        return [[[marg[(x, y, z)] for x in range(w)] for y in range(h)] for z in range(d)]

    return {"agent": nested(0), "objects": [nested(i + 1) for i in range(m)],
            "log_evidence": log_ev}


# The generator: a true run, readings drawn from the sensor model.

def kernel(rng, spread):
    k = [[[0.0] * 3 for _ in range(3)] for _ in range(3)]
    e = [round(rng.uniform(0.01, spread), 3) for _ in range(6)]
    k[1][1][0], k[1][1][2], k[1][0][1], k[1][2][1], k[0][1][1], k[2][1][1] = e
    k[1][1][1] = round(1.0 - sum(e), 3)
    return k


def generate(seed, dims, m, steps, radius, pd, pf, noise=0.0, agent_prior="uniform",
             object_prior="uniform", version=None):
    rng = random.Random(seed)
    w, h, d = dims
    sc = {}
    if version is not None:
        sc["version"] = version
    sc["grid"] = {"width": w, "height": h, "depth": d}
    sc["agent_prior"] = agent_prior
    sc["objects"] = [object_prior(rng, dims) if callable(object_prior) else object_prior
                     for _ in range(m)]
    sc["sensor"] = {"radius": radius, "p_detect": pd, "p_false": pf}

    def draw(spec):
        p = prior(spec, dims)
        cs = sorted(p)
        return rng.choices(cs, weights=[p[c] for c in cs])[0]

    agent = draw(agent_prior)
    objs = [draw(p) for p in sc["objects"]]
    out = []
    for _ in range(steps):
        while True:
            mv = [rng.choice([-1, 0, 0, 1]) for _ in range(3)]
            t = tuple(agent[k] + mv[k] for k in range(3))
            if inside(t, dims):
                break
        agent = t
        step = {"move": mv}
        if noise and rng.random() < noise:
            k = kernel(rng, 0.06)
            step["noise"] = k
            offs = [((i - 1, j - 1, l - 1), k[l][j][i]) for l in range(3) for j in range(3)
                    for i in range(3) if k[l][j][i] > 0]
            offs = [(o, p) for o, p in offs
                    if inside(tuple(agent[q] + o[q] for q in range(3)), dims)]
            o = rng.choices([o for o, _ in offs], weights=[p for _, p in offs])[0]
            agent = tuple(agent[q] + o[q] for q in range(3))

        def read(touching):
            if rng.random() < 0.25:
                return None
            return 1 if rng.random() < (pd if touching else pf) else 0

        step["contacts"] = [
            read(max(abs(agent[q] - o[q]) for q in range(3)) <= radius) for o in objs]
        if rng.random() < 0.6:
            step["walls"] = [read(agent[a] == (0 if e == 0 else dims[a] - 1))
                             for a in range(3) for e in range(2)]
        out.append(step)
    sc["steps"] = out
    return sc


def weighted(rng, dims):
    w, h, d = dims
    return [[[rng.choice([0, 0, 1, 2, 3]) for _ in range(w)] for _ in range(h)]
            for _ in range(d)]


def fixtures():
    yield "h01", generate(24, (4, 3, 2), 1, 6, 0, 0.9, 0.05,
                          agent_prior={"box": [0, 0, 0, 3, 1, 1]},
                          object_prior=weighted, version=2)
    yield "h02", generate(2, (3, 3, 3), 2, 5, 1, 0.95, 0.02)
    yield "h03-noise", generate(11, (3, 3, 2), 1, 6, 0, 0.85, 0.1, noise=0.6)
    yield "h04-agent-noise", generate(4, (5, 4, 3), 0, 8, 0, 0.9, 0.1, noise=0.5,
                                      agent_prior={"box": [0, 0, 0, 4, 3, 1]})
    yield "h05-agent", generate(5, (4, 4, 4), 0, 8, 0, 0.95, 0.05)
    yield "h06", generate(6, (2, 3, 4), 1, 7, 1, 0.8, 0.1, object_prior=weighted)
    # A perfect sensor reporting the bottom and the top wall of a 3-deep grid at once.
    yield "h07-contradiction", {
        "grid": {"width": 2, "height": 2, "depth": 3},
        "agent_prior": "uniform",
        "objects": [],
        "sensor": {"radius": 0, "p_detect": 1.0, "p_false": 0.0},
        "steps": [
            {"move": [0, 0, 1], "walls": [None, None, None, None, False, None]},
            {"move": [1, 0, 0], "walls": [None, None, None, None, None, True]},
            {"move": [0, 0, 0], "walls": [None, None, None, None, True, None]},
        ],
    }


def main():
    if len(sys.argv) > 1:
        with open(sys.argv[1]) as f:
            res = run(json.load(f))
        print(json.dumps(res) if isinstance(res, dict) else f"steps[{res}]: no hypothesis")
        return
    here = os.path.dirname(os.path.abspath(__file__))
    for name, sc in fixtures():
        with open(os.path.join(here, name + ".json"), "w") as f:
            json.dump(sc, f)
            f.write("\n")
        res = run(sc)
        if isinstance(res, dict):
            with open(os.path.join(here, name + ".expected.json"), "w") as f:
                json.dump(res, f)
                f.write("\n")
            print(name, "log evidence", res["log_evidence"])
        else:
            with open(os.path.join(here, name + ".expected.txt"), "w") as f:
                f.write(f"steps[{res}]: the evidence leaves no possible hypothesis\n")
            print(name, "contradiction at step", res)


if __name__ == "__main__":
    main()
