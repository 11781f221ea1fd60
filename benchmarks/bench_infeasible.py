"""Time to a verdict on impossible maneuvers (issue 14, item 3), and whether the verdict is right.

The corpus (:data:`CASES`): variants of the shipped maneuvers that cannot be flown, each with the
verdict it must get. Two kinds:

* ``spec``: contradicted by the file alone; ``tjff-ocp solve`` must refuse it before solving, exit
  2, one line ``file:line: key.path: ...`` naming ``key``;
* ``elastic``: a truly infeasible maneuver; the solve must end exit 1 with ``summary.json``
  written, and its elastic diagnosis must name ``key`` (a YAML key of phase ``phase``) with the
  direction ``side`` ("at least": the bound must grow).

Each case runs ``python3 -m tjff_ocp.cli solve`` as a child process; reported per case: exit code,
wall time and the child's CPU time (user + sys), the verdict text, whether it is the expected one.
With ``--check-values`` each named value is also checked by two more solves of the maneuver with
that limit moved (``--set``): ``1 + margin`` beyond the named value must solve (status solved or
inaccurate: the NLP converged) and ``well_below`` of the way from the current value must not.

Run (from the repository root)::

    python3 benchmarks/bench_infeasible.py --json benchmarks/results/infeasible.json
    python3 benchmarks/bench_infeasible.py --cases dive_tilt_rate_1 --check-values
    python3 benchmarks/bench_infeasible.py --wide --check-values --json benchmarks/results/infeasible_wide_seed15.json
    python3 benchmarks/bench_infeasible.py --borderline --check-values --json benchmarks/results/infeasible_borderline.json
    python3 benchmarks/bench_infeasible.py --near --json benchmarks/results/infeasible_near_seed23.json

``--wide`` runs the wider randomized set instead (:func:`random_cases_wide`, seed 15, 15 variants
of all four maneuvers); a variant marked ``or_solved`` may be feasible after all and is right only
if it solves. ``--borderline`` runs limits just below and just above the thresholds the corpus
named (:func:`borderline_cases`): right if it solves, or if it is diagnosed and (with
``--check-values``) the stated value, applied, solves.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: name -> spec, --set overrides, expected verdict
CASES: dict[str, dict[str, Any]] = {
    # the three slow cases
    "dive_tilt_rate_1": {"spec": "dive", "sets": [f"phases.{p}.tilt_rate_max_deg_s=1"
                                                   for p in ("airborne", "entry", "submerged")],
                         "kind": "elastic", "key": "tilt_rate_max_deg_s", "side": "at least"},
    "water_exit_submerged_0.1s": {"spec": "water_exit", "sets": ["phases.submerged.duration=0.1"],
                                  "kind": "elastic", "key": "duration", "phase": "submerged",
                                  "side": "at least"},
    "water_exit_air_omega_400": {"spec": "water_exit", "sets": ["phases.airborne.omega_max=400"],
                                 "kind": "spec", "key": "phases[2].omega_max"},
    # others
    "transit_duration_0.6": {"spec": "underwater_transit", "sets": ["phases.transit.duration={min: 0.5, max: 0.6}"],
                             "kind": "elastic", "key": "duration.max", "phase": "transit", "side": "at least"},
    "water_exit_altitude_5_in_0.8s": {"spec": "water_exit",
                                      "sets": ["phases.airborne.end.altitude=5",
                                               "phases.airborne.duration={min: 0.5, max: 0.8, guess: 0.7}"],
                                      "kind": "elastic", "key": "duration.max", "phase": "airborne",
                                      "side": "at least"},
    "dive_air_omega_500": {"spec": "dive", "sets": ["phases.airborne.omega_max=500"],
                           "kind": "spec", "key": "phases[0].omega_max"},
    "transit_depth_limit_above_start": {"spec": "underwater_transit", "sets": ["phases.transit.depth.max=0.8"],
                                        "kind": "spec", "key": "phases[0].start.depth"},
    "water_exit_tilt_60": {"spec": "water_exit",
                           "sets": ["phases.submerged.tilt_max_deg=60", "phases.submerged.tilt_min_deg=-60"],
                           "kind": "spec", "key": "phases[0].tilt_max_deg"},
    "transit_end_depth_outside": {"spec": "underwater_transit", "sets": ["phases.transit.end.depth=2.5"],
                                  "kind": "spec", "key": "phases[0].end.depth"},
}


#: the seed of the randomized variants (:func:`random_cases`)
SEED = 14


def random_cases(seed: int = SEED) -> dict[str, dict[str, Any]]:
    """Randomized infeasible variants (fixed ``seed``): one value of each drawn at random within a
    range where the maneuver cannot be flown. ``keys``: the verdict may name any of these YAML keys
    (an elastic verdict is one sufficient combination, not a unique one)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    w_air = float(np.round(rng.uniform(300.0, 590.0), 1))  # below the air hover's 599.7 rad/s
    # lateral offset flown in the air only (the water phase and the breach end at x = 0), thrust
    # tilted at most tilt + att from the vertical: accel <= g tan(tilt + att), rest to rest takes
    # at least 2 sqrt(x / a) = 3.7-6.5 s against a duration.max of 1.5-2.5 s
    x_off = float(np.round(rng.uniform(2.0, 3.0), 2))
    tilt = float(np.round(rng.uniform(1.0, 3.0), 1))
    att = float(np.round(rng.uniform(1.0, 2.0), 1))
    t_air = float(np.round(rng.uniform(1.5, 2.5), 2))
    d_max = float(np.round(rng.uniform(0.4, 0.9), 2))  # the dive's submerged waypoint is at 1 m depth
    y_off = float(np.round(rng.uniform(2.0, 3.0), 2))
    t_tr = float(np.round(rng.uniform(0.6, 1.0), 2))
    return {
        f"rand_dive_air_omega_{w_air:g}": {"spec": "dive", "sets": [f"phases.airborne.omega_max={w_air:g}"],
                                            "kind": "spec", "key": "phases[0].omega_max"},
        f"rand_exit_offset_{x_off:g}_tilt_{tilt:g}": {
            "spec": "water_exit",
            "sets": ["phases.submerged.end.x=0", "phases.breach.end.x=0",
                     f"phases.airborne.end.x={x_off:g}", f"phases.airborne.tilt_max_deg={tilt:g}",
                     f"phases.airborne.tilt_min_deg={-tilt:g}", f"phases.airborne.roll_max_deg={att:g}",
                     f"phases.airborne.pitch_max_deg={att:g}",
                     f"phases.airborne.duration={{min: 0.5, max: {t_air:g}, guess: {t_air:g}}}"],
            "kind": "elastic", "keys": ["tilt_max_deg", "tilt_min_deg", "roll_max_deg", "pitch_max_deg",
                                        "duration.max"], "phase": None},
        f"rand_dive_depth_max_{d_max:g}": {"spec": "dive", "sets": [f"phases.submerged.depth={{max: {d_max:g}}}"],
                                           "kind": "spec", "key": "phases[2].end.depth"},
        f"rand_transit_offset_{y_off:g}_in_{t_tr:g}s": {
            "spec": "underwater_transit",
            "sets": [f"phases.transit.end.y={y_off:g}", f"phases.transit.duration={{min: 0.5, max: {t_tr:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": "transit", "side": "at least"},
    }


#: the seed of the wider randomized set (:func:`random_cases_wide`)
SEED_WIDE = 15


def random_cases_wide(seed: int = SEED_WIDE) -> dict[str, dict[str, Any]]:
    """A wider randomized set (fixed ``seed``): 15 variants of the four shipped maneuvers over the
    families tilt and tilt-rate limits too tight, durations too short, rotor limits too low, depth
    and altitude limits contradicting the boundaries, offsets too large for the time.

    Each value is drawn where the maneuver is meant to be impossible; where that is not certain
    from physics alone (``or_solved``: a variant the vehicle may fly after all, e.g. by pitching
    the body instead of tilting the units, or by flying the offset in the air), the right verdict
    is either an elastic diagnosis naming one of ``keys`` or a ``solved`` trajectory (re-simulated
    within tolerance: a proof that it can be flown); never a failure without a verdict."""
    import numpy as np

    rng = np.random.default_rng(seed)

    def u(lo: float, hi: float, nd: int = 2) -> float:
        return float(np.round(rng.uniform(lo, hi), nd))

    rate = u(0.3, 1.2)            # the dive's least tilt rate is near 1.8-1.9 deg/s (BENCHMARKS.md)
    tilt = u(30.0, 85.0, 1)       # a level underwater hover needs a unit tilted past 90 deg (push down)
    t_tr = u(0.6, 1.5)            # the transit's 3 m need ~1.95 s
    t_sd = u(0.15, 0.4)           # surface dive: 0.95 m down from a float
    w_air = u(300.0, 595.0, 1)    # below the air hover's 599.7 rad/s
    w_edge = u(600.2, 603.0)      # just above hover: 0.07-1 % thrust margin to climb 0.9 m in 6 s
    d_max = u(0.4, 0.95)          # the transit starts and ends at 1 m depth
    a_max = u(0.3, 0.9)           # the water exit ends at 1 m altitude
    x_dv, t_dv = u(2.0, 3.0), u(1.0, 1.5)   # dive: the offset may be flown in the air (no x target there)
    y_sd, t_sd2 = u(2.0, 3.0), u(0.8, 1.3)
    rate_tr = u(0.5, 3.0)         # transit: the body may pitch instead of tilting the units
    t_we = u(0.15, 0.5)           # water exit: 1 m up to the breach needs ~0.63 s
    t_air = u(0.25, 0.5)          # water exit: from the breach up 1 m to a hover, at most ~2.5 g of thrust
    x_tr, t_tr2 = u(4.0, 6.0), u(1.0, 1.5)   # transit: 3 m need ~1.95 s
    t_dd = u(0.15, 0.35)          # dive: 0.95 m down from the surface
    return {
        f"w15_dive_tilt_rate_{rate:g}": {
            "spec": "dive",
            "sets": [f"phases.{p}.tilt_rate_max_deg_s={rate:g}" for p in ("airborne", "entry", "submerged")],
            "kind": "elastic", "keys": ["tilt_rate_max_deg_s"], "phase": None, "side": "at least", "or_solved": True},
        f"w15_exit_tilt_{tilt:g}": {
            "spec": "water_exit",
            "sets": [f"phases.submerged.tilt_max_deg={tilt:g}", f"phases.submerged.tilt_min_deg={-tilt:g}"],
            "kind": "spec", "key": "phases[0].tilt_max_deg"},
        f"w15_transit_duration_{t_tr:g}": {
            "spec": "underwater_transit", "sets": [f"phases.transit.duration={{min: 0.3, max: {t_tr:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": "transit", "side": "at least"},
        f"w15_surface_dive_submerged_{t_sd:g}s": {
            "spec": "surface_dive", "sets": [f"phases.submerged.duration={{min: 0.1, max: {t_sd:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": "submerged", "side": "at least"},
        f"w15_exit_air_omega_{w_air:g}": {
            "spec": "water_exit", "sets": [f"phases.airborne.omega_max={w_air:g}"],
            "kind": "spec", "key": "phases[2].omega_max"},
        f"w15_exit_air_omega_edge_{w_edge:g}": {
            "spec": "water_exit", "sets": [f"phases.airborne.omega_max={w_edge:g}"],
            "kind": "elastic", "keys": ["omega_max", "duration.max"], "phase": "airborne", "side": "at least",
            "or_solved": True},
        f"w15_transit_depth_max_{d_max:g}": {
            "spec": "underwater_transit", "sets": [f"phases.transit.depth.max={d_max:g}"],
            "kind": "spec", "key": "phases[0].start.depth"},
        f"w15_exit_altitude_max_{a_max:g}": {
            "spec": "water_exit", "sets": [f"phases.airborne.altitude={{max: {a_max:g}}}"],
            "kind": "spec", "key": "phases[2].end.altitude"},
        f"w15_dive_offset_{x_dv:g}_in_{t_dv:g}s": {
            "spec": "dive", "sets": [f"phases.submerged.end.x={x_dv:g}",
                                     f"phases.submerged.duration={{min: 0.5, max: {t_dv:g}}}"],
            "kind": "elastic", "keys": ["duration.max", "roll_max_deg", "pitch_max_deg"], "phase": None,
            "or_solved": True},
        f"w15_surface_dive_offset_{y_sd:g}_in_{t_sd2:g}s": {
            "spec": "surface_dive", "sets": [f"phases.submerged.end.y={y_sd:g}",
                                             f"phases.submerged.duration={{min: 0.5, max: {t_sd2:g}}}"],
            "kind": "elastic", "keys": ["duration.max", "roll_max_deg", "pitch_max_deg"], "phase": None,
            "or_solved": True},
        f"w15_transit_tilt_rate_{rate_tr:g}": {
            "spec": "underwater_transit", "sets": [f"phases.transit.tilt_rate_max_deg_s={rate_tr:g}"],
            "kind": "elastic", "keys": ["tilt_rate_max_deg_s", "duration.max", "roll_max_deg", "pitch_max_deg"],
            "phase": "transit", "side": "at least", "or_solved": True},
        f"w15_exit_submerged_{t_we:g}s": {
            "spec": "water_exit", "sets": [f"phases.submerged.duration={{min: 0.05, max: {t_we:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": "submerged", "side": "at least"},
        f"w15_exit_airborne_{t_air:g}s": {
            "spec": "water_exit", "sets": [f"phases.airborne.duration={{min: 0.2, max: {t_air:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": None, "side": "at least"},
        f"w15_transit_offset_{x_tr:g}_in_{t_tr2:g}s": {
            "spec": "underwater_transit", "sets": [f"phases.transit.end.x={x_tr:g}",
                                                   f"phases.transit.duration={{min: 0.5, max: {t_tr2:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": "transit", "side": "at least"},
        f"w15_dive_submerged_{t_dd:g}s": {
            "spec": "dive", "sets": [f"phases.submerged.duration={{min: 0.1, max: {t_dd:g}}}"],
            "kind": "elastic", "keys": ["duration.max"], "phase": None, "side": "at least"},
    }


#: the thresholds the corpus named on the quiet machine (main at c085e52+, 18 Dec,
#: ``benchmarks/results/infeasible_quiet_merged_18dec.json``): the least value of the named limit
#: as the verdict stated it (confirmed to solve at the file's mesh, except the dive's tilt rate)
THRESHOLDS: dict[str, float] = {
    "dive_submerged_tilt_rate_deg_s": 3.8543,   # dive_tilt_rate_1 (the other phases at 1 deg/s); NOT confirmed
    "water_exit_submerged_duration_s": 0.632,   # water_exit_submerged_0.1s (a fixed duration); confirmed
    "transit_duration_max_s": 1.9483,           # transit_duration_0.6; confirmed
    "water_exit_airborne_duration_max_s": 1.165,  # water_exit_altitude_5_in_0.8s (end altitude 5 m); confirmed
}


def borderline_cases() -> dict[str, dict[str, Any]]:
    """Limits just below and just above the thresholds of :data:`THRESHOLDS` (the tilt rate at
    0.9 / 1.1 x, the durations at 0.95 / 1.05 x), and the dive with 2.23 deg/s in all three phases
    (a spec whose elastic re-solve needed no limit moved, then resumed for minutes: BENCHMARKS.md).

    The right verdict (``expect``): ``"solved"`` for a value above one confirmed to solve (a
    ``solved`` trajectory, exit 0); ``"either"`` where feasibility is not known: a ``solved``
    trajectory, or a diagnosis naming one of ``keys`` whose stated value, applied, solves (checked
    with ``--check-values``). A verdict without a named limit (``no_limit``, the budget ran out) is
    not right, only honest if it says so."""
    th = THRESHOLDS
    rate, sub, tr, air = (th["dive_submerged_tilt_rate_deg_s"], th["water_exit_submerged_duration_s"],
                          th["transit_duration_max_s"], th["water_exit_airborne_duration_max_s"])
    out: dict[str, dict[str, Any]] = {}
    for f in (0.9, 1.1):
        out[f"bl_dive_submerged_rate_{f:g}x"] = {
            "spec": "dive", "sets": ["phases.airborne.tilt_rate_max_deg_s=1", "phases.entry.tilt_rate_max_deg_s=1",
                                     f"phases.submerged.tilt_rate_max_deg_s={f * rate:.4g}"],
            "kind": "borderline", "expect": "either", "keys": ["tilt_rate_max_deg_s"], "phase": None,
            "side": "at least"}
    out["bl_dive_rate_2.23_all"] = {
        "spec": "dive", "sets": [f"phases.{p}.tilt_rate_max_deg_s=2.23" for p in ("airborne", "entry", "submerged")],
        "kind": "borderline", "expect": "either", "keys": ["tilt_rate_max_deg_s"], "phase": None, "side": "at least"}
    for f in (0.95, 1.05):
        out[f"bl_exit_submerged_{f:g}x"] = {
            "spec": "water_exit", "sets": [f"phases.submerged.duration={f * sub:.4g}"], "kind": "borderline",
            "expect": "solved" if f > 1 else "either", "keys": ["duration"], "phase": "submerged",
            "side": "at least"}
        out[f"bl_transit_duration_{f:g}x"] = {
            "spec": "underwater_transit", "sets": [f"phases.transit.duration={{min: 0.5, max: {f * tr:.4g}}}"],
            "kind": "borderline", "expect": "solved" if f > 1 else "either", "keys": ["duration.max"],
            "phase": "transit", "side": "at least"}
        out[f"bl_exit_airborne_{f:g}x"] = {
            "spec": "water_exit", "sets": ["phases.airborne.end.altitude=5",
                                           f"phases.airborne.duration={{min: 0.5, max: {f * air:.4g}, guess: 0.7}}"],
            "kind": "borderline", "expect": "solved" if f > 1 else "either",
            "keys": ["duration.max", "duration.min"], "phase": None, "side": None}
    return out


#: the seed of the randomized near-threshold set (:func:`random_cases_near`; not used by any other set)
SEED_NEAR = 23


def random_cases_near(seed: int = SEED_NEAR) -> dict[str, dict[str, Any]]:
    """Randomized limits near the thresholds of :data:`THRESHOLDS` (fixed ``seed``), to check that
    the borderline verdicts were not tuned to :func:`borderline_cases`: the water exit's submerged
    duration at 0.9-1.15 x, its airborne duration.max (end altitude 5 m) at 0.92-1.1 x, the transit's
    duration.max at 0.9-1.1 x, and the water exit's submerged duration with the end depth moved.
    Feasibility is not known for any (``expect`` ``"either"``): right is a ``solved`` trajectory or a
    diagnosis naming one of ``keys`` (``--check-values``: whose stated value, applied, solves)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    th = THRESHOLDS

    def u(lo: float, hi: float) -> float:
        return float(np.round(rng.uniform(lo, hi), 4))

    sub = u(0.9, 1.15) * th["water_exit_submerged_duration_s"]
    air = u(0.92, 1.1) * th["water_exit_airborne_duration_max_s"]
    tr = u(0.9, 1.1) * th["transit_duration_max_s"]
    sub2, depth = u(0.95, 1.15) * th["water_exit_submerged_duration_s"], u(1.0, 1.3)
    return {
        f"n23_exit_submerged_{sub:.4g}s": {
            "spec": "water_exit", "sets": [f"phases.submerged.duration={sub:.4g}"], "kind": "borderline",
            "expect": "either", "keys": ["duration"], "phase": "submerged", "side": "at least"},
        f"n23_exit_airborne_{air:.4g}s": {
            "spec": "water_exit", "sets": ["phases.airborne.end.altitude=5",
                                           f"phases.airborne.duration={{min: 0.5, max: {air:.4g}, guess: 0.7}}"],
            "kind": "borderline", "expect": "either", "keys": ["duration.max", "duration.min"], "phase": None,
            "side": None},
        f"n23_transit_duration_{tr:.4g}s": {
            "spec": "underwater_transit", "sets": [f"phases.transit.duration={{min: 0.5, max: {tr:.4g}}}"],
            "kind": "borderline", "expect": "either", "keys": ["duration.max"], "phase": "transit",
            "side": "at least"},
        f"n23_exit_depth_{depth:.3g}_submerged_{sub2:.4g}s": {
            "spec": "water_exit", "sets": [f"phases.submerged.start.depth={depth:.3g}",
                                           f"phases.submerged.duration={sub2:.4g}"], "kind": "borderline",
            "expect": "either", "keys": ["duration"], "phase": "submerged", "side": "at least"},
    }


RANDOM_CASES = random_cases()
WIDE_CASES = random_cases_wide()
BORDERLINE_CASES = borderline_cases()
NEAR_CASES = random_cases_near()
ALL_CASES = {**CASES, **RANDOM_CASES, **WIDE_CASES, **BORDERLINE_CASES, **NEAR_CASES}


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_solve(spec: str, sets: list[str], out: Path, timeout: float = 1800.0) -> dict[str, Any]:
    """``tjff-ocp solve`` in a child process: exit code, wall and CPU time, stderr, summary."""
    cmd = [sys.executable, "-m", "tjff_ocp.cli", "solve", str(ROOT / "problems" / f"{spec}.yaml"), "--quiet",
           "--out", str(out), "--force"]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    c0, t0, load0 = _child_cpu(), time.perf_counter(), os.getloadavg()[0]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    wall, cpu = time.perf_counter() - t0, _child_cpu() - c0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    # the machine's load (1-min average) at the start and end: wall times scale with it on a shared machine
    return {"exit": r.returncode, "wall_s": wall, "cpu_s": cpu, "stderr": r.stderr.strip(), "summary": summary,
            "load_1min": [load0, os.getloadavg()[0]]}


def judge(case: dict[str, Any], r: dict[str, Any]) -> dict[str, Any]:
    """The verdict of one run against the case's expectation."""
    if case["kind"] == "spec":
        lines = [ln for ln in r["stderr"].splitlines() if ln.strip()]
        ok = r["exit"] == 2 and len(lines) == 1 and f": {case['key']}: " in lines[0]
        return {"right": ok, "verdict": lines[-1] if lines else "", "limits": []}
    s = r["summary"] or {}
    if case["kind"] == "borderline":
        return _judge_borderline(case, r, s)
    if case.get("or_solved") and r["exit"] == 0 and s.get("status") == "solved":
        # feasible after all: right only because it solved (re-simulated within tolerance)
        return {"right": True, "verdict": f"solved (feasible after all): {s.get('message', '')}", "limits": [],
                "named": [], "solved": True, "main_iterations": s.get("ipopt_iterations")}
    d = s.get("diagnosis") or {}
    limits = d.get("limits", [])
    keys = case.get("keys") or [case["key"]]
    named = [x for x in limits if x.get("yaml_key") in keys and
             (case.get("phase") is None or x.get("phase") == case["phase"]) and
             (case.get("side") is None or case["side"] in x.get("text", ""))]
    ok = r["exit"] == 1 and s.get("status") in ("infeasible", "failed") and d.get("status") == "diagnosed" and \
        bool(named)
    return {"right": ok, "verdict": d.get("text", s.get("message", r["stderr"][-300:])), "limits": limits,
            "named": named, "diagnosis_time_s": d.get("time_s"), "stages": d.get("stages"),
            "verification": d.get("verification"), "main_iterations": s.get("ipopt_iterations")}


def _judge_borderline(case: dict[str, Any], r: dict[str, Any], s: dict[str, Any]) -> dict[str, Any]:
    """A borderline case: right if it solved, or (``expect`` ``"either"``) if its diagnosis names an
    expected key and direction (the stated value is checked by :func:`check_values`); ``honest``:
    the run ended with summary.json, exit 0 only if solved, and a text saying what is known."""
    d = s.get("diagnosis") or {}
    limits = d.get("limits", [])
    solved = r["exit"] == 0 and s.get("status") == "solved"
    named = [x for x in limits if x.get("yaml_key") in case["keys"] and
             (case.get("phase") is None or x.get("phase") == case["phase"]) and
             (case.get("side") is None or case["side"] in x.get("text", ""))]
    diagnosed = r["exit"] == 1 and d.get("status") == "diagnosed" and bool(named)
    right = solved or (case["expect"] == "either" and diagnosed)
    honest = bool(s) and (solved or (r["exit"] == 1 and s.get("status") != "solved" and bool(d.get("text"))))
    verdict = (f"solved: {s.get('message', '')}" if solved else
               d.get("text", s.get("message", r["stderr"][-300:])))
    # solved as written by the diagnosis near the threshold (diagnose._bracket), not by the first solve
    as_written = [h["elastic"] for h in s.get("history", []) if (h.get("elastic") or {}).get("status") ==
                  "solved_as_written"]
    if as_written:
        verdict += f" (solved as written after the diagnosis near the threshold: {as_written[0].get('text', '')})"
    return {"right": right, "honest": honest, "solved": solved, "verdict": verdict, "limits": limits,
            "solved_as_written": bool(as_written), "bracket": (as_written[0] if as_written else d).get("bracket"),
            "named": named if diagnosed else [], "diagnosis_status": d.get("status"),
            "resumed": d.get("resumed"), "diagnosis_time_s": d.get("time_s"),
            "verification": d.get("verification"), "main_iterations": s.get("ipopt_iterations")}


def check_values(case: dict[str, Any], named: list[dict[str, Any]], tmp: Path, margin: float = 0.03,
                 well_below: float | None = 0.5) -> dict[str, Any]:
    """Re-solve with every named limit moved just beyond the named value (must converge) and with
    the first one only ``well_below`` of the way from its current to its named value (must not;
    ``None``: not run, as for a borderline case whose current value is already next to the named one)."""
    def sets_for(frac: float | None, only_first: bool = False) -> list[str]:
        out = list(case["sets"])
        for i, x in enumerate(named):
            cur, req = x["current"], x["required"]
            if frac is None:
                v = req + margin * (req - cur)
            else:
                v = cur + frac * (req - cur) if (i == 0 or not only_first) else req + margin * (req - cur)
            out.append(f"{x['key']}={v:.6g}")
        return out

    above = run_solve(case["spec"], sets_for(None), tmp / "above")

    def converged(r: dict[str, Any]) -> bool:
        return (r["summary"] or {}).get("status") in ("solved", "inaccurate")

    out = {"above": {"sets": sets_for(None), "status": (above["summary"] or {}).get("status"),
                     "converged": converged(above), "cpu_s": above["cpu_s"], "wall_s": above["wall_s"]}}
    if well_below is None:
        out["right"] = converged(above)
        return out
    below = run_solve(case["spec"], sets_for(well_below, only_first=True), tmp / "below")
    out["below"] = {"sets": sets_for(well_below, True), "status": (below["summary"] or {}).get("status"),
                    "converged": converged(below), "cpu_s": below["cpu_s"], "wall_s": below["wall_s"]}
    out["right"] = converged(above) and not converged(below)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", nargs="+", default=None, choices=list(ALL_CASES),
                    help="default: the fixed corpus and the randomized variants (seed SEED); see --wide")
    ap.add_argument("--wide", action="store_true",
                    help="run the wider randomized set (seed SEED_WIDE) instead of the default cases")
    ap.add_argument("--borderline", action="store_true",
                    help="run the borderline cases (limits just below and above the named thresholds) instead")
    ap.add_argument("--near", action="store_true",
                    help="run the randomized near-threshold cases (seed SEED_NEAR) instead")
    ap.add_argument("--check-values", action="store_true",
                    help="re-solve with each named limit just beyond (must solve) and well short of (must not) "
                         "the named value")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None, metavar="DIR",
                    help="write each case's output folder (summary.json, solver.log, ...) under DIR instead of a "
                         "temporary folder")
    ap.add_argument("--wall", default=None, metavar="SECONDS|off",
                    help="the runs' wall-time target (TJFF_OCP_DIAGNOSIS_WALL_S; default: the diagnosis' own, 30 s "
                         "from the command's start); 'off': the CPU budgets alone, to judge the verdicts apart "
                         "from the machine's load")
    a = ap.parse_args(argv)
    if a.wall is not None:
        os.environ["TJFF_OCP_DIAGNOSIS_WALL_S"] = a.wall  # inherited by every child run
    names = a.cases or (list(WIDE_CASES) if a.wide else list(BORDERLINE_CASES) if a.borderline else
                        list(NEAR_CASES) if a.near else list(CASES) + list(RANDOM_CASES))
    rows = []
    with tempfile.TemporaryDirectory() if a.keep is None else contextlib.nullcontext(str(a.keep)) as td:
        for name in names:
            case = ALL_CASES[name]
            r = run_solve(case["spec"], case["sets"], Path(td) / name)
            v = judge(case, r)
            row = {"case": name, **{k: case.get(k) for k in ("spec", "sets", "kind", "key", "keys")}, "exit": r["exit"],
                   "wall_s": r["wall_s"], "cpu_s": r["cpu_s"], "load_1min": r["load_1min"], **v}
            diag = (r["summary"] or {}).get("diagnosis") or {}
            # the stages the run's wall deadline cut (diagnose.RUN_WALL_S), and what the first solve took
            row["wall_cut"] = diag.get("wall_cut")
            row["summary_written"] = r["summary"] is not None
            row["status"] = (r["summary"] or {}).get("status")
            # the solve before the diagnosis stopped at the verdict's wall points (diagnose.FIRST_SOLVE_WALL)
            row["first_solve"] = diag.get("first_solve")
            # what a cut stage left unchecked and the CPU the run had (diagnose.hedge_text), and the continuation
            # from a tightened start after a no-evidence no_limit verdict (diagnose._from_below)
            row["not_checked"] = diag.get("not_checked")
            row["cpu_share"] = diag.get("cpu_share")
            row["from_below"] = diag.get("from_below")
            if a.check_values and case["kind"] in ("elastic", "borderline") and v.get("named"):
                row["values"] = check_values(case, v["named"], Path(td) / f"{name}_check",
                                             well_below=None if case["kind"] == "borderline" else 0.5)
                if case["kind"] == "borderline":  # right only if the stated value, applied, solves
                    row["right"] = v["right"] = bool(v["right"] and row["values"]["right"])
            rows.append(row)
            ver = v.get("verification") or {}
            row["named_values"] = [{"phase": x.get("phase"), "key": x.get("yaml_key"), "required": x.get("required"),
                                    "estimate": x.get("estimate"), "unit": x.get("unit"),
                                    "verified": x.get("verified")} for x in v.get("limits", [])]
            row["verified_at"] = (f"{ver.get('mesh')} (solves)" if ver.get("solves") else
                                  f"{ver.get('mesh')} (converges; re-simulation above tolerance)" if ver.get("converges")
                                  else "coarse only (lower bound)" if (ver.get("coarse") or {}).get("solves")
                                  else "no") if ver else None
            print(f"[bench_infeasible] {name}: exit {r['exit']}, {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU, "
                  f"load {r['load_1min'][0]:.1f}-{r['load_1min'][1]:.1f}, cut {row['wall_cut']}, "
                  f"first solve {'stopped by the clock at %.1f s' % row['first_solve']['elapsed_s'] if row['first_solve'] else '-'}, "
                  f"{'RIGHT' if v['right'] else 'WRONG'}: {v['verdict'][:400]}"
                  + (f"; values {'RIGHT' if row['values']['right'] else 'WRONG'}: {row['values']}"
                     if "values" in row else ""), flush=True)
    res = {"command": "python3 benchmarks/bench_infeasible.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "nproc": os.cpu_count(), "load_1min": os.getloadavg()[0],
           "wall_target": os.environ.get("TJFF_OCP_DIAGNOSIS_WALL_S", "default"), "rows": rows}
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=1, default=float))
    print("\n| case | kind | exit | wall [s] | CPU [s] | load | cut | right | named (value) | verified at | verdict |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        named = "; ".join(f"{x['phase']}.{x['key']} {x['required']:.3g} {x['unit']}" for x in row["named_values"])
        print(f"| {row['case']} | {row['kind']} | {row['exit']} | {row['wall_s']:.1f} | {row['cpu_s']:.1f} | "
              f"{row['load_1min'][0]:.0f}-{row['load_1min'][1]:.0f} | {','.join(row['wall_cut'] or []) or '-'} | "
              f"{'yes' if row['right'] else 'NO'} | {named} | {row['verified_at']} | {row['verdict'][:160]} |")
    return 0 if all(r["right"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
