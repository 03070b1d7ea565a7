"""Redraws the paper's Fig. 1 with matplotlib from dsmpc.run_study.

    pip install ./python matplotlib
    python examples/python/fig1.py [SCENARIO.toml] [--runs N] [--shown N] [--out fig1_python.png]
                                   [--dpi 200]

One row per controller, one column per state: the kept realizations (thin), the mean of all
realizations (thick, from the summary), the state constraints (dashed red), the output's
setpoint where an output is a state (dotted), and the step from which the plant's persistent
disturbance acts (dashed grey), each in the legend; every column shares one y-range, so the
controllers compare at a glance -- the content of `dsmpc run`'s fig1. The format follows
the extension of --out (.png, .svg, .pdf).
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import dsmpc  # noqa: E402

COLORS = {
    "dsrmpc": "#1f77b4",
    "dsrmpc_recursive": "#17becf",
    "dsrmpc_first_step": "#9467bd",
    "rtmpc": "#d4a017",
    "smpc": "#1a9e77",
    "nominal": "#7570b3",
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", help="scenario file (default: the embedded DC-DC)")
    parser.add_argument("--runs", type=int, default=None, help="realizations (default: the scenario's)")
    parser.add_argument("--shown", type=int, default=200, help="realizations drawn thin")
    parser.add_argument("--out", default="fig1_python.png", help="output file (.png, .svg, .pdf)")
    parser.add_argument("--dpi", type=int, default=200, help="resolution of a PNG")
    args = parser.parse_args()

    scenario = dsmpc.load_scenario(args.scenario)
    study = dsmpc.run_study(scenario, runs=args.runs, keep=args.shown)
    summary = study["summary"]
    names = summary["controller_order"]
    n = scenario.n_states
    h, f = scenario.state_constraints
    c = scenario.C
    switch = scenario.persistent_from
    steps = np.arange(summary["steps"] + 1)

    fig, axes = plt.subplots(
        len(names), n, figsize=(6 * n, 3.2 * len(names)), squeeze=False, sharex=True
    )
    for row, name in enumerate(names):
        color = COLORS.get(name, "black")
        label = dsmpc.CONTROLLER_LABELS[name]
        states = study["controllers"][name]["states"]
        stats = summary["controllers"][name]
        mean = np.array(
            [[np.nan if v is None else v for v in s] for s in stats["mean_state"]], dtype=float
        )
        for i in range(n):
            ax = axes[row, i]
            state = scenario.state_names[i]
            lines = ax.plot(steps, states[:, :, i].T, color=color, alpha=0.15, lw=0.6)
            if lines:
                lines[0].set_label("realizations")
            ax.plot(steps, mean[:, i], color="white", lw=3.5)
            ax.plot(steps, mean[:, i], color=color, lw=2.0, label=f"{label}: mean")
            # A constraint row on this state alone: a horizontal line at f_j / h_ji.
            for j in range(h.shape[0]):
                if h[j, i] != 0 and np.count_nonzero(h[j]) == 1:
                    bound = f[j] / h[j, i]
                    sign = "≤" if h[j, i] > 0 else "≥"
                    ax.axhline(bound, color="#d62728", ls="--", lw=1.2,
                               label=f"constraint {state} {sign} {bound:g}")
            # An output that is this state: its setpoint and the mean output offset.
            for o in range(c.shape[0]):
                if c[o, i] == 1 and np.count_nonzero(c[o]) == 1:
                    ax.plot(steps, [scenario.setpoint(int(k))[o] for k in steps], "k:", lw=1.2,
                            label=f"setpoint of {scenario.output_names[o]}")
                    offset = stats["mean_output_offset"][o]
                    ax.text(
                        0.97, 0.75, f"{scenario.output_names[o]}: mean offset {offset:+.4f}",
                        transform=ax.transAxes, ha="right", color=color, fontsize=9,
                    )
            if switch is not None:
                ax.axvline(switch, color="grey", ls="--", lw=1,
                           label=f"persistent disturbance from k = {switch}")
            ax.set_title(f"{label}: {state}")
            ax.set_ylabel(f"state {state}")
            ax.grid(alpha=0.3)
            ax.set_xlim(steps[0], steps[-1])
            ax.legend(loc="best", fontsize=7, framealpha=0.8)
    # One y-range per column (state): the rows compare at a glance.
    for i in range(n):
        lo = min(axes[r, i].get_ylim()[0] for r in range(len(names)))
        hi = max(axes[r, i].get_ylim()[1] for r in range(len(names)))
        for r in range(len(names)):
            axes[r, i].set_ylim(lo, hi)
    for ax in axes[-1]:
        ax.set_xlabel("time step k")
    kept = len(study["controllers"][names[0]]["run_ids"])
    fig.suptitle(
        f"Closed-loop states: {kept} of {summary['runs']} realizations shown (thin), "
        f"mean of all {summary['runs']} (thick)",
        fontsize=14, fontweight="bold",
    )
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(args.out, dpi=args.dpi)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
