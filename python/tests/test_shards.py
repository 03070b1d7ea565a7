"""run_study(shard=(i, n)) and dsmpc.merge: a study split across shards (and processes) adds
up to the unsplit study."""

from __future__ import annotations

import json
import multiprocessing
import pickle
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import dsmpc
from conftest import ROOT, run_cli
from test_cli_equality import summary_without_times

ARGS = {"runs": 9, "steps": 30, "seed": 5, "keep": 5, "controllers": ["dsrmpc", "nominal"]}


def assert_same_study(a: dict, b: dict) -> None:
    assert summary_without_times(a["summary"]) == summary_without_times(b["summary"])
    assert list(a["controllers"]) == list(b["controllers"])
    for name, ca in a["controllers"].items():
        cb = b["controllers"][name]
        for key in ("run_ids", "states", "inputs", "outputs", "setpoints", "fallback"):
            np.testing.assert_array_equal(ca[key], cb[key], err_msg=f"{name} {key}")


@pytest.fixture(scope="module")
def unsplit(scenario: dsmpc.Scenario) -> dict:
    return dsmpc.run_study(scenario, **ARGS)


@pytest.fixture(scope="module")
def shards(scenario: dsmpc.Scenario) -> list[dict]:
    return [dsmpc.run_study(scenario, shard=(i, 3), **ARGS) for i in range(3)]


def test_shards_merge_into_the_unsplit_study(unsplit: dict, shards: list[dict]) -> None:
    # Each shard runs its own realizations and keeps those below keep.
    assert [s["summary"]["runs"] for s in shards] == [3, 3, 3]
    assert [list(s["controllers"]["dsrmpc"]["run_ids"]) for s in shards] == [[0, 3], [1, 4], [2]]
    assert shards[1]["summary"]["shard"] == "1/3"
    # In any order, and after a trip through pickle (as from a worker process).
    merged = dsmpc.merge(pickle.loads(pickle.dumps(s)) for s in reversed(shards))
    assert merged["shard"] == (0, 1)
    assert_same_study(merged, unsplit)
    assert json.loads(merged["accumulators"])["shard"] == [0, 1]


def test_a_merged_study_merges_again(unsplit: dict, shards: list[dict]) -> None:
    assert_same_study(dsmpc.merge([dsmpc.merge(shards)]), unsplit)


def test_merge_refuses_what_is_not_one_study(scenario: dsmpc.Scenario, shards: list[dict]) -> None:
    with pytest.raises(dsmpc.MergeError, match="shard 2/3 is missing"):
        dsmpc.merge(shards[:2])
    with pytest.raises(dsmpc.MergeError, match="given twice"):
        dsmpc.merge([shards[0], shards[0], shards[1]])
    other_seed = dsmpc.run_study(scenario, shard=(2, 3), **{**ARGS, "seed": 6})
    with pytest.raises(dsmpc.MergeError, match="differ"):
        dsmpc.merge([shards[0], shards[1], other_seed])
    other_keep = dsmpc.run_study(scenario, shard=(2, 3), **{**ARGS, "keep": 4})
    with pytest.raises(dsmpc.MergeError, match="different keep"):
        dsmpc.merge([shards[0], shards[1], other_keep])
    with pytest.raises(dsmpc.MergeError, match="one result"):
        dsmpc.merge(shards[0])
    with pytest.raises(dsmpc.MergeError, match="no results"):
        dsmpc.merge([])
    with pytest.raises(dsmpc.MergeError, match="not a run_study result"):
        dsmpc.merge([{"summary": {}}])
    edited = dict(shards[2], accumulators="{}")
    with pytest.raises(dsmpc.MergeError, match="part 2"):
        dsmpc.merge([shards[0], shards[1], edited])


@pytest.mark.parametrize(
    ("shard", "match"),
    [
        ((3, 3), "0 <= I < N"),
        ((0, 0), "0 <= I < N"),
        ((0, 10), "exceed the 9 realizations"),
        ((-1, 3), "must not be negative"),
        ((0, 1, 2), "a pair"),
        ("0/3", "a pair"),
        ((0.5, 3), "whole number"),
    ],
)
def test_bad_shards_name_the_argument(scenario: dsmpc.Scenario, shard: object, match: str) -> None:
    with pytest.raises(dsmpc.ScenarioError, match=match) as err:
        dsmpc.run_study(scenario, shard=shard, **ARGS)
    assert err.value.key == "shard"


def test_a_shard_equals_the_cli_shard(
    scenario: dsmpc.Scenario, shards: list[dict], dsmpc_bin: str, tmp_path: Path
) -> None:
    out = tmp_path / "s1"
    run_cli(
        dsmpc_bin, "run", "--runs", "9", "--steps", "30", "--seed", "5", "--keep", "5",
        "--controller", "dsrmpc", "--controller", "nominal", "--shard", "1/3",
        "--out", str(out), "--quiet",
    )
    cli = json.loads((out / "summary.json").read_text())
    assert summary_without_times(shards[1]["summary"]) == summary_without_times(cli)
    py_acc = json.loads(shards[1]["accumulators"])["controllers"]
    cli_acc = json.loads((out / "accumulators.json").read_text())["controllers"]
    # Everything but the measured step times.
    for acc in (py_acc, cli_acc):
        for stats in acc.values():
            stats.pop("step_times_us")
    assert py_acc == cli_acc


@pytest.mark.parametrize("start", ["spawn", "fork"])
def test_shards_in_worker_processes(scenario: dsmpc.Scenario, unsplit: dict, start: str) -> None:
    # After this process ran studies (its thread pool exists): a forked worker must not wait
    # on threads it does not have.
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context(start)) as pool:
        jobs = [pool.submit(dsmpc.run_study, scenario, shard=(i, 3), **ARGS) for i in range(3)]
        merged = dsmpc.merge(job.result(timeout=300) for job in jobs)
    assert_same_study(merged, unsplit)


def test_the_parallel_example_runs() -> None:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "examples/python/parallel_study.py"), "--runs", "12",
         "--workers", "2"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "merged summary equals the unsplit one: True" in proc.stdout


@pytest.mark.parametrize(
    ("shard", "why"),
    [
        ((5, 2), "expected (I, N) with 0 <= I < N, got (5, 2)"),
        ((0, 0), "expected (I, N) with 0 <= I < N, got (0, 0)"),
        ((0, 10), "N = 10 shards exceed the 9 realizations: shard 9 would be empty (N <= runs)"),
    ],
)
def test_a_shard_that_does_not_split_the_study_is_refused(
    scenario: dsmpc.Scenario, shard: tuple[int, int], why: str
) -> None:
    with pytest.raises(dsmpc.ScenarioError) as e:
        dsmpc.run_study(scenario, shard=shard, **ARGS)
    assert str(e.value) == f"shard: {why}"
    assert e.value.key == "shard"
