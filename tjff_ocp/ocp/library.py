"""A library of solved neighbours: the initial guess of a solve from the nearest solved maneuver.

A cold solve starts from a guess built from the boundary values (a coarse pre-solve, then the first
mesh, then the refinements: 68-140 IPOPT iterations on the shipped maneuvers). Most maneuvers a user
solves are small edits of a few families, so a solved variant of the same family is usually a far
better start. The library keeps solved trajectories, each under

* a **structure key** (:func:`structure_key`): the method (collocation kind and degree), the phases'
  names, order, media and state/input names, and the names of the spec's finite scalars; two
  problems with equal keys have the same decision-vector layout on the same mesh (up to scaling);
* a **feature vector** (:func:`features`): those scalars, in SI units, taken from the built
  :class:`~tjff_ocp.ocp.problem.OcpProblem`: every finite start and end bound, state and input
  bound, boundary-constraint bound (vertical speed, rotor depth), duration bound and objective
  weight.

At solve time (:func:`solve_with_library`) the entry of matching structure whose feature vector is
nearest (Euclidean distance, each feature divided by its spread over the library's entries of that
structure, limits weighted by :data:`LIMIT_WEIGHT`) is put onto the new problem. With a pre-solve
(the shipped files), the entry's optimum on the pre-solve mesh replaces the cold pre-solve's start:
its node values copied, the states stretched onto the new boundary values
(:func:`~tjff_ocp.ocp.warm.shift_onto_boundaries`, as a ``--warm-start``), its multipliers rescaled
to the new variable and row scales; IPOPT solves that coarse problem from each of the
:data:`CANDIDATES` nearest entries, and the engine goes on from the lowest converged objective as
after its own pre-solve. Without a pre-solve, or within :data:`NEAR_DISTANCE`, the solve starts on the
entry's own refined mesh instead (no pre-solve). If the library solve does not end ``solved`` (at
most :data:`MAX_ITER` iterations from the neighbour), or its objective is more than
:data:`MAX_WORSE` above the neighbour's, the cold path runs as without the library, and the summary
says so (``guess``); of a library solve refused for its objective and the cold one, the lower
objective stands (``guess["checked"]`` when it is the library's).

The shipped library (``tjff_ocp/data/guess_library/``) holds solved randomized variants of the four
shipped maneuvers (the generator of ``benchmarks/bench_planner_sweep.py``, a seed the sweep tests do
not use), none within :data:`MIN_SHIPPED_DISTANCE` of a shipped file. It is rebuilt with::

    python3 -m tjff_ocp.ocp.library build --seed 1414 --per-family 16 --out tjff_ocp/data/guess_library
    python3 -m tjff_ocp.ocp.library build --seed 1414 --per-family 16 --continuation --families water_exit \
        --out tjff_ocp/data/guess_library

(from the checkout's root: the generator lives in ``benchmarks/``). The water-exit file is built
with ``--continuation`` (each variant also solved from the shipped optimum, the lower minimum
kept): from it the shipped water exit reaches its cold optimum (:func:`build`). Then every file is
relaxed (:func:`relax`: each entry re-solved from its 3 nearest neighbours and the shipped optimum,
the lower minimum kept, until no entry improves), the water exit's nearest entry left as built::

    python3 -m tjff_ocp.ocp.library relax --families dive surface_dive underwater_transit --freeze "dive[11]"
    python3 -m tjff_ocp.ocp.library relax --families water_exit --freeze "water_exit[14]"

(the shipped dive file was relaxed without the freeze and dive[11] put back as built afterwards:
its provenance says so). A cold-built entry often stores a worse minimum than a neighbour's start
reaches on its own problem (seed 1414: 35 of 63 entries lowered, by up to 20 %), and a new
problem's start from it then lands in that worse minimum too (BENCHMARKS.md, planner robustness,
s14-lib8).
"""
from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Entry", "Library", "structure_key", "features", "default_library", "library_start",
           "solve_with_library", "library_presolve", "entry_from_solution", "LIBRARY_DIR", "MAX_DISTANCE", "NEAR_DISTANCE", "MAX_ITER", "MAX_WORSE", "CANDIDATES",
           "MIN_SHIPPED_DISTANCE"]

#: the shipped library
LIBRARY_DIR = Path(__file__).resolve().parent.parent / "data" / "guess_library"
FORMAT = "tjff-ocp-guess-library/1"
#: weight of a limit (a bound along a phase, a duration bound, an objective weight) in the distance,
#: against 1 for a start or end value (:func:`feature_weights`)
LIMIT_WEIGHT = 0.3
#: the nearest entry is used only within this normalized distance (else: the cold path)
MAX_DISTANCE = 6.0
#: IPOPT iterations the library start may take (all meshes) before the cold path takes over
MAX_ITER = 150
#: within this distance the pre-solve is skipped: the solve starts on the neighbour's own refined mesh
NEAR_DISTANCE = 0.0
#: the library solve is refused (cold path) if its objective exceeds the neighbour's by more than this fraction
MAX_WORSE = 0.25
#: with a pre-solve, the pre-solve starts from each of this many nearest entries (within
#: :data:`MAX_DISTANCE`) and the lowest converged objective goes on to the fine mesh: the nearest
#: entry alone led to a minimum more than 1 % above the cold path's in 8 of 45 variants of the
#: seed-16 sweep, two candidates in 3, at 1.25 x the CPU of one (BENCHMARKS.md, planner robustness,
#: s14-sweep7); the pre-solve's objective ranked the fine optima right in every case checked.
#: The default is 1, the nearest entry only: two cost the other candidate's pre-solve on every
#: solve (the shipped water exit 56 against 31 IPOPT iterations, the dive 68 against 49, the
#: surface dive 55 against 29, the transit 43 against 29, the same optima); a file asks for more
#: with ``solver.guess_library_candidates``.
CANDIDATES = 1
#: no entry of the shipped library lies within this normalized distance of a shipped maneuver file
MIN_SHIPPED_DISTANCE = 0.5
#: IPOPT options of the start from a neighbour, on top of the engine's warm-start options: the
#: neighbour's optimum is not the new problem's, so it is pushed into its bounds as the mapped
#: pre-solve optimum is (:data:`tjff_ocp.ocp.presolve.PRESOLVE_START_OPTIONS`)
START_OPTIONS: dict[str, Any] = {"warm_start_bound_push": 1e-3, "warm_start_bound_frac": 1e-3,
                                 "warm_start_slack_bound_push": 1e-3, "warm_start_slack_bound_frac": 1e-3,
                                 "warm_start_mult_bound_push": 1e-3}
#: IPOPT options of the pre-solve from a neighbour, on top of the pre-solve's
#: (:data:`tjff_ocp.ocp.presolve.PRESOLVE_IPOPT`, ``tol`` 1e-5): converged to 3e-6, the shipped dive's
#: pre-solve took 32 instead of 27 iterations and its first mesh 15 instead of 22 from there (the
#: coarse point IPOPT stopped at with 1e-5 was a poor start for the fine mesh's multipliers), the same
#: J; the water exit and the surface dive the same iterates, the transit one more pre-solve iteration
#: (BENCHMARKS.md, planner speed, cold solves round 9)
START_IPOPT: dict[str, Any] = {"tol": 3e-6}


# ------------------------------------------------------------------------------------------------
# keys and features
# ------------------------------------------------------------------------------------------------
def features(problem) -> tuple[list[str], np.ndarray]:
    """The spec's scalars (SI units) of a built problem: names and values of every finite bound.

    Per phase: start and end bounds of each state, state and input bounds, boundary-constraint
    bounds, duration bounds (or the fixed duration); the objective weights (Lagrange terms per
    phase, Mayer terms).
    """
    names: list[str] = []
    vals: list[float] = []

    def put(name: str, v: float) -> None:
        if np.isfinite(v):
            names.append(name)
            vals.append(float(v))

    for ph in problem.phases:
        p = ph.name
        for arr, what in ((ph.x0_lb, "start.min"), (ph.x0_ub, "start.max"), (ph.xf_lb, "end.min"),
                          (ph.xf_ub, "end.max"), (ph.x_lb, "min"), (ph.x_ub, "max")):
            for n, v in zip(ph.state_names, arr):
                put(f"{p}.{n}.{what}", v)
        for arr, what in ((ph.u_lb, "min"), (ph.u_ub, "max")):
            for n, v in zip(ph.input_names, arr):
                put(f"{p}.{n}.{what}", v)
        for c in ph.boundary:
            for lab, lo, hi in zip(c.labels, c.lb, c.ub):
                put(f"{p}.{c.where}.{c.name}[{lab}].min", lo)
                put(f"{p}.{c.where}.{c.name}[{lab}].max", hi)
        lo, hi = ph.duration.bounds
        put(f"{p}.duration.min", lo)
        put(f"{p}.duration.max", hi)
        for t in ph.lagrange:
            put(f"{p}.lagrange.{t.name}", t.weight)
        for w, idx in ph.smoothness:
            put(f"{p}.smoothness{list(idx)}", w)
    for m in problem.mayer:
        put(f"mayer.{m.name}", m.weight)
    return names, np.asarray(vals, float)


def feature_weights(names: list[str]) -> np.ndarray:
    """Weight of each feature in the distance: 1 for the start and end values and the boundary
    constraints, :data:`LIMIT_WEIGHT` for the limits (state and input bounds along a phase, duration
    bounds, objective weights), which change the solution only where they are active."""
    return np.array([1.0 if (".start." in n or ".end." in n) else LIMIT_WEIGHT for n in names])


def structure_key(problem, method, names: list[str] | None = None) -> str:
    """What two problems must share for one's solution to be laid onto the other's nodes: the method
    (kind, degree), each phase's name, medium, state and input names (order included), and the names
    of the finite feature scalars (:func:`features`)."""
    if names is None:
        names = features(problem)[0]
    sig = method.signature() if hasattr(method, "signature") else repr(method)
    kind = sig.split("(")[0].split(":")[0]
    parts = [kind, str(getattr(method, "degree", ""))]
    for ph in problem.phases:
        parts.append(f"{ph.name}/{getattr(ph, 'medium', '')}/{','.join(ph.state_names)}/{','.join(ph.input_names)}")
    parts.append(";".join(names))
    return hashlib.sha1("|".join(parts).encode()).hexdigest()[:16]


# ------------------------------------------------------------------------------------------------
# the library
# ------------------------------------------------------------------------------------------------
@dataclass
class Entry:
    """One solved trajectory: its structure key, features and solution (unscaled node values)."""

    name: str
    key: str
    feature_names: list[str]
    features: np.ndarray
    objective: float
    fractions: list[np.ndarray] = field(default_factory=list)
    #: per phase ``(T, X, U)`` unscaled, on ``fractions``
    nodes: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)
    #: the multipliers in unscaled units: ``lam_x / w_scale`` and ``lam_g / g_scale`` of the solve
    mu_x: np.ndarray | None = None
    mu_g: np.ndarray | None = None
    #: the same minimum on the spec's pre-solve mesh (uniform, ``coarse_intervals`` per phase):
    #: ``{"fractions", "nodes", "mu_x", "mu_g"}`` as above, or empty
    coarse: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)
    _loader: Any = None

    def load(self) -> "Entry":
        """The arrays (read lazily from the library file)."""
        if not self.nodes and self._loader is not None:
            self._loader(self)
        return self


class Library:
    """Entries grouped by structure key; :meth:`nearest` finds a problem's nearest solved neighbour."""

    def __init__(self, entries: list[Entry] | None = None, provenance: dict[str, Any] | None = None):
        self.entries: list[Entry] = list(entries or [])
        self.provenance = provenance or {}

    def __len__(self) -> int:
        return len(self.entries)

    def of_key(self, key: str) -> list[Entry]:
        """The entries of one structure key."""
        return [e for e in self.entries if e.key == key]

    def scales(self, key: str) -> np.ndarray | None:
        """Per feature of a structure key, the normalization: the standard deviation over its entries,
        or 1 (SI unit) where they do not vary."""
        es = self.of_key(key)
        if not es:
            return None
        F = np.vstack([e.features for e in es])
        s = F.std(axis=0)
        return np.where(s > 1e-9 * (1.0 + np.abs(F).max(axis=0)), s, 1.0)

    def distances(self, key: str, f: np.ndarray) -> list[tuple[float, Entry]]:
        """Normalized distances of ``f`` to every entry of ``key``, nearest first (the limits weighted
        by :data:`LIMIT_WEIGHT`, :func:`feature_weights`)."""
        es = self.of_key(key)
        if not es:
            return []
        s = self.scales(key) / feature_weights(es[0].feature_names)
        out = [(float(np.linalg.norm((e.features - f) / s)), e) for e in es]
        return sorted(out, key=lambda t: t[0])

    def ranked(self, problem, method) -> tuple[list[tuple[float, Entry]], str]:
        """The entries of matching structure with their distances, nearest first, and why there are
        none if the list is empty."""
        names, f = features(problem)
        key = structure_key(problem, method, names)
        d = self.distances(key, f)
        return d, ("" if d else f"no entry with this problem's structure (key {key}) among {len(self)} entries")

    def nearest(self, problem, method) -> tuple[Entry | None, float, str]:
        """The nearest entry of matching structure, its distance, and why none if ``None``."""
        d, why = self.ranked(problem, method)
        return (d[0][1], d[0][0], "") if d else (None, math.inf, why)

    # -- persistence --------------------------------------------------------------------------
    def save(self, out: str | Path, name: str = "library") -> Path:
        """Write ``out/<name>.npz`` (float32 arrays, a JSON index with the features and provenance)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        index = []
        for i, e in enumerate(self.entries):
            e.load()
            for k, (fr, (T, X, U)) in enumerate(zip(e.fractions, e.nodes)):
                arrays[f"e{i}_p{k}_fr"] = np.asarray(fr, np.float64)
                arrays[f"e{i}_p{k}_X"] = np.asarray(X, np.float32)
                arrays[f"e{i}_p{k}_U"] = np.asarray(U, np.float32)
            if e.mu_x is not None:
                arrays[f"e{i}_mu_x"] = np.asarray(e.mu_x, np.float32)
                arrays[f"e{i}_mu_g"] = np.asarray(e.mu_g, np.float32)
            if e.coarse:
                for k, (fr, (T, X, U)) in enumerate(zip(e.coarse["fractions"], e.coarse["nodes"])):
                    arrays[f"e{i}_c{k}_fr"] = np.asarray(fr, np.float64)
                    arrays[f"e{i}_c{k}_X"] = np.asarray(X, np.float32)
                    arrays[f"e{i}_c{k}_U"] = np.asarray(U, np.float32)
                arrays[f"e{i}_c_mu_x"] = np.asarray(e.coarse["mu_x"], np.float32)
                arrays[f"e{i}_c_mu_g"] = np.asarray(e.coarse["mu_g"], np.float32)
            index.append({"name": e.name, "key": e.key, "feature_names": e.feature_names,
                          "features": [float(v) for v in e.features], "objective": e.objective,
                          "durations": [float(T) for T, _, _ in e.nodes],
                          "coarse_durations": [float(T) for T, _, _ in e.coarse.get("nodes", [])], "meta": e.meta})
        arrays["index"] = np.array(json.dumps({"format": FORMAT, "provenance": self.provenance, "entries": index}))
        path = out / f"{name}.npz"
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, folder: str | Path) -> "Library":
        """Every ``*.npz`` library file in ``folder`` (the arrays are read when an entry is used)."""
        lib = cls()
        for path in sorted(Path(folder).glob("*.npz")):
            z = np.load(path, allow_pickle=False)
            idx = json.loads(str(z["index"]))
            if idx.get("format") != FORMAT:
                raise ValueError(f"{path}: not a {FORMAT} file (format {idx.get('format')!r})")
            lib.provenance[path.stem] = idx.get("provenance", {})
            for i, d in enumerate(idx["entries"]):
                def loader(e: Entry, z=z, i=i, durations=d["durations"], cd=d.get("coarse_durations", [])) -> None:
                    k = 0
                    while f"e{i}_p{k}_X" in z.files:
                        e.fractions.append(np.asarray(z[f"e{i}_p{k}_fr"], float))
                        e.nodes.append((float(durations[k]), np.asarray(z[f"e{i}_p{k}_X"], float),
                                        np.asarray(z[f"e{i}_p{k}_U"], float)))
                        k += 1
                    if f"e{i}_mu_x" in z.files:
                        e.mu_x = np.asarray(z[f"e{i}_mu_x"], float)
                        e.mu_g = np.asarray(z[f"e{i}_mu_g"], float)
                    if f"e{i}_c_mu_x" in z.files:
                        n = len(cd)
                        e.coarse = {"fractions": [np.asarray(z[f"e{i}_c{k}_fr"], float) for k in range(n)],
                                    "nodes": [(float(cd[k]), np.asarray(z[f"e{i}_c{k}_X"], float),
                                               np.asarray(z[f"e{i}_c{k}_U"], float)) for k in range(n)],
                                    "mu_x": np.asarray(z[f"e{i}_c_mu_x"], float),
                                    "mu_g": np.asarray(z[f"e{i}_c_mu_g"], float)}

                lib.entries.append(Entry(name=d["name"], key=d["key"], feature_names=list(d["feature_names"]),
                                         features=np.asarray(d["features"], float), objective=float(d["objective"]),
                                         meta=d.get("meta", {}), _loader=loader))
        return lib


_DEFAULT: dict[str, Library] = {}


def default_library() -> Library:
    """The shipped library (loaded once per process)."""
    if "lib" not in _DEFAULT:
        _DEFAULT["lib"] = Library.load(LIBRARY_DIR) if LIBRARY_DIR.is_dir() else Library()
    return _DEFAULT["lib"]


def _level(tr, w: np.ndarray, lam_x: np.ndarray, lam_g: np.ndarray) -> dict[str, Any]:
    """A stored solution level: mesh, unscaled nodes and multipliers (``lam / scale``)."""
    return {"fractions": [np.asarray(lay.fractions, float) for lay in tr.layouts],
            "nodes": [(float(T), np.asarray(X), np.asarray(U)) for T, X, U in tr.unpack(np.asarray(w, float))],
            "mu_x": np.asarray(lam_x, float) / tr.w_scale,
            "mu_g": np.asarray(lam_g, float) / np.where(tr.g_scale != 0, tr.g_scale, 1.0)}


def _start_on(tr, level: dict[str, Any]) -> dict[str, Any]:
    """A stored level laid onto ``tr`` (the same mesh, another problem of the same structure): the
    nodes copied (durations clipped into the new bounds) and stretched onto the new boundary values
    (:func:`~tjff_ocp.ocp.warm.shift_onto_boundaries`), the multipliers rescaled to ``tr``'s
    variable and row scales (primal values only if the row count differs)."""
    from tjff_ocp.ocp.warm import shift_onto_boundaries

    nodes = []
    for (T, X, U), ph in zip(level["nodes"], tr.problem.phases):
        lo, hi = ph.duration.bounds
        nodes.append((float(np.clip(T, lo, hi)), X, U))
    out: dict[str, Any] = {"w": shift_onto_boundaries(tr, tr.pack(nodes))}
    mu_x, mu_g = level.get("mu_x"), level.get("mu_g")
    if mu_x is not None and mu_x.size == tr.n_w and mu_g is not None and mu_g.size == tr.n_g:
        out.update(lam_x=mu_x * tr.w_scale, lam_g=mu_g * tr.g_scale)
    return out


def _coarse_optimum(tr_c, start: dict[str, Any], user_opts: dict[str, Any], progress=None, max_iter: int = 3000,
                    stall_iterations: int | None = None):
    """IPOPT on a coarse transcription from a primal-dual start; ``(solution or None, info)`` as
    :func:`~tjff_ocp.ocp.presolve.presolve_coarse` returns them (``stall_iterations``: stopped, as the
    pre-solve is, when no iterate comes near feasibility)."""
    import contextlib

    from tjff_ocp.ocp.presolve import PRESOLVE_IPOPT, PRESOLVE_START_OPTIONS, presolve_solution
    from tjff_ocp.ocp.solve import CONVERGED, WARM_START_OPTIONS

    opts = {**user_opts, **PRESOLVE_IPOPT, **START_IPOPT}
    if "lam_x" in start:
        for k, v in {**WARM_START_OPTIONS, **PRESOLVE_START_OPTIONS}.items():
            opts.setdefault(k, v)
    opts["max_iter"] = min(int(opts.get("max_iter", 3000)), max_iter)
    lbx, ubx, lbg, ubg = tr_c.bounds()
    solver = tr_c.solver(opts)
    if tr_c.recorder is not None:
        tr_c.recorder.stall_after = stall_iterations
        tr_c.recorder.reset(lbg, ubg, lbx, ubx)
    args = {"x0": np.clip(start["w"], lbx, ubx), "p": tr_c.parameters(), "lbx": lbx, "ubx": ubx, "lbg": lbg,
            "ubg": ubg}
    if "lam_x" in start:
        args.update(lam_x0=start["lam_x"], lam_g0=start["lam_g"])
    t0 = time.perf_counter()
    with progress.capture() if progress is not None else contextlib.nullcontext():
        res = solver(**args)
    dt = time.perf_counter() - t0
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    stalled = bool(tr_c.recorder is not None and tr_c.recorder.stalled)
    if tr_c.recorder is not None:
        tr_c.recorder.stall_after = None
    info = {"intervals": [lay.N for lay in tr_c.layouts], "iterations": int(st.get("iter_count", 0)),
            "ipopt_status": status, "objective": float(res["f"]), "solve_time_s": dt,
            "build_time_s": tr_c.build_time, "stalled": stalled, "saddle_checks": []}
    if status not in CONVERGED or stalled:
        return None, info
    return presolve_solution(tr_c, res, info), info


def _uniform(problem, n: int) -> list[np.ndarray]:
    return [np.full(n, 1.0 / n) for _ in problem.phases]


def entry_from_solution(name: str, problem, method, sol, tr, meta: dict[str, Any] | None = None,
                        coarse_intervals: int | None = None) -> Entry:
    """A library entry from a solved problem and the transcription of its last mesh; with
    ``coarse_intervals`` also the same minimum on that uniform pre-solve mesh (the solution mapped
    there, primal and dual, and converged again)."""
    from tjff_ocp.ocp.presolve import mapped_start
    from tjff_ocp.ocp.transcription import transcribe

    names, f = features(problem)
    fine = _level(tr, sol.nlp["w"], sol.nlp["lam_x"], sol.nlp["lam_g"])
    e = Entry(name=name, key=structure_key(problem, method, names), feature_names=names, features=f,
              objective=float(sol.objective), fractions=fine["fractions"], nodes=fine["nodes"],
              mu_x=fine["mu_x"], mu_g=fine["mu_g"], meta=dict(meta or {}))
    if coarse_intervals:
        tr_c = transcribe(problem, method, _uniform(problem, coarse_intervals))
        sol_c, info = _coarse_optimum(tr_c, mapped_start(tr_c, tr, sol), {"print_level": 0})
        if sol_c is not None:
            e.coarse = _level(tr_c, sol_c.nlp["w"], sol_c.nlp["lam_x"], sol_c.nlp["lam_g"])
            e.meta["coarse"] = {"intervals": coarse_intervals, "iterations": info["iterations"],
                                "objective": info["objective"]}
    return e


# ------------------------------------------------------------------------------------------------
# the start from a neighbour
# ------------------------------------------------------------------------------------------------
def library_start(problem, method, entry: Entry, cache: bool = True):
    """The warm start of ``problem`` on the entry's own (refined) mesh: a
    :class:`~tjff_ocp.ocp.solution.Solution` whose ``nlp`` is laid out for ``problem``
    (:func:`_start_on`), for ``solve(..., warm_start=...)``; and its transcription."""
    from tjff_ocp.ocp.solution import Solution
    from tjff_ocp.ocp.solve import _phase_solutions
    from tjff_ocp.ocp.transcription import transcribe

    entry.load()
    tr = transcribe(problem, method, [np.asarray(f, float) for f in entry.fractions], cache=cache)
    start = _start_on(tr, {"nodes": entry.nodes, "mu_x": entry.mu_x, "mu_g": entry.mu_g})
    nlp: dict[str, Any] = {"w": start["w"]}
    if "lam_x" in start:
        nlp.update(lam_x=start["lam_x"], lam_g=start["lam_g"], layout_key=tr.layout_key())
    sol = Solution(phases=_phase_solutions(tr, start["w"]), status="solved", ipopt_status="Solve_Succeeded",
                   objective=entry.objective, iterations=0, build_time=0.0, solve_time=0.0, resim_error=0.0,
                   resim_tol=0.0, max_violation=0.0, nlp=nlp)
    return sol, tr


def library_presolve(problem, method, entry: Entry, intervals: int, user_opts: dict[str, Any], progress=None,
                     cache: bool = True, stall_iterations: int = 80):
    """The pre-solve from a neighbour: the entry's optimum on the uniform ``intervals`` mesh laid
    onto ``problem`` (:func:`_start_on`) and converged there (at most :data:`MAX_ITER` iterations);
    ``(coarse transcription, solution or None, info)`` for ``solve(..., presolved=...)``, or ``None``
    if the entry has no level on that mesh."""
    from tjff_ocp.ocp.transcription import transcribe

    entry.load()
    if not entry.coarse or any(fr.size != intervals for fr in entry.coarse["fractions"]):
        return None
    tr_c = transcribe(problem, method, _uniform(problem, intervals), cache=cache)
    if progress is not None:
        progress.stage(f"pre-solve with IPOPT from library entry {entry.name}: "
                       f"{'/'.join(str(intervals) for _ in problem.phases)} intervals, {tr_c.n_w} variables")
    sol_c, info = _coarse_optimum(tr_c, _start_on(tr_c, entry.coarse), user_opts, progress, MAX_ITER,
                                  stall_iterations)
    if progress is not None:
        progress.note(f"pre-solve IPOPT {info['ipopt_status']}: {info['iterations']} iterations in "
                      f"{info['solve_time_s']:.1f} s, J = {info['objective']:.6g} (from library entry {entry.name})")
    return tr_c, sol_c, info


def solve_with_library(problem, method, library: Library | None = None, *, progress=None,
                       max_distance: float = MAX_DISTANCE, near_distance: float | None = None,
                       candidates: int | None = None, **kwargs):
    """:func:`~tjff_ocp.ocp.solve.solve` from the nearest solved neighbour, else (or if that fails) cold.

    With a pre-solve (``presolve=N``) and a neighbour that has a level on that mesh, the pre-solve
    starts from the neighbour instead of the cold guess (its primal and dual values, stretched onto
    the new boundary values) and the engine goes on as after its own pre-solve (the first mesh
    sized from it, warm-started, refined). A neighbour within ``near_distance`` (default
    :data:`NEAR_DISTANCE`), or any neighbour without a pre-solve, starts the solve on its own
    refined mesh instead: no pre-solve at all.

    Parameters
    ----------
    problem, method
        As for :func:`~tjff_ocp.ocp.solve.solve`.
    library
        Default: the shipped library (:func:`default_library`).
    progress
        The progress view (the choice of guess is noted in it).
    max_distance
        The nearest entry is used only within this normalized distance.
    near_distance
        Within this distance the pre-solve is skipped (the start on the neighbour's own mesh).
    candidates
        With a pre-solve, how many nearest entries it starts from (the lowest converged objective
        goes on; the others' iterations are counted). Default :data:`CANDIDATES`.
    **kwargs
        Every other argument of :func:`~tjff_ocp.ocp.solve.solve` (the cold path uses them as given).

    Returns
    -------
    (Solution, dict)
        The solution and the guess record for ``summary.json``: ``{"source": "library", "entry",
        "distance", ...}`` (with ``"checked"`` and ``"cold"`` when the library solve was refused for
        its objective, solved cold too, and kept as the lower one) or ``{"source": "cold", ...}``
        (with ``"library"``: why it was not used or how its solve ended).
    """
    from tjff_ocp.ocp.solve import solve

    near = NEAR_DISTANCE if near_distance is None else near_distance
    lib = default_library() if library is None else library
    c0 = time.process_time()
    ranked, why = lib.ranked(problem, method)
    entry, dist = (ranked[0][1], ranked[0][0]) if ranked else (None, math.inf)
    record: dict[str, Any] = {"source": "cold"}
    if entry is None or dist > max_distance:
        record["library"] = {"used": False, "reason": why or f"nearest entry {entry.name} at distance {dist:.3g} > "
                                                             f"{max_distance:g}"}
        if progress is not None:
            progress.note(f"guess: cold ({record['library']['reason']})")
        return solve(problem, method, progress=progress, **kwargs), record
    cache = kwargs.get("cache", True)
    presolve = kwargs.get("presolve")
    if progress is not None:
        progress.note(f"guess: library entry {entry.name} (distance {dist:.3g}, J = {entry.objective:.6g})")
    pre = None
    tried: list[dict[str, Any]] = []
    if presolve and dist > near:
        user = dict(kwargs.get("ipopt_options") or {})
        if progress is None and not kwargs.get("verbose", True):
            user.setdefault("print_level", 0)
        n_cand = max(1, CANDIDATES if candidates is None else int(candidates))
        for d_k, e_k in [(d, e) for d, e in ranked[:n_cand] if d <= max_distance]:  # the pre-solve from each candidate; the lowest converged objective goes on
            p_k = library_presolve(problem, method, e_k, int(presolve), user, progress, cache,
                                   int(kwargs.get("stall_iterations", 80)))
            if p_k is None:
                continue
            tried.append({"entry": e_k.name, "distance": d_k, "converged": p_k[1] is not None,
                          **{k: p_k[2][k] for k in ("iterations", "ipopt_status", "objective", "solve_time_s")}})
            if pre is None or (p_k[1] is not None and (pre[1] is None or p_k[2]["objective"] < pre[2]["objective"])):
                pre, entry, dist = p_k, e_k, d_k
        if len(tried) > 1 and progress is not None:
            progress.note(f"guess: library entry {entry.name} (distance {dist:.3g}): the lowest pre-solve objective of "
                          + ", ".join(f"{t['entry']} {t['objective']:.6g}" + ("" if t["converged"] else " (failed)")
                                      for t in tried))
    if pre is not None:
        mode = "presolve"
        if pre[1] is None:  # the neighbour's pre-solve did not converge: the cold path
            sol = None
        else:
            lib_kwargs = {k: v for k, v in kwargs.items() if k != "diagnose"}
            sol = solve(problem, method, progress=progress, presolved=pre, **lib_kwargs)
    else:
        mode = "own_mesh"
        warm, _ = library_start(problem, method, entry, cache=cache)
        lib_kwargs = {k: v for k, v in kwargs.items() if k not in ("presolve", "diagnose", "guess", "warm_predictor")}
        opts = dict(kwargs.get("ipopt_options") or {})
        for k, v in START_OPTIONS.items():
            opts.setdefault(k, v)
        opts["max_iter"] = min(int(opts.get("max_iter", 3000)), MAX_ITER)
        lib_kwargs["ipopt_options"] = opts
        sol = solve(problem, method, warm_start=warm, progress=progress, **lib_kwargs)
    others = [t for t in tried if t["entry"] != entry.name]
    if sol is not None and others:  # the other candidates' pre-solves are part of this solve's cost
        sol.iterations += sum(t["iterations"] for t in others)
        sol.solve_time += sum(t["solve_time_s"] for t in others)
    info = {"entry": entry.name, "distance": dist, "mode": mode, "neighbour_objective": entry.objective,
            "cpu_s": time.process_time() - c0}  # CPU of the library path (look-up, start, solve)
    if pre is not None:
        info["presolve"] = {k: pre[2][k] for k in ("iterations", "ipopt_status", "objective")}
    if len(tried) > 1:
        info["candidates"] = [{k: v for k, v in t.items() if k != "solve_time_s"} for t in tried]
    if sol is not None:
        worse = sol.objective / entry.objective - 1.0 if entry.objective else 0.0
        info.update(status=sol.status, iterations=sol.iterations, objective=sol.objective)
        if sol.success and worse <= MAX_WORSE:
            return sol, {"source": "library", **info}
        reason = (f"library solve ended {sol.status}" if not sol.success else
                  f"library solve's J = {sol.objective:.6g} is {100 * worse:.0f} % above the neighbour's")
    else:
        reason = f"pre-solve from the neighbour ended {pre[2]['ipopt_status']}"
        info.update(status="failed", iterations=sum(t["iterations"] for t in tried) or pre[2]["iterations"])
    if progress is not None:
        progress.note(f"guess: {reason} after {info['iterations']} iterations; solving cold")
    diag = kwargs.get("diagnose")
    if isinstance(diag, dict) and diag.get("verify_cpu_deadline") is not None:
        # the diagnosis' CPU deadline (set before the solve) does not count the library attempt
        kwargs = {**kwargs, "diagnose": {**diag, "verify_cpu_deadline": diag["verify_cpu_deadline"] +
                                         time.process_time() - c0}}
    if kwargs.get("cache", True):  # the cold path as from a fresh start: no transcription or solver of the attempt
        from tjff_ocp.ocp.transcription import clear_cache

        clear_cache()
    cold = solve(problem, method, progress=progress, **kwargs)
    if sol is not None and sol.success and (not cold.success or sol.objective < cold.objective):
        # the library solve was refused only for its objective, and the cold one is no better (or
        # failed): the better of the two solutions stands (the neighbour's objective is another
        # problem's; seed 16 of the sweep: 3 of 8 refused library optima were below the cold ones)
        info["cold"] = {"status": cold.status, "objective": cold.objective, "iterations": cold.iterations}
        if progress is not None:
            progress.note(f"guess: the cold solve ended {cold.status}, J = {cold.objective:.6g}: the library "
                          f"solve's J = {sol.objective:.6g} stands")
        return sol, {"source": "library", "checked": reason, **info}
    return cold, {"source": "cold", "library": {"used": True, "fallback": reason, **info}}


# ------------------------------------------------------------------------------------------------
# the build command
# ------------------------------------------------------------------------------------------------
SHIPPED = ("water_exit", "dive", "surface_dive", "underwater_transit")


def _solve_spec(spec_path: Path, overrides: list[str], warm_start=None):
    """Build and solve a maneuver file cold as ``tjff-ocp solve`` does (no library), or from
    ``warm_start`` (a solution of another variant of the same file, as ``--warm-start``); returns
    ``(problem, method, solution, transcription of its last mesh, pre-solve intervals)``."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.ocp.transcription import transcribe
    from tjff_ocp.params import load_vehicle

    spec, vpath = load_maneuver(spec_path, overrides)
    params = load_vehicle(vpath)
    built = build_problem(spec, build_model(params), params)
    t = spec.transcription
    sol = solve(built.problem, built.method, guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt),
                resim_tol=t.resim_tol, refine=t.refine, max_refinements=t.max_refinements,
                presolve=t.presolve_intervals, verbose=False, warm_start=warm_start)
    tr = transcribe(built.problem, built.method, [np.asarray(p.fractions, float) for p in sol.phases])
    return built.problem, built.method, sol, tr, t.presolve_intervals


def shipped_features(root: Path) -> dict[str, tuple[str, np.ndarray, list[str]]]:
    """Per shipped maneuver: structure key, features and their names."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    out = {}
    for fam in SHIPPED:
        spec, vpath = load_maneuver(root / "problems" / f"{fam}.yaml")
        params = load_vehicle(vpath)
        built = build_problem(spec, build_model(params), params)
        names, f = features(built.problem)
        out[fam] = (structure_key(built.problem, built.method, names), f, names)
    return out


#: boundary-value keys of the sweep's overrides that a "local" variant moves only part of the way
#: from the shipped file's value (the limits it keeps as drawn)
_LOCAL_KEYS = ("start.depth", "start.altitude", "start.yaw_deg", "end.depth", "end.altitude", "end.x", "end.y",
               "end.yaw_deg")
#: a local variant moves its boundary values this fraction (uniform) of the way to the drawn ones
LOCAL_SHRINK = (0.15, 0.4)
#: an entry's objective must differ from the shipped file's optimum by at least this fraction
MIN_SHIPPED_OBJECTIVE_GAP = 0.005


def _shipped_value(data: Any, key: str) -> float | None:
    """The shipped file's number at ``phases.<name>.a.b`` (``None`` if absent or not a number)."""
    parts = key.split(".")
    cur = data
    for i, part in enumerate(parts):
        if isinstance(cur, list):
            cur = next((item for item in cur if isinstance(item, dict) and item.get("name") == part), None)
        elif isinstance(cur, dict):
            cur = cur.get(part)
        else:
            return None
        if cur is None:
            return None
    return float(cur) if isinstance(cur, (int, float)) and not isinstance(cur, bool) else None


def local_variant(overrides: list[str], shipped_data: Any, rng: np.random.Generator) -> list[str]:
    """A sweep variant moved towards the shipped file: each boundary value (:data:`_LOCAL_KEYS`) the
    fraction ``lam ~ U(LOCAL_SHRINK)`` of the way from the shipped value to the drawn one; the
    limits (tilt, tilt rate, rotor speeds, durations) as drawn."""
    lam = float(rng.uniform(*LOCAL_SHRINK))
    out = []
    for item in overrides:
        key, text = item.split("=", 1)
        ship = _shipped_value(shipped_data, key) if key.endswith(_LOCAL_KEYS) else None
        if ship is not None:
            v = ship + lam * (float(text) - ship)
            item = f"{key}={v:.4g}"
        out.append(item)
    return out


def build(seed: int, per_family: int, out: Path, families: tuple[str, ...] = SHIPPED,
          root: Path | None = None, local_fraction: float = 0.5, continuation: bool = False) -> dict[str, Any]:
    """Solve ``per_family`` randomized variants of each family (the sweep's generator, seed
    ``seed``; the last ``local_fraction`` of them moved towards the shipped file by
    :func:`local_variant`), keep the solved ones that lie at least :data:`MIN_SHIPPED_DISTANCE`
    from the shipped file and whose objective differs from its optimum by at least
    :data:`MIN_SHIPPED_OBJECTIVE_GAP`, and write one library file per family to ``out``.

    With ``continuation`` each variant is also solved from the shipped file's optimum (its primal
    and dual values, as ``--warm-start``) and the lower of the two minima is kept: the entries then
    lie in the shipped optimum's basin wherever that basin is the better one. (The water exit's
    nearest entry, water_exit[14], solved cold ends at J = 2.12099 and leads the shipped file to a
    minimum 0.54 % above its cold one; continued from the shipped optimum it ends at 2.11749 and
    leads it to the cold minimum: BENCHMARKS.md, "Main job, round 6".)"""
    from benchmarks.bench_planner_sweep import variants  # the sweep's generator (run from the checkout)
    from tjff_ocp.errors import SpecError
    from tjff_ocp.yamlio import load_yaml

    root = Path(root or Path.cwd())
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                check=False).stdout.strip()
    except OSError:
        commit = ""
    shipped = shipped_features(root)
    report: dict[str, Any] = {}
    for fam in families:
        entries = []
        rows = []
        spec_path = root / "problems" / f"{fam}.yaml"
        data, _ = load_yaml(spec_path, SpecError)
        _, _, ship_sol, _, _ = _solve_spec(spec_path, [])
        n_local = int(round(local_fraction * per_family))
        for v in variants(seed, per_family, (fam,)):
            if v["index"] >= per_family - n_local:
                v["overrides"] = local_variant(v["overrides"], data,
                                               np.random.default_rng([seed, SHIPPED.index(fam), v["index"], 7]))
                v["local"] = True
            c0 = time.process_time()
            problem, method, sol, tr, n_pre = _solve_spec(spec_path, v["overrides"])
            start = "cold"
            cont = None
            if continuation:  # the same variant from the shipped file's optimum: keep the lower minimum
                cont = _solve_spec(spec_path, v["overrides"], warm_start=ship_sol)
                if cont[2].success and (not sol.success or cont[2].objective < sol.objective):
                    problem, method, sol, tr, n_pre = cont
                    start = "continuation"
            gap = abs(sol.objective / ship_sol.objective - 1.0)
            row = {"index": v["index"], "local": bool(v.get("local")), "status": sol.status,
                   "iterations": sol.iterations, "objective": sol.objective, "gap_to_shipped": gap,
                   "start": start, "cpu_s": time.process_time() - c0}
            if cont is not None:
                row["continuation"] = {"status": cont[2].status, "iterations": cont[2].iterations,
                                       "objective": cont[2].objective}
            rows.append(row)
            print(f"{fam}[{v['index']}]: {sol.status} ({start}), {sol.iterations} it, J = {sol.objective:.6g}, "
                  f"{row['cpu_s']:.1f} s CPU", file=sys.stderr, flush=True)
            if sol.success and gap >= MIN_SHIPPED_OBJECTIVE_GAP:
                entries.append(entry_from_solution(f"{fam}[{v['index']}]", problem, method, sol, tr,
                                                   {"family": fam, "seed": seed, "index": v["index"],
                                                    "overrides": v["overrides"], "local": bool(v.get("local")),
                                                    "start": start,
                                                    "iterations": sol.iterations,
                                                    "resim_error": sol.resim_error}, n_pre))
        lib = Library(entries)
        key, f_ship, _ = shipped[fam]
        dropped = []
        while True:  # drop entries too close to the shipped file (in the metric of what is kept)
            d = lib.distances(key, f_ship)
            if not d or d[0][0] >= MIN_SHIPPED_DISTANCE:
                break
            dropped.append(d[0][1].name)
            lib.entries.remove(d[0][1])
        d = lib.distances(key, f_ship)
        lib.provenance = {"family": fam, "seed": seed, "per_family": per_family, "commit": commit,
                          "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                          "command": f"python3 -m tjff_ocp.ocp.library build --seed {seed} --per-family {per_family}"
                                     f"{' --continuation' if continuation else ''} --families {fam}",
                          "continuation": continuation,
                          "generator": "benchmarks/bench_planner_sweep.py:variants; the last "
                                       f"{n_local} moved towards the shipped file (local_variant, {LOCAL_SHRINK})",
                          "shipped_objective": ship_sol.objective,
                          "min_distance_required": MIN_SHIPPED_DISTANCE,
                          "min_objective_gap_required": MIN_SHIPPED_OBJECTIVE_GAP,
                          "min_distance_to_shipped": d[0][0] if d else None, "dropped_near_shipped": dropped,
                          "solves": rows}
        path = lib.save(out, fam)
        report[fam] = {"kept": len(lib), "of": per_family, "file": str(path),
                       "size_bytes": path.stat().st_size, "min_distance_to_shipped": d[0][0] if d else None,
                       "dropped_near_shipped": dropped}
        print(json.dumps({fam: report[fam]}), file=sys.stderr, flush=True)
    return report


#: a relaxation step must lower an entry's objective (pre-solve mesh and fine mesh) by at least this fraction
RELAX_TOL = 1e-3


def _entry_problem(spec_path: Path, e: Entry):
    """The built problem of an entry (its family's file plus its overrides) and the solve's arguments."""
    from tjff_ocp.model import build_model
    from tjff_ocp.ocp.maneuver import build_problem
    from tjff_ocp.ocp.spec import load_maneuver
    from tjff_ocp.params import load_vehicle

    spec, vpath = load_maneuver(spec_path, list(e.meta.get("overrides", [])))
    params = load_vehicle(vpath)
    built = build_problem(spec, build_model(params), params)
    t = spec.transcription
    kw = dict(guess=spec.solver.guess, ipopt_options=dict(spec.solver.ipopt), resim_tol=t.resim_tol, refine=t.refine,
              max_refinements=t.max_refinements, presolve=t.presolve_intervals, verbose=False)
    return built.problem, built.method, kw


def relax(folder: Path, out: Path, families: tuple[str, ...] = SHIPPED, neighbours: int = 3, passes: int = 3,
          root: Path | None = None, with_shipped: bool = True, freeze: tuple[str, ...] = ()) -> dict[str, Any]:
    """A relaxation pass over a library: each entry is pre-solved again from its ``neighbours`` nearest
    other entries (and, with ``with_shipped``, from the shipped file's optimum), as a new problem would
    be (:func:`library_presolve`); where a start reaches a pre-solve minimum more than
    :data:`RELAX_TOL` below the entry's own, the fine mesh is solved from it (``solve(...,
    presolved=...)``) and, if that optimum is lower too (and still :data:`MIN_SHIPPED_OBJECTIVE_GAP`
    from the shipped optimum), it replaces the entry (same problem, same name: ``meta["relaxed_from"]``).
    Passes repeat until no entry improves (at most ``passes``; a later pass re-solves only the entries
    with a replaced one among their nearest, from their neighbours only); the entries named in ``freeze``
    are kept as they are (they still serve as starts). Neighbours then share the lowest basin
    any of them found, so the nearest entry of a new problem leads to it more often.

    The entries' problems (features) do not change, only the minimum each one stores."""
    from tjff_ocp.ocp.solve import solve
    from tjff_ocp.ocp.transcription import transcribe

    root = Path(root or Path.cwd())
    src = Library.load(folder)
    report: dict[str, Any] = {}
    for fam in families:
        spec_path = root / "problems" / f"{fam}.yaml"
        entries = [e.load() for e in src.entries if e.meta.get("family") == fam]
        lib = Library(entries, dict(src.provenance.get(fam, {})))
        built = {e.name: _entry_problem(spec_path, e) for e in entries}
        n_pre = next(iter(built.values()))[2]["presolve"]
        starts_extra: list[Entry] = []
        ship_J = lib.provenance.get("shipped_objective")
        if with_shipped:
            problem, method, sol, tr, n_pre_s = _solve_spec(spec_path, [])
            starts_extra.append(entry_from_solution("shipped", problem, method, sol, tr, {}, n_pre_s))
            ship_J = sol.objective
        changes: list[dict[str, Any]] = []
        n_pass = 0
        todo = {e.name for e in entries if e.name not in freeze}
        for n_pass in range(1, passes + 1):
            changed: set[str] = set()
            for i, e in enumerate(list(lib.entries)):
                if e.name not in todo:
                    continue
                problem, method, kw = built[e.name]
                own = float(e.meta.get("coarse", {}).get("objective", e.objective))
                near = [n for _, n in lib.distances(e.key, e.features) if n.name != e.name][:neighbours]
                best = None
                for n in near + (starts_extra if n_pass == 1 else []):
                    p = library_presolve(problem, method, n, int(n_pre), {"print_level": 0})
                    if p is None or p[1] is None:
                        continue
                    if p[2]["objective"] < own * (1 - RELAX_TOL) and (best is None or p[2]["objective"] <
                                                                      best[1][2]["objective"]):
                        best = (n, p)
                if best is None:
                    continue
                n, p = best
                sol = solve(problem, method, presolved=p, **kw)
                gap = abs(sol.objective / ship_J - 1.0) if ship_J else 1.0
                row = {"pass": n_pass, "entry": e.name, "from": n.name, "coarse": [own, p[2]["objective"]],
                       "objective": [e.objective, sol.objective], "status": sol.status,
                       "iterations": sol.iterations}
                if sol.success and sol.objective < e.objective * (1 - RELAX_TOL) and gap >= MIN_SHIPPED_OBJECTIVE_GAP:
                    tr = transcribe(problem, method, [np.asarray(ph.fractions, float) for ph in sol.phases])
                    meta = {**e.meta, "relaxed_from": n.name, "relaxed_pass": n_pass, "objective_before": e.objective,
                            "iterations": sol.iterations, "resim_error": sol.resim_error}
                    meta.pop("coarse", None)
                    lib.entries[i] = entry_from_solution(e.name, problem, method, sol, tr, meta, int(n_pre))
                    row["kept"] = True
                    changed.add(e.name)
                else:
                    row["kept"] = False
                changes.append(row)
                print(f"relax {fam} pass {n_pass}: {e.name} from {n.name}: coarse {own:.6g} -> {p[2]['objective']:.6g}, "
                      f"J {e.objective:.6g} -> {sol.objective:.6g} ({sol.status}) {'kept' if row['kept'] else 'not kept'}",
                      file=sys.stderr, flush=True)
            if not changed:
                break
            # the next pass re-solves only the entries with a replaced one among their nearest
            todo = {e.name for e in lib.entries if e.name not in freeze and
                    changed & {n.name for _, n in lib.distances(e.key, e.features)[1:neighbours + 1]}}
        lib.provenance["relaxation"] = {
            "command": f"python3 -m tjff_ocp.ocp.library relax --families {fam} --neighbours {neighbours}"
                       f"{'' if with_shipped else ' --no-shipped'}" + "".join(f' --freeze "{n}"' for n in freeze),
            "neighbours": neighbours, "with_shipped": with_shipped, "passes": n_pass, "frozen": list(freeze), "tol": RELAX_TOL,
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"), "changes": changes}
        path = lib.save(out, fam)
        report[fam] = {"entries": len(lib), "passes": n_pass, "replaced": sorted({c["entry"] for c in changes if c["kept"]}),
                       "file": str(path)}
        print(json.dumps({fam: report[fam]}), file=sys.stderr, flush=True)
    return report


def main(argv: list[str] | None = None) -> int:
    """``python3 -m tjff_ocp.ocp.library build|relax|show``."""
    ap = argparse.ArgumentParser(prog="python3 -m tjff_ocp.ocp.library", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="solve randomized variants of the shipped maneuvers into a library")
    b.add_argument("--seed", type=int, required=True, help="generator seed (not one of the sweep tests': 14, 15)")
    b.add_argument("--per-family", type=int, default=12)
    b.add_argument("--families", nargs="+", default=list(SHIPPED), choices=list(SHIPPED))
    b.add_argument("--out", type=Path, default=LIBRARY_DIR)
    b.add_argument("--local-fraction", type=float, default=0.5,
                   help="fraction of the variants moved towards the shipped file (local_variant)")
    b.add_argument("--continuation", action="store_true",
                   help="also solve each variant from the shipped file's optimum and keep the lower minimum")
    r = sub.add_parser("relax", help="re-solve each entry from its nearest neighbours and keep the lower minimum")
    r.add_argument("--dir", type=Path, default=LIBRARY_DIR, help="the library to relax")
    r.add_argument("--out", type=Path, default=LIBRARY_DIR)
    r.add_argument("--families", nargs="+", default=list(SHIPPED), choices=list(SHIPPED))
    r.add_argument("--neighbours", type=int, default=3)
    r.add_argument("--passes", type=int, default=3)
    r.add_argument("--no-shipped", action="store_true", help="do not start the entries from the shipped optimum")
    r.add_argument("--freeze", nargs="+", default=[], help="entries kept as they are (e.g. water_exit[14])")
    s = sub.add_parser("show", help="list a library's entries and their distances to the shipped files")
    s.add_argument("--dir", type=Path, default=LIBRARY_DIR)
    args = ap.parse_args(argv)
    if args.cmd == "build":
        print(json.dumps(build(args.seed, args.per_family, args.out, tuple(args.families), None, args.local_fraction,
                               args.continuation), indent=1))
        return 0
    if args.cmd == "relax":
        print(json.dumps(relax(args.dir, args.out, tuple(args.families), args.neighbours, args.passes, None,
                               not args.no_shipped, tuple(args.freeze)), indent=1))
        return 0
    lib = Library.load(args.dir)
    ship = shipped_features(Path.cwd())
    for fam, (key, f, _) in ship.items():
        d = lib.distances(key, f)
        print(f"{fam}: {len(d)} entries; nearest to the shipped file: " +
              ", ".join(f"{e.name} {x:.2f}" for x, e in d[:3]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
