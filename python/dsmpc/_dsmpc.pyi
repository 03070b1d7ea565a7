"""Type stubs of the compiled module dsmpc._dsmpc (python/src/lib.rs)."""

from typing import Any

import numpy as np
import numpy.typing as npt

DEFAULT_SCENARIO: str
CONTROLLERS: list[str]
CONTROLLER_LABELS: dict[str, str]
__version__: str

class Scenario:
    name: str
    n_states: int
    n_inputs: int
    n_outputs: int
    A: npt.NDArray[np.float64]
    B: npt.NDArray[np.float64]
    C: npt.NDArray[np.float64]
    D: npt.NDArray[np.float64]
    plant_a: npt.NDArray[np.float64]
    plant_b: npt.NDArray[np.float64]
    runs: int
    steps: int
    seed: int
    x0: npt.NDArray[np.float64]
    controllers: list[str]
    epsilon: list[float]
    state_constraints: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]
    input_constraints: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]
    persistent_from: int | None
    state_names: list[str]
    output_names: list[str]
    def setpoint(self, k: int) -> npt.NDArray[np.float64]: ...

class DesignHandle:
    controller: str

class Controller:
    status: str | None
    qp_status: str | None
    step_seconds: float | None
    nominal_state: npt.NDArray[np.float64] | None
    name: str
    n_states: int
    n_inputs: int
    n_outputs: int
    def __init__(self, design: Any, solver: str = "active-set") -> None: ...
    def reset(self, x0: npt.ArrayLike) -> None: ...
    def step(self, x: npt.ArrayLike, setpoint: npt.ArrayLike) -> npt.NDArray[np.float64]: ...

def load_default() -> Scenario: ...
def load_file(path: str) -> Scenario: ...
def load_toml(text: str, source_name: str = "<string>") -> Scenario: ...
def load_dict(scenario: dict[str, Any]) -> Scenario: ...
def design(scenario: Scenario, controller: str) -> tuple[DesignHandle, str]: ...
def run_study(
    scenario: Scenario,
    controllers: list[str],
    runs: int | None,
    steps: int | None,
    seed: int | None,
    keep: int,
    shard: tuple[int, int] | None,
    solver: str,
    allow_skip: bool,
    progress: Any,
) -> tuple[str, list[tuple[Any, ...]], list[int], list[tuple[str, str]], list[str], str]: ...
def merge_parts(parts: list[str], order: list[str]) -> tuple[str, str]: ...
def identify(
    scenario: Scenario,
    csv_text: str,
    settings_json: str,
    region: tuple[list[float], list[float], list[float], list[float]] | None,
    region_source: str,
    data_name: str,
    want_merged: bool,
) -> tuple[str, str, str | None]: ...
