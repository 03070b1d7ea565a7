"""The Python results equal the command line's on the DC-DC scenario."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dsmpc
from conftest import ROOT, run_cli


def without(d: dict[str, Any], *keys: str) -> dict[str, Any]:
    """``d`` without ``keys`` (measured wall times, which differ between any two runs)."""
    return {k: v for k, v in d.items() if k not in keys}


def summary_without_times(summary: dict[str, Any]) -> dict[str, Any]:
    out = dict(summary)
    out["controllers"] = {
        name: without(stats, "solve_time_us") for name, stats in summary["controllers"].items()
    }
    return out


def read_trajectories(path: Path) -> dict[str, dict[int, list[dict[str, str]]]]:
    """trajectories.csv as {controller: {run: [rows by step]}}."""
    out: dict[str, dict[int, list[dict[str, str]]]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            out.setdefault(row["controller"], {}).setdefault(int(row["run"]), []).append(row)
    return out


@pytest.mark.parametrize(
    ("kwargs", "cli_args"),
    [
        ({"runs": 20}, ["--runs", "20"]),
        (
            {"runs": 7, "steps": 25, "seed": 3, "controllers": ["smpc", "dsrmpc"], "keep": 4},
            ["--runs", "7", "--steps", "25", "--seed", "3", "--controller", "smpc",
             "--controller", "dsrmpc", "--keep", "4"],
        ),
    ],
)
def test_run_study_equals_cli(
    scenario: dsmpc.Scenario, dsmpc_bin: str, tmp_path: Path, kwargs: dict, cli_args: list
) -> None:
    out = tmp_path / "out"
    run_cli(dsmpc_bin, "run", *cli_args, "--quiet", "--out", str(out))
    cli_summary = json.loads((out / "summary.json").read_text())
    study = dsmpc.run_study(scenario, **kwargs)
    # Every statistic equal, bit for bit, but the measured solve times.
    assert summary_without_times(study["summary"]) == summary_without_times(cli_summary)
    assert set(study["summary"]["controllers"]["dsrmpc"]["solve_time_us"]) == set(
        cli_summary["controllers"]["dsrmpc"]["solve_time_us"]
    )
    # The kept realizations equal trajectories.csv value for value.
    cli_traj = read_trajectories(out / "trajectories.csv")
    assert list(study["controllers"]) == cli_summary["controller_order"]
    for name, tr in study["controllers"].items():
        runs = cli_traj[name]
        assert sorted(runs) == tr["run_ids"].tolist()
        n, m, p = tr["states"].shape[2], tr["inputs"].shape[2], tr["outputs"].shape[2]
        for j, r in enumerate(tr["run_ids"]):
            rows = runs[int(r)]
            assert len(rows) == tr["states"].shape[1]
            for k, row in enumerate(rows):
                assert int(row["step"]) == k
                assert [float(row[f"x{i + 1}"]) for i in range(n)] == tr["states"][j, k].tolist()
                assert [float(row[f"y{i + 1}"]) for i in range(p)] == tr["outputs"][j, k].tolist()
                assert [
                    float(row[f"setpoint{i + 1}"]) for i in range(p)
                ] == tr["setpoints"][j, k].tolist()
                if k < tr["inputs"].shape[1]:
                    assert [float(row[f"u{i + 1}"]) for i in range(m)] == tr["inputs"][j, k].tolist()
                    assert row["fallback"] == ("1" if tr["fallback"][j, k] else "0")


@pytest.mark.parametrize(
    ("file", "controller"),
    [
        (None, "dsrmpc"),
        (None, "rtmpc"),
        (None, "smpc"),
        (None, "nominal"),
        ("scenarios/dcdc_recursive.toml", "dsrmpc_recursive"),
    ],
)
def test_design_equals_cli(
    scenario: dsmpc.Scenario, dsmpc_bin: str, file: str | None, controller: str
) -> None:
    proc = run_cli(dsmpc_bin, "design", *([file] if file else []), "--json", "--controller", controller)
    cli = json.loads(proc.stdout)
    sc = dsmpc.load_scenario(ROOT / file) if file else scenario
    design = dsmpc.design(sc, controller)

    def strip(report: dict[str, Any]) -> dict[str, Any]:
        r = dict(report)
        r["controllers"] = {
            k: without(v, "design_seconds") for k, v in report["controllers"].items()
        }
        return r

    assert strip(design.to_dict()) == strip(cli)
    # The attributes are the report's numbers; K has the CLI's sign (u = K x).
    np.testing.assert_array_equal(design.K, np.array(cli["K"]))
    np.testing.assert_array_equal(design.P, np.array(cli["P"]))
    np.testing.assert_array_equal(design.eta, np.array(cli["eta"]))
    np.testing.assert_array_equal(design.mu, np.array(cli["mu"]))
    np.testing.assert_array_equal(design.terminal["A"], np.array(cli["terminal"]["constraints"]["H"]))
    np.testing.assert_array_equal(design.terminal["b"], np.array(cli["terminal"]["constraints"]["h"]))
    if controller == "rtmpc":
        np.testing.assert_array_equal(design.E["H"], np.array(cli["rpi"]["H"]))
    else:
        assert design.E is None


@pytest.mark.parametrize("controller", ["dsrmpc_recursive", "dsrmpc_first_step"])
def test_design_error_equals_cli(dsmpc_bin: str, controller: str, tmp_path: Path) -> None:
    """On DC-DC with x1 in [-1, 2] the recursive tubes leave no room: the same message as the
    CLI's, as a DesignError. (With x1 <= 2 alone they leave steady states with x1 < 0, and the
    variants are designed.)"""
    text = (ROOT / "scenarios" / "dcdc.toml").read_text().replace(
        "[constraints.input]",
        "[[constraints.state]]\nh = [-1.0, 0.0]\nf = 1.0\nepsilon = 0.2\n\n[constraints.input]",
        1,
    )
    path = tmp_path / "dcdc_lower.toml"
    path.write_text(text)
    proc = subprocess.run(
        [dsmpc_bin, "design", str(path), "--controller", controller],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 2
    message = proc.stderr.strip().splitlines()[-1]
    assert message.startswith("error: ")
    assert "leave no room" in message
    with pytest.raises(dsmpc.DesignError) as e:
        dsmpc.design(dsmpc.load_scenario(path), controller)
    assert "error: " + str(e.value) == message


def test_scenario_file_equals_embedded(scenario: dsmpc.Scenario) -> None:
    """scenarios/dcdc.toml is the embedded scenario: the same study from the file and from
    the dict of the embedded text."""
    from_file = dsmpc.load_scenario(ROOT / "scenarios" / "dcdc.toml")
    from_dict = dsmpc.load_scenario(dsmpc.default_scenario_dict())
    a = dsmpc.run_study(scenario, runs=5, controllers="dsrmpc")["summary"]
    b = dsmpc.run_study(from_file, runs=5, controllers="dsrmpc")["summary"]
    c = dsmpc.run_study(from_dict, runs=5, controllers="dsrmpc")["summary"]
    assert summary_without_times(a) == summary_without_times(b) == summary_without_times(c)


def test_identify_equals_cli(scenario: dsmpc.Scenario, dsmpc_bin: str, tmp_path: Path) -> None:
    """`dsmpc.identify` gives the report and fragment of `dsmpc identify` on the same data."""
    data = tmp_path / "data.csv"
    run_cli(dsmpc_bin, "simulate", "--closed-loop", "--amplitude", "0.2", "--hold", "5",
            "--steps", "505", "--runs", "4", "--out", str(data))
    out, report = tmp_path / "id.toml", tmp_path / "report"
    run_cli(dsmpc_bin, "identify", str(data), "--skip", "5", "--offset-includes-zero",
            "--region", "data", "--out", str(out), "--report", str(report))
    res = dsmpc.identify(scenario, data, region="data", skip=5, offset_includes_zero=True)
    cli_report = json.loads((report / "identify.json").read_text())
    assert res["report"] == cli_report
    assert res["fragment"] == out.read_text()
    assert res["report"]["transitions"] == 2000
    # Issue 25 #1: one default on both sides (the scenario's from_mismatch region), and
    # --merged as merged=.
    out2, report2, merged = tmp_path / "id2.toml", tmp_path / "report2", tmp_path / "m.toml"
    run_cli(dsmpc_bin, "identify", str(data), "--skip", "5", "--offset-includes-zero",
            "--out", str(out2), "--report", str(report2), "--merged", str(merged))
    py_merged = tmp_path / "py_m.toml"
    res2 = dsmpc.identify(scenario, data, merged=py_merged, skip=5, offset_includes_zero=True)
    assert res2["report"] == json.loads((report2 / "identify.json").read_text())
    assert res2["fragment"] == out2.read_text()
    assert "from_mismatch" in res2["fragment"]
    assert py_merged.read_text() == merged.read_text() == res2["merged"]
    dsmpc.load_scenario(py_merged)
