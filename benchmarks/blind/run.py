"""Blind evaluation of ``tjff-ocp identify`` on records from an independent truth (issue 12, item 6).

Each case draws an effect (or none), its magnitude, an excitation family (multisine, random steps,
pilot-like doublets) and a sensor set (full state or IMU + depth) from a fixed seed. The truth
simulator (:mod:`benchmarks.blind.truth`) makes a record for ``identify`` and a second, unseen one
(another excitation seed). ``tjff-ocp identify`` runs as a user would run it, through the command
line; its verdict is classified (:func:`benchmarks.blind.score.classify`), and the held-out error of
the nominal and of the augmented vehicle file is measured independently on the unseen record
(:func:`benchmarks.blind.score.kstep_error`).

Run::

    python3 -m benchmarks.blind.run --cases 24 --seed 7 --out out/blind            # full (slow)
    python3 -m benchmarks.blind.run --cases 4 --duration 20 --out out/blind_small  # smoke
    python3 -m benchmarks.blind.run --cases 12 --duration 60 --out out/blind_screen -- --screen-static
    python3 -m benchmarks.blind.run --out-of-library 8 --seed 4 --sensors imu_depth --out out/ool_imu
    python3 -m benchmarks.blind.run --combine out/b15f/cases.csv out/b15i/cases.csv --out out/fresh  # several runs
                                         # every drawn case on one sensor set
                                         # arguments after ``--`` are passed to every identify

Writes ``cases.csv`` (one row per case, as it finishes), ``confusion.json`` and ``confusion.md``.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .score import OUT_OF_LIBRARY, RIGHT_CLASSES, VERDICT_CLASSES, Verdict, classify, kstep_error
from .truth import Effect, TruthConfig, simulate_record

#: The effect draws: name -> function(rng) -> Effect (magnitudes randomized over physical ranges).
DRAWS = {
    "none": None,
    "tether": lambda r: Effect("tether", {"k": r.uniform(0.6, 2.0), "c": r.uniform(0.2, 1.0), "dx": r.choice([-1.0, 1.0])},
                               in_library=False),
    "damaged_prop": lambda r: Effect("damaged_prop", {"rotor": float(r.integers(1, 5)), "eta": r.uniform(0.65, 0.85)}),
    "payload": lambda r: Effect("payload", {"m": r.uniform(0.08, 0.2), "dz": r.uniform(0.02, 0.04)}),
    "rotor_lag": lambda r: Effect("rotor_lag", {"tau": r.uniform(0.06, 0.2)}),
    "servo_lag": lambda r: Effect("servo_lag", {"tau": r.uniform(0.04, 0.12)}),
    "current": lambda r: Effect("current", {"V": r.uniform(0.08, 0.2), "chi": r.uniform(-np.pi, np.pi)}),
    "cg_shift": lambda r: Effect("cg_shift", {"dx": r.uniform(1.5, 3.5) * r.choice([-1, 1]) * 1e-3,
                                              "dy": r.uniform(1.5, 3.5) * r.choice([-1, 1]) * 1e-3}),
    "buoyancy": lambda r: Effect("buoyancy", {"dV": r.uniform(0.006, 0.02) * r.choice([-1, 1]) * 1.67e-3}),
    "drift_force": lambda r: Effect("drift_force", {"F1": r.uniform(0.3, 0.8), "dir": r.uniform(-np.pi, np.pi)},
                                    in_library=False),
}
#: More out-of-library forms (``--out-of-library N``; kept out of :data:`DRAWS` so that the draws of
#: :func:`draw_cases` for a seed stay what they were).
EXTRA_DRAWS = {
    "tether": DRAWS["tether"],
    "drift_force": DRAWS["drift_force"],
    "hull_compression": lambda r: Effect("hull_compression", {"kappa": r.uniform(0.04, 0.1)}, in_library=False),
    "yaw_cable": lambda r: Effect("yaw_cable", {"k": r.uniform(0.05, 0.2), "psi0": r.uniform(-0.3, 0.3)},
                                  in_library=False),
}
#: Combined cases (pairs of the draws above).
COMBOS = (("rotor_lag", "cg_shift"), ("current", "servo_lag"))
EXCITATIONS = ("multisine", "steps", "doublets")
SENSORS = ("full_state", "imu_depth")


def draw_cases(n: int, seed: int) -> list[dict]:
    """``n`` randomized cases; every effect, and the negative control, appear in turn."""
    rng = np.random.default_rng(seed)
    kinds = list(DRAWS) + [c for c in COMBOS]
    cases = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        names = kind if isinstance(kind, tuple) else (() if kind == "none" else (kind,))
        effects = tuple(DRAWS[k](rng) for k in names)
        cases.append({"id": i, "effects": effects, "excitation": EXCITATIONS[int(rng.integers(3))],
                      "excitation_unseen": EXCITATIONS[int(rng.integers(3))],
                      "sensors": SENSORS[int(rng.integers(2))], "amplitude": float(rng.uniform(0.7, 1.2)),
                      "depth": float(rng.uniform(0.8, 1.6)), "seed": int(rng.integers(1 << 30))})
    return cases


def draw_negative(n: int, seed: int) -> list[dict]:
    """``n`` negative-control cases (no effect) for the false-alarm rate: the excitation family and the
    sensor set cycle through all six pairs (so that every family meets both sensor sets once in six), the
    amplitude, depth and the record's own seed are random from ``seed``. Ids are ``1000 + i``, so that
    their case directories never collide with :func:`draw_cases`' ones."""
    rng = np.random.default_rng([seed, 104729])
    cases = []
    for i in range(n):
        cases.append({"id": 1000 + i, "effects": (), "excitation": EXCITATIONS[i % 3], "excitation_unseen": None,
                      "sensors": SENSORS[(i // 3) % 2], "amplitude": float(rng.uniform(0.7, 1.2)),
                      "depth": float(rng.uniform(0.8, 1.6)), "seed": int(rng.integers(1 << 30)),
                      "negative_control": True})
    return cases


def draw_out_of_library(n: int, seed: int) -> list[dict]:
    """``n`` cases of out-of-library effects (:data:`EXTRA_DRAWS` in turn, full state and IMU + depth in turn
    per kind, random excitation family and magnitudes); ids ``2000 + i``."""
    rng = np.random.default_rng([seed, 7919])
    kinds = list(EXTRA_DRAWS)
    cases = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        cases.append({"id": 2000 + i, "effects": (EXTRA_DRAWS[kind](rng),), "excitation": EXCITATIONS[int(rng.integers(3))],
                      "excitation_unseen": EXCITATIONS[int(rng.integers(3))],
                      "sensors": SENSORS[(i // len(kinds)) % 2], "amplitude": float(rng.uniform(0.7, 1.2)),
                      "depth": float(rng.uniform(0.8, 1.6)), "seed": int(rng.integers(1 << 30))})
    return cases


def with_sensors(cases: list[dict], sensors: str) -> list[dict]:
    """The same cases (effects, magnitudes, excitations, record seeds) on one sensor set (``--sensors``)."""
    if sensors not in SENSORS:
        raise ValueError(f"sensors: expected one of {', '.join(SENSORS)}, got {sensors!r}")
    return [{**c, "sensors": sensors} for c in cases]


def _describe(effects: tuple[Effect, ...]) -> str:
    return " + ".join(f"{e.name}(" + ", ".join(f"{k}={v:.4g}" for k, v in e.values.items()) + ")" for e in effects) or "none"


def case_records(case: dict, out: Path, duration: float, rate: float, reuse: bool = False):
    """The two truth records of one case (identify's and the unseen one), cached in ``out``'s case
    directory (``records.pkl``) and, with ``reuse``, loaded from there if made for the same case."""
    d = out / f"case_{case['id']:03d}"
    d.mkdir(parents=True, exist_ok=True)
    common = dict(effects=case["effects"], duration=duration, rate=rate, sensors=case["sensors"],
                  amplitude=case["amplitude"], depth=case["depth"])
    cache = d / "records.pkl"
    key = repr((case, duration, rate))
    rec = unseen = None
    if reuse and cache.exists():
        with open(cache, "rb") as fh:
            got = pickle.load(fh)
        if got[0] == key:
            rec, unseen = got[1], got[2]
    if rec is None:
        rec = simulate_record(TruthConfig(excitation=case["excitation"], seed=case["seed"], **common))
        # a negative control needs no unseen record (there is no effect whose explanation to score)
        unseen = None if case.get("negative_control") else \
            simulate_record(TruthConfig(excitation=case["excitation_unseen"], seed=case["seed"] + 1, **common))
        with open(cache, "wb") as fh:
            pickle.dump((key, rec, unseen), fh)
    return d, rec, unseen


def _run_identify(d: Path, timeout: float, extra_args: list[str]) -> tuple[int, str, float]:
    """``tjff-ocp identify`` on the case's ``train.csv`` through the command line: (exit code, last
    stderr line, CPU time [s] of the command, user + system); its stderr goes to ``identify.log``."""
    env = {**os.environ, "MPLBACKEND": "Agg"}
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)

    def cpu() -> float:
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime - ru0.ru_utime - ru0.ru_stime
    # its own process group: at the timeout the whole group goes (identify forks workers for independent fits,
    # which would otherwise live on as orphans)
    proc = subprocess.Popen([sys.executable, "-m", "tjff_ocp.cli", "identify", str(d / "train.csv"), "--out",
                             str(d / "ident"), "--force", *extra_args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
        (d / "identify.log").write_text(err)
        return proc.returncode, (err.strip().splitlines() or [""])[-1], cpu()
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        # keep what it printed up to the timeout (where it spent the time)
        (d / "identify.log").write_text((err or "") + f"\n[benchmarks.blind.run: killed at the timeout, {timeout:.0f} s]\n")
        return -9, f"timeout after {timeout:.0f} s", float("nan")


def run_case(case: dict, out: Path, duration: float, rate: float, timeout: float, extra_args: list[str],
             reuse: bool = False, keep_ident: bool = False) -> dict:
    """Make the two records of one case (or, with ``reuse``, load them from an earlier run of the same
    case in ``out``), run identify (or, with ``keep_ident``, score the run already there), classify,
    score the held-out error."""
    d, rec, unseen = case_records(case, out, duration, rate, reuse)
    rec.write_csv(d / "train.csv")
    rep_path = d / "ident" / "report.json"
    t0 = time.time()
    run_path = d / "identify_run.json"
    if keep_ident and rep_path.exists():
        rep = json.loads(rep_path.read_text())
        code = 1 if rep.get("verdict") == "fit_failed" else (0 if rep.get("final", True) else 3)
        err_tail, wall = "identify run kept from an earlier call", float(rep.get("wall_time_s", float("nan")))
        cpu_s = float("nan")
        if run_path.exists():
            kept = json.loads(run_path.read_text())
            code, wall, cpu_s = kept["exit_code"], kept["wall_s"], kept["cpu_s"]
    else:
        if rep_path.exists():
            rep_path.unlink()       # a report of an earlier run must not be scored for this one
        code, err_tail, cpu_s = _run_identify(d, timeout, extra_args)
        wall = time.time() - t0
        run_path.write_text(json.dumps({"exit_code": code, "wall_s": wall, "cpu_s": cpu_s, "args": extra_args}))
    verdict, names, descs, unobs = "none", (), (), ()
    if rep_path.exists():
        rep = json.loads(rep_path.read_text())
        verdict = rep.get("verdict", "none")
        acc = rep.get("accepted_effects", [])
        names = tuple(a.get("name", "") for a in acc)
        descs = tuple(str(a.get("description", "")) + " " + str(a.get("title", "")) + " " + str(a.get("equation", ""))
                      for a in acc)
        unobs = tuple(o.get("name", "") for o in rep.get("not_observable", []))
    v = Verdict(code, verdict, names, descs, unobs)
    cls = classify(tuple(e.name for e in case["effects"]), v)
    row = {"id": case["id"], "truth": _describe(case["effects"]),
           "truth_kind": "+".join(e.name for e in case["effects"]) or "none",
           "out_of_library": any(e.name in OUT_OF_LIBRARY for e in case["effects"]),
           "excitation": case["excitation"], "sensors": case["sensors"], "exit_code": code, "verdict": verdict,
           "accepted": ";".join(names), "not_observable": ";".join(unobs), "class": cls, "identify_wall_s": round(wall, 1),
           "identify_cpu_s": round(cpu_s, 1), "stderr_last": err_tail}
    if unseen is None:       # a negative control: only the verdict counts
        row.update(kstep_nominal=float("nan"), kstep_augmented=float("nan"), error_ratio=float("nan"),
                   reason=str(rep.get("reason", "")) if rep_path.exists() else "")
        return row
    # independent held-out error on the unseen record: nominal vs the written vehicle file
    row["kstep_nominal"] = kstep_error(None, unseen)
    aug = d / "ident" / "vehicle_augmented.yaml"
    if aug.exists() and verdict == "effect_found":
        try:
            row["kstep_augmented"] = kstep_error(aug, unseen)
        except Exception as exc:  # the written file must load: if it does not, that is a finding
            row["kstep_augmented"] = float("nan")
            row["stderr_last"] = f"augmented vehicle file unusable: {exc}"
        row["error_ratio"] = row["kstep_nominal"] / row["kstep_augmented"]
    else:
        row["kstep_augmented"] = float("nan")
        row["error_ratio"] = float("nan")
    return row


def write_cases_csv(rows: list[dict], path: Path) -> None:
    """One row per case (strings quoted, numbers and booleans bare), as each case finishes."""
    import csv

    keys = list(rows[0])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, quoting=csv.QUOTE_MINIMAL)
        w.writerow(keys)
        for r in rows:
            w.writerow([r.get(k) for k in keys])


def read_cases_csv(path: Path) -> list[dict]:
    """The rows of a ``cases.csv`` written by :func:`main` (strings JSON-quoted, numbers and booleans bare)."""
    import csv

    def val(v: str):
        if v in ("True", "False"):
            return v == "True"
        for kind in (int, float):
            try:
                return kind(v)
            except ValueError:
                pass
        return v
    with open(path) as fh:
        return [{k: val(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def summarize(rows: list[dict]) -> dict:
    """Confusion matrix (truth kind x verdict class) and the headline rates."""
    kinds = sorted({r["truth_kind"] for r in rows})
    matrix = {k: {c: sum(1 for r in rows if r["truth_kind"] == k and r["class"] == c) for c in VERDICT_CLASSES}
              for k in kinds}
    n = len(rows)
    neg = [r for r in rows if r["truth_kind"] == "none"]
    ool = [r for r in rows if r["out_of_library"]]
    present = [r for r in rows if r["truth_kind"] != "none" and r["class"] == "right" and np.isfinite(r["error_ratio"])]
    cpu = [r["identify_cpu_s"] for r in rows if np.isfinite(r.get("identify_cpu_s", float("nan")))]
    return {
        "cases": n,
        "right_rate": sum(r["class"] in RIGHT_CLASSES for r in rows) / max(n, 1),
        "right_rate_strict": sum(r["class"] == "right" for r in rows) / max(n, 1),
        "error_ratio_below_2_where_effect_found": sum(1 for r in rows if r["truth_kind"] != "none"
                                                     and np.isfinite(r["error_ratio"]) and r["error_ratio"] < 2.0),
        "negative_control_right_rate": (sum(r["class"] == "right" for r in neg) / len(neg)) if neg else None,
        "out_of_library_confident_wrong": sum(r["class"] == "wrong_confident" for r in ool),
        "wrong_confident_total": sum(r["class"] == "wrong_confident" for r in rows),
        "error_ratio_min_where_right": min((r["error_ratio"] for r in present), default=None),
        "error_ratio_median_where_right": float(np.median([r["error_ratio"] for r in present])) if present else None,
        "identify_wall_s_max": max((r["identify_wall_s"] for r in rows), default=None),
        "identify_wall_s_median": float(np.median([r["identify_wall_s"] for r in rows])) if rows else None,
        "identify_cpu_s_max": max(cpu) if cpu else None,
        "identify_cpu_s_median": float(np.median(cpu)) if cpu else None,
        "matrix": matrix,
    }


def clopper_pearson(k: int, n: int, conf: float = 0.95) -> tuple[float, float]:
    """One-sided exact (Clopper-Pearson) bounds of a binomial rate from ``k`` successes in ``n`` trials.

    Returns
    -------
    (lower, upper) : the rate is above ``lower`` with confidence ``conf`` and, separately, below ``upper``
        with confidence ``conf`` (0 and 1 at the ends: ``k = 0`` has no lower bound, ``k = n`` no upper one).
    """
    from scipy.stats import beta

    if n <= 0:
        return float("nan"), float("nan")
    lower = 0.0 if k <= 0 else float(beta.ppf(1.0 - conf, k, n - k + 1))
    upper = 1.0 if k >= n else float(beta.ppf(conf, k + 1, n - k))
    return lower, upper


def combine(sources: list[tuple[str, list[dict]]]) -> dict:
    """The confusion matrix and headline rates over several runs' ``cases.csv`` (e.g. fresh seeds on both
    sensor sets), each with its one-sided 95 % Clopper-Pearson bound.

    Parameters
    ----------
    sources : (label, rows) per run; each row is tagged with its label as ``source``

    Returns
    -------
    :func:`summarize` of all rows, plus ``sources``, ``right`` / ``right_lower_95`` (runs with a verdict in
    :data:`RIGHT_CLASSES`), ``negative_control_right`` / ``..._lower_95``, ``wrong_confident_upper_95``
    (rate of confident wrong names, upper bound), the same per sensor set (``by_sensors``), and
    ``error_ratio_below_2``: the cases with an accepted effect whose augmented file is less than 2 x better
    than nominal on the unseen run.
    """
    rows = [dict(r, source=label) for label, rs in sources for r in rs]
    s = summarize(rows)
    s["sources"] = [label for label, _ in sources]

    def rates(rs: list[dict]) -> dict:
        n, k = len(rs), sum(r["class"] in RIGHT_CLASSES for r in rs)
        wrong = sum(r["class"] == "wrong_confident" for r in rs)
        neg = [r for r in rs if r["truth_kind"] == "none"]
        kn = sum(r["class"] == "right" for r in neg)
        return {"runs": n, "right": k, "right_lower_95": clopper_pearson(k, n)[0],
                "wrong_confident": wrong, "wrong_confident_upper_95": clopper_pearson(wrong, n)[1],
                "negative_control_runs": len(neg), "negative_control_right": kn,
                "negative_control_right_lower_95": clopper_pearson(kn, len(neg))[0]}

    s.update(rates(rows))
    s["by_sensors"] = {sens: rates([r for r in rows if r["sensors"] == sens])
                       for sens in sorted({r["sensors"] for r in rows})}
    s["error_ratio_below_2"] = [f"{r['source']} case {r['id']}" for r in rows if r["truth_kind"] != "none"
                                and np.isfinite(r["error_ratio"]) and r["error_ratio"] < 2.0]
    return s


def _combined_markdown(s: dict, rows: list[dict]) -> str:
    cls = VERDICT_CLASSES
    lines = ["Runs: " + ", ".join(s["sources"]), "",
             "| truth | " + " | ".join(cls) + " |", "|---|" + "---|" * len(cls)]
    for k, v in s["matrix"].items():
        lines.append(f"| {k} | " + " | ".join(str(v[c]) for c in cls) + " |")
    tot = {c: sum(v[c] for v in s["matrix"].values()) for c in cls}
    lines.append(f"| all {s['runs']} | " + " | ".join(str(tot[c]) for c in cls) + " |")
    lines.append("")
    for label, r in [("all", s)] + list(s["by_sensors"].items()):
        lines.append(f"- {label}: right {r['right']} of {r['runs']} ({r['right'] / max(r['runs'], 1):.1%}; above "
                     f"{r['right_lower_95']:.1%} at one-sided 95 %), confident wrong {r['wrong_confident']} (rate below "
                     f"{r['wrong_confident_upper_95']:.1%}), negative control {r['negative_control_right']} of "
                     f"{r['negative_control_runs']} (above {r['negative_control_right_lower_95']:.1%})")
    ratios = sorted(r["error_ratio"] for r in rows if r["truth_kind"] != "none" and np.isfinite(r["error_ratio"]))
    if ratios:
        lines.append(f"- error ratio (nominal / augmented, unseen run) wherever an effect was accepted: {len(ratios)} "
                     f"runs, min {ratios[0]:.3g}, median {float(np.median(ratios)):.3g}, max {ratios[-1]:.3g}; "
                     f"below 2: {', '.join(s['error_ratio_below_2']) or 'none'}")
    lines += ["", "| run | id | truth | sensors | verdict | accepted | class | ratio | CPU s |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        acc = str(r["accepted"])
        acc = acc if len(acc) <= 60 else acc[:57] + "..."
        lines.append(f"| {r['source']} | {r['id']} | {r['truth']} | {r['sensors']} | {r['verdict']} | {acc} | "
                     f"{r['class']} | {r['error_ratio']:.3g} | {r.get('identify_cpu_s', '')} |")
    return "\n".join(lines) + "\n"


def _markdown(summary: dict, rows: list[dict]) -> str:
    cls = VERDICT_CLASSES
    lines = ["| truth | " + " | ".join(cls) + " |", "|---|" + "---|" * len(cls)]
    for k, v in summary["matrix"].items():
        lines.append(f"| {k} | " + " | ".join(str(v[c]) for c in cls) + " |")
    lines += ["", f"right verdict {summary['right_rate']:.0%} of {summary['cases']} (strictly named or no effect: "
                  f"{summary['right_rate_strict']:.0%}; the rest of the right ones: an effect the sensors cannot see, "
                  f"stated as not observable); negative control right "
                  f"{summary['negative_control_right_rate']}; confident wrong on out-of-library effects "
                  f"{summary['out_of_library_confident_wrong']}; error ratio (nominal / augmented, unseen run) "
                  f"min {summary['error_ratio_min_where_right']}, median {summary['error_ratio_median_where_right']}; "
                  f"identify wall time median {summary['identify_wall_s_median']} s, max {summary['identify_wall_s_max']} s "
                  f"(CPU median {summary['identify_cpu_s_median']} s, max {summary['identify_cpu_s_max']} s)",
              "", "| id | truth | excitation | sensors | verdict | accepted | not observable | class | ratio | wall s | CPU s |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['id']} | {r['truth']} | {r['excitation']} | {r['sensors']} | {r['verdict']} | "
                     f"{r['accepted']} | {r.get('not_observable', '')} | {r['class']} | {r['error_ratio']:.2f} | "
                     f"{r['identify_wall_s']} | {r.get('identify_cpu_s', float('nan'))} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=24,
                    help="number of cases drawn (default 24): the effects of DRAWS and the two combinations in turn, "
                         "the negative control first, each with its own magnitude, excitation and sensor set")
    ap.add_argument("--seed", type=int, default=7,
                    help="seed of the draws (default 7); the same seed and --cases give the same cases, so take a "
                         "seed not used before for a blind run")
    ap.add_argument("--duration", type=float, default=60.0, help="record length [s]")
    ap.add_argument("--rate", type=float, default=100.0, help="log rate [Hz]")
    ap.add_argument("--timeout", type=float, default=600.0, help="per identify run [s]")
    ap.add_argument("--only", default="", help="comma-separated truth kinds to keep (e.g. none,tether)")
    ap.add_argument("--ids", default="", help="comma-separated case ids to keep (e.g. 2,3; ids as drawn for --cases)")
    ap.add_argument("--reuse-records", action="store_true",
                    help="reuse the truth records of an earlier run of the same case in --out (records.pkl)")
    ap.add_argument("--keep-ident", action="store_true",
                    help="score an identify run already in --out for the case instead of running it again")
    ap.add_argument("--negative-control", type=int, default=0, metavar="N",
                    help="instead of --cases: N no-effect records (excitation families x sensor sets in turn, "
                         "other draws from --seed) for the false-alarm rate")
    ap.add_argument("--out-of-library", type=int, default=0, metavar="N",
                    help="instead of --cases: N cases of out-of-library effects (tether, drift force, hull compressed "
                         "with depth, twisting cable) in turn")
    ap.add_argument("--triples", type=int, default=0, metavar="N",
                    help="instead of --cases: N three-effect cases (benchmarks/blind/triples.py; ids 3000 + i)")
    ap.add_argument("--sensors", choices=SENSORS, default=None,
                    help="every drawn case on this sensor set (the other draws, magnitudes and seeds unchanged; "
                         "the case directories are the same, so use another --out)")
    ap.add_argument("--summarize", action="store_true",
                    help="only write confusion.json / confusion.md from the cases.csv already in --out (a run stopped "
                         "part way)")
    ap.add_argument("--combine", nargs="+", default=[], metavar="CASES_CSV",
                    help="only write confusion.json / confusion.md in --out over the cases.csv of several runs (e.g. "
                         "fresh seeds on both sensor sets), with one-sided 95 %% Clopper-Pearson bounds; each run is "
                         "labelled by its folder's name")
    ap.add_argument("--out", required=True)
    ap.add_argument("identify_args", nargs="*", help="extra arguments passed to identify (after --)")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.combine:
        sources = [(Path(p).parent.name if Path(p).name == "cases.csv" else Path(p).stem, read_cases_csv(Path(p)))
                   for p in a.combine]
        summary = combine(sources)
        rows = [dict(r, source=label) for label, rs in sources for r in rs]
        (out / "confusion.json").write_text(json.dumps({"summary": summary, "cases": rows}, indent=1, default=str))
        (out / "confusion.md").write_text(_combined_markdown(summary, rows))
        print(_combined_markdown(summary, rows))
        return 0
    if a.summarize:
        rows = read_cases_csv(out / "cases.csv")
        summary = summarize(rows)
        summary.update(seed=a.seed, duration_s=a.duration, identify_args=list(a.identify_args), partial_run=True)
        (out / "confusion.json").write_text(json.dumps({"summary": summary, "cases": rows}, indent=1, default=str))
        (out / "confusion.md").write_text(_markdown(summary, rows))
        print(_markdown(summary, rows))
        return 0
    cases = draw_negative(a.negative_control, a.seed) if a.negative_control else \
        draw_out_of_library(a.out_of_library, a.seed) if a.out_of_library else draw_cases(a.cases, a.seed)
    if a.triples:
        from .triples import draw_triples
        cases = draw_triples(a.triples, a.seed)
    if a.sensors:
        cases = with_sensors(cases, a.sensors)
    if a.only:
        keep = set(a.only.split(","))
        cases = [c for c in cases if ("+".join(e.name for e in c["effects"]) or "none") in keep]
    if a.ids:
        ids = {int(i) for i in a.ids.split(",")}
        cases = [c for c in cases if c["id"] in ids]
    rows = []
    for c in cases:
        print(f"[{len(rows) + 1}/{len(cases)}] case {c['id']}: {_describe(c['effects'])}, {c['excitation']}, "
              f"{c['sensors']}", file=sys.stderr, flush=True)
        row = run_case(c, out, a.duration, a.rate, a.timeout, a.identify_args, reuse=a.reuse_records, keep_ident=a.keep_ident)
        rows.append(row)
        print(f"    -> {row['verdict']} [{row['accepted']}] = {row['class']}, ratio {row['error_ratio']:.2f}, "
              f"{row['identify_wall_s']} s" + (f": {row['reason']}" if row.get("reason") and row["class"] != "right" else ""),
              file=sys.stderr, flush=True)
        write_cases_csv(rows, out / "cases.csv")
    summary = summarize(rows)
    summary["identify_args"] = list(a.identify_args)
    summary["seed"], summary["duration_s"] = a.seed, a.duration
    summary["sensors_forced"] = a.sensors
    try:
        summary["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                           cwd=Path(__file__).resolve().parent).stdout.strip()
    except OSError:
        summary["commit"] = ""
    (out / "confusion.json").write_text(json.dumps({"summary": summary, "cases": rows}, indent=1, default=str))
    (out / "confusion.md").write_text(_markdown(summary, rows))
    print(_markdown(summary, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
