"""A policy study sharded over a Ray cluster, equal byte for byte to the serial run.

A study's searches are independent seeded rollouts, addressed by index: the teachers'
demonstrations ``0..demonstration_count`` and the policies' searches ``0..search_count``.
This driver splits each phase into ``--shards`` index ranges, runs them as Ray tasks, learns
from the demonstrations in one task, and writes the report from the parts put back in
order. Every search draws from its own stream (seeded by the study's seed and the search's
coordinates), so the report is the serial run's, byte for byte: ``--check`` runs the study
serially too and compares.

    python study_on_ray.py --study table --shards 4 --quick --check
    python study_on_ray.py --study socket --shards 16 --address auto   # on a running cluster

On one machine it starts a local cluster (``ray.init()``). On several machines, start the
cluster first (``ray start --head`` on one, ``ray start --address=HEAD:6379`` on the others,
with the same ``haptic`` wheel installed on every node), then run this script on a node with
``--address auto``. The last line of stdout is the report as JSON, the line the Rust
program ``table_search --json`` / ``socket_search --json`` prints for the same settings.
"""

import argparse
import sys
import time

import haptic

try:
    import ray
except ImportError:  # pragma: no cover - the message is the point
    sys.exit("study_on_ray.py needs Ray: pip install ray")


def make_study(study, settings):
    """The study of these settings (every task builds its own, from the same settings)."""
    cls = haptic.TableStudy if study == "table" else haptic.SocketStudy
    return cls(**settings)


def ranges(count, shards):
    """``shards`` contiguous index ranges covering ``0..count`` (some empty if shards > count)."""
    bounds = [count * k // shards for k in range(shards + 1)]
    return list(zip(bounds[:-1], bounds[1:]))


@ray.remote
def demonstrate(study, settings, start, stop):
    return make_study(study, settings).demonstrate(start, stop)


@ray.remote
def learn(study, settings, *parts):
    return make_study(study, settings).learn(list(parts))


@ray.remote
def search(study, settings, learned, start, stop):
    return make_study(study, settings).search(learned, start, stop)


def sharded(study, settings, shards):
    """The report of the study run as Ray tasks, as the JSON line."""
    local = make_study(study, settings)
    demos = [
        demonstrate.remote(study, settings, a, b)
        for a, b in ranges(local.demonstration_count, shards)
    ]
    # The learned policies go to the object store once; every search task reads them there.
    learned = learn.remote(study, settings, *demos)
    runs = [
        search.remote(study, settings, learned, a, b)
        for a, b in ranges(local.search_count, shards)
    ]
    return local.report(ray.get(demos), ray.get(learned), ray.get(runs), format="json")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", choices=["table", "socket"], default="table")
    p.add_argument("--shards", type=int, default=4, help="index ranges per phase")
    p.add_argument("--seed", type=int, default=None, help="the study's seed (default: its own)")
    p.add_argument("--quick", action="store_true", help="the small version of the study")
    p.add_argument("--address", default=None, help="a running cluster's address (or 'auto')")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local cluster")
    p.add_argument("--check", action="store_true", help="also run serially and compare")
    args = p.parse_args()
    if args.shards < 1:
        p.error("--shards must be at least 1")
    settings = {"quick": args.quick}
    if args.seed is not None:
        settings["seed"] = args.seed

    ray.init(address=args.address, num_cpus=args.num_cpus, include_dashboard=False,
             logging_level="ERROR")
    t = time.perf_counter()
    report = sharded(args.study, settings, args.shards)
    took = time.perf_counter() - t
    print(f"{args.study} study, {args.shards} shards on Ray: {took:.1f} s", file=sys.stderr)
    status = 0
    if args.check:
        t = time.perf_counter()
        serial = make_study(args.study, settings).run(format="json")
        print(f"serial run in this process: {time.perf_counter() - t:.1f} s", file=sys.stderr)
        same = serial == report
        print("sharded and serial reports are byte-identical" if same
              else "the sharded report differs from the serial one", file=sys.stderr)
        status = 0 if same else 1
    print(report)
    ray.shutdown()
    sys.exit(status)


if __name__ == "__main__":
    main()
