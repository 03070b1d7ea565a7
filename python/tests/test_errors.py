"""Errors are Python exceptions with the library's key-and-reason messages."""

from __future__ import annotations

import numpy as np
import pytest

import dsmpc
from conftest import ROOT


def modified(**changes: object) -> dict:
    """The DC-DC scenario dict with dotted keys set (a value of None removes the key)."""
    d = dsmpc.default_scenario_dict()
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        t = d
        for k in path:
            t = t[k]
        if value is None:
            del t[last]
        else:
            t[last] = value
    return d


def test_hierarchy() -> None:
    assert issubclass(dsmpc.ScenarioError, dsmpc.DsmpcError)
    assert issubclass(dsmpc.ScenarioError, ValueError)
    assert issubclass(dsmpc.DesignError, dsmpc.DsmpcError)
    assert issubclass(dsmpc.DesignError, ValueError)
    assert issubclass(dsmpc.ControllerError, dsmpc.DsmpcError)


def test_dict_with_horizon_zero() -> None:
    with pytest.raises(dsmpc.ScenarioError, match="^controller.horizon: must be at least 1$") as e:
        dsmpc.load_scenario(modified(controller__horizon=0))
    assert e.value.key == "controller.horizon"


def test_dict_and_file_give_the_same_message(tmp_path) -> None:
    text = (ROOT / "scenarios" / "dcdc.toml").read_text().replace("horizon = 5", "horizon = 0")
    assert "horizon = 0" in text
    path = tmp_path / "h0.toml"
    path.write_text(text)
    with pytest.raises(dsmpc.ScenarioError) as from_file:
        dsmpc.load_scenario(path)
    with pytest.raises(dsmpc.ScenarioError) as from_dict:
        dsmpc.load_scenario(modified(controller__horizon=0))
    assert str(from_file.value) == str(from_dict.value)


def test_bad_dicts() -> None:
    with pytest.raises(dsmpc.ScenarioError, match=r"controller\.horizn: unknown field `horizn`"):
        dsmpc.load_scenario(modified(controller__horizn=5))
    with pytest.raises(dsmpc.ScenarioError, match=r"simulation\.x0: missing field `x0`") as e:
        dsmpc.load_scenario(modified(simulation__x0=None))
    assert e.value.key == "simulation.x0"
    with pytest.raises(dsmpc.ScenarioError, match=r"^model\.A: None has no TOML form"):
        d = dsmpc.default_scenario_dict()
        d["model"]["A"] = None
        dsmpc.load_scenario(d)
    with pytest.raises(dsmpc.ScenarioError, match=r"^model\.A\[0\]\[1\]: a value of type object"):
        d = dsmpc.default_scenario_dict()
        d["model"]["A"][0][1] = object()
        dsmpc.load_scenario(d)
    with pytest.raises(dsmpc.ScenarioError, match=r"^model\.A: must be square, found 2x3"):
        dsmpc.load_scenario(modified(model__A=np.ones((2, 3))))
    with pytest.raises(TypeError, match="expected a path, a dict or None"):
        dsmpc.load_scenario(42)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"controller__horizon": -3},
            "controller.horizon: invalid value: integer `-3`, expected a whole number (0, 1, 2, ...)",
        ),
        (
            {"controller__horizon": 2.5},
            "controller.horizon: invalid type: floating point `2.5`, expected a whole number "
            "(0, 1, 2, ...)",
        ),
        (
            {"simulation__runs": -1},
            "simulation.runs: invalid value: integer `-1`, expected a whole number (0, 1, 2, ...)",
        ),
        ({"model__A": "x"}, 'model.A: invalid type: string "x", expected an array'),
        ({"simulation": 5}, "simulation: invalid type: integer `5`, expected a table"),
    ],
)
def test_dict_errors_name_the_key_not_a_generated_line(changes: dict, message: str) -> None:
    # Issue 25 #9: no "<dict>: line 44, column 2" of a TOML the user never wrote, no Rust type
    # names ("expected usize", "struct RawSimulation").
    with pytest.raises(dsmpc.ScenarioError) as e:
        dsmpc.load_scenario(modified(**changes))
    assert str(e.value) == message
    assert e.value.key == message.split(":")[0]


def test_self_containing_dicts_are_errors_not_crashes() -> None:
    # A dict or list that contains itself once overflowed the Rust stack and ended the
    # interpreter.
    d = dsmpc.default_scenario_dict()
    d["controller"]["Q"].append(d["controller"]["Q"])
    with pytest.raises(dsmpc.ScenarioError, match=r"^controller\.Q\[2\]\[2\].*nested more than 64"):
        dsmpc.load_scenario(d)
    d = dsmpc.default_scenario_dict()
    d["model"]["loop"] = d["model"]
    with pytest.raises(dsmpc.ScenarioError, match="nested more than 64"):
        dsmpc.load_scenario(d)
    deep: list = [1.0]
    for _ in range(100_000):
        deep = [deep]
    with pytest.raises(dsmpc.ScenarioError, match="nested more than 64"):
        dsmpc.load_scenario(modified(model__A=deep))


def test_numpy_values_in_a_dict() -> None:
    d = dsmpc.default_scenario_dict()
    d["model"]["A"] = np.array(d["model"]["A"])
    d["simulation"]["runs"] = np.int64(7)
    sc = dsmpc.load_scenario(d)
    assert sc.runs == 7
    np.testing.assert_array_equal(sc.A, d["model"]["A"])


def test_missing_file() -> None:
    with pytest.raises(dsmpc.ScenarioError, match="^/nonexistent/s.toml: cannot read the scenario"):
        dsmpc.load_scenario("/nonexistent/s.toml")


def test_unknown_controller(scenario: dsmpc.Scenario) -> None:
    with pytest.raises(dsmpc.ScenarioError, match='^controller: unknown controller "lqg"') as e:
        dsmpc.design(scenario, "lqg")
    assert "dsrmpc_first_step" in str(e.value)
    with pytest.raises(dsmpc.ScenarioError, match='^controllers: unknown controller "lqg"'):
        dsmpc.run_study(scenario, controllers=["dsrmpc", "lqg"], runs=2)
    with pytest.raises(dsmpc.ScenarioError, match='^solver: unknown solver "osqp"'):
        dsmpc.run_study(scenario, runs=2, solver="osqp")


def test_bad_counts(scenario: dsmpc.Scenario) -> None:
    with pytest.raises(dsmpc.ScenarioError, match="^runs: must be at least 1"):
        dsmpc.run_study(scenario, runs=0)
    with pytest.raises(dsmpc.ScenarioError, match="^steps: must be at least 1"):
        dsmpc.run_study(scenario, steps=0)
    # Issue 25 #9: every refusal of an argument names it in err.key, as runs=0 does.
    for kwargs, key in (
        ({"runs": -3}, "runs"),
        ({"runs": "10"}, "runs"),
        ({"runs": 10.0}, "runs"),
        ({"seed": -1}, "seed"),
        ({"keep": -1}, "keep"),
        ({"runs": 0}, "runs"),
    ):
        with pytest.raises(dsmpc.ScenarioError, match=f"^{key}: ") as e:
            dsmpc.run_study(scenario, **kwargs)
        assert e.value.key == key, (kwargs, e.value.key)
    with pytest.raises(dsmpc.ScenarioError, match="^runs: must not be negative, got -3"):
        dsmpc.run_study(scenario, runs=-3)
    with pytest.raises(dsmpc.ScenarioError, match=r"^seed: expected a whole number"):
        dsmpc.run_study(scenario, seed=1.5)
    # The memory bound of the kept realizations names Python's argument, not the CLI's flag.
    with pytest.raises(dsmpc.ScenarioError, match=r"^keep: keeping .* lower keep ") as e:
        dsmpc.run_study(scenario, runs=3_000_000, steps=1000, keep=3_000_000)
    assert e.value.key == "keep"


def test_design_error_is_raised() -> None:
    """A D so large that DS-RMPC's tightened constraints are empty: a DesignError."""
    d = modified()
    d["uncertainty"]["deterministic"] = {"lower": [-5.0, -5.0], "upper": [5.0, 5.0]}
    sc = dsmpc.load_scenario(d)
    with pytest.raises(dsmpc.DesignError, match="empty after tightening"):
        dsmpc.design(sc, "dsrmpc")


def test_wrong_lengths(scenario: dsmpc.Scenario) -> None:
    ctrl = dsmpc.Controller(dsmpc.design(scenario))
    with pytest.raises(ValueError, match="^x: expected length 2, found 3$"):
        ctrl.step([1.0, 2.0, 3.0], [0.0])
    with pytest.raises(ValueError, match="^setpoint: expected length 1, found 2$"):
        ctrl.step([1.0, 2.0], [0.0, 1.0])
    with pytest.raises(ValueError, match=r"^x: expected a 1-D array of 2 numbers, got ndarray of shape \(2, 2\)"):
        ctrl.step(np.zeros((2, 2)), [0.0])
    with pytest.raises(ValueError, match="^x0: expected length 2, found 1$"):
        ctrl.reset([1.0])
    with pytest.raises(ValueError, match="^x: expected a 1-D array of 2 numbers, got str"):
        ctrl.step("ab", [0.0])
    with pytest.raises(TypeError, match="^design: expected a dsmpc.Design"):
        dsmpc.Controller(scenario)
    # Nothing above changed the controller: it still steps.
    assert ctrl.step(scenario.x0, [0.0]).shape == (1,)


def test_a_nan_measurement_gets_the_safe_input(scenario: dsmpc.Scenario) -> None:
    """Issue 25 #4: a NaN reading raises ControllerError with the safe input (U's Chebyshev
    centre, u = 0 for |u| <= 0.8), never a NaN command, and the next finite step is the same
    as without the bad reading; a huge state gets an input inside U."""
    d = dsmpc.design(scenario)
    ctrl, clean = dsmpc.Controller(d), dsmpc.Controller(d)
    x = np.asarray(scenario.x0, dtype=float)
    u_clean = clean.step(x, [0.0])
    ctrl.step(x, [0.0])
    for bad in ([1.0, float("nan")], [float("inf"), 0.0]):
        with pytest.raises(dsmpc.ControllerError, match="measured state: contains a NaN") as e:
            ctrl.step(bad, [0.0])
        assert np.all(np.isfinite(e.value.safe_input))
        assert abs(e.value.safe_input[0]) < 1e-9
    with pytest.raises(dsmpc.ControllerError, match="setpoint: contains a NaN") as e:
        ctrl.step(x, [float("nan")])
    x1 = x * 0.9
    assert np.allclose(ctrl.step(x1, [0.0]), clean.step(x1, [0.0]), rtol=1e-9, atol=1e-12)
    assert u_clean.shape == (1,)
    for name in ("dsrmpc", "smpc", "nominal"):
        c = dsmpc.Controller(dsmpc.design(scenario, name))
        u = c.step([1e16, 1e16], [0.0])
        assert np.all(np.abs(u) <= 0.8), (name, u)


def test_identify_errors_name_the_input(scenario: dsmpc.Scenario, tmp_path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("run,step,x1,x2,u1\n0,0,1.0,2.0,0.1\n0,1,1.5,oops,0.2\n0,2,1.0,1.0,\n")
    with pytest.raises(dsmpc.IdentifyError, match="line 3, column `x2`"):
        dsmpc.identify(scenario, bad)
    with pytest.raises(dsmpc.IdentifyError, match="unknown field `skp`") as e:
        dsmpc.identify(scenario, bad, skp=5)
    # Issue 25 #9: keyword arguments are not a JSON text: no "at line 1 column 6".
    assert "at line" not in str(e.value)
    # The command line's spelling of a choice is accepted (the library's too).
    with pytest.raises(dsmpc.IdentifyError, match="line 3, column `x2`"):
        dsmpc.identify(scenario, bad, offsets="per-run", distribution="truncated-gaussian")
    with pytest.raises(dsmpc.IdentifyError, match="region: missing"):
        dsmpc.identify(scenario, bad, region={"state_lower": [0, 0]})
    with pytest.raises(dsmpc.IdentifyError, match="^ridge: must be finite"):
        dsmpc.identify(scenario, bad, ridge=float("nan"))
    nested = {"state_lower": [[0, 0]], "state_upper": [1, 1], "input_lower": [0], "input_upper": [1]}
    with pytest.raises(dsmpc.IdentifyError, match="region.state_lower: expected a vector"):
        dsmpc.identify(scenario, bad, region=nested)
    # A constant input: the offset absorbs it, so dB cannot be fitted.
    rows = ["run,step,x1,x2,u1"] + [f"0,{k},{0.01 * (k % 7)},{0.02 * (k % 5)},0.3" for k in range(40)]
    flat = tmp_path / "flat.csv"
    flat.write_text("\n".join(rows) + "\n")
    with pytest.raises(dsmpc.IdentifyError, match="u1 does not vary"):
        dsmpc.identify(scenario, flat)
    with pytest.raises(dsmpc.IdentifyError, match="^confidence: must lie in"):
        dsmpc.identify(scenario, flat, confidence=2.0)
    # numpy scalars are settings like Python numbers.
    with pytest.raises(dsmpc.IdentifyError, match="u1 does not vary"):
        dsmpc.identify(scenario, flat, skip=np.int64(1))


def test_skips_are_loud() -> None:
    """Issue 25 #3: a controller asked for by name that cannot be run is an error (NotRunError,
    exit 3 in the CLI) unless allow_skip=True, which warns; an empty list is an error."""
    sc = dsmpc.load_scenario(ROOT / "scenarios" / "dcdc_tight_d.toml")
    with pytest.raises(dsmpc.NotRunError, match=r"^rtmpc asked for by name but not run: ") as e:
        dsmpc.run_study(sc, controllers=["dsrmpc", "rtmpc"], runs=2, steps=5)
    assert e.value.key == "controllers"
    with pytest.warns(dsmpc.SkippedWarning, match="^rtmpc was not run: "):
        study = dsmpc.run_study(sc, controllers=["dsrmpc", "rtmpc"], runs=2, steps=5, allow_skip=True)
    assert list(study["controllers"]) == ["dsrmpc"]
    assert "rtmpc" in study["skipped"]
    # The scenario's own list (no names): skipped with a warning, as the CLI does.
    with pytest.warns(dsmpc.SkippedWarning):
        dsmpc.run_study(sc, runs=2, steps=5)
    with pytest.raises(dsmpc.ScenarioError, match="^controllers: an empty list"):
        dsmpc.run_study(sc, controllers=[], runs=2, steps=5)


def test_properties_are_read_only(scenario: dsmpc.Scenario) -> None:
    """Issue 25 #5: each property access returns a new array; an assignment into it raises
    instead of changing nothing."""
    for arr in (scenario.x0, scenario.A, scenario.plant_b, scenario.state_constraints[1]):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 100.0
    d = dsmpc.design(scenario)
    with pytest.raises(ValueError, match="read-only"):
        d.K[0, 0] = 0.0
    # A copy is the documented way to modify.
    x = np.array(scenario.x0)
    x[0] = 100.0
    assert scenario.x0[0] != 100.0


def test_setpoint_index(scenario: dsmpc.Scenario) -> None:
    """Issue 25 #9: a negative or non-integer step is a ValueError naming k (was an
    OverflowError about unsigned ints); numpy integers work."""
    assert scenario.setpoint(np.int64(3)).shape == (1,)
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match=r"^k: expected a step index"):
            scenario.setpoint(bad)


def test_complex_and_object_arrays(scenario: dsmpc.Scenario) -> None:
    """Issue 25 #9: a complex input is refused (its imaginary part was dropped silently); an
    object array of numbers is taken as floats."""
    ctrl = dsmpc.Controller(dsmpc.design(scenario))
    with pytest.raises(ValueError, match=r"^x: expected real numbers, got complex"):
        ctrl.step(np.array([1.0 + 2j, 0.5]), [0.0])
    with pytest.raises(ValueError, match=r"^x: expected real numbers, got complex"):
        ctrl.step([1.0, 0.5j], [0.0])
    u = ctrl.step(np.array([1.0, 0.5], dtype=object), [0.0])
    assert u.shape == (1,)
    with pytest.raises(ValueError, match=r"^x: expected numbers, got an object array"):
        ctrl.step(np.array([1.0, "a"], dtype=object), [0.0])


def test_design_and_study_take_a_path_or_a_dict() -> None:
    """Issue 25 #8: design/run_study accept a path or a dict (once: TypeError 'dict' object is
    not an instance of 'Scenario'); anything else gets a TypeError that says what is taken."""
    path = ROOT / "scenarios" / "dcdc.toml"
    a = dsmpc.design(str(path)).K
    b = dsmpc.design(dsmpc.default_scenario_dict()).K
    assert np.array_equal(a, b)
    s = dsmpc.run_study(path, runs=2, steps=5, controllers="dsrmpc")
    assert list(s["controllers"]) == ["dsrmpc"]
    with pytest.raises(TypeError, match="^design: expected a dsmpc.Scenario, a path"):
        dsmpc.design(42)


def test_an_unreachable_setpoint_is_said() -> None:
    """Issue 25 #2: x2 = 2.5 is inside the constraints but beyond DS-RMPC's reach after its
    tightening: the design says the range, each step says the setpoint was not admissible,
    run_study warns (SetpointWarning) for that controller only."""
    d = dsmpc.default_scenario_dict()
    d["simulation"]["reference"] = [{"from_step": 0, "value": [2.5]}]
    sc = dsmpc.load_scenario(d)
    des = dsmpc.design(sc, "dsrmpc")
    hi = des.admissible_setpoints["upper"][0]
    assert 1.5 < hi < 2.5
    ctrl = dsmpc.Controller(des)
    assert ctrl.setpoint_admissible is None
    ctrl.step([0.5, 0.5], [2.5])
    assert ctrl.setpoint_admissible is False
    ctrl.step([0.5, 0.5], [0.0])
    assert ctrl.setpoint_admissible is True
    with pytest.warns(dsmpc.SetpointWarning, match=r"^dsrmpc cannot reach simulation.reference\[0\]"):
        dsmpc.run_study(sc, controllers=["dsrmpc", "nominal"], runs=2, steps=5)


def test_progress_callback(scenario: dsmpc.Scenario) -> None:
    """Issue 25 #11: a progress callback sees (done, total, seconds_left) and the end; an
    exception it raises stops the study."""
    calls = []
    dsmpc.run_study(scenario, runs=40, steps=10, controllers="nominal",
                    progress=lambda d, t, eta: calls.append((d, t, eta)))
    assert calls and calls[-1] == (40, 40, 0.0)
    assert all(t == 40 and 0 <= d <= 40 for d, t, _ in calls)

    def stop(d, t, eta):
        raise RuntimeError("enough")

    with pytest.raises(RuntimeError, match="enough"):
        dsmpc.run_study(scenario, runs=40, steps=10, controllers="nominal", progress=stop)
