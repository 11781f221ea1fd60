"""The solution of an optimal-control problem: per-phase node values, collocation-polynomial
interpolation, sampling of model quantities, verification results, save and load.

Arrays are shaped (n_signals, n_points). Times are absolute [s] (phase ``k`` starts where phase
``k-1`` ends). A solution is self-contained: loading it needs no problem or model, and its
interpolation uses the same polynomials the transcription used.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import casadi as ca
import numpy as np

from tjff_ocp.ocp.methods import Method, method_from_dict

__all__ = ["PhaseSolution", "Solution", "load_solution"]


def _intervals(i: np.ndarray) -> list[int]:
    """The distinct interval indices in ``i``, ascending (``np.unique`` would import ``numpy.ma``
    for its masked-array check: 11 ms of the main job's start-up; BENCHMARKS.md, main job round 8)."""
    return sorted(set(np.ravel(i).tolist()))


@dataclass
class PhaseSolution:
    """The trajectory of one phase.

    Attributes
    ----------
    name
        Phase name.
    t0, duration
        Start time and duration [s].
    fractions
        Interval lengths as fractions of the phase duration.
    method
        The transcription (its polynomials interpolate the nodes).
    x, xdot
        State values and time derivatives at the state nodes, (nx, n_x_nodes).
    u
        Control values at the control nodes, (nu, n_u_nodes).
    state_names, input_names, state_units, input_units
        Signal names and units.
    x_scale, u_scale
        Nominal magnitudes (the re-simulation error is normalized by ``x_scale``).
    u_lb, u_ub
        Input bounds of the phase (re-simulation clips the interpolated controls to them).
    """

    name: str
    t0: float
    duration: float
    fractions: np.ndarray
    method: Method
    x: np.ndarray
    xdot: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_units: tuple[str, ...]
    x_scale: np.ndarray
    u_scale: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    resim_error: float = float("nan")
    interval_errors: np.ndarray | None = None

    # -- grids --------------------------------------------------------------------------------
    @property
    def N(self) -> int:
        """Number of mesh intervals."""
        return len(self.fractions)

    @property
    def t_mesh(self) -> np.ndarray:
        """Interval boundaries [s], (N+1,)."""
        edges = np.concatenate([[0.0], np.cumsum(self.fractions)])
        edges[-1] = 1.0
        return self.t0 + self.duration * edges

    @property
    def t_x(self) -> np.ndarray:
        """Times of the state nodes [s]."""
        return self.t0 + self.duration * self.method.node_tau(self.fractions, "x")

    @property
    def t_u(self) -> np.ndarray:
        """Times of the control nodes [s]."""
        return self.t0 + self.duration * self.method.node_tau(self.fractions, "u")

    @property
    def t_end(self) -> float:
        """End time [s]."""
        return self.t0 + self.duration

    # -- interpolation ------------------------------------------------------------------------
    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mesh = self.t_mesh
        t = np.clip(np.asarray(t, dtype=float).ravel(), mesh[0], mesh[-1])
        i = np.clip(np.searchsorted(mesh, t, side="right") - 1, 0, self.N - 1)
        tau = (t - mesh[i]) / (mesh[i + 1] - mesh[i])
        return i, tau

    def state(self, t: float | np.ndarray, interval: np.ndarray | None = None) -> np.ndarray:
        """States at times ``t`` [s] from the collocation polynomials, (nx, len(t))."""
        i, tau = self._locate(t)
        if interval is not None:
            i = np.asarray(interval)
            tau = (np.asarray(t, dtype=float).ravel() - self.t_mesh[i]) / (self.t_mesh[i + 1] - self.t_mesh[i])
        out = np.zeros((len(self.state_names), tau.size))
        h = self.duration * self.fractions
        for k in _intervals(i):
            sel = i == k
            blk = self.method.x_block(int(k))
            out[:, sel] = self.method.interpolate_x(self.x[:, blk], self.xdot[:, blk], h[k], tau[sel])
        return out

    def control(self, t: float | np.ndarray, interval: np.ndarray | None = None, clip: bool = False) -> np.ndarray:
        """Controls at times ``t`` [s] from the collocation polynomials, (nu, len(t)).

        At a mesh point the interval to the right is used (unless ``interval`` says otherwise).
        ``clip`` limits the polynomial to the phase's input bounds.
        """
        i, tau = self._locate(t)
        if interval is not None:
            i = np.asarray(interval)
            tau = (np.asarray(t, dtype=float).ravel() - self.t_mesh[i]) / (self.t_mesh[i + 1] - self.t_mesh[i])
        out = np.zeros((len(self.input_names), tau.size))
        for k in _intervals(i):
            sel = i == k
            out[:, sel] = self.method.interpolate_u(self.u[:, self.method.u_block(int(k))], tau[sel])
        if clip:
            out = np.clip(out, self.u_lb[:, None], self.u_ub[:, None])
        return out

    def grid(self, kind: str = "x", refine: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """A time grid and the interval of each point.

        ``kind``: ``"x"`` state nodes, ``"u"`` control nodes, ``"mesh"`` interval boundaries,
        ``"uniform"`` ``refine`` equally spaced points per interval (plus the end).
        ``refine > 1`` with ``"x"``/``"u"``/``"mesh"`` subdivides each interval uniformly instead.
        """
        mesh = self.t_mesh
        if refine > 1 or kind == "uniform":
            k = max(int(refine), 1)
            loc = np.arange(k) / k
            t = (mesh[:-1, None] + np.diff(mesh)[:, None] * loc[None, :]).ravel()
            itv = np.repeat(np.arange(self.N), k)
            return np.append(t, mesh[-1]), np.append(itv, self.N - 1)
        if kind == "mesh":
            return mesh.copy(), np.append(np.arange(self.N), self.N - 1)
        tau_loc = self.method.tau_x if kind == "x" else self.method.tau_u
        stride = self.method.stride_x if kind == "x" else self.method.stride_u
        ts, its = [], []
        for i in range(self.N):
            loc = tau_loc[:stride]
            ts.append(mesh[i] + (mesh[i + 1] - mesh[i]) * loc)
            its.append(np.full(loc.size, i))
        tail = tau_loc[stride:]
        ts.append(mesh[-2] + (mesh[-1] - mesh[-2]) * tail)
        its.append(np.full(tail.size, self.N - 1))
        return np.concatenate(ts), np.concatenate(its)

    def sample(self, fun: ca.Function | Callable | None = None, grid: str | np.ndarray = "x",
               refine: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate ``fun(x, u)`` (a ``ca.Function`` or callable, e.g. ``model.output('thrust')``)
        along the phase. Returns ``(t, values)`` with ``values`` (n_out, len(t)); with ``fun=None``
        returns ``(t, vstack(x, u))``."""
        if isinstance(grid, str):
            t, itv = self.grid(grid, refine)
        else:
            t = np.asarray(grid, dtype=float).ravel()
            itv, _ = self._locate(t)
        X = self.state(t, interval=itv)
        U = self.control(t, interval=itv)
        if fun is None:
            return t, np.vstack([X, U])
        if isinstance(fun, ca.Function):
            vals = np.array(fun.map(t.size)(X, U))
        else:
            vals = np.column_stack([np.atleast_1d(np.asarray(fun(X[:, j], U[:, j]), dtype=float).ravel())
                                    for j in range(t.size)])
        return t, vals.reshape(-1, t.size)

    def x_named(self, name: str) -> np.ndarray:
        """State node values of one state by name."""
        return self.x[self.state_names.index(name)]

    def u_named(self, name: str) -> np.ndarray:
        """Control node values of one input by name."""
        return self.u[self.input_names.index(name)]


@dataclass
class Solution:
    """Result of :func:`tjff_ocp.ocp.solve`.

    ``success`` is True only if IPOPT converged **and** the re-simulation error is within
    ``resim_tol`` (``status == "solved"``). Otherwise ``status`` is one of ``"inaccurate"``
    (converged, re-simulation error too large), ``"infeasible"``, ``"failed"``, and
    ``violations`` lists the worst violated constraints by name and phase.
    """

    phases: list[PhaseSolution]
    status: str
    ipopt_status: str
    objective: float
    iterations: int
    build_time: float
    solve_time: float
    resim_error: float
    resim_tol: float
    max_violation: float
    violations: list[dict[str, Any]] = field(default_factory=list)
    message: str = ""
    refinements: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    nlp: dict[str, Any] = field(default_factory=dict)
    #: per phase, how far the polynomials leave each bound between the nodes
    #: (:func:`tjff_ocp.ocp.verify.bound_excess`)
    bound_excess: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    #: the elastic re-solve's verdict on an infeasible maneuver (:mod:`tjff_ocp.ocp.diagnose`)
    diagnosis: dict[str, Any] = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """IPOPT converged and the re-simulation is within tolerance."""
        return self.status == "solved"

    @property
    def final_time(self) -> float:
        """End time of the last phase [s]."""
        return self.phases[-1].t_end

    def phase(self, name_or_index: str | int) -> PhaseSolution:
        """A phase's result by name or index."""
        if isinstance(name_or_index, int):
            return self.phases[name_or_index]
        for p in self.phases:
            if p.name == name_or_index:
                return p
        raise KeyError(f"unknown phase {name_or_index!r}; phases are {', '.join(p.name for p in self.phases)}")

    def sample(self, fun: ca.Function | Callable | None = None, grid: str = "x",
               refine: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample ``fun(x, u)`` over all phases: returns ``(t, values, phase_index)``."""
        ts, vs, ks = [], [], []
        for k, ph in enumerate(self.phases):
            t, v = ph.sample(fun, grid, refine)
            ts.append(t)
            vs.append(v)
            ks.append(np.full(t.size, k))
        return np.concatenate(ts), np.hstack(vs), np.concatenate(ks)

    def summary(self) -> dict[str, Any]:
        """The machine-readable summary (written as ``summary.json`` by the CLI)."""
        return {
            "status": self.status,
            "success": self.success,
            "message": self.message,
            "ipopt_status": self.ipopt_status,
            "objective": self.objective,
            "final_time_s": self.final_time,
            "phase_durations_s": {p.name: p.duration for p in self.phases},
            "phase_intervals": {p.name: p.N for p in self.phases},
            "method": self.phases[0].method.to_dict() if self.phases else {},
            "ipopt_iterations": self.iterations,
            "build_time_s": self.build_time,
            "solve_time_s": self.solve_time,
            "max_resimulation_error": self.resim_error,
            "resimulation_error_per_phase": {p.name: p.resim_error for p in self.phases},
            "resimulation_tolerance": self.resim_tol,
            "max_constraint_violation": self.max_violation,
            "worst_violations": self.violations[:10],
            "mesh_refinements": self.refinements,
            "history": self.history,
            "max_excess_between_nodes": self.bound_excess,
            **({"diagnosis": self.diagnosis} if self.diagnosis else {}),
        }

    def report(self) -> str:
        """A human-readable multi-line report of the status and, on failure, what was violated."""
        lines = [f"status: {self.status} (IPOPT: {self.ipopt_status}, {self.iterations} iterations)",
                 f"objective: {self.objective:.6g}; final time {self.final_time:.4g} s; "
                 f"phases: " + ", ".join(f"{p.name} {p.duration:.4g} s" for p in self.phases),
                 f"re-simulation error: {self.resim_error:.3g} (tolerance {self.resim_tol:.3g}); "
                 f"max constraint violation: {self.max_violation:.3g}"]
        if self.message:
            lines.append(self.message)
        if not self.success and self.violations:
            lines.append("worst violated constraints:")
            for v in self.violations[:10]:
                lines.append(f"  {v['text']}")
        return "\n".join(lines)

    # -- persistence --------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Save to ``.npz`` (arrays plus a JSON header); :func:`load_solution` reads it back."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        arrays: dict[str, np.ndarray] = {}
        meta_phases = []
        for k, p in enumerate(self.phases):
            for key in ("fractions", "x", "xdot", "u", "x_scale", "u_scale", "u_lb", "u_ub"):
                arrays[f"p{k}_{key}"] = np.asarray(getattr(p, key))
            if p.interval_errors is not None:
                arrays[f"p{k}_interval_errors"] = p.interval_errors
            meta_phases.append({"name": p.name, "t0": p.t0, "duration": p.duration, "method": p.method.to_dict(),
                                "state_names": list(p.state_names), "input_names": list(p.input_names),
                                "state_units": list(p.state_units), "input_units": list(p.input_units),
                                "resim_error": p.resim_error})
        for key in ("w", "lam_x", "lam_g", "lbx", "ubx", "lbg", "ubg"):  # the bounds: a warm start's predictor
            if key in self.nlp:
                arrays[f"nlp_{key}"] = np.asarray(self.nlp[key])
        meta = {"format": "tjff-ocp-solution/1", "phases": meta_phases, "status": self.status,
                "ipopt_status": self.ipopt_status, "objective": self.objective, "iterations": self.iterations,
                "build_time": self.build_time, "solve_time": self.solve_time, "resim_error": self.resim_error,
                "resim_tol": self.resim_tol, "max_violation": self.max_violation,
                "violations": self.violations, "message": self.message, "refinements": self.refinements,
                "history": self.history, "layout_key": self.nlp.get("layout_key", "")}
        arrays["meta"] = np.array(json.dumps(_jsonable(meta)))
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **arrays)
        return path


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj


def load_solution(path: str | Path) -> Solution:
    """Load a solution saved by :meth:`Solution.save`.

    Raises
    ------
    tjff_ocp.errors.InputFileError
        If the file is missing or not a tjff-ocp solution.
    """
    from tjff_ocp.errors import InputFileError

    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        meta = json.loads(str(data["meta"]))
    except (OSError, KeyError, ValueError) as exc:
        raise InputFileError(str(path), f"not a tjff-ocp solution file (.npz): {exc}") from None
    if meta.get("format") != "tjff-ocp-solution/1":
        raise InputFileError(str(path), "not a tjff-ocp solution file (format tag missing)")
    nan = float("nan")
    phases = []
    for k, mp in enumerate(meta["phases"]):
        ie = data[f"p{k}_interval_errors"] if f"p{k}_interval_errors" in data else None
        phases.append(PhaseSolution(
            name=mp["name"], t0=mp["t0"], duration=mp["duration"], fractions=data[f"p{k}_fractions"],
            method=method_from_dict(mp["method"]), x=data[f"p{k}_x"], xdot=data[f"p{k}_xdot"], u=data[f"p{k}_u"],
            state_names=tuple(mp["state_names"]), input_names=tuple(mp["input_names"]),
            state_units=tuple(mp["state_units"]), input_units=tuple(mp["input_units"]),
            x_scale=data[f"p{k}_x_scale"], u_scale=data[f"p{k}_u_scale"], u_lb=data[f"p{k}_u_lb"],
            u_ub=data[f"p{k}_u_ub"], resim_error=nan if mp["resim_error"] is None else mp["resim_error"],
            interval_errors=ie))
    nlp = {key: data[f"nlp_{key}"] for key in ("w", "lam_x", "lam_g", "lbx", "ubx", "lbg", "ubg") if f"nlp_{key}" in data}
    nlp["layout_key"] = meta.get("layout_key", "")

    def num(v: Any) -> float:
        return nan if v is None else float(v)

    return Solution(phases=phases, status=meta["status"], ipopt_status=meta["ipopt_status"],
                    objective=num(meta["objective"]), iterations=int(meta["iterations"]),
                    build_time=num(meta["build_time"]), solve_time=num(meta["solve_time"]),
                    resim_error=num(meta["resim_error"]), resim_tol=num(meta["resim_tol"]),
                    max_violation=num(meta["max_violation"]), violations=meta.get("violations", []),
                    message=meta.get("message", ""), refinements=int(meta.get("refinements", 0)),
                    history=meta.get("history", []), nlp=nlp)
