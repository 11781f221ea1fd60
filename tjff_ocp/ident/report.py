"""Reports of the loop: report.json, report.md, error-table CSVs, plots, the augmented vehicle file."""
from __future__ import annotations

from pathlib import Path

import os
import sys

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from tjff_ocp.errors import ParameterFileError  # noqa: E402
from tjff_ocp.ident.data import CHANNEL_DOF, CHANNEL_UNITS  # noqa: E402
from tjff_ocp.ident.fit import PARAM_BOUNDS  # noqa: E402
from tjff_ocp.model.propulsion import SURFACE_TABLE_PARAMS  # noqa: E402
from tjff_ocp.ident.residual import ErrorTable  # noqa: E402
from tjff_ocp.params import VehicleFile, VehicleParams, generic_terms_dict, load_vehicle_file  # noqa: E402
from tjff_ocp.results import write_csv, write_json  # noqa: E402
from tjff_ocp.yamlio import validate_data  # noqa: E402

__all__ = ["write_error_csv", "write_report", "augmented_vehicle_dict", "write_vehicle", "plot_compare"]


def _plt():
    """matplotlib's pyplot on the Agg backend, imported when a plot is drawn (about 0.8 s of CPU: ``identify`` draws
    its plots in a forked process, :func:`write_report`, so the command itself never pays it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_error_csv(path: str | Path, table: ErrorTable) -> Path:
    """Per-channel error table as CSV (units in the header)."""
    return write_csv(path, {
        "channel": ("", list(table.channels)), "dof": ("", [CHANNEL_DOF[c] for c in table.channels]),
        "unit": ("", [CHANNEL_UNITS[c] for c in table.channels]),
        "rmse_free_run": ("channel unit", table.rmse_free), "fit_free_run": ("%", table.fit_free),
        "rmse_k_step": ("channel unit", table.rmse_k), "fit_k_step": ("%", table.fit_k),
        "noise_floor": ("channel unit", table.noise), "factor_k_step": ("1", table.rmse_k / table.noise)})


def _fmt_table(before: ErrorTable, after: ErrorTable | None) -> str:
    head = "| channel | DOF | unit | RMSE free before | fit % before | RMSE k-step before |"
    sep = "|---|---|---|---|---|---|"
    if after is not None:
        head += " RMSE free after | fit % after | RMSE k-step after | factor to noise (k-step after) |"
        sep += "---|---|---|---|"
    rows = [head, sep]
    for i, c in enumerate(before.channels):
        r = f"| {c} | {CHANNEL_DOF[c]} | {CHANNEL_UNITS[c]} | {before.rmse_free[i]:.4g} | {before.fit_free[i]:.1f} | {before.rmse_k[i]:.4g} |"
        if after is not None:
            r += (f" {after.rmse_free[i]:.4g} | {after.fit_free[i]:.1f} | {after.rmse_k[i]:.4g} | "
                  f"{after.rmse_k[i] / after.noise[i]:.2f} |")
        rows.append(r)
    return "\n".join(rows)


def plot_compare(path: str | Path, before: ErrorTable, after: ErrorTable, title: str = "") -> Path:
    """Measured against predicted (free run) before and after, and the residual, per channel."""
    plt = _plt()
    n = len(before.channels)
    fig, axes = plt.subplots(n, 2, figsize=(12, 1.7 * n), sharex=True, squeeze=False)
    for i, c in enumerate(before.channels):
        ax = axes[i, 0]
        ax.plot(before.t, before.y[i], "k.", ms=2, label="measured")
        ax.plot(before.t, before.y_free[i], "C3", lw=1, label="nominal model")
        ax.plot(after.t, after.y_free[i], "C0", lw=1, label="augmented model")
        ax.set_ylabel(f"{c} [{CHANNEL_UNITS[c]}]")
        ax2 = axes[i, 1]
        ax2.plot(before.t, before.y_free[i] - before.y[i], "C3", lw=0.8, label="before")
        ax2.plot(after.t, after.y_free[i] - after.y[i], "C0", lw=0.8, label="after")
        ax2.axhspan(-2 * after.noise[i], 2 * after.noise[i], color="0.85", zorder=0)
        ax2.set_ylabel(f"residual {c}")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[0, 1].legend(fontsize=7, loc="upper right")
    axes[0, 0].set_title("held-out: measured vs free-run prediction")
    axes[0, 1].set_title("held-out residual (grey: +-2 noise floor)")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    h = 1.7 * n
    if title:
        fig.suptitle(title, y=1 - 0.18 / h)
    # fixed margins in inches (the labels' room) instead of tight_layout, which measured every axis's text
    # (about 45 % of the plot's CPU)
    fig.subplots_adjust(left=0.075, right=0.99, wspace=0.22, hspace=0.12, top=1 - 0.85 / h, bottom=0.45 / h)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_ranking(path: str | Path, ranking: list[dict]) -> Path:
    """Bar chart of the held-out gain of each candidate in the first ranking round."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    names = [r["name"] for r in ranking]
    gains = [100 * r["heldout_gain"] for r in ranking]
    colors = ["C2" if r["physical_sign"] and r["p_value"] < 1e-2 else "0.6" for r in ranking]
    ax.barh(names[::-1], gains[::-1], color=colors[::-1])
    ax.set_xlabel("predicted held-out error drop [%] (green: significant, physical)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


_EFFECT_KEYS = {"vc_n": ("effects", "current_n", 0), "vc_e": ("effects", "current_n", 1),
                "vc_d": ("effects", "current_n", 2), "c_inflow": ("effects", "thrust_inflow_loss", None),
                "c_inflow2": ("effects", "thrust_inflow_quadratic", None),
                "c_surface": ("effects", "surface_thrust_loss", None),
                "L_surface": ("effects", "surface_loss_reach", None),
                **{n: ("effects", "surface_loss_table", k) for k, n in enumerate(SURFACE_TABLE_PARAMS)}, "tau_rotor": ("actuators", "rotor_lag", None),
                "tau_servo": ("actuators", "servo_lag", None), "k_servo": ("actuators", "servo_rate_limit", None),
                "m": ("rigid_body", "mass", None),
                "V": ("rigid_body", "volume", None), "x_G": ("rigid_body", "r_g", 0), "y_G": ("rigid_body", "r_g", 1),
                "z_G": ("rigid_body", "r_g", 2), "x_B": ("rigid_body", "r_b", 0), "y_B": ("rigid_body", "r_b", 1),
                "z_B": ("rigid_body", "r_b", 2), "I_xx": ("rigid_body", "inertia_cg", 0),
                "I_yy": ("rigid_body", "inertia_cg", 1), "I_zz": ("rigid_body", "inertia_cg", 2),
                **{f"eta_{i + 1}": ("effects", "rotor_efficiency", i) for i in range(4)},
                **{f"domega_{i + 1}": ("effects", "rotor_command_offset", i) for i in range(4)}}
_UNITS = {"current_n": "m/s", "thrust_inflow_loss": "N s^2/m", "thrust_inflow_quadratic": "N s^2/m^2",
          "surface_thrust_loss": "1", "surface_loss_reach": "m", "surface_loss_table": "1", "rotor_lag": "s",
          "servo_lag": "s", "servo_rate_limit": "rad/s", "rotor_efficiency": "1", "rotor_command_offset": "rad/s"}
#: Parameters fitted as the inverse of their vehicle-file value (k_servo = 1 / servo_rate_limit).
_INVERSE = {"k_servo"}
def _cv_md(cv: dict) -> list[str]:
    """A cross-validation entry (:meth:`tjff_ocp.ident.crossval.CrossValidation.as_dict`) as a markdown table."""
    rows = ["| fold | held out [s] | trained on [s] | held-out cost before | after | gain % | refit |",
            "|---|---|---|---|---|---|---|"]
    for j, f in enumerate(cv["folds"]):
        tr = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in f["train_s"])
        rows.append(f"| {j + 1}{' (the loop split)' if f['is_loop_split'] else ''} | {f['held_out_s'][0]:.1f}-"
                    f"{f['held_out_s'][1]:.1f} | {tr} | {f.get('cost_before', float('nan')):.4g} | {f['cost']:.4g} | "
                    f"{100 * f.get('gain', float('nan')):.1f} | {f['refit_status']}, {f['refit_iterations']} it |")
    g = cv.get("gain_spread")
    if g:
        rows += ["", f"Gain across the folds: {100 * g['min']:.1f} % to {100 * g['max']:.1f} % (std {100 * g['std']:.1f} %)."]
    return rows


def _intervals_md(iv: dict) -> list[str]:
    """The ``intervals`` entry of the report as markdown: what the 95 % intervals mean, per parameter."""
    if not iv:
        return []
    out = ["## 95 % intervals", "", iv["method"] + ".", ""]
    if iv.get("parameters"):
        out += [f"Cross-validation over {iv['folds']} folds ({iv['dof']} degrees of freedom, t quantile "
                f"{iv['t_quantile']:.2f})"
                + (f"; inflation of the model-based errors {iv['inflation']:.2f}, t {iv['t_pooled']:.2f} with "
                   f"{iv['pooled_dof']} degrees of freedom" if "inflation" in iv else "") + ".", "", "| parameter | estimate | 95 % interval | interval from | se model | "
                "se folds | estimate per fold |", "|---|---|---|---|---|---|---|"]
        for n, v in iv["parameters"].items():
            out.append(f"| {n} | {v['estimate']:.5g} | [{v['ci95'][0]:.5g}, {v['ci95'][1]:.5g}] | {v['source']} | "
                       f"{v['se_model']:.3g} | {v['se_fold']:.3g} | " + ", ".join(f"{e:.5g}" for e in v["fold_estimates"])
                       + " |")
    return out + [""]


_VECTOR_LENGTH = {"surface_loss_table": len(SURFACE_TABLE_PARAMS), "rotor_efficiency": 4, "rotor_command_offset": 4}
#: Entries of a vector key that no fitted parameter sets (the efficiencies are 1 by default, not 0).
_VECTOR_DEFAULT = {"rotor_efficiency": 1.0}


def _discovery_md(d: dict | None) -> list[str]:
    """The discovery's findings in words (``report.md``): what it claimed, what the residual points to, and
    the best terms it did not claim, with why."""
    if not d:
        return []
    md = ["## Discovery beyond the library", "", f"{d.get('status', '')}: {d.get('reason', '')}"
          + (f" ({d['decision']})" if d.get("decision") else ""), ""]
    for a in d.get("accepted", []):
        md.append(f"- claimed: {a['words']}")
    for a in d.get("points_to", []):
        md.append(f"- points to (diagnostic, not put in the model): {a['words']}")
    for a in [a for a in d.get("not_accepted", []) if a.get("kind") != "diagnostic"][:5]:
        md.append(f"- not claimed: {a.get('words', a.get('term', ''))}: {a.get('reason', '')}")
    return md + [""]


def augmented_vehicle_dict(base_file: str | Path | None, params: VehicleParams, fitted: dict[str, tuple[float, float, float]],
                           data_source: str) -> dict:
    """The vehicle file (as a dict) of the identified, augmented vehicle.

    ``fitted`` maps parameter names to (estimate, ci_low, ci_high); their ``source`` becomes
    ``identified: <data> (95% CI [lo, hi])``. Damping becomes ``from: explicit`` with the values of
    ``params``; unfitted entries keep their provenance.
    """
    from tjff_ocp.params import DEFAULT_VEHICLE
    vf = load_vehicle_file(DEFAULT_VEHICLE if base_file is None else base_file)
    d = vf.model_dump(mode="json", by_alias=True, exclude_none=True)

    def src(names: list[str]) -> str:
        parts = [f"{n} 95% CI [{fitted[n][1]:.4g}, {fitted[n][2]:.4g}]" for n in names if n in fitted]
        return f"identified: {Path(data_source).name}; " + "; ".join(parts)

    for n, (sec, key, i) in _EFFECT_KEYS.items():
        if n not in fitted:
            continue
        val = fitted[n][0]
        if n in PARAM_BOUNDS:
            # the estimator's physical bounds (losses non-negative, lags and reach positive), so that
            # round-off below a bound does not make the vehicle file invalid
            val = min(max(val, PARAM_BOUNDS[n][0]), PARAM_BOUNDS[n][1])
        if n in _INVERSE:
            val = 1.0 / val
        d.setdefault(sec, {})
        if i is None:
            d[sec][key] = {"value": float(val), "unit": d[sec].get(key, {}).get("unit", _UNITS.get(key, "1")),
                           "source": src([n])}
        else:
            cur = d[sec].get(key) or {"value": [_VECTOR_DEFAULT.get(key, 0.0)] * _VECTOR_LENGTH.get(key, 3),
                                      "unit": _UNITS.get(key, "m")}
            vals = list(cur["value"])
            vals[i] = float(val)
            names = [m for m, (s2, k2, _) in _EFFECT_KEYS.items() if s2 == sec and k2 == key]
            d[sec][key] = {"value": vals, "unit": cur["unit"], "source": src(names)}
    dmp = [n for n in fitted if n.startswith(("dL_", "dQ_", "dC_"))]
    if dmp:
        d["damping"] = {"from": "explicit", "linear": {"value": [float(v) for v in params.damping_linear], "unit": "SI",
                                                       "source": src([n for n in dmp if n.startswith("dL_")]) if any(n.startswith("dL_") for n in dmp) else "fitted: paper Tables 3-4 (CFD)"},
                        "quadratic": {"value": [float(v) for v in params.damping_quadratic], "unit": "SI",
                                      "source": src([n for n in dmp if n.startswith("dQ_")]) if any(n.startswith("dQ_") for n in dmp) else "fitted: paper Tables 3-4 (CFD)"},
                        "coupling_linear": {"value": [float(v) for v in params.damping_coupling], "unit": "SI",
                                            "source": src([n for n in dmp if n.startswith("dC_")]) if any(n.startswith("dC_") for n in dmp) else "assumed: zero in the nominal model"},
                        "air_scale": d["damping"]["air_scale"]}
    for n, med, coef in (("Kt_water", "water", "K_t"), ("Kq_water", "water", "K_q"), ("Kt_air", "air", "K_t"),
                         ("Kq_air", "air", "K_q")):
        if n in fitted:
            q = d["thrusters"][med][coef]
            vals = list(q["value"])
            vals[0] = float(fitted[n][0])
            d["thrusters"][med][coef] = {"value": vals, "unit": q["unit"], "source": src([n])}
    if params.generic_terms:
        gen = [n for n in fitted if n.startswith("gen_")]
        d.setdefault("effects", {})["generic_terms"] = generic_terms_dict(
            params.generic_terms, src(gen) if gen else f"identified: {Path(data_source).name}; discovery (equation error)")
    d["name"] = f"{d['name']} (identified)"
    return d


def write_vehicle(path: str | Path, d: dict, header: str = "") -> Path:
    """Validate and write a vehicle file dict (refuses to overwrite).

    The file is written under a temporary name, loaded back with
    :func:`tjff_ocp.params.load_vehicle` (schema and physical checks, damping, thrusters) and only
    then renamed to ``path``: a file that would not load is never left behind.
    """
    import os

    from tjff_ocp.params import load_vehicle
    path = Path(path)
    if path.exists():
        raise ParameterFileError(str(path), "file exists; refusing to overwrite it (choose another --out)")
    text = "".join(f"# {ln}\n" for ln in header.splitlines()) + yaml.safe_dump(d, sort_keys=False)
    validate_data(yaml.safe_load(text), VehicleFile, path, error=ParameterFileError)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    try:
        load_vehicle(tmp)
    except ParameterFileError as err:
        tmp.unlink()
        raise ParameterFileError(str(path), f"the identified vehicle does not validate, not written: {err}") from None
    except BaseException:
        tmp.unlink()
        raise
    os.replace(tmp, path)
    return path


def write_report(out: str | Path, result, data_source: str, base_vehicle: str | Path | None) -> dict[str, Path]:
    """Write report.json, report.md, error CSVs, plots and vehicle_augmented.yaml into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    rep = result.as_dict()
    rep["data"] = data_source
    files["err_before"] = write_error_csv(out / "errors_before.csv", result.before)
    files["err_after"] = write_error_csv(out / "errors_after.csv", result.after)
    # the plots (most of the report's time, matplotlib's import included) in a forked process while the rest is
    # written; if it fails they are drawn here
    plots = _PlotWorker(out, result, data_source)
    files["compare"] = out / "compare_heldout.png"
    if result.ranking:
        files["ranking"] = out / "ranking.png"
    fitted = {n: (float(e), float(lo), float(hi)) for n, e, lo, hi in
              zip(result.fit_after.free, result.fit_after.estimate, result.fit_after.ci_low, result.fit_after.ci_high)}
    vehicle_note = ""
    stale = out / "vehicle_augmented.yaml"
    if stale.exists():
        # the caller checked the folder (tjff_ocp.outdir.check_out_dir: absent, or --force): a vehicle file of an
        # earlier run must not stay beside this run's report (write_vehicle refuses to overwrite, so it did: a
        # rerun with --force kept the old file and the blind benchmark scored it)
        stale.unlink()
    if getattr(result, "failed", False):
        vehicle_note = "no vehicle file written: the verdict is a failure (" + result.reason + ")"
    else:
        vd = augmented_vehicle_dict(base_vehicle, result.params_after, fitted, data_source)
        head = f"Identified by tjff-ocp identify from {data_source}; verdict {result.verdict}"
        if getattr(result, "partial", None):
            head += ("\nholds the best partial explanation (not accepted): "
                     + ", ".join(a["name"] for a in result.partial))
        try:
            files["vehicle"] = write_vehicle(out / "vehicle_augmented.yaml", vd, head)
        except ParameterFileError as err:
            vehicle_note = f"no vehicle file written: {err}"
    rep["vehicle_file"] = vehicle_note or "vehicle_augmented.yaml (loads and validates)"
    files["json"] = write_json(out / "report.json", rep)
    md = [f"# Identification report: {Path(data_source).name}", "", f"**Verdict: `{result.verdict}`**"
          + ("" if getattr(result, "final", True) else " (not final: time budget reached)"), ""]
    if getattr(result, "reason", ""):
        md += [f"Why: {result.reason}", ""]
    if vehicle_note:
        md += [vehicle_note, ""]
    if getattr(result, "partial", None):
        md += ["## Best partial explanation (not accepted)", ""]
        for a in result.partial:
            md.append(f"- {a['name']}: " + (a.get("why_not_accepted") or "the verdict's checks failed"))
        md.append("")
    if result.accepted:
        md += ["## Accepted effects", ""]
        for a in result.accepted:
            md.append(f"- **{a['name']}** ({a['title']}): `{a['equation']}`" +
                      (f"; ambiguous with {a['ambiguous_with']} (collinear)" if a["ambiguous_with"] else ""))
            for p in a["parameters"]:
                md.append(f"  - {p['name']} = {p['estimate']:.5g} {p['unit']}, 95% CI [{p['ci95'][0]:.5g}, {p['ci95'][1]:.5g}]"
                          + ({"folds": " (interval from cross-validation)", "model": " (Gauss-Newton/HAC interval)",
                              "inflated": " (Gauss-Newton/HAC interval inflated by the folds' spread)",
                              "model_form": " (widened for a model-form error: an effective value, see the 95 % intervals)"}
                             .get(p.get("interval_source", ""), "")))
            if a.get("varying_during_record"):
                md.append(f"  - varies during the record: {a['varying_during_record']['note']} (report.json "
                          "`checks.varying_current`)")
        md.append("")
        for a in result.accepted:
            if a.get("cross_validation"):
                md += [f"### Cross-validation of {a['name']}", "",
                       "Each fold refits the model without and with the effect on the fold's training part and "
                       "scores both on its held-out block (whitened held-out MSE summed over channels); the effect "
                       "counts only if it lowers the error on every fold.", "", *_cv_md(a["cross_validation"]), ""]
    md += _intervals_md(getattr(result, "intervals", {}) or {})
    if result.collinear:
        md += ["## Collinear candidates", ""] + [f"- {c['note']}" for c in result.collinear] + [""]
    if getattr(result, "refused", None):
        md += ["## Candidates refused (unidentifiable before fitting, or physically negligible after)", ""] + [f"- {r['name']}: {r['reason']}" for r in result.refused] + [""]
    md += _discovery_md((result.unexplained or {}).get("discovery"))
    if result.unexplained:
        md += ["## Unexplained residual", "", f"```\n{yaml.safe_dump(result.unexplained, sort_keys=False)}```", ""]
    if result.ranking:
        md += ["## Candidate ranking (first round)", "", "| candidate | identifiable | LM (HAC) | p | held-out gain % | "
               "effect size | physical |", "|---|---|---|---|---|---|---|"]
        for r in result.ranking[0]:
            idf = "yes" if r.get("identifiable", True) and not r.get("unidentifiable_params") else (
                "no" if not r.get("identifiable", True) else "not " + ", ".join(r["unidentifiable_params"]))
            md.append(f"| {r['name']} | {idf} | {r['lm_hac']:.1f} | {r['p_value']:.1e} | {100 * r['heldout_gain']:.2f} | "
                      f"{r['effect_size']:.2f} | {r['physical_sign']} |")
        md.append("")
    md += ["## Held-out error before and after", "", f"k-step horizon {result.after.horizon_s:.2f} s", "",
           _fmt_table(result.before, result.after), "", "![compare](compare_heldout.png)", "",
           "## Log", "", "```", *result.log, "```", ""]
    (out / "report.md").write_text("\n".join(md))
    files["md"] = out / "report.md"
    plots.wait()
    return files


def _draw_plots(out: Path, result, data_source: str) -> None:
    """The report's plots: held-out comparison and the first round's ranking."""
    plot_compare(out / "compare_heldout.png", result.before, result.after,
                 f"{Path(data_source).name}: verdict {result.verdict}")
    if result.ranking:
        plot_ranking(out / "ranking.png", result.ranking[0])


class _PlotWorker:
    """:func:`_draw_plots` in a forked process (started here, waited for by :meth:`wait`); where ``fork`` is not
    available, or the process fails, :meth:`wait` draws them in this process (so an error surfaces as before)."""

    def __init__(self, out: Path, result, data_source: str):
        self.args, self.pid = (out, result, data_source), None
        if hasattr(os, "fork"):
            sys.stdout.flush()
            sys.stderr.flush()
            pid = os.fork()
            if pid == 0:                                       # pragma: no cover - the child's exit code is checked
                code = 1
                try:
                    _draw_plots(*self.args)
                    code = 0
                finally:
                    os._exit(code)
            self.pid = pid

    def wait(self) -> None:
        if self.pid is not None:
            _, status = os.waitpid(self.pid, 0)
            out, result, _ = self.args
            want = [out / "compare_heldout.png"] + ([out / "ranking.png"] if result.ranking else [])
            if os.waitstatus_to_exitcode(status) == 0 and all(f.is_file() for f in want):
                return
        _draw_plots(*self.args)
