"""Coverage of the 95 % intervals over repeated records with randomized magnitudes (issue 12, item 2; s12-calib8).

Do the reported 95 % intervals cover the truth in about 95 % of repeated records, and how wide are they? For
each effect, ``--records`` records are made by the blind evaluation's independent truth simulator
(:mod:`benchmarks.blind.truth`, not :mod:`tjff_ocp.ident.synth`), each with its own magnitudes drawn uniformly
from the blind draws' ranges (:data:`benchmarks.blind.run.DRAWS`), its own excitation family (multisine,
random steps, doublets in turn) and its own excitation and noise seed. The records are short (``--duration``,
30 s by default, 100 Hz), read and decimated as ``tjff-ocp identify`` does, fitted with the effect's model
structure and the default base parameters by the loop's own refit, cross-validated over the loop's folds, and
given intervals by both the method before this branch (:func:`tjff_ocp.ident.crossval.calibrated_intervals`
with ``method="wider"``) and the reported one (``method="calibrated"``, what ``identify`` writes). Ranking and
acceptance are not part of it (the blind run measures those).

The effects (truth -> the fitted structure; the parameters whose truth is exact):

- ``rotor_lag`` (tau 0.06-0.2 s) -> ``rotor_lag``: ``tau_rotor``;
- ``cg_shift`` (+-1.5-3.5 mm each way) -> ``cg_offset``: ``x_G``, ``y_G``;
- ``payload`` (a point mass of 0.08-0.2 kg 2-4 cm below the CG) -> ``payload + cg_height``: ``m`` (the total
  mass) and ``z_G`` (the combined CG, z_G0 + m_p dz / (m0 + m_p)), and ``I_xx``, ``I_yy``, which the loop's
  refit of that pair frees too (:data:`tjff_ocp.ident.candidates.JOINT_FREES`): the point mass adds
  m0 m_p dz^2 / (m0 + m_p) to the roll and pitch inertia about the combined CG (about 1e-4 kg m^2, 1 %).
  ``--no-joint-frees`` refits without them (the form before s12-calib8, a model-form error);
- ``current`` (0.08-0.2 m/s from any heading, **constant**: the truth's ``vary`` = 0, so that the truth of
  the library's constant current is exact) -> ``current``: ``vc_n``, ``vc_e``, ``vc_d`` (0);
- ``tether`` (k 0.6-2 N/m, c 0.2-1 N s/m, anchor 1 m north or south at the hover depth; out of the library)
  -> the discovered form, three generic springs ``x_n``, ``y_n``, ``z_n`` proportional to the position with
  free anchors (the damper is an isotropic linear damping, which the free base damping ``dL_surge``,
  ``dL_sway``, ``dL_heave`` carries exactly: their truth is nominal + c): ``gen_1`` = -k, ``gen_1_x0`` = the
  anchor's north, ``gen_2`` = -k, ``gen_3`` = -k, ``gen_3_x0`` = the depth.

Model-form cases (s12-calib9; the truth's form differs from the candidate's, so every fold is biased alike):

- ``rotor_esc`` (tau 0.06-0.15 s behind the ESC's own pole tau_esc 0.02-0.05 s: two poles) -> the one-pole
  ``rotor_lag``: ``tau_rotor``, whose "truth" is the one-pole equivalent with the same mean delay, tau + tau_esc;
- ``servo_knee`` (the truth's servo clipped hard at 2 rad/s, tau 0.04-0.12 s) -> ``servo_rate_limit`` with its
  smooth 32nd-power knee: ``tau_servo``, ``k_servo`` = 0.5 s/rad.

Each row also carries the model-form test (:mod:`tjff_ocp.ident.modelform`: ``mf_z``, ``mf_delta_low``,
``mf_delta_high``, ``mf_split_hz``, ``mf_knee_shift``, ``mf_flagged``, ``mf_factor``) and the interval before its
widening (``half_unwidened``); ``--recompute`` recomputes the reported intervals from these stored columns with the
current rule. ``--sensors imu_depth`` runs the IMU + depth sensor set (the tether needs the horizontal position).

The base parameters (``Kt_water``, ``Kq_water``, ``dL_*``) are counted too, against the nominal vehicle file
the truth integrates (and nominal + c for the tether's damping).

Per parameter: the empirical coverage with its exact (Clopper-Pearson) 95 % interval, for the model-based
interval alone, the folds alone, the earlier reported interval (the wider of the two) and the calibrated one;
the median half-width relative to the truth and the median ratio of the half-width to the actual error
|estimate - truth| (about 2 for a calibrated normal interval: 1.96 / 0.674; much larger: wider than needed).
For ``payload`` also the joint (m, z_G) 95 % region.

Run (single-threaded, one effect at a time; about 10-25 s CPU per record)::

    OMP_NUM_THREADS=1 python3 -m benchmarks.bench_coverage --effect rotor_lag --records 20 --out out/cov
    python3 -m benchmarks.bench_coverage --summarize --out out/cov        # all effects found in --out

Writes ``OUT/<effect>.csv`` (one row per record and parameter, as each record finishes) and
``OUT/coverage.json`` / ``coverage.md`` (every effect found in ``OUT``).
"""
from __future__ import annotations

import argparse
import csv
import json
import resource
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from benchmarks.blind.truth import Effect, TruthConfig, simulate_record

__all__ = ["CASES", "record_rows", "summarize", "main"]

EXCITATIONS = ("multisine", "steps", "doublets")
#: The rows summarized last (for the model-form lines of the markdown).
_ROWS: list[dict] = []


@dataclass(frozen=True)
class Case:
    """One effect of the benchmark: how to draw it, the structure fitted, the true values of its parameters."""

    draw: Callable[[np.random.Generator], Effect]
    structure: tuple[tuple[str, tuple[str, ...]], ...]      # library candidates (name, params); () for the tether
    truth: Callable[[Effect, object, dict], dict]            # (effect, nominal VehicleParams, base) -> {param: value}
    seed_offset: int
    extra_free: tuple[str, ...] = ()                          # base parameters freed as well for this case


def _truth_payload(e: Effect, P, base: dict) -> dict:
    m0, zg0, mp, dz = base["m"], base["z_G"], e.values["m"], e.values["dz"]
    return {"m": m0 + mp, "z_G": zg0 + mp * dz / (m0 + mp)}


def _truth_payload_inertia(e: Effect, P, base: dict) -> dict:
    m0, mp, dz = base["m"], e.values["m"], e.values["dz"]
    dI = m0 * mp * dz ** 2 / (m0 + mp)          # the point mass's roll and pitch inertia about the combined CG
    return {**_truth_payload(e, P, base), "I_xx": base["I_xx"] + dI, "I_yy": base["I_yy"] + dI}


def _truth_tether(e: Effect, P, base: dict) -> dict:
    k, c = e.values["k"], e.values["c"]
    return {"gen_1": -k, "gen_1_x0": e.values["dx"], "gen_2": -k, "gen_3": -k, "gen_3_x0": 1.0,
            "dL_surge": base["dL_surge"] + c, "dL_sway": base["dL_sway"] + c, "dL_heave": base["dL_heave"] + c}


CASES: dict[str, Case] = {
    "rotor_lag": Case(lambda r: Effect("rotor_lag", {"tau": r.uniform(0.06, 0.2)}), (("rotor_lag", ("tau_rotor",)),),
                      lambda e, P, b: {"tau_rotor": e.values["tau"]}, 0),
    "cg_shift": Case(lambda r: Effect("cg_shift", {"dx": r.uniform(1.5, 3.5) * r.choice([-1, 1]) * 1e-3,
                                                   "dy": r.uniform(1.5, 3.5) * r.choice([-1, 1]) * 1e-3}),
                     (("cg_offset", ("x_G", "y_G")),),
                     lambda e, P, b: {"x_G": b["x_G"] + e.values["dx"], "y_G": b["y_G"] + e.values["dy"]}, 1),
    # the loop's refit of payload + cg_height frees the roll and pitch inertia too (candidates.JOINT_FREES); before
    # s12-calib8 it did not (``--no-joint-frees`` reproduces that)
    "payload": Case(lambda r: Effect("payload", {"m": r.uniform(0.08, 0.2), "dz": r.uniform(0.02, 0.04)}),
                    (("payload", ("m",)), ("cg_height", ("z_G",))), _truth_payload_inertia, 2),
    "current": Case(lambda r: Effect("current", {"V": r.uniform(0.08, 0.2), "chi": r.uniform(-np.pi, np.pi), "vary": 0.0}),
                    (("current", ("vc_n", "vc_e", "vc_d")),),
                    lambda e, P, b: {"vc_n": e.values["V"] * np.cos(e.values["chi"]),
                                     "vc_e": e.values["V"] * np.sin(e.values["chi"]), "vc_d": 0.0}, 3),
    # model-form cases (s12-calib9): a truth whose form differs from the fitted candidate's, every fold biased alike.
    # A rotor lag with the ESC's own pole (two poles) fitted by the one-pole rotor_lag: its "truth" is the
    # one-pole equivalent with the same mean delay, tau + tau_esc (the low-frequency phase); the servo clipped hard
    # at 2 rad/s fitted by servo_rate_limit's smooth 32nd-power knee: k_servo = 1 / 2 s/rad
    "rotor_esc": Case(lambda r: Effect("rotor_lag", {"tau": r.uniform(0.06, 0.15), "tau_esc": r.uniform(0.02, 0.05)}),
                      (("rotor_lag", ("tau_rotor",)),),
                      lambda e, P, b: {"tau_rotor": e.values["tau"] + e.values["tau_esc"]}, 5),
    "servo_knee": Case(lambda r: Effect("servo_lag", {"tau": r.uniform(0.04, 0.12)}),
                       (("servo_rate_limit", ("tau_servo", "k_servo")),),
                       lambda e, P, b: {"tau_servo": e.values["tau"], "k_servo": 0.5}, 6),
    "tether": Case(lambda r: Effect("tether", {"k": r.uniform(0.6, 2.0), "c": r.uniform(0.2, 1.0),
                                               "dx": float(r.choice([-1.0, 1.0]))}, in_library=False),
                   (), _truth_tether, 4),
}


def _cpu() -> float:
    """CPU time [s] of this process and its reaped children (the folds' refits run in forked workers)."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                resource.getrusage(resource.RUSAGE_CHILDREN)))


def _fit_tether(P, ds, train, sig, free_base, dx_sign: float):
    """The discovered form of a tether (three NED springs with free anchors) refitted by output error, started
    where the discovery's regression would leave it roughly (coefficients -1 N/m, the anchors 0.5 m off)."""
    from tjff_ocp.ident.discovery import augment_with_terms
    from tjff_ocp.ident.fit import fit_output_error
    from tjff_ocp.model import build_model
    from tjff_ocp.model.generic import GenericTerm

    terms = (GenericTerm("x_n", "x_n", -1.0, 0.5 * dx_sign), GenericTerm("y_n", "y_n", -1.0, 0.0),
             GenericTerm("z_n", "z_n", -1.0, 0.8))
    m = build_model(augment_with_terms(P, terms))
    free = tuple(free_base) + ("gen_1", "gen_1_x0", "gen_2", "gen_3", "gen_3_x0")
    return m, fit_output_error(m, ds, free, m.p_nominal.copy(), train, sig, label="fit[tether form]")


def _bootstrap_rows(eff: Effect, ds, train, hold, sig, free_base, like: dict) -> list[dict]:
    """The discovery's own (equation-error regression, block-bootstrap) 95 % intervals of the tether's springs on
    the record (:func:`tjff_ocp.ident.discovery.discover` from the nominal base, as
    ``benchmarks/discovery_on_truth.py``), as rows ``boot:<target>`` (coefficient) and ``boot:<target>_x0``
    (anchor); none for a spring it does not claim (``boot_claimed`` says which it did)."""
    from tjff_ocp.ident.discovery import discover
    from tjff_ocp.ident.pipeline import _model
    from tjff_ocp.params import load_vehicle

    m = _model(load_vehicle())
    r = discover(m, ds, m.p_nominal, train, hold, np.maximum(sig, 1e-6), free_base)
    k = eff.values["k"]
    truth = {("x_n", False): -k, ("x_n", True): eff.values["dx"], ("y_n", False): -k, ("y_n", True): 0.0,
             ("z_n", False): -k, ("z_n", True): 1.0}
    out = []
    for a in r.accepted:
        if a.get("feature") != a.get("target") or a.get("target") not in ("x_n", "y_n", "z_n"):
            continue
        for anchor in (False, True):
            ci = a.get("anchor_ci95") if anchor else a.get("ci95")
            if not ci:
                continue
            est = float(a["anchor"] if anchor else a["coefficient"])
            v = truth[(a["target"], anchor)]
            h = 0.5 * (ci[1] - ci[0])
            cov = bool(ci[0] <= v <= ci[1])
            out.append({**{key: like[key] for key in ("effect", "record", "excitation", "seed", "magnitudes")},
                        "fit_status": r.status, "param": f"boot:{a['target']}" + ("_x0" if anchor else ""),
                        "effect_param": True, "truth": v, "estimate": est, "abs_error": abs(est - v),
                        "se_model": h / 1.96, "se_fold": float("nan"), "dof": 0, "t": float("nan"),
                        "half_before": h, "half_after": h, "source_before": "bootstrap", "source_after": "bootstrap",
                        "covers_model": cov, "covers_folds": cov, "covers_before": cov, "covers_after": cov,
                        "cpu_s": like["cpu_s"], "truth_sim_cpu_s": like["truth_sim_cpu_s"]})
    return out


def record_rows(effect: str, i: int, duration: float = 30.0, sensors: str = "full_state", seed0: int = 7100,
                fit_rate: float = 25.0, folds: int | None = None, bootstrap: bool = False,
                joint_frees: bool = True) -> list[dict]:
    """Record ``i`` of effect ``effect``: one row per free parameter (truth, estimate, both methods' intervals)."""
    from tjff_ocp.ident import crossval
    from tjff_ocp.ident.cli import _prepare
    from tjff_ocp.ident.data import dataset_from_columns
    from tjff_ocp.ident.pipeline import IdentOptions, _refit, split_segments
    from tjff_ocp.model import build_model
    from tjff_ocp.params import load_vehicle

    case = CASES[effect]
    P = load_vehicle()
    m0 = build_model(P)
    base = dict(zip(m0.param_names, map(float, m0.p_nominal)))
    opts = IdentOptions() if folds is None else IdentOptions(folds=folds)
    seed = seed0 + 1000 * case.seed_offset + 17 * i
    eff = case.draw(np.random.default_rng(seed))
    cfg = TruthConfig(effects=(eff,), duration=duration, rate=100.0, sensors=sensors,
                      excitation=EXCITATIONS[i % 3], seed=seed)
    t0 = _cpu()
    ds, sig = _prepare(dataset_from_columns(simulate_record(cfg).columns), fit_rate)
    t_sim = _cpu() - t0
    train, hold = split_segments(ds.n, opts.holdout)
    if case.structure and not joint_frees:
        from tjff_ocp.ident import candidates
        saved = dict(candidates.JOINT_FREES)
        candidates.JOINT_FREES.clear()
        try:
            m, f = _refit(P, list(case.structure), tuple(opts.free) + case.extra_free, None, None, ds, train, sig,
                          False, "fit")
        finally:
            candidates.JOINT_FREES.update(saved)
    elif case.structure:
        m, f = _refit(P, list(case.structure), tuple(opts.free) + case.extra_free, None, None, ds, train, sig, False,
                      "fit")
    else:
        m, f = _fit_tether(P, ds, train, sig, opts.free, eff.values["dx"])
    mse = crossval.heldout_mse(m, ds, f.p, hold[0], sig)
    cv = crossval.cross_validate(m, ds, f, crossval.make_folds(ds.n, train, hold, opts.folds), sig, mse)
    ci_old = crossval.calibrated_intervals(f, cv, method="wider")
    ci = crossval.calibrated_intervals(f, cv, model=m, data=ds)
    mf = ci["model_form"]
    cpu = _cpu() - t0
    truth = {n: base[n] for n in f.free if n in base}
    truth.update(case.truth(eff, P, base))
    mags = ";".join(f"{k}={v:.6g}" for k, v in eff.values.items())
    rows = []
    for k, n in enumerate(f.free):
        v, est = truth[n], float(f.estimate[k])
        err = abs(est - v)
        row = {"effect": effect, "record": i, "excitation": cfg.excitation, "seed": seed, "magnitudes": mags,
               "fit_status": f.status, "param": n, "effect_param": n not in base or n in case.truth(eff, P, base),
               "truth": v, "estimate": est, "abs_error": err,
               "se_model": float(ci["se_model"][k]), "se_fold": float(ci["se_fold"][k]), "dof": int(ci["dof"]),
               "t": float(ci["t"]),
               "half_before": float(ci_old["half_width"][k]), "half_after": float(ci["half_width"][k]),
               "source_before": str(ci_old["source"][k]), "source_after": str(ci["source"][k]),
               "covers_model": bool(err <= ci["z"] * ci["se_model"][k]),
               "covers_folds": bool(ci["dof"] > 0 and err <= ci["t"] * ci["se_fold"][k]),
               "covers_before": bool(err <= ci_old["half_width"][k]), "covers_after": bool(err <= ci["half_width"][k]),
               # the frequency-split model-form test (tjff_ocp.ident.modelform) and the interval before its widening
               "mf_z": float(mf["z"][k]), "mf_delta_low": float(mf["delta_low"][k]),
               "mf_delta_high": float(mf["delta_high"][k]), "mf_se_diff": float(mf["se_diff"][k]),
               "mf_split_hz": float(mf["split_hz"][k]), "mf_flagged": bool(ci["flagged"][k]),
               "mf_knee_shift": float(mf.get("knee_shift", np.zeros(len(f.free)))[k]),
               "mf_factor": float(ci["widening"][k]), "half_unwidened": float(ci["half_unwidened"][k]),
               "cpu_s": round(cpu, 1), "truth_sim_cpu_s": round(t_sim, 1)}
        # the raw material of the intervals, so that other combinations can be computed from the CSV
        row.update({"se_gn": float(f.se_gn[k]), "se_hac": float(f.se_hac[k]),
                    "fold_estimates": " ".join(f"{v:.10g}" for v in cv.estimates[:, k]),
                    "fold_main": next(j for j, ff in enumerate(cv.folds) if ff.fold.main),
                    "fold_refitted": " ".join(str(int(ff.refitted)) for ff in cv.folds)})
        for key in ("inflation", "whiteness_factor"):
            if key in ci:
                row[key] = float(np.atleast_1d(ci[key])[k] if np.ndim(ci[key]) else ci[key])
        rows.append(row)
    if effect == "tether" and bootstrap:
        rows += _bootstrap_rows(eff, ds, train, hold, sig, opts.free, rows[0])
    if effect == "payload" and f.correlation.size:
        i, j = f.free.index("m"), f.free.index("z_G")
        for r in rows:
            if r["param"] in ("m", "z_G"):
                r["corr_m_zG"] = float(f.correlation[i, j])
    return rows


def recompute(rows: list[dict]) -> list[dict]:
    """The rows with both methods' intervals recomputed from their stored standard errors
    (:func:`tjff_ocp.ident.crossval.combine_intervals`): records run on earlier code of the combination
    summarized with the current one. The discovery's bootstrap rows (``boot:*``) are left as they are."""
    from tjff_ocp.ident.crossval import combine_intervals
    from tjff_ocp.ident.modelform import widen_for_model_form
    out = [dict(r) for r in rows]
    groups: dict = {}
    for r in out:
        if not str(r["param"]).startswith("boot:"):
            groups.setdefault((r["effect"], r["record"]), []).append(r)
    for rs in groups.values():
        se_m = np.array([r["se_model"] for r in rs], float)
        se_f = np.array([r["se_fold"] for r in rs], float)
        for key, method in (("before", "wider"), ("after", "calibrated")):
            c = combine_intervals(se_m, se_f, int(rs[0]["dof"]), method=method)
            half, src_ = c["half_width"], c["source"]
            if key == "after" and all("mf_z" in r for r in rs):
                # the model-form widening from the stored frequency-split test (s12-calib9)
                w = widen_for_model_form(half, {k: np.array([r.get(f"mf_{k}", 0.0) for r in rs], float)
                                                for k in ("z", "delta_low", "delta_high", "knee_shift")})
                for r, h0, fl, fa in zip(rs, half, w["flagged"], w["factor"]):
                    r.update(half_unwidened=float(h0), mf_flagged=bool(fl), mf_factor=float(fa))
                half, src_ = w["half_width"], np.where(w["flagged"], "model_form", src_)
            for r, h, src in zip(rs, half, src_):
                r[f"half_{key}"], r[f"source_{key}"] = float(h), str(src)
                r[f"covers_{key}"] = bool(r["abs_error"] <= h)
                if key == "after":
                    r["inflation"] = c["inflation"]
    return out


def _cp(k: int, n: int) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided 95 % interval of a binomial proportion k / n."""
    from scipy.stats import beta
    lo = float(beta.ppf(0.025, k, n - k + 1)) if k > 0 else 0.0
    hi = float(beta.ppf(0.975, k + 1, n - k)) if k < n else 1.0
    return lo, hi


def summarize(rows: list[dict]) -> dict:
    """Per effect and parameter: coverage counts of each interval with their 95 % binomial intervals, median
    relative half-widths and median ratio of the half-width to the actual error."""
    from scipy.stats import binom
    out: dict = {}
    for eff in dict.fromkeys(r["effect"] for r in rows):
        re_ = [r for r in rows if r["effect"] == eff]
        per = {}
        for n in dict.fromkeys(r["param"] for r in re_):
            rs = [r for r in re_ if r["param"] == n]
            N = len(rs)
            s = {"records": N, "effect_param": bool(rs[0]["effect_param"]),
                 "truth_median": float(np.median([r["truth"] for r in rs]))}
            for key in ("model", "folds", "before", "after"):
                k = sum(bool(r[f"covers_{key}"]) for r in rs)
                s[f"covers_{key}"] = k
                s[f"ci95_{key}"] = list(_cp(k, N))
            s["p_this_low_if_95_after"] = float(binom.cdf(s["covers_after"], N, 0.95))
            if all("mf_flagged" in r for r in rs):
                s["mf_flagged"] = sum(bool(r["mf_flagged"]) for r in rs)
                s["covers_unwidened"] = sum(bool(r["abs_error"] <= r["half_unwidened"]) for r in rs)
                s["records_fit_flagged"] = None
            s["p_this_low_if_95_before"] = float(binom.cdf(s["covers_before"], N, 0.95))
            for key in ("before", "after"):
                h = np.array([r[f"half_{key}"] for r in rs], float)
                e = np.array([r["abs_error"] for r in rs], float)
                tv = np.array([abs(r["truth"]) for r in rs], float)
                s[f"median_rel_half_{key}"] = float(np.median(h / tv)) if np.all(tv > 0) else None
                s[f"median_half_{key}"] = float(np.median(h))
                s[f"median_width_over_error_{key}"] = float(np.median(h / np.maximum(e, 1e-300)))
            z = np.array([(r["estimate"] - r["truth"]) / r["se_model"] for r in rs if r["se_model"] > 0])
            s["rms_z_model"] = float(np.sqrt(np.mean(z ** 2))) if z.size else None
            per[n] = s
        out[eff] = per
    return out


def _md(summary: dict, meta: dict) -> str:
    lines = [f"# Interval coverage over repeated records (s12-calib8, s12-calib9)", "",
             f"{meta.get('note', '')}", "",
             "| effect | parameter | records | model-based covers | folds covers | before: reported (wider) covers "
             "[95 % CI] | after: calibrated covers [95 % CI] | median half-width / |truth| before -> after | "
             "median half-width / |error| before -> after |",
             "|---|---|---|---|---|---|---|---|---|"]
    for eff, per in summary.items():
        for n, s in per.items():
            N = s["records"]
            rel = (f"{s['median_rel_half_before']:.3g} -> {s['median_rel_half_after']:.3g}"
                   if s["median_rel_half_before"] is not None else
                   f"{s['median_half_before']:.3g} -> {s['median_half_after']:.3g} (abs)")
            lines.append(f"| {eff} | `{n}`{' (effect)' if s['effect_param'] else ''} | {N} | {s['covers_model']} | "
                         f"{s['covers_folds']} | {s['covers_before']} [{s['ci95_before'][0]:.2f}, {s['ci95_before'][1]:.2f}] | "
                         f"{s['covers_after']} [{s['ci95_after'][0]:.2f}, {s['ci95_after'][1]:.2f}] | {rel} | "
                         f"{s['median_width_over_error_before']:.2f} -> {s['median_width_over_error_after']:.2f} |")
    lines.append("")
    for eff, per in summary.items():
        tot = {k: sum(s[f"covers_{k}"] for s in per.values()) for k in ("model", "folds", "before", "after")}
        n_all = sum(s["records"] for s in per.values())
        ef = [s for s in per.values() if s["effect_param"]]
        tot_e = {k: sum(s[f"covers_{k}"] for s in ef) for k in ("model", "folds", "before", "after")}
        n_e = sum(s["records"] for s in ef)
        lines.append(f"- {eff}: all parameters model {tot['model']}/{n_all}, folds {tot['folds']}/{n_all}, before "
                     f"{tot['before']}/{n_all}, after {tot['after']}/{n_all}; the effect's parameters before "
                     f"{tot_e['before']}/{n_e} [{_cp(tot_e['before'], n_e)[0]:.2f}, {_cp(tot_e['before'], n_e)[1]:.2f}], "
                     f"after {tot_e['after']}/{n_e} [{_cp(tot_e['after'], n_e)[0]:.2f}, {_cp(tot_e['after'], n_e)[1]:.2f}]"
                     + (f"; joint (m, z_G) region {next(iter(s['joint_covers_after'] for s in per.values() if 'joint_covers_after' in s))}"
                        f"/{ef[0]['records']}" if any("joint_covers_after" in s for s in per.values()) else ""))
    for eff in summary:
        rs = [r for r in _ROWS if r["effect"] == eff and "mf_flagged" in r]
        if rs:
            recs = sorted({r["record"] for r in rs})
            fl = sorted({r["record"] for r in rs if r["mf_flagged"]})
            lines.append(f"- {eff}: the model-form test flags {len(fl)} of {len(recs)} records (any parameter; "
                         f"{sum(bool(r['mf_flagged']) for r in rs)} of {len(rs)} intervals widened); the intervals "
                         f"before the widening cover {sum(r['abs_error'] <= r['half_unwidened'] for r in rs)}/{len(rs)}")
    lines += ["", "Half-width / |error|: the median over records of the interval's half-width over the actual error "
                  "(a calibrated normal 95 % interval gives about 2.9 = 1.96 / 0.674; much more: needlessly wide). "
                  "The parameters of one record share its noise, so the counts over parameters are not independent."]
    return "\n".join(lines) + "\n"


def _write_csv(rows: list[dict], path: Path) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _read_csv(path: Path) -> list[dict]:
    def conv(v: str):
        if v in ("True", "False"):
            return v == "True"
        try:
            return int(v)
        except ValueError:
            try:
                return float(v)
            except ValueError:
                return v
    with open(path) as fh:
        return [{k: conv(v) for k, v in r.items() if v != ""} for r in csv.DictReader(fh)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--effect", choices=sorted(CASES), default="rotor_lag")
    ap.add_argument("--records", type=int, default=10)
    ap.add_argument("--first", type=int, default=0, help="index of the first record (to extend a run)")
    ap.add_argument("--duration", type=float, default=30.0, help="record length [s]")
    ap.add_argument("--sensors", choices=("full_state", "imu_depth"), default="full_state")
    ap.add_argument("--seed", type=int, default=7100)
    ap.add_argument("--fit-rate", type=float, default=25.0)
    ap.add_argument("--folds", type=int, default=None)
    ap.add_argument("--summarize", action="store_true", help="only summarize the CSVs already in --out")
    ap.add_argument("--bootstrap", action="store_true",
                    help="tether: also the discovery's own block-bootstrap intervals (rows boot:*; the discovery "
                         "claims the springs on 60 s records, mostly not on 30 s ones)")
    ap.add_argument("--no-joint-frees", action="store_true",
                    help="refit without the base parameters candidates.JOINT_FREES adds (the payload's inertia): "
                         "the loop before s12-calib8")
    ap.add_argument("--recompute", action="store_true",
                    help="recompute both methods' intervals from the stored standard errors (records made by "
                         "earlier code of the combination)")
    ap.add_argument("--note", default="", help="a line for the markdown (commit, machine)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if not a.summarize:
        path = out / f"{a.effect}.csv"
        rows = [r for r in _read_csv(path) if r["record"] < a.first] if a.first and path.exists() else []
        for i in range(a.first, a.first + a.records):
            got = record_rows(a.effect, i, a.duration, a.sensors, a.seed, a.fit_rate, a.folds, a.bootstrap,
                              not a.no_joint_frees)
            rows += got
            print(f"{a.effect} record {i} ({got[0]['excitation']}, {got[0]['magnitudes']}, {got[0]['fit_status']}, "
                  f"CPU {got[0]['cpu_s']} s): " + "; ".join(
                      f"{r['param']} {r['estimate']:.5g} (truth {r['truth']:.5g}) +-{r['half_before']:.3g} "
                      f"{'ok' if r['covers_before'] else 'MISS'} -> +-{r['half_after']:.3g} "
                      f"{'ok' if r['covers_after'] else 'MISS'}" for r in got if r["effect_param"]),
                  file=sys.stderr, flush=True)
            _write_csv(rows, path)
    rows = [r for p in sorted(out.glob("*.csv")) if p.stem in CASES for r in _read_csv(p)]
    if a.recompute:
        rows = recompute(rows)
    summary = summarize(rows)
    _ROWS[:] = rows
    meta = {"note": a.note, "duration": a.duration, "sensors": a.sensors, "fit_rate": a.fit_rate}
    (out / "coverage.json").write_text(json.dumps({"meta": meta, "summary": summary}, indent=1))
    (out / "coverage.md").write_text(_md(summary, meta))
    print(_md(summary, meta))
    return 0


if __name__ == "__main__":
    sys.exit(main())
