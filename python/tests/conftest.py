"""Shared fixtures of the dsmpc Python tests."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

import dsmpc

#: The repository's root (python/tests/ is two levels below).
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def scenario() -> dsmpc.Scenario:
    """The embedded DC-DC scenario."""
    return dsmpc.load_scenario()


@pytest.fixture(scope="session")
def dsmpc_bin() -> str:
    """The path of the ``dsmpc`` command line (``DSMPC_BIN``), against which the results are
    compared. Without it the comparisons are skipped, except in CI (``CI`` set), where a
    missing binary fails them."""
    path = os.environ.get("DSMPC_BIN")
    if not path:
        if os.environ.get("CI"):
            pytest.fail("DSMPC_BIN is not set in CI: the CLI comparisons would not run")
        pytest.skip("DSMPC_BIN (the path of the dsmpc binary) is not set")
    if not os.access(path, os.X_OK):
        pytest.fail(f"DSMPC_BIN={path} is not an executable file")
    return path


def run_cli(binary: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Runs the dsmpc binary in the repository's root; fails the test on a nonzero status."""
    proc = subprocess.run(
        [binary, *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"dsmpc {' '.join(args)} failed:\n{proc.stderr}"
    return proc
