"""A Monte Carlo study split across worker processes and merged (python/README.md, "A study
across processes").

    python examples/python/parallel_study.py [--scenario dcdc] [--runs 400] [--workers 4]

Each worker runs one shard (``run_study(..., shard=(i, n))``: the realizations r with
r mod n = i); ``dsmpc.merge`` adds the shards up. The script then runs the same study in one
process and checks that the merged summary equals it (apart from the measured solve times),
which holds for any split: realization r draws from (seed, r) wherever it runs, and the
statistics add exactly.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor

import dsmpc


def without_times(summary: dict) -> dict:
    out = dict(summary)
    out["controllers"] = {
        name: {k: v for k, v in st.items() if k != "solve_time_us"}
        for name, st in summary["controllers"].items()
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="dcdc", help="a shipped scenario's name or a path")
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--workers", type=int, default=min(4, os.cpu_count() or 1))
    args = ap.parse_args()
    sc = (
        dsmpc.scenarios.load(args.scenario)
        if args.scenario in dsmpc.scenarios.names()
        else dsmpc.load_scenario(args.scenario)
    )
    n = args.workers
    started = time.perf_counter()
    with ProcessPoolExecutor(n) as pool:
        jobs = [pool.submit(dsmpc.run_study, sc, runs=args.runs, shard=(i, n)) for i in range(n)]
        study = dsmpc.merge(job.result() for job in jobs)
    split = time.perf_counter() - started
    started = time.perf_counter()
    whole = dsmpc.run_study(sc, runs=args.runs)
    single = time.perf_counter() - started
    same = without_times(study["summary"]) == without_times(whole["summary"])
    print(
        f"{sc.name}: {args.runs} realizations in {n} shards ({split:.1f} s) "
        f"and in one process ({single:.1f} s)"
    )
    for name, st in study["summary"]["controllers"].items():
        print(f"  {name:18} mean cost {st['mean_cost']:.4g}")
    print("merged summary equals the unsplit one:", same)
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
