"""dsmpc: robust and stochastic MPC of linear systems with mixed uncertainty.

Python bindings of the dsmpc Rust library: DS-RMPC (deterministic-stochastic robust MPC with
offset-free tracking), robust tube MPC, stochastic MPC and nominal tracking MPC.

>>> import dsmpc
>>> sc = dsmpc.load_scenario()                  # the embedded DC-DC scenario
>>> d = dsmpc.design(sc, "dsrmpc")
>>> ctrl = dsmpc.Controller(d)
>>> u = ctrl.step(sc.x0, sc.setpoint(0))        # u = K x + c*_0 from the OCP
>>> study = dsmpc.run_study(sc, runs=20)
>>> study["summary"]["controllers"]["dsrmpc"]["mean_cost"]   # doctest: +SKIP

Sign convention: dsmpc's feedback is **u = K x** (``Design.K``, ``u_k = K x_k + c_k``);
python-control's ``dlqr`` returns the gain for u = −K x, so ``control.dlqr(A, B, Q, R)[0]``
equals ``-design.K`` for the LQR feedback (``controller.feedback = "lqr"``).

Errors are :class:`DsmpcError` subclasses whose message is the library's ``key: reason`` text
(the same as the command line's); wrong argument lengths raise ``ValueError``.
"""

from __future__ import annotations

import json
import os
import tomllib
import warnings
from typing import Any, Iterable, Mapping, Union

import numpy as np

from . import _dsmpc, scenarios
from ._dsmpc import Scenario
from .errors import (
    ControllerError,
    DesignError,
    DsmpcError,
    IdentifyError,
    MergeError,
    NotRunError,
    ScenarioError,
    SetpointWarning,
    SkippedWarning,
)

__version__: str = _dsmpc.__version__

#: The names of every controller, as ``design`` and ``run_study`` accept them.
CONTROLLERS: list[str] = list(_dsmpc.CONTROLLERS)

#: A readable label per controller name ("DS-RMPC (proposed)", ...), as in the figures.
CONTROLLER_LABELS: dict[str, str] = dict(_dsmpc.CONTROLLER_LABELS)

#: The text of the embedded DC-DC scenario (``scenarios/dcdc.toml``).
DEFAULT_SCENARIO_TOML: str = _dsmpc.DEFAULT_SCENARIO

#: Realizations kept whole by default (as ``dsmpc run --keep``).
DEFAULT_KEEP = 1000


def default_scenario_dict() -> dict[str, Any]:
    """The embedded DC-DC scenario as a dict (the layout of a scenario file, as ``tomllib``
    reads it): a starting point to modify and pass to :func:`load_scenario`."""
    return tomllib.loads(DEFAULT_SCENARIO_TOML)


def load_scenario(source: str | os.PathLike[str] | Mapping[str, Any] | None = None) -> Scenario:
    """Loads and validates a scenario.

    ``source`` is a path to a scenario file (TOML, see ``docs/scenario.md``), a dict with the
    same layout (numpy arrays allowed for matrices and vectors), or None for the embedded DC-DC
    scenario. A dict is written as TOML and goes through the same checks as a file, so it
    raises the same :class:`ScenarioError` messages (``controller.horizon: must be at least
    1``).
    """
    if source is None:
        return _dsmpc.load_default()
    if isinstance(source, Mapping):
        return _dsmpc.load_dict(dict(source))
    if isinstance(source, (str, os.PathLike)):
        return _dsmpc.load_file(os.fspath(source))
    raise TypeError(
        f"load_scenario: expected a path, a dict or None, got {type(source).__name__}"
    )


def _array(value: Any, ncols: int | None = None) -> np.ndarray:
    """A JSON matrix (rows) or vector as a read-only float array; an empty matrix keeps
    ``ncols``. Each access returns a new array, so an assignment into it would change nothing:
    read-only, it raises numpy's "assignment destination is read-only" instead (copy it with
    ``np.array(...)`` to modify)."""
    a = np.array(value, dtype=float)
    if a.size == 0 and ncols is not None:
        a = a.reshape(0, ncols)
    a.flags.writeable = False
    return a


class Design:
    """The offline design of one controller (from :func:`design`).

    Attributes are numpy arrays taken from the design report that ``dsmpc design --json
    --controller NAME`` prints (:meth:`to_dict` returns that report itself):

    - ``K`` (m × n): the tube feedback, **u = K x** (python-control's ``dlqr`` gives −K);
    - ``P`` (n × n): the LQR cost matrix (terminal weight), ``Phi`` = A + B K, and
      ``spectral_radius`` of Phi;
    - ``D``: the deterministic set, a dict with ``lower``/``upper`` (a box) or ``H``/``h``
      (``{d : H d ≤ h}``), and ``source``;
    - ``eta`` (steps × state rows): the state back-offs η_i per prediction step i = 0..N+N̂,
      one column per row of the state constraints; ``mu`` likewise for the input rows;
      ``eta_d``/``eta_w``, ``mu_d``/``mu_w``: DS-RMPC's parts for D and for W (empty for the
      other controllers);
    - ``E``: robust tube MPC's RPI set (dict with ``H``, ``h``, ``s``, ``alpha``,
      ``bounding_box``, ...), None for the other controllers;
    - ``terminal``: the terminal set Z_f as a dict with ``A`` and ``b`` ({(z_N, θ̃) : A (z_N, θ̃)
      ≤ b}), ``n_star``, ``n_hat``, ``lambda``.
    """

    def __init__(self, handle: Any, report: dict[str, Any], scenario: Scenario) -> None:
        self._handle = handle
        self._report = report
        self._scenario = scenario
        self._n = scenario.n_states
        self._m = scenario.n_inputs

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickling (multiprocessing, Dask, Ray): a design travels as its scenario and
        controller name and is designed again on the other side (designs are deterministic:
        the scenario samples are seeded), giving the same K, P, tubes and QP."""
        return (design, (self._scenario, self.controller))

    def __copy__(self) -> "Design":
        # Immutable: a copy may share everything.
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> "Design":
        return self

    @property
    def controller(self) -> str:
        """The controller's short name (``dsrmpc``, ``rtmpc``, ...)."""
        return self._handle.controller

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the paper's name)
        """The feedback gain (m × n) of u = K x (python-control's dlqr returns −K)."""
        return _array(self._report["K"], self._n)

    @property
    def P(self) -> np.ndarray:  # noqa: N802
        """The LQR cost matrix P (n × n)."""
        return _array(self._report["P"], self._n)

    @property
    def Phi(self) -> np.ndarray:  # noqa: N802
        """The closed-loop matrix Φ = A + B K (n × n)."""
        return _array(self._report["Phi"], self._n)

    @property
    def spectral_radius(self) -> float:
        """ρ(Φ)."""
        return float(self._report["spectral_radius"])

    @property
    def D(self) -> dict[str, Any]:  # noqa: N802
        """The deterministic set D: ``{"lower", "upper", "source"}`` or ``{"H", "h", "source"}``."""
        return {
            k: (v if k == "source" else _array(v, self._n)) for k, v in self._report["D"].items()
        }

    def _tube(self, key: str) -> np.ndarray:
        return _array(self._report[key], 0)

    @property
    def eta(self) -> np.ndarray:
        """State back-offs η_i (steps × state constraint rows)."""
        return self._tube("eta")

    @property
    def mu(self) -> np.ndarray:
        """Input back-offs μ_i (steps × input constraint rows)."""
        return self._tube("mu")

    @property
    def eta_d(self) -> np.ndarray:
        """DS-RMPC's state back-offs for D alone (empty for the other controllers)."""
        return self._tube("eta_d")

    @property
    def eta_w(self) -> np.ndarray:
        """DS-RMPC's state back-offs for W alone (empty for the other controllers)."""
        return self._tube("eta_w")

    @property
    def mu_d(self) -> np.ndarray:
        """DS-RMPC's input back-offs for D alone."""
        return self._tube("mu_d")

    @property
    def mu_w(self) -> np.ndarray:
        """DS-RMPC's input back-offs for W alone."""
        return self._tube("mu_w")

    @property
    def E(self) -> dict[str, Any] | None:  # noqa: N802
        """Robust tube MPC's RPI set E (None for the other controllers)."""
        rpi = self._report.get("rpi")
        if rpi is None:
            return None
        out: dict[str, Any] = dict(rpi)
        out["H"] = _array(rpi["H"], self._n)
        out["h"] = _array(rpi["h"])
        out["bounding_box"] = {k: _array(v) for k, v in rpi["bounding_box"].items()}
        return out

    @property
    def admissible_setpoints(self) -> dict[str, np.ndarray]:
        """The setpoints this design reaches after its tightening: ``{"lower", "upper"}`` per
        output, the range of the admissible artificial steady states' outputs (±inf for an
        unbounded side). Outside it the loop settles at the closest admissible steady state,
        with an offset."""
        a = self._report["admissible_setpoints"]
        side = lambda v, inf: _array([inf if x is None else x for x in v])  # noqa: E731
        return {"lower": side(a["lower"], -np.inf), "upper": side(a["upper"], np.inf)}

    @property
    def terminal(self) -> dict[str, Any]:
        """The terminal set Z_f: ``{"A", "b", "n_star", "n_hat", "lambda", "variables"}``."""
        t = self._report["terminal"]
        c = t["constraints"]
        return {
            "A": np.array(c["H"], dtype=float),
            "b": _array(c["h"]),
            "variables": c["variables"],
            "n_star": t["n_star"],
            "n_hat": t["n_hat"],
            "lambda": t["lambda"],
        }

    def to_dict(self) -> dict[str, Any]:
        """The design report, equal to ``json.loads`` of ``dsmpc design --json --controller
        NAME`` (but for the measured ``design_seconds``): plain lists, no numpy arrays."""
        return json.loads(json.dumps(self._report))

    def __repr__(self) -> str:
        return f"Design({self.controller!r}, spectral_radius={self.spectral_radius:.4g})"


ScenarioLike = Union[Scenario, str, "os.PathLike[str]", Mapping[str, Any]]


def _as_scenario(scenario: Any, where: str) -> Scenario:
    """A Scenario from a Scenario, a path or a dict (as :func:`load_scenario` takes them)."""
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike, Mapping)):
        return load_scenario(scenario)
    raise TypeError(
        f"{where}: expected a dsmpc.Scenario, a path to a scenario file or a dict with the "
        f"scenario layout, got {type(scenario).__name__}"
    )


def design(scenario: ScenarioLike, controller: str = "dsrmpc") -> Design:
    """Designs one controller for ``scenario`` as ``dsmpc design --controller NAME`` does.

    ``scenario`` is a :class:`Scenario`, a path or a dict (loaded as :func:`load_scenario`
    does).

    ``controller`` is one of :data:`CONTROLLERS`. Raises :class:`DesignError` when the design
    cannot be built and :class:`ScenarioError` for an unknown name or an OCP that is infeasible
    at the scenario's x_0.
    """
    scenario = _as_scenario(scenario, "design")
    handle, text = _dsmpc.design(scenario, controller)
    return Design(handle, json.loads(text), scenario)


class Controller:
    """The online controller of a :class:`Design`: u_k = K x_k + c*_{0|k} from the OCP solved
    at each step (the controller ``run_study`` runs, with its disturbance estimator and warm
    start).

    ``solver`` is the QP backend: ``"active-set"`` (the default, with Clarabel as its backup)
    or ``"clarabel"``. A controller may be made in one thread and used (and collected) in
    another, e.g. the thread of a control loop; it is one closed loop's state, so give each
    loop its own.
    """

    __slots__ = ("_inner",)

    def __init__(self, design: Design, solver: str = "active-set") -> None:
        if not isinstance(design, Design):
            raise TypeError(
                f"design: expected a dsmpc.Design (from dsmpc.design), got {type(design).__name__}"
            )
        self._inner = _dsmpc.Controller(design._handle, solver)

    def __copy__(self) -> "Controller":
        raise TypeError(
            "a Controller holds its solver's warm start and its estimator's state, which "
            "cannot be shared or duplicated; make another with dsmpc.Controller(design)"
        )

    def __deepcopy__(self, memo: dict[int, Any]) -> "Controller":
        return self.__copy__()

    def __reduce__(self) -> Any:
        raise TypeError(
            "a Controller cannot be pickled (its solver state lives in this process); pickle "
            "its Design and make a Controller from it on the other side"
        )

    def reset(self, x0: Any) -> None:
        """Restarts from the initial state ``x0`` (length n): clears the disturbance estimator
        and the warm start, so the next steps behave as those of a fresh controller."""
        self._inner.reset(x0)

    def step(self, x: Any, setpoint: Any) -> np.ndarray:
        """The input u_k (length m) for the measured state ``x`` (length n) and the desired
        setpoint (length p). The first step of a new controller resets it to ``x`` (as a closed
        loop starts at x_0). Wrong lengths raise ValueError; a NaN or infinite measurement raises
        ControllerError whose ``safe_input`` is the input to apply instead (U's Chebyshev centre)."""
        return self._inner.step(x, setpoint)

    @property
    def status(self) -> str | None:
        """The last step's status: ``"optimal"`` (the OCP was solved) or ``"fallback"`` (it was
        not, and the fallback policy chose u); None before the first step and after a step
        that raised on a non-finite measurement (no plan; its ``safe_input`` was the input)."""
        return self._inner.status

    @property
    def qp_status(self) -> str | None:
        """The last step's QP status: ``"solved"``, ``"infeasible"``, ``"failed"`` or None."""
        return self._inner.qp_status

    @property
    def step_seconds(self) -> float | None:
        """Wall time of the last step in seconds, or None."""
        return self._inner.step_seconds

    @property
    def setpoint_admissible(self) -> bool | None:
        """Whether the last step's setpoint (after the disturbance estimate's shift) lies in
        the range the design reaches after its tightening (``Design.admissible_setpoints``);
        False: the loop settles at the closest admissible steady state, with an offset. None
        before the first step."""
        return self._inner.setpoint_admissible

    @property
    def nominal_state(self) -> np.ndarray | None:
        """The nominal state z_0 of the last plan (robust tube MPC), else None."""
        return self._inner.nominal_state

    @property
    def name(self) -> str:
        """The controller's short name."""
        return self._inner.name

    @property
    def n_states(self) -> int:
        """n, the length of x."""
        return self._inner.n_states

    @property
    def n_inputs(self) -> int:
        """m, the length of u."""
        return self._inner.n_inputs

    @property
    def n_outputs(self) -> int:
        """p, the length of the setpoint."""
        return self._inner.n_outputs

    def __repr__(self) -> str:
        return f"Controller({self._inner.name!r}, status={self._inner.status!r})"


def _keyed(name: str, message: str) -> ScenarioError:
    """A ScenarioError about the argument ``name`` (``err.key == name``), as the library's
    errors name their scenario key."""
    err = ScenarioError(message)
    err.key = name
    return err


def _count(name: str, value: Any) -> int | None:
    """A nonnegative integer argument (None passes through)."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise _keyed(name, f"{name}: expected a whole number (0, 1, 2, ...), got {value!r}")
    try:
        v = int(value.__index__())
    except (AttributeError, TypeError):
        raise _keyed(
            name, f"{name}: expected a whole number (0, 1, 2, ...), got {value!r}"
        ) from None
    if v < 0:
        raise _keyed(name, f"{name}: must not be negative, got {v}")
    if v >= 2**64:
        raise _keyed(name, f"{name}: {v} is too large")
    return v


def run_study(
    scenario: ScenarioLike,
    controllers: str | Iterable[str] | None = None,
    runs: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    keep: int | None = None,
    solver: str = "active-set",
    allow_skip: bool = False,
    progress: Any = None,
    shard: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Runs a Monte Carlo study as ``dsmpc run`` does.

    ``shard=(i, n)`` (``--shard i/n``) runs only the realizations r with r mod n = i, so that
    n processes or machines can share one study; :func:`merge` adds their results up into
    what the unsplit study returns (the summary equal, the kept realizations in order). Each
    shard is given the same scenario and arguments; 0 <= i < n <= runs.

    A controller named in ``controllers`` that cannot be run on the scenario (robust tube MPC
    whose tube leaves no room, …) raises :class:`NotRunError`, as ``dsmpc run --controller``
    exits with status 3; with ``allow_skip=True`` (``--allow-skip``) the others run and each
    skipped one is reported by a :class:`SkippedWarning` and in ``["skipped"]``. The default
    controllers (``controllers=None``) are always skipped with a warning. An empty list of
    controllers is an error (it would otherwise mean the defaults).

    ``progress``, a callable, is called every 0.2 s while the study runs, on the calling
    thread, as ``progress(done, total, seconds_left)`` (realizations finished, realizations
    to run, the estimate from the rate so far or None before the first), and once more when
    the study is done (``seconds_left`` 0); an exception it raises stops the study. Without it, a study estimated to need more than a minute warns
    once with the estimate.

    ``controllers`` (names, default the scenario's ``simulation.controllers``), ``runs``,
    ``steps`` and ``seed`` override the scenario as ``--controller``, ``--runs``, ``--steps``
    and ``--seed`` do; ``keep`` (default 1000) is how many realizations are kept whole. The GIL
    is released while the study runs; Ctrl-C stops it (KeyboardInterrupt).

    Returns a dict:

    - ``summary``: equal to the ``summary.json`` that ``dsmpc run`` writes for the same
      inputs (plain JSON values; NaN is None as in the file);
    - ``controllers``: per controller name, the kept realizations as arrays: ``states``
      (runs_kept × (T+1) × n), ``inputs`` (runs_kept × T × m), ``outputs`` and ``setpoints``
      (runs_kept × (T+1) × p), ``fallback`` (runs_kept × T, bool: the step used the fallback
      policy), ``nominal`` (runs_kept × T × n, robust tube MPC's z_0, else None), ``run_ids``
      (the realizations' ids: realization r draws its disturbances from (seed, r));
    - ``skipped``: controllers not run, and why;
    - ``setpoint_warnings``: the messages of the :class:`SetpointWarning` issued;
    - ``shard`` ((i, n), (0, 1) for an unsplit study), ``keep``, and ``accumulators``: the
      text of the ``accumulators.json`` that ``dsmpc run`` writes (the streaming statistics
      :func:`merge` adds up).

    The result is plain data (dicts, lists, numpy arrays, str): it pickles, so it can come
    back from a worker process.
    """
    scenario = _as_scenario(scenario, "run_study")
    shard_t = _shard(shard)
    if controllers is None:
        names: list[str] = []
    elif isinstance(controllers, str):
        names = [controllers]
    else:
        names = list(controllers)
        if not names:
            raise ScenarioError(
                "controllers: an empty list names no controller; pass None for the "
                "scenario's simulation.controllers"
            )
        for c in names:
            if not isinstance(c, str):
                raise ScenarioError(
                    f"controllers: expected controller names (str), got {type(c).__name__}"
                )
    keep_n = _count("keep", keep)
    keep_v = DEFAULT_KEEP if keep_n is None else keep_n
    summary, trajectories, run_ids, skipped, untrackable, part = _dsmpc.run_study(
        scenario,
        names,
        _count("runs", runs),
        _count("steps", steps),
        _count("seed", seed),
        keep_v,
        shard_t,
        solver,
        bool(allow_skip),
        progress,
    )
    ids = np.array(run_ids, dtype=np.int64)
    out_ctrl: dict[str, dict[str, Any]] = {}
    for name, states, inputs, outputs, setpoints, fallback, nominal in trajectories:
        out_ctrl[name] = {
            "states": states,
            "inputs": inputs,
            "outputs": outputs,
            "setpoints": setpoints,
            "fallback": fallback,
            "nominal": nominal,
            "run_ids": ids.copy(),
        }
    summary_dict = json.loads(summary)
    _study_warnings(summary_dict, skipped, untrackable)
    return {
        "summary": summary_dict,
        "controllers": out_ctrl,
        "skipped": dict(skipped),
        "setpoint_warnings": list(untrackable),
        "shard": shard_t or (0, 1),
        "keep": keep_v,
        "accumulators": part,
    }


def _shard(shard: Any) -> tuple[int, int] | None:
    """``shard=(i, n)`` checked for its form; its range is checked against ``runs`` later."""
    if shard is None:
        return None
    if isinstance(shard, str) or not isinstance(shard, Iterable):
        raise _keyed("shard", f"shard: expected a pair (i, n) of whole numbers, got {shard!r}")
    pair = list(shard)
    if len(pair) != 2:
        raise _keyed("shard", f"shard: expected a pair (i, n) of whole numbers, got {shard!r}")
    i, n = (_count("shard", v) for v in pair)
    assert i is not None and n is not None
    return (i, n)


def _study_warnings(
    summary: dict[str, Any], skipped: Iterable[tuple[str, str]], untrackable: Iterable[str]
) -> None:
    """The warnings ``dsmpc run`` prints on stderr, issued by run_study and again by merge
    (a worker's warnings may never reach the user)."""
    # As `dsmpc run` warns on stderr: the guarantees assume d_k in D.
    for name, st in summary["controllers"].items():
        rates = [r for r in st.get("d_outside_rate", []) if r is not None]
        if rates and max(rates) > 0:
            warnings.warn(
                f"{name}: the true mismatch d_k left D in up to {100 * max(rates):.1f} % of the "
                "realizations; guarantees that assume d_k in D are conditional here "
                "(summary: d_outside_rate, d_max_excursion)",
                stacklevel=3,
            )
    for name, why in skipped:
        warnings.warn(f"{name} was not run: {why}", SkippedWarning, stacklevel=3)
    # As `dsmpc run` warns: a setpoint a controller cannot reach after its tightening.
    for message in untrackable:
        warnings.warn(message, SetpointWarning, stacklevel=3)


_STUDY_KEYS = ("summary", "controllers", "skipped", "shard", "keep", "accumulators")


def merge(results: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Adds up the shards of one study, as ``dsmpc merge`` does: ``results`` are what
    ``run_study(..., shard=(i, n))`` returned for i = 0 .. n-1, in any order.

    Returns what the unsplit ``run_study`` returns: ``summary`` equal to its summary (counts,
    exact sums and quantile sketches add exactly, whatever the split), the kept realizations
    of every shard in realization order, ``shard`` (0, 1). The shards must be parts of one
    study: the same scenario with the same overrides (runs, steps, seed), the same
    controllers and ``keep``, every shard exactly once; otherwise :class:`MergeError` says
    which differ. The warnings of the shards (mismatch outside D, skipped controllers,
    untrackable setpoints) are issued again for the merged study.

    Across processes (``examples/python/parallel_study.py``; Dask and Ray in
    ``python/README.md``)::

        from concurrent.futures import ProcessPoolExecutor
        n = 4
        with ProcessPoolExecutor(n) as pool:
            jobs = [pool.submit(dsmpc.run_study, sc, runs=2000, shard=(i, n)) for i in range(n)]
            study = dsmpc.merge(job.result() for job in jobs)
    """
    if isinstance(results, Mapping):
        raise MergeError("merge: expected the list of run_study results, got one result")
    parts = list(results)
    if not parts:
        raise MergeError("merge: no results given")
    for i, r in enumerate(parts):
        if not isinstance(r, Mapping) or any(k not in r for k in _STUDY_KEYS):
            raise MergeError(
                f"merge: result {i} is not a run_study result (expected the keys "
                f"{', '.join(_STUDY_KEYS)})"
            )
    keeps = {int(r["keep"]) for r in parts}
    if len(keeps) > 1:
        raise MergeError(
            f"merge: the shards were run with different keep ({sorted(keeps)}): together they "
            "keep realizations no unsplit study keeps; run them with one keep"
        )
    first = parts[0]
    order = list(first["summary"].get("controller_order", first["controllers"].keys()))
    summary, part = _dsmpc.merge_parts([str(r["accumulators"]) for r in parts], order)
    summary_dict = json.loads(summary)
    names = list(first["controllers"].keys())
    for i, r in enumerate(parts):
        if list(r["controllers"].keys()) != names:
            raise MergeError(
                f"merge: result {i} kept the controllers {list(r['controllers'].keys())}, "
                f"result 0 {names}"
            )
    out_ctrl: dict[str, dict[str, Any]] = {}
    for name in names:
        runs = [r["controllers"][name] for r in parts]
        ids = np.concatenate([np.asarray(c["run_ids"], dtype=np.int64) for c in runs])
        for i, (r, c) in enumerate(zip(parts, runs)):
            si, sn = r["shard"]
            own = np.asarray(c["run_ids"], dtype=np.int64)
            if own.size and np.any(own % sn != si):
                raise MergeError(
                    f"merge: result {i} (shard {si}/{sn}) keeps realizations of another shard"
                )
            if len(c["states"]) != own.size:
                raise MergeError(
                    f"merge: result {i}, controller {name}: {len(c['states'])} kept "
                    f"realizations but {own.size} run ids"
                )
        order_ids = np.argsort(ids, kind="stable")
        merged: dict[str, Any] = {"run_ids": ids[order_ids]}
        for key in ("states", "inputs", "outputs", "setpoints", "fallback", "nominal"):
            arrays = [c[key] for c in runs]
            if any(a is None for a in arrays):
                merged[key] = None
                continue
            merged[key] = np.concatenate([np.asarray(a) for a in arrays])[order_ids]
        out_ctrl[name] = merged
    skipped = dict(first["skipped"])
    untrackable = list(first.get("setpoint_warnings", []))
    _study_warnings(summary_dict, skipped.items(), untrackable)
    return {
        "summary": summary_dict,
        "controllers": out_ctrl,
        "skipped": skipped,
        "setpoint_warnings": untrackable,
        "shard": (0, 1),
        "keep": keeps.pop(),
        "accumulators": part,
    }


def identify(
    scenario: ScenarioLike,
    data: str | os.PathLike[str],
    region: str | Mapping[str, Iterable[float]] | None = None,
    merged: str | os.PathLike[str] | None = None,
    **settings: Any,
) -> dict[str, Any]:
    """D and W from data against ``scenario``'s model, as ``dsmpc identify`` (docs/identify.md).

    ``data`` is the path of a CSV file with the header ``run,step,x1..xn,u1..um`` (what
    ``dsmpc simulate`` writes; ``trajectories.csv`` of ``dsmpc run`` is read as it is).
    ``region`` is where the operating region D bounds d over comes from, with the command
    line's rule: None or ``"scenario"`` (the default, ``--region scenario``) takes the scenario's
    ``from_mismatch`` region; ``"data"`` (``--region data``) the data's bounding box for the
    states and U's bounding box for the inputs; a mapping of ``state_lower``, ``state_upper``,
    ``input_lower``, ``input_upper`` gives it (``--state-lower`` ... ``--input-upper``).
    ``merged`` (``--merged``), a path: also write the scenario with its ``[uncertainty]``
    tables replaced by the fragment (checked to load). ``settings`` are the fields of the library's ``IdentifySettings``: ``skip``, ``offsets`` ("none", "constant",
    "per_run"), ``offset_includes_zero``, ``free_delta_a``/``free_delta_b`` (rows of bools),
    ``free_offsets``, ``ridge``, ``confidence``, ``support`` ("box", "polytope"),
    ``support_margin``, ``support_beta``, ``distribution`` ("auto", "uniform",
    "truncated_gaussian", "empirical"), ``whiteness_lags``, ``rank_tolerance``,
    ``tightening`` ("blocks", the default: the tubes from the residuals in time order, a
    confidence statement for the true law; "distribution": from the fitted law, an assumption).

    Returns ``{"report": ..., "fragment": ..., "merged": ...}``: the report as ``identify.json``
    holds it (a dict), the scenario fragment (TOML text, every number commented) and, with
    ``merged``, the merged scenario (TOML text; else None). Raises
    :class:`IdentifyError` naming the line and column of bad data, the direction of a
    rank-deficient regression or the setting out of range.
    """
    scenario = _as_scenario(scenario, "identify")
    path = os.fspath(data)
    with open(path, encoding="utf-8") as f:
        text = f.read()
    reg = None
    source = "scenario"
    if isinstance(region, str):
        if region not in ("scenario", "data"):
            raise IdentifyError(
                f'region: expected "scenario", "data" or a mapping of bounds, got "{region}"'
            )
        source = region
    elif region is not None:
        keys = ("state_lower", "state_upper", "input_lower", "input_upper")
        unknown = set(region) - set(keys)
        if unknown:
            raise IdentifyError(f"region: unknown keys {sorted(unknown)}; expected {list(keys)}")
        missing = [k for k in keys if k not in region]
        if missing:
            raise IdentifyError(f"region: missing {missing}")
        bounds = []
        for k in keys:
            if np.iscomplexobj(region[k]):
                raise IdentifyError(f"region.{k}: expected real numbers, got complex ones")
            v = np.asarray(region[k], dtype=float)
            if v.ndim != 1:
                raise IdentifyError(f"region.{k}: expected a vector, got shape {v.shape}")
            bounds.append([float(x) for x in v])
        reg = tuple(bounds)

    def plain(key: str, value: Any) -> Any:
        # numpy scalars and arrays as JSON values; a non-finite number named by its setting
        # (JSON has no NaN, so the library would only see a syntax error).
        if isinstance(value, np.generic):
            value = value.item()
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        if isinstance(value, float) and not np.isfinite(value):
            raise IdentifyError(f"{key}: must be finite, got {value}")
        if isinstance(value, (list, tuple)):
            return [plain(key, v) for v in value]
        return value

    # The command line's spellings of the choices (`per-run`, `truncated-gaussian`) are
    # accepted as well as the library's (`per_run`, `truncated_gaussian`).
    for key in ("offsets", "distribution", "support", "tightening", "clusters"):
        if isinstance(settings.get(key), str):
            settings[key] = settings[key].replace("-", "_")
    settings_json = json.dumps({k: plain(k, v) for k, v in settings.items()})
    report, fragment, merged_text = _dsmpc.identify(
        scenario, text, settings_json, reg, source, path, merged is not None
    )
    if merged is not None:
        with open(os.fspath(merged), "w", encoding="utf-8") as f:
            f.write(merged_text)
    return {"report": json.loads(report), "fragment": fragment, "merged": merged_text}


__all__ = [
    "CONTROLLERS",
    "CONTROLLER_LABELS",
    "DEFAULT_SCENARIO_TOML",
    "Controller",
    "ControllerError",
    "Design",
    "DesignError",
    "DsmpcError",
    "IdentifyError",
    "NotRunError",
    "Scenario",
    "ScenarioError",
    "SetpointWarning",
    "SkippedWarning",
    "default_scenario_dict",
    "design",
    "identify",
    "load_scenario",
    "merge",
    "MergeError",
    "run_study",
    "scenarios",
]
