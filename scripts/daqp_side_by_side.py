#!/usr/bin/env python3
"""The online QP against DAQP, side by side on the same instances (docs/performance.md).

usage: scripts/daqp_side_by_side.py [SCENARIO] [--rounds R] [--runs N] [--repeats P]

Each round runs `dsmpc bench SCENARIO --json --qpseq DIR` (the project's active-set solver,
each solve timed on its own, over P passes of the recorded closed-loop QPs) and then
`../shared/anchors/daqp/run.sh DIR/<controller>.qpseq P` (DAQP warm and cold on exactly those
instances, in the same order), alternating so that both see the same machine load. The table
gives, per controller, the median over the rounds of each statistic (`--stat min`: the
minimum, which discards rounds slowed by bursts of load from elsewhere on a shared machine). DAQP is a measuring
instrument in ../shared/anchors/daqp, never linked into the project.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

here = os.path.dirname(os.path.abspath(__file__))
root = os.path.dirname(here)
anchor = os.path.join(root, "..", "shared", "anchors", "daqp", "run.sh")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("scenario", nargs="?")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--binary", default=os.path.join(root, "target", "release", "dsmpc"))
    p.add_argument("--stat", choices=["median", "min"], default="median",
                   help="how rounds are combined: the median, or the minimum (the quietest "
                        "round of each tool, for a machine whose load comes in bursts)")
    a = p.parse_args()
    if not os.path.exists(anchor):
        sys.exit(f"the DAQP anchor is not at {anchor}")
    ours, theirs = {}, {}
    with tempfile.TemporaryDirectory() as d:
        for r in range(a.rounds):
            cmd = [a.binary, "bench", "--json", "--runs", str(a.runs), "--repeats", str(a.repeats), "--qpseq", d]
            if a.scenario:
                cmd.insert(2, a.scenario)
            rep = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
            for name, c in rep["controllers"].items():
                ours.setdefault(name, []).append(c)
                out = subprocess.run([anchor, os.path.join(d, name + ".qpseq"), str(a.repeats)],
                                     check=True, capture_output=True, text=True).stdout
                theirs.setdefault(name, []).append(json.loads(out))
            print(f"round {r + 1}/{a.rounds} done", file=sys.stderr)
    med = statistics.median if a.stat == "median" else min
    print("| controller (vars x rows) | dsmpc median / p99 / mean us | DAQP warm median / p99 / mean us | iterations dsmpc / DAQP | max abs y diff | ratio of medians |")
    print("|---|---|---|---|---|---|")
    for name in sorted(ours):
        o, t = ours[name], theirs[name]
        om = [med([x["fast"][k] for x in o]) for k in ("median_us", "p99_us", "mean_us")]
        tm = [med([x["daqp_warm"][k] for x in t]) for k in ("median_us", "p99_us", "mean_us")]
        it_o = med([x["mean_iterations"] for x in o])
        it_t = med([x["daqp_warm"]["mean_iterations"] for x in t])
        diff = max(x["max_abs_y_diff"] or 0.0 for x in t)
        print(f"| {name} ({t[0]['n']} x {t[0]['m']}) | {om[0]:.3f} / {om[1]:.2f} / {om[2]:.3f} | "
              f"{tm[0]:.3f} / {tm[1]:.2f} / {tm[2]:.3f} | {it_o:.2f} / {it_t:.2f} | {diff:.1e} | {om[0] / tm[0]:.2f} |")


if __name__ == "__main__":
    main()
