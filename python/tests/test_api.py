"""Shapes, the sign convention and the online controller."""

from __future__ import annotations

import numpy as np
import pytest

import dsmpc


def test_scenario_attributes(scenario: dsmpc.Scenario) -> None:
    assert (scenario.n_states, scenario.n_inputs, scenario.n_outputs) == (2, 1, 1)
    assert scenario.A.shape == (2, 2) and scenario.B.shape == (2, 1)
    assert scenario.C.shape == (1, 2) and scenario.D.shape == (1, 1)
    np.testing.assert_array_equal(scenario.A, [[0.98, 0.0075], [-0.143, 0.976]])
    assert (scenario.runs, scenario.steps, scenario.seed) == (100, 40, 0)
    assert scenario.controllers == ["dsrmpc", "rtmpc", "smpc", "nominal"]
    np.testing.assert_array_equal(scenario.x0, [2.5, 2.8])
    assert scenario.setpoint(0).shape == (1,)
    h, f = scenario.state_constraints
    assert h.shape[1] == 2 and f.shape == (h.shape[0],)
    g, gr = scenario.input_constraints
    assert g.shape[1] == 1 and gr.shape == (g.shape[0],)


def test_run_study_shapes(scenario: dsmpc.Scenario) -> None:
    study = dsmpc.run_study(scenario, runs=6, steps=12, keep=4, controllers=["dsrmpc", "rtmpc"])
    assert study["summary"]["runs"] == 6 and study["summary"]["steps"] == 12
    assert list(study["controllers"]) == ["dsrmpc", "rtmpc"]
    assert study["skipped"] == {}
    for name, tr in study["controllers"].items():
        assert tr["states"].shape == (4, 13, 2)
        assert tr["inputs"].shape == (4, 12, 1)
        assert tr["outputs"].shape == (4, 13, 1)
        assert tr["setpoints"].shape == (4, 13, 1)
        assert tr["fallback"].shape == (4, 12) and tr["fallback"].dtype == bool
        assert tr["run_ids"].tolist() == [0, 1, 2, 3]
        # Every realization starts at x_0.
        np.testing.assert_array_equal(tr["states"][:, 0, :], np.tile(scenario.x0, (4, 1)))
        if name == "rtmpc":
            assert tr["nominal"].shape == (4, 12, 2)
        else:
            assert tr["nominal"] is None
    # The summary's per-step means are the realizations' means when all are kept.
    full = dsmpc.run_study(scenario, runs=6, steps=12, controllers="dsrmpc")
    mean = np.array(full["summary"]["controllers"]["dsrmpc"]["mean_state"])
    states = full["controllers"]["dsrmpc"]["states"]
    assert mean.shape == (13, 2)
    np.testing.assert_allclose(mean, states.mean(axis=0), rtol=1e-12, atol=1e-12)


def test_keep_zero_keeps_no_realization(scenario: dsmpc.Scenario) -> None:
    study = dsmpc.run_study(scenario, runs=3, steps=5, keep=0, controllers="nominal")
    tr = study["controllers"]["nominal"]
    assert tr["states"].shape == (0, 6, 2) and tr["run_ids"].shape == (0,)
    assert study["summary"]["runs"] == 3


def dare(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The stabilizing solution of the discrete algebraic Riccati equation (fixed point)."""
    p = q.copy()
    for _ in range(100000):
        bp = b.T @ p
        nxt = q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + bp @ b, bp @ a)
        if np.max(np.abs(nxt - p)) <= 1e-13 * np.max(np.abs(nxt)):
            return nxt
        p = nxt
    raise AssertionError("the Riccati iteration did not converge")


def test_sign_convention_is_u_equals_k_x(scenario: dsmpc.Scenario) -> None:
    """dsmpc's K is for u = K x: Φ = A + B K, and K is minus python-control's dlqr gain
    (K_pc = (R + B'PB)^{-1} B'PA for u = -K_pc x)."""
    d = dsmpc.design(scenario, "dsrmpc")
    a, b = scenario.A, scenario.B
    np.testing.assert_allclose(d.Phi, a + b @ d.K, rtol=0, atol=1e-14)
    assert d.spectral_radius == pytest.approx(max(abs(np.linalg.eigvals(d.Phi))), rel=1e-12)
    assert d.spectral_radius < 1
    raw = dsmpc.default_scenario_dict()["controller"]
    q, r = np.array(raw["Q"], dtype=float), np.array(raw["R"], dtype=float)
    p = dare(a, b, q, r)
    k_control = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(d.K, -k_control, rtol=1e-9)
    np.testing.assert_allclose(d.P, p, rtol=1e-9)


def test_design_attributes(scenario: dsmpc.Scenario) -> None:
    d = dsmpc.design(scenario)
    assert d.controller == "dsrmpc"
    assert d.K.shape == (1, 2) and d.P.shape == (2, 2)
    h, _ = scenario.state_constraints
    g, _ = scenario.input_constraints
    n_steps = d.eta.shape[0]
    assert d.eta.shape == (n_steps, h.shape[0]) and d.mu.shape == (n_steps, g.shape[0])
    assert d.eta_d.shape == d.eta.shape and d.eta_w.shape == d.eta.shape
    # DS-RMPC's back-off is its D part plus its W part, and grows from η_0 = 0.
    np.testing.assert_allclose(d.eta, d.eta_d + d.eta_w, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(d.eta[0], np.zeros(h.shape[0]))
    assert np.all(np.diff(d.eta_d, axis=0) >= 0)
    assert set(d.D) == {"lower", "upper", "source"} and d.D["lower"].shape == (2,)
    assert np.all(d.D["lower"] <= d.D["upper"])
    t = d.terminal
    assert t["A"].shape[0] == t["b"].shape[0] and t["A"].shape[1] == 2 + 1  # (z_N, θ̃)
    assert d.E is None
    e = dsmpc.design(scenario, "rtmpc").E
    assert e is not None and e["bounding_box"]["lower"].shape == (2,)
    assert dsmpc.design(scenario, "nominal").eta.max() == 0


def replay(design: dsmpc.Design, tr: dict, j: int) -> np.ndarray:
    """The inputs a fresh Controller gives along realization j's measured states."""
    ctrl = dsmpc.Controller(design)
    ctrl.reset(tr["states"][j, 0])
    return np.array(
        [ctrl.step(tr["states"][j, k], tr["setpoints"][j, k]) for k in range(tr["inputs"].shape[1])]
    )


@pytest.mark.parametrize("controller", ["dsrmpc", "rtmpc", "smpc", "nominal"])
def test_controller_reproduces_the_closed_loop(scenario: dsmpc.Scenario, controller: str) -> None:
    """Stepping a Controller along a realization's states gives exactly its inputs: the
    online controller is the one run_study runs (its estimator and warm start included)."""
    study = dsmpc.run_study(scenario, runs=4, controllers=controller)
    tr = study["controllers"][controller]
    d = dsmpc.design(scenario, controller)
    for j in range(4):
        np.testing.assert_array_equal(replay(d, tr, j), tr["inputs"][j])
    # The same controller object, reset, replays realization 0 again.
    ctrl = dsmpc.Controller(d)
    first = [ctrl.step(tr["states"][1, k], tr["setpoints"][1, k]) for k in range(5)]
    ctrl.reset(tr["states"][0, 0])
    again = [ctrl.step(tr["states"][0, k], tr["setpoints"][0, k]) for k in range(5)]
    np.testing.assert_array_equal(np.array(again), tr["inputs"][0, :5])
    assert np.array(first).shape == (5, 1)


def test_controller_respects_input_constraints_and_is_deterministic(
    scenario: dsmpc.Scenario,
) -> None:
    d = dsmpc.design(scenario, "dsrmpc")
    g, gr = scenario.input_constraints
    rng = np.random.default_rng(1)
    states = rng.uniform(-3, 3, size=(50, 2))
    a = dsmpc.Controller(d)
    b = dsmpc.Controller(d, solver="clarabel")
    statuses = set()
    for x in states:
        a.reset(x)
        u = a.step(x, [0.0])
        statuses.add(a.status)
        assert u.shape == (1,)
        assert np.all(g @ u <= gr + 1e-9)
        c = dsmpc.Controller(d)
        np.testing.assert_array_equal(c.step(x, [0.0]), u)
        b.reset(x)
        ub = b.step(x, [0.0])
        if a.status == "optimal" and b.status == "optimal":
            np.testing.assert_allclose(ub, u, atol=1e-5)
    assert statuses <= {"optimal", "fallback"} and "optimal" in statuses
    assert a.qp_status in {"solved", "infeasible", "failed"}
    assert a.step_seconds > 0
    assert (a.n_states, a.n_inputs, a.n_outputs, a.name) == (2, 1, 1, "dsrmpc")


def test_robust_tube_controller_reports_its_nominal_state(scenario: dsmpc.Scenario) -> None:
    ctrl = dsmpc.Controller(dsmpc.design(scenario, "rtmpc"))
    assert ctrl.status is None and ctrl.nominal_state is None
    ctrl.step(scenario.x0, scenario.setpoint(0))
    assert ctrl.status == "optimal" and ctrl.nominal_state.shape == (2,)
    assert dsmpc.Controller(dsmpc.design(scenario, "smpc")).nominal_state is None


def test_controller_moves_between_threads(scenario: dsmpc.Scenario) -> None:
    """A Controller made in one thread steps in another (a control loop's thread) exactly as
    in its own, and one made in a worker thread is collected in this one without PyO3's
    "unsendable ... dropped on another thread" warning (issue 25 #10)."""
    import subprocess
    import sys
    import threading

    d = dsmpc.design(scenario)
    here = dsmpc.Controller(d)
    expected = [here.step(scenario.x0, scenario.setpoint(k)) for k in range(5)]
    moved = dsmpc.Controller(d)
    got: list[np.ndarray] = []
    t = threading.Thread(
        target=lambda: got.extend(moved.step(scenario.x0, scenario.setpoint(k)) for k in range(5))
    )
    t.start()
    t.join()
    np.testing.assert_array_equal(np.array(got), np.array(expected))
    script = (
        "import gc, threading, dsmpc\n"
        "d = dsmpc.design(dsmpc.load_scenario())\n"
        "made = []\n"
        "t = threading.Thread(target=lambda: made.append(dsmpc.Controller(d)))\n"
        "t.start(); t.join()\n"
        "made[0].step([2.5, 2.8], [0.0])\n"
        "del made[0]; gc.collect()\n"
        "print('done')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "done"
    assert proc.stderr == ""


def test_ctrl_c_stops_a_study() -> None:
    """SIGINT during run_study (which runs without the GIL) stops it within moments with
    KeyboardInterrupt, instead of after the whole study."""
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import signal, time, dsmpc\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "sc = dsmpc.load_scenario()\n"
        "print('start', flush=True)\n"
        "try:\n"
        "    dsmpc.run_study(sc, runs=2_000_000, keep=0)\n"
        "    print('finished')\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted')\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "start"
        time.sleep(1.0)
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
        assert out.strip() == "interrupted"
        assert time.monotonic() - sent < 20
    finally:
        proc.kill()


def test_shipped_scenarios_pickling_and_a_hand_loop() -> None:
    """Issue 25 #7 #8: the shipped scenarios load without the repository; Scenario and Design
    pickle (a Controller refuses, as copy does, instead of sharing its state); a hand loop
    with sample_w and plant_step reproduces realization r of run_study exactly."""
    import copy
    import pickle

    assert {"dcdc", "dcdc_paper", "masses"} <= set(dsmpc.scenarios.names())
    sc = dsmpc.scenarios.load("dcdc_paper")
    assert sc.name == "dcdc_paper"
    back = pickle.loads(pickle.dumps(sc))
    assert back.toml == sc.toml and np.array_equal(back.A, sc.A)
    assert sc.to_dict()["plant"]["persistent"][0]["from_step"] == sc.persistent_from
    d = dsmpc.design(sc, "dsrmpc")
    d2 = pickle.loads(pickle.dumps(d))
    assert np.array_equal(d.K, d2.K) and np.array_equal(d.eta, d2.eta)
    ctrl = dsmpc.Controller(d)
    with pytest.raises(TypeError, match="make another with dsmpc.Controller"):
        copy.copy(ctrl)
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(ctrl)
    # Realization 3 of a study, by hand.
    steps, r = 12, 3
    study = dsmpc.run_study(sc, controllers="dsrmpc", runs=5, steps=steps)
    kept = study["controllers"]["dsrmpc"]
    idx = list(kept["run_ids"]).index(r)
    w = sc.sample_w(r, steps=steps)
    assert w.shape == (steps, sc.n_states)
    x = np.array(sc.x0)
    hand = dsmpc.Controller(d)
    states = [x]
    for k in range(steps):
        u = hand.step(x, sc.setpoint(k))
        assert np.array_equal(u, kept["inputs"][idx, k]), k
        x = sc.plant_step(x, u, k, w[k])
        states.append(x)
    assert np.array_equal(np.array(states), kept["states"][idx])
