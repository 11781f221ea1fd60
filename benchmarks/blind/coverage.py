"""Interval calibration over repeated records of the independent truth (issue 12, item 2).

Do the reported 95 % intervals cover the truth in about 95 % of repeated records? Each record is made by
the blind evaluation's truth simulator (:mod:`benchmarks.blind.truth`, not :mod:`tjff_ocp.ident.synth`)
with one effect of a fixed magnitude and its own excitation and noise seed (the excitation family cycles
through multisine, random steps and doublets). Each record is read and decimated as ``tjff-ocp identify``
does (:func:`tjff_ocp.ident.cli._prepare`), fitted with the effect's library candidate and the default base
parameters by the loop's own refit (``pipeline._refit``), cross-validated over the loop's folds and given
the loop's reported intervals (:func:`tjff_ocp.ident.crossval.calibrated_intervals`, what ``identify``
writes for an accepted effect). The ranking and acceptance are not part of it (the blind run measures
those).

Coverage is counted for *every* free parameter: the effect's (truth: its injected value) and the base
parameters' (truth: the nominal vehicle file, which the truth simulator integrates unchanged). The model-based
(Gauss-Newton / HAC) and the fold intervals are counted separately too, so that a miscalibration shows
where it comes from.

Run::

    python3 -m benchmarks.blind.coverage --effect rotor_lag --records 20 --duration 30 --out out/cov_lag
    python3 -m benchmarks.blind.coverage --effect buoyancy --records 20 --sensors imu_depth --out out/cov_b
    python3 -m benchmarks.blind.coverage --summarize --out out/cov_lag      # a run stopped part way

Writes ``records.csv`` (one row per record and parameter, as each record finishes), ``coverage.json`` and
``coverage.md``.
"""
from __future__ import annotations

import argparse
import csv
import json
import resource
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .truth import Effect, TruthConfig, simulate_record

__all__ = ["CASES", "CoverageCase", "record_intervals", "summarize", "main"]


@dataclass(frozen=True)
class CoverageCase:
    """One single-effect case: the truth's effect, the library candidate that describes it, and the true
    value of each of the candidate's parameters as a function of the nominal vehicle."""

    effect: Effect
    candidate: str
    params: tuple[str, ...]

    def truth(self, nominal) -> dict[str, float]:
        """True values of the candidate's parameters (SI)."""
        v = self.effect.values
        if self.candidate == "rotor_lag":
            return {"tau_rotor": v["tau"]}
        if self.candidate == "cg_offset":
            return {"x_G": float(nominal.r_g[0]) + v["dx"], "y_G": float(nominal.r_g[1]) + v["dy"]}
        if self.candidate == "buoyancy":
            return {"V": float(nominal.volume) + v["dV"]}
        raise ValueError(self.candidate)


#: The single-effect cases (magnitudes inside the blind draws' ranges of :data:`benchmarks.blind.run.DRAWS`).
CASES = {
    "rotor_lag": CoverageCase(Effect("rotor_lag", {"tau": 0.12}), "rotor_lag", ("tau_rotor",)),
    "cg_shift": CoverageCase(Effect("cg_shift", {"dx": 2.5e-3, "dy": -2.0e-3}), "cg_offset", ("x_G", "y_G")),
    "buoyancy": CoverageCase(Effect("buoyancy", {"dV": 0.012 * 1.67e-3}), "buoyancy", ("V",)),
}
EXCITATIONS = ("multisine", "steps", "doublets")


def _cpu() -> float:
    """CPU time [s] of this process and its reaped children (the folds' refits run in forked workers)."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                resource.getrusage(resource.RUSAGE_CHILDREN)))


def record_intervals(case: CoverageCase, i: int, duration: float = 30.0, sensors: str = "full_state",
                     seed0: int = 7000, fit_rate: float = 25.0, folds: int | None = None) -> list[dict]:
    """Record ``i`` of a coverage run: one row per free parameter (truth, estimate, the reported interval, the
    model-based and the fold standard errors, which was wider, whether each interval covers the truth)."""
    from tjff_ocp.ident import crossval
    from tjff_ocp.ident.cli import _prepare
    from tjff_ocp.ident.data import dataset_from_columns
    from tjff_ocp.ident.pipeline import IdentOptions, _refit, split_segments
    from tjff_ocp.params import load_vehicle

    P = load_vehicle()
    opts = IdentOptions() if folds is None else IdentOptions(folds=folds)
    cfg = TruthConfig(effects=(case.effect,), duration=duration, rate=100.0, sensors=sensors,
                      excitation=EXCITATIONS[i % 3], seed=seed0 + 17 * i)
    t0 = _cpu()
    ds, sig = _prepare(dataset_from_columns(simulate_record(cfg).columns), fit_rate)
    t_sim = _cpu() - t0
    train, hold = split_segments(ds.n, opts.holdout)
    m, f = _refit(P, [(case.candidate, case.params)], opts.free, None, None, ds, train, sig, False, "fit")
    mse = crossval.heldout_mse(m, ds, f.p, hold[0], sig)
    cv = crossval.cross_validate(m, ds, f, crossval.make_folds(ds.n, train, hold, opts.folds), sig, mse)
    ci = crossval.calibrated_intervals(f, cv)
    cpu = _cpu() - t0
    truth = {n: float(m.p_nominal[m.param_names.index(n)]) for n in f.free}
    truth.update(case.truth(P))
    rows = []
    for k, n in enumerate(f.free):
        v, est = truth[n], float(f.estimate[k])
        lo, hi = float(ci["low"][k]), float(ci["high"][k])
        se_m, se_f = float(ci["se_model"][k]), float(ci["se_fold"][k])
        rows.append({"record": i, "excitation": cfg.excitation, "seed": cfg.seed, "fit_status": f.status,
                     "param": n, "effect_param": n in case.params, "truth": v, "estimate": est, "low": lo, "high": hi,
                     "source": str(ci["source"][k]), "se_model": se_m, "se_fold": se_f, "dof": int(ci["dof"]),
                     "covers": bool(lo <= v <= hi),
                     "covers_model": bool(abs(est - v) <= ci["z"] * se_m),
                     "covers_folds": bool(ci["dof"] > 0 and abs(est - v) <= ci["t"] * se_f),
                     "z_model": (est - v) / se_m if se_m > 0 else float("nan"),
                     "rel_half_width": float(ci["half_width"][k]) / abs(v) if v else float("nan"),
                     "cpu_s": round(cpu, 1), "truth_sim_cpu_s": round(t_sim, 1)})
    return rows


def effect_truth(effects, nominal) -> dict[str, float]:
    """The true values of the library parameters that describe the truth's effects exactly (no entry for an
    effect whose truth form the library only approximates: a point-mass payload, a slowly varying current, an
    out-of-library effect), and of the base parameters (the nominal vehicle file, which the truth integrates)."""
    out = {}
    for e in effects:
        v = e.values
        if e.name == "rotor_lag":
            out["tau_rotor"] = v["tau"]
        elif e.name == "servo_lag":
            out["tau_servo"], out["k_servo"] = v["tau"], 1.0 / 2.0     # the truth's servo is clipped at 2 rad/s
        elif e.name == "cg_shift":
            out["x_G"], out["y_G"] = float(nominal.r_g[0]) + v["dx"], float(nominal.r_g[1]) + v["dy"]
        elif e.name == "buoyancy":
            out["V"] = float(nominal.volume) + v["dV"]
        elif e.name == "damaged_prop":
            out.update({f"eta_{j}": (v["eta"] if j == int(v["rotor"]) else 1.0) for j in range(1, 5)})
    return out


def blind_report_coverage(run_dir: Path, seed: int, n_cases: int, kind: str = "cases") -> list[dict]:
    """Coverage of the intervals ``identify`` reported in a blind run (``benchmarks.blind.run``'s ``--out``): for
    every case whose verdict is ``effect_found`` or ``no_effect_needed``, every reported parameter whose truth is
    known exactly (:func:`effect_truth`; base parameters: nominal, unless an accepted effect describes the truth
    only approximately)."""
    from tjff_ocp.model import build_model
    from tjff_ocp.params import load_vehicle

    from .run import draw_cases, draw_out_of_library

    P = load_vehicle()
    m0 = build_model(P)
    base = dict(zip(m0.param_names, map(float, m0.p_nominal)))
    cases = draw_out_of_library(n_cases, seed) if kind == "out_of_library" else draw_cases(n_cases, seed)
    rows = []
    for c in cases:
        rp = Path(run_dir) / f"case_{c['id']:03d}" / "ident" / "report.json"
        if not rp.exists():
            continue
        rep = json.loads(rp.read_text())
        if rep.get("verdict") not in ("effect_found", "no_effect_needed"):
            continue
        exact = {e.name for e in c["effects"]} <= {"rotor_lag", "servo_lag", "cg_shift", "buoyancy", "damaged_prop"}
        truth = {**(base if exact else {}), **effect_truth(c["effects"], P)}
        for n, v in rep.get("intervals", {}).get("parameters", {}).items():
            if n not in truth:
                continue
            lo, hi = v["ci95"]
            rows.append({"case": c["id"], "truth_kind": "+".join(e.name for e in c["effects"]) or "none", "param": n,
                         "truth": truth[n], "estimate": v["estimate"], "low": lo, "high": hi, "source": v["source"],
                         "covers": bool(lo <= truth[n] <= hi),
                         "z_model": (v["estimate"] - truth[n]) / v["se_model"] if v["se_model"] > 0 else float("nan")})
    return rows


def summarize(rows: list[dict], level: float = 0.95) -> dict:
    """Coverage per parameter (reported, model-based, folds), with a two-sided 95 % Clopper-Pearson interval of
    the reported coverage and the probability of a count this low or lower if the coverage were ``level``."""
    from scipy.stats import beta, binom, norm, t as student_t

    zq = float(norm.ppf(0.5 + level / 2))

    def widths(r) -> tuple[float, float]:
        """Half-widths of the model-based and of the fold interval alone [units of the parameter]."""
        se_m, se_f, dof = r.get("se_model", np.nan), r.get("se_fold", np.nan), r.get("dof", 0)
        h_f = float(student_t.ppf(0.5 + level / 2, dof)) * se_f if dof and dof > 0 else np.nan
        return zq * se_m, h_f
    out = {}
    for n in dict.fromkeys(r["param"] for r in rows):
        rs = [r for r in rows if r["param"] == n]
        k, N = sum(r["covers"] for r in rs), len(rs)
        lo = float(beta.ppf(0.025, k, N - k + 1)) if k > 0 else 0.0
        hi = float(beta.ppf(0.975, k + 1, N - k)) if k < N else 1.0
        z = np.array([r["z_model"] for r in rs], float)
        out[n] = {"records": N, "covers": k, "covers_model": sum(r["covers_model"] for r in rs),
                  "covers_folds": sum(r["covers_folds"] for r in rs), "coverage": k / N,
                  "coverage_ci95": [lo, hi], "p_this_low_if_calibrated": float(binom.cdf(k, N, level)),
                  "source_folds": sum(r["source"] == "folds" for r in rs),
                  "effect_param": bool(rs[0]["effect_param"]), "truth": rs[0]["truth"],
                  "median_rel_half_width": float(np.median([r["rel_half_width"] for r in rs])),
                  # how much narrower each interval alone is than the reported (the wider) one, median over records
                  "median_model_over_reported": float(np.nanmedian([widths(r)[0] / np.nanmax(widths(r)) for r in rs]))
                  if all("se_model" in r for r in rs) else None,
                  "median_folds_over_reported": float(np.nanmedian([widths(r)[1] / np.nanmax(widths(r)) for r in rs]))
                  if all("se_fold" in r for r in rs) else None,
                  "rms_z_model": float(np.sqrt(np.mean(z[np.isfinite(z)] ** 2))) if np.isfinite(z).any() else None,
                  "bias_over_se_model": float(np.mean(z[np.isfinite(z)])) if np.isfinite(z).any() else None}
    return out


def _markdown(summary: dict, meta: dict) -> str:
    lines = [f"Coverage of the reported 95 % intervals: {meta['effect']} ({meta['sensors']}, {meta['duration']:g} s at "
             f"100 Hz fitted at {meta['fit_rate']:g} Hz, {meta['records']} records, folds {meta['folds']})", "",
             "| parameter (truth) | reported covers | model-based covers | folds cover | wider was folds | "
             "95 % CI of coverage | P(this low if 95 %) | RMS z (model) | mean z (model) | median half-width | "
             "model / reported width | folds / reported width |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, s in summary.items():
        N = s["records"]
        lines.append(f"| `{n}` ({s['truth']:.6g}){' effect' if s['effect_param'] else ''} | {s['covers']} / {N} | "
                     f"{s['covers_model']} / {N} | {s['covers_folds']} / {N} | {s['source_folds']} | "
                     f"[{s['coverage_ci95'][0]:.2f}, {s['coverage_ci95'][1]:.2f}] | {s['p_this_low_if_calibrated']:.3g} | "
                     f"{s['rms_z_model']:.2f} | {s['bias_over_se_model']:+.2f} | {s['median_rel_half_width']:.3%} | "
                     f"{s['median_model_over_reported']:.2f} | {s['median_folds_over_reported']:.2f} |")
    tot = sum(s["covers"] for s in summary.values())
    n_all = sum(s["records"] for s in summary.values())
    tot_m = sum(s["covers_model"] for s in summary.values())
    tot_f = sum(s["covers_folds"] for s in summary.values())
    lines += ["", f"All parameters together: reported {tot} / {n_all}, model-based alone {tot_m} / {n_all}, folds alone "
                  f"{tot_f} / {n_all} (not independent: the parameters of one record share its noise).",
              "", "RMS z (model): root mean square of (estimate - truth) / se_model over the records (1 if the "
                  "model-based standard error is right); mean z: its bias in the same units; model / reported and "
                  "folds / reported width: the median ratio of each interval's half-width alone to the reported one."]
    return "\n".join(lines) + "\n"


def _write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _read_csv(path: Path) -> list[dict]:
    """Rows of a CSV this module or the runner wrote (numbers and booleans parsed)."""
    from .run import read_cases_csv

    return read_cases_csv(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effect", choices=sorted(CASES), default="rotor_lag")
    ap.add_argument("--records", type=int, default=20)
    ap.add_argument("--duration", type=float, default=30.0, help="record length [s]")
    ap.add_argument("--sensors", choices=("full_state", "imu_depth"), default="full_state")
    ap.add_argument("--seed", type=int, default=7000, help="record i has seed SEED + 17 i")
    ap.add_argument("--fit-rate", type=float, default=25.0)
    ap.add_argument("--folds", type=int, default=None, help="cross-validation folds (default: the loop's)")
    ap.add_argument("--summarize", action="store_true", help="only summarize the records.csv already in --out")
    ap.add_argument("--from-blind", default="", metavar="DIR",
                    help="instead: the coverage of the intervals identify reported in a blind run's --out DIR "
                         "(with --blind-seed, --blind-cases; --out-of-library for such a run)")
    ap.add_argument("--blind-seed", type=int, default=9)
    ap.add_argument("--blind-cases", type=int, default=12)
    ap.add_argument("--out-of-library", action="store_true")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.from_blind:
        rows = blind_report_coverage(Path(a.from_blind), a.blind_seed, a.blind_cases,
                                     "out_of_library" if a.out_of_library else "cases")
        lines = ["| case | truth | parameter | truth value | estimate [95 % interval] | covers | wider was | z (model) |",
                 "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {r['case']} | {r['truth_kind']} | `{r['param']}` | {r['truth']:.6g} | {r['estimate']:.6g} "
                  f"[{r['low']:.6g}, {r['high']:.6g}] | {'yes' if r['covers'] else 'NO'} | {r['source']} | "
                  f"{r['z_model']:+.2f} |" for r in rows]
        n_in = sum(r["covers"] for r in rows)
        lines += ["", f"{n_in} of {len(rows)} intervals cover the truth"]
        (out / "blind_coverage.md").write_text("\n".join(lines) + "\n")
        (out / "blind_coverage.json").write_text(json.dumps(rows, indent=1))
        print("\n".join(lines))
        return 0
    from tjff_ocp.ident.pipeline import IdentOptions
    meta = {"effect": a.effect, "sensors": a.sensors, "duration": a.duration, "fit_rate": a.fit_rate,
            "seed": a.seed, "folds": a.folds or IdentOptions().folds}
    if a.summarize:
        rows = _read_csv(out / "records.csv")
    else:
        rows = []
        for i in range(a.records):
            got = record_intervals(CASES[a.effect], i, a.duration, a.sensors, a.seed, a.fit_rate, a.folds)
            rows += got
            print(f"record {i} ({got[0]['excitation']}, {got[0]['fit_status']}, CPU {got[0]['cpu_s']} s): "
                  + "; ".join(f"{r['param']} {r['estimate']:.5g} [{r['low']:.5g}, {r['high']:.5g}] "
                              f"{'ok' if r['covers'] else 'MISS'} ({r['source']}, z {r['z_model']:+.2f})" for r in got),
                  file=sys.stderr, flush=True)
            _write_csv(rows, out / "records.csv")
    meta["records"] = len({r["record"] for r in rows})
    summary = summarize(rows)
    (out / "coverage.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1))
    (out / "coverage.md").write_text(_markdown(summary, meta))
    print(_markdown(summary, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
