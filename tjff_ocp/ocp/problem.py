"""The declarative optimal-control problem: phases, bounds, constraints, objective, linkage.

Nothing here knows how the problem is discretized (see :mod:`tjff_ocp.ocp.methods`) or solved
(:mod:`tjff_ocp.ocp.solve`). Every numeric value (bounds, boundary values, durations) is kept
separate from the symbolic structure (the ``ca.Function`` objects), so changing a bound reuses the
built NLP and can be warm-started.

Example
-------
>>> import casadi as ca
>>> x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
>>> f = ca.Function("f", [x, u], [ca.vertcat(x[1], u)])
>>> ocp = OcpProblem()
>>> ph = ocp.add_phase("move", f, ["pos", "vel"], ["acc"], duration=Duration(min=0.1, max=10))
>>> ph.bound_input("acc", -1, 1)
>>> ph.initial(pos=0, vel=0); ph.final(pos=1, vel=0)
>>> ocp.minimize_time()
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import casadi as ca
import numpy as np

__all__ = ["Duration", "Phase", "OcpProblem", "PathConstraint", "BoundaryConstraint",
           "EventConstraint", "Linkage", "LagrangeTerm", "MayerTerm"]


@dataclass
class Duration:
    """Phase duration: ``fixed`` [s], or free in ``[min, max]`` with ``min > 0``.

    Parameters
    ----------
    fixed
        Fixed duration [s] (then ``min``/``max`` are ignored).
    min, max
        Bounds of a free duration [s]; ``min`` must be strictly positive (a free duration that may
        shrink to zero makes the collocation mesh degenerate).
    guess
        Initial guess [s]; default: ``fixed``, else the geometric mean of the bounds.
    """

    fixed: float | None = None
    min: float | None = None
    max: float | None = None
    guess: float | None = None

    def __post_init__(self) -> None:
        if self.fixed is not None:
            if not self.fixed > 0:
                raise ValueError(f"fixed duration must be > 0 s (got {self.fixed})")
            return
        if self.min is None or not self.min > 0:
            raise ValueError(f"a free duration needs a strictly positive lower bound min > 0 s (got {self.min})")
        if self.max is None or not np.isfinite(self.max):
            raise ValueError("a free duration needs a finite upper bound max")
        if self.max < self.min:
            raise ValueError(f"duration min ({self.min}) is above max ({self.max})")

    @property
    def is_free(self) -> bool:
        """True if the duration is a decision variable."""
        return self.fixed is None

    @property
    def bounds(self) -> tuple[float, float]:
        """(lower, upper) [s]."""
        if self.fixed is not None:
            return float(self.fixed), float(self.fixed)
        return float(self.min), float(self.max)  # type: ignore[arg-type]

    @property
    def initial_guess(self) -> float:
        """The guess [s], clipped to the bounds."""
        lo, hi = self.bounds
        g = self.guess if self.guess is not None else (self.fixed if self.fixed is not None else np.sqrt(lo * hi))
        return float(np.clip(g, lo, hi))


@dataclass
class PathConstraint:
    """``lb <= fun(x, u) <= ub`` at every collocation node of the phase."""

    name: str
    fun: ca.Function
    lb: np.ndarray
    ub: np.ndarray
    scale: np.ndarray
    labels: tuple[str, ...]


@dataclass
class BoundaryConstraint:
    """``lb <= fun(x, u) <= ub`` at the start or end of a phase (``where``)."""

    name: str
    where: str
    fun: ca.Function
    lb: np.ndarray
    ub: np.ndarray
    scale: np.ndarray
    labels: tuple[str, ...]


@dataclass
class EventConstraint:
    """``lb <= fun(x_a, u_a, x_b, u_b, ...) <= ub`` on points ``refs = [(phase, 'start'|'end')]``."""

    name: str
    fun: ca.Function
    refs: tuple[tuple[int, str], ...]
    lb: np.ndarray
    ub: np.ndarray
    scale: np.ndarray
    labels: tuple[str, ...]


@dataclass
class Linkage:
    """``x_b(start)[states] - x_a(end)[states] = offset`` between phases ``a`` and ``b``."""

    a: int
    b: int
    states: tuple[str, ...]
    offset: np.ndarray


@dataclass
class LagrangeTerm:
    """``weight * integral of fun(x, u) dt`` over a phase."""

    name: str
    fun: ca.Function
    weight: float


@dataclass
class MayerTerm:
    """``weight * fun(x_a, u_a, ...)`` on boundary points, or ``weight * T`` (``fun is None``)."""

    name: str
    fun: ca.Function | None
    refs: tuple[tuple[int, str], ...]
    weight: float


def _vec(value: float | Sequence[float] | np.ndarray, n: int, what: str) -> np.ndarray:
    a = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if a.size == 1 and n != 1:
        a = np.full(n, float(a[0]))
    if a.size != n:
        raise ValueError(f"{what}: expected {n} values, got {a.size}")
    return a


def _check_bounds(lb: np.ndarray, ub: np.ndarray, what: str) -> None:
    bad = np.nonzero(lb > ub)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{what}: lower bound {lb[i]} is above upper bound {ub[i]}")


class Phase:
    """One phase: dynamics, named states and inputs, bounds, constraints and objective terms.

    Create phases with :meth:`OcpProblem.add_phase`.

    Parameters
    ----------
    name
        Unique phase name (used in reports).
    f
        Dynamics ``ca.Function f(x[nx], u[nu]) -> xdot[nx]`` (SX).
    state_names, input_names
        Names of the states and inputs.
    duration
        :class:`Duration`.
    state_units, input_units
        Optional unit strings (for reports and CSV headers).
    N
        Intervals for this phase; default: the method's ``N``.
    """

    def __init__(self, name: str, f: ca.Function, state_names: Sequence[str], input_names: Sequence[str],
                 duration: Duration, state_units: Sequence[str] | None = None,
                 input_units: Sequence[str] | None = None, N: int | None = None):
        if f.n_in() != 2 or f.n_out() < 1:
            raise ValueError(f"phase {name!r}: dynamics must be a Function f(x, u) -> xdot")
        self.name = name
        self.f = f
        self.state_names = tuple(state_names)
        self.input_names = tuple(input_names)
        self.nx, self.nu = len(self.state_names), len(self.input_names)
        if f.size1_in(0) != self.nx or f.size1_in(1) != self.nu or f.size1_out(0) != self.nx:
            raise ValueError(f"phase {name!r}: f has shape ({f.size1_in(0)}, {f.size1_in(1)}) -> "
                             f"{f.size1_out(0)}, names give nx={self.nx}, nu={self.nu}")
        self.state_units = tuple(state_units) if state_units else ("",) * self.nx
        self.input_units = tuple(input_units) if input_units else ("",) * self.nu
        self.duration = duration
        self.N = N
        inf = np.inf
        self.x_lb, self.x_ub = np.full(self.nx, -inf), np.full(self.nx, inf)
        self.u_lb, self.u_ub = np.full(self.nu, -inf), np.full(self.nu, inf)
        self.x0_lb, self.x0_ub = np.full(self.nx, -inf), np.full(self.nx, inf)
        self.xf_lb, self.xf_ub = np.full(self.nx, -inf), np.full(self.nx, inf)
        self.x_scale_user: dict[str, float] = {}
        self.u_scale_user: dict[str, float] = {}
        self.path: list[PathConstraint] = []
        self.boundary: list[BoundaryConstraint] = []
        self.lagrange: list[LagrangeTerm] = []
        self.smoothness: list[tuple[float, tuple[int, ...]]] = []
        self.x_guess: dict[str, tuple[float, float]] = {}
        self.u_guess: dict[str, tuple[float, float]] = {}

    # -- names --------------------------------------------------------------------------------
    def state_index(self, name: str) -> int:
        """Position of a state by name (``KeyError`` naming the valid ones)."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise KeyError(f"phase {self.name!r}: unknown state {name!r}; states are {', '.join(self.state_names)}") from None

    def input_index(self, name: str) -> int:
        """Position of an input by name."""
        try:
            return self.input_names.index(name)
        except ValueError:
            raise KeyError(f"phase {self.name!r}: unknown input {name!r}; inputs are {', '.join(self.input_names)}") from None

    # -- bounds -------------------------------------------------------------------------------
    def bound_state(self, name: str, lb: float = -np.inf, ub: float = np.inf) -> None:
        """Bound a state at every node of the phase."""
        if lb > ub:
            raise ValueError(f"phase {self.name!r}: state {name}: lower bound {lb} is above upper bound {ub}")
        i = self.state_index(name)
        self.x_lb[i], self.x_ub[i] = lb, ub

    def bound_input(self, name: str, lb: float = -np.inf, ub: float = np.inf) -> None:
        """Bound an input at every control node of the phase."""
        if lb > ub:
            raise ValueError(f"phase {self.name!r}: input {name}: lower bound {lb} is above upper bound {ub}")
        i = self.input_index(name)
        self.u_lb[i], self.u_ub[i] = lb, ub

    def initial(self, **values: float | tuple[float, float]) -> None:
        """Fix (value) or bound ((lb, ub)) states at the phase start: ``ph.initial(z_n=2.0)``."""
        self._set_point(self.x0_lb, self.x0_ub, values, "initial")

    def final(self, **values: float | tuple[float, float]) -> None:
        """Fix or bound states at the phase end."""
        self._set_point(self.xf_lb, self.xf_ub, values, "final")

    def _set_point(self, lb: np.ndarray, ub: np.ndarray, values: dict, what: str) -> None:
        for name, v in values.items():
            i = self.state_index(name)
            lo, hi = (v, v) if np.isscalar(v) else v
            lo = -np.inf if lo is None else float(lo)
            hi = np.inf if hi is None else float(hi)
            if lo > hi:
                raise ValueError(f"phase {self.name!r}: {what} {name}: lower bound {lo} is above upper bound {hi}")
            lb[i], ub[i] = lo, hi

    def scale(self, **scales: float) -> None:
        """Nominal magnitudes of states/inputs (variables are divided by them inside the NLP)."""
        for name, s in scales.items():
            if not s > 0:
                raise ValueError(f"phase {self.name!r}: scale of {name} must be > 0")
            if name in self.state_names:
                self.x_scale_user[name] = float(s)
            else:
                self.input_index(name)
                self.u_scale_user[name] = float(s)

    def guess(self, **values: float | tuple[float, float]) -> None:
        """Initial-guess values of states or inputs: a constant or a (start, end) ramp."""
        for name, v in values.items():
            pair = (float(v), float(v)) if np.isscalar(v) else (float(v[0]), float(v[1]))
            if name in self.state_names:
                self.x_guess[name] = pair
            else:
                self.input_index(name)
                self.u_guess[name] = pair

    # -- constraints and objective ---------------------------------------------------------------
    def add_path_constraint(self, name: str, fun: ca.Function, lb: float | Sequence[float] = -np.inf,
                            ub: float | Sequence[float] = np.inf, scale: float | Sequence[float] = 1.0,
                            labels: Sequence[str] | None = None) -> None:
        """``lb <= fun(x, u) <= ub`` at every node; ``fun`` is a ``ca.Function`` (x, u) -> vector."""
        n = fun.size1_out(0)
        lbv, ubv = _vec(lb, n, name), _vec(ub, n, name)
        _check_bounds(lbv, ubv, f"phase {self.name!r}: path constraint {name!r}")
        self.path.append(PathConstraint(name, fun, lbv, ubv, _vec(scale, n, name),
                                        tuple(labels) if labels else tuple(str(k) for k in range(n))))

    def add_boundary_constraint(self, name: str, where: str, fun: ca.Function, lb: float | Sequence[float] = -np.inf,
                                ub: float | Sequence[float] = np.inf, scale: float | Sequence[float] = 1.0,
                                labels: Sequence[str] | None = None) -> None:
        """``lb <= fun(x, u) <= ub`` at the phase ``where`` = ``"start"`` or ``"end"``."""
        if where not in ("start", "end"):
            raise ValueError("where must be 'start' or 'end'")
        n = fun.size1_out(0)
        lbv, ubv = _vec(lb, n, name), _vec(ub, n, name)
        _check_bounds(lbv, ubv, f"phase {self.name!r}: boundary constraint {name!r}")
        self.boundary.append(BoundaryConstraint(name, where, fun, lbv, ubv, _vec(scale, n, name),
                                                tuple(labels) if labels else tuple(str(k) for k in range(n))))

    def add_lagrange(self, name: str, fun: ca.Function, weight: float = 1.0) -> None:
        """Add ``weight * integral of fun(x, u) dt`` to the objective."""
        if fun.size1_out(0) != 1:
            raise ValueError(f"Lagrange term {name!r} must be scalar")
        self.lagrange.append(LagrangeTerm(name, fun, float(weight)))

    def add_control_smoothness(self, weight: float, inputs: Sequence[str] | None = None) -> None:
        """Add ``weight * integral of sum_i (du_i/dt / u_scale_i)^2 dt`` (finite differences of
        consecutive control nodes): a regularization that keeps controls resolvable by the mesh
        (real rotors and servos have finite bandwidth) instead of chattering between bounds."""
        idx = tuple(range(self.nu)) if inputs is None else tuple(self.input_index(n) for n in inputs)
        self.smoothness.append((float(weight), idx))

    # -- derived ------------------------------------------------------------------------------
    def x_scale(self) -> np.ndarray:
        """Nominal state magnitudes: user value, else max |finite bound|, else 1."""
        return self._scale(self.state_names, self.x_scale_user, (self.x_lb, self.x_ub, self.x0_lb, self.x0_ub,
                                                                  self.xf_lb, self.xf_ub))

    def u_scale(self) -> np.ndarray:
        """Nominal input magnitudes."""
        return self._scale(self.input_names, self.u_scale_user, (self.u_lb, self.u_ub))

    @staticmethod
    def _scale(names: tuple[str, ...], user: dict[str, float], arrays: tuple[np.ndarray, ...]) -> np.ndarray:
        out = np.ones(len(names))
        for i, n in enumerate(names):
            if n in user:
                out[i] = user[n]
                continue
            vals = [abs(a[i]) for a in arrays[:2] if np.isfinite(a[i])]
            if not vals:
                vals = [abs(a[i]) for a in arrays[2:] if np.isfinite(a[i])]
            m = max(vals) if vals else 1.0
            out[i] = m if m > 1e-6 else 1.0
        return out

    def structure_key(self) -> str:
        """What makes two phases build the same NLP graph (functions, names, constraint shapes)."""
        parts = [self.name, self.f.serialize(), repr(self.state_names), repr(self.input_names)]
        parts += [f"P{c.name}:{c.fun.serialize()}" for c in self.path]
        parts += [f"B{c.name}:{c.where}:{c.fun.serialize()}" for c in self.boundary]
        parts += [f"L{t.name}:{t.fun.serialize()}:{t.weight!r}" for t in self.lagrange]
        parts += [f"S{w!r}:{idx}" for w, idx in self.smoothness]
        return "|".join(parts)


class OcpProblem:
    """A multi-phase optimal-control problem.

    Phases run in sequence; by default every phase's states are continuous across its boundary
    with the previous phase (``link="all"`` in :meth:`add_phase`).
    """

    def __init__(self) -> None:
        self.phases: list[Phase] = []
        self.linkages: list[Linkage] = []
        self.events: list[EventConstraint] = []
        self.mayer: list[MayerTerm] = []

    def add_phase(self, name: str, f: ca.Function, state_names: Sequence[str], input_names: Sequence[str],
                  duration: Duration, link: str | Sequence[str] | None = "all", **kwargs) -> Phase:
        """Append a phase; ``link``: ``"all"`` (states with equal names are continuous with the
        previous phase), a list of state names, or ``None`` (no automatic linkage)."""
        if any(p.name == name for p in self.phases):
            raise ValueError(f"duplicate phase name {name!r}")
        ph = Phase(name, f, state_names, input_names, duration, **kwargs)
        self.phases.append(ph)
        if link is not None and len(self.phases) > 1:
            prev = self.phases[-2]
            names = [s for s in ph.state_names if s in prev.state_names] if link == "all" else list(link)
            self.link(len(self.phases) - 2, len(self.phases) - 1, names)
        return ph

    def phase(self, name_or_index: str | int) -> Phase:
        """A phase by name or index."""
        if isinstance(name_or_index, int):
            return self.phases[name_or_index]
        for p in self.phases:
            if p.name == name_or_index:
                return p
        raise KeyError(f"unknown phase {name_or_index!r}; phases are {', '.join(p.name for p in self.phases)}")

    def phase_index(self, name_or_index: str | int) -> int:
        """Index of a phase."""
        return self.phases.index(self.phase(name_or_index))

    def link(self, a: str | int, b: str | int, states: Iterable[str], offset: float | Sequence[float] = 0.0) -> None:
        """Require ``x_b(start) - x_a(end) = offset`` for the given states."""
        ia, ib = self.phase_index(a), self.phase_index(b)
        states = tuple(states)
        for s in states:
            self.phases[ia].state_index(s)
            self.phases[ib].state_index(s)
        self.linkages = [lk for lk in self.linkages if not (lk.a == ia and lk.b == ib)]
        if states:
            self.linkages.append(Linkage(ia, ib, states, _vec(offset, len(states), "link offset")))

    def add_event_constraint(self, name: str, fun: ca.Function, refs: Sequence[tuple[str | int, str]],
                             lb: float | Sequence[float] = -np.inf, ub: float | Sequence[float] = np.inf,
                             scale: float | Sequence[float] = 1.0, labels: Sequence[str] | None = None) -> None:
        """``lb <= fun(x_1, u_1, x_2, u_2, ...) <= ub`` with points ``refs = [(phase, "start"|"end"), ...]``."""
        rr = tuple((self.phase_index(p), w) for p, w in refs)
        if any(w not in ("start", "end") for _, w in rr):
            raise ValueError("event refs must be (phase, 'start'|'end')")
        if fun.n_in() != 2 * len(rr):
            raise ValueError(f"event {name!r}: fun must take (x, u) for each of the {len(rr)} refs")
        n = fun.size1_out(0)
        lbv, ubv = _vec(lb, n, name), _vec(ub, n, name)
        _check_bounds(lbv, ubv, f"event constraint {name!r}")
        self.events.append(EventConstraint(name, fun, rr, lbv, ubv, _vec(scale, n, name),
                                           tuple(labels) if labels else tuple(str(k) for k in range(n))))

    def minimize_time(self, weight: float = 1.0, phases: Sequence[str | int] | None = None) -> None:
        """Add ``weight * (sum of phase durations)`` to the objective."""
        idx = range(len(self.phases)) if phases is None else [self.phase_index(p) for p in phases]
        for i in idx:
            self.mayer.append(MayerTerm(f"time[{self.phases[i].name}]", None, ((i, "end"),), float(weight)))

    def add_mayer(self, name: str, fun: ca.Function, refs: Sequence[tuple[str | int, str]], weight: float = 1.0) -> None:
        """Add ``weight * fun(x_1, u_1, ...)`` on boundary points to the objective."""
        rr = tuple((self.phase_index(p), w) for p, w in refs)
        self.mayer.append(MayerTerm(name, fun, rr, float(weight)))

    def structure_key(self) -> str:
        """A string that changes whenever the symbolic NLP would change."""
        parts = [p.structure_key() for p in self.phases]
        parts += [f"K{lk.a}-{lk.b}:{lk.states}" for lk in self.linkages]
        parts += [f"E{e.name}:{e.refs}:{e.fun.serialize()}" for e in self.events]
        parts += [f"M{m.name}:{m.refs}:{m.weight!r}:{m.fun.serialize() if m.fun is not None else ''}" for m in self.mayer]
        return "||".join(parts)
