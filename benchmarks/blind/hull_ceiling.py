"""What held-out error ratio a hull losing buoyancy with depth can give at all (issue 12, item 6's 2x target).

For out-of-library hull-compression cases (:data:`benchmarks.blind.run.EXTRA_DRAWS`), the unseen record's k-step
error of the blind scorer (:func:`benchmarks.blind.score.kstep_error`: 0.5 s predictions from the true states, RMS
over the twelve state channels in units of the sensor noise) is computed for the nominal vehicle and for the
nominal vehicle plus the *true* depth term (the discovery's generic term ``z_n x z_n`` with the truth's stiffness
rho g V kappa and anchor): the best ratio any identified model can reach. Per channel as well, to show where the
error is. No identify run: a few seconds per case.

Run::

    python3 -m benchmarks.blind.hull_ceiling --seeds 5,6,7 --out benchmarks/results/blind/s12cases8_hull_ceiling.md
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml

from tjff_ocp.params import DEFAULT_VEHICLE, load_vehicle

from .run import draw_out_of_library
from .score import NOISE, _STATE_CH, kstep_error
from .truth import TruthConfig, simulate_record

G = 9.81


def with_depth_term(k: float, z0: float, path: Path) -> Path:
    """The shipped vehicle file plus the generic term ``k (z_n - z0)`` along z_n, written to ``path``."""
    d = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    d.setdefault("effects", {}) or d.update(effects={})
    d["effects"] = dict(d["effects"] or {})
    d["effects"]["generic_terms"] = [{"target": "z_n", "feature": "z_n",
                                      "coefficient": {"value": float(k), "unit": "N/m", "source": "assumed: the truth's value"},
                                      "anchor": {"value": float(z0), "unit": "m", "source": "assumed: the truth's value"},
                                      "description": "truth: buoyancy lost with depth"}]
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    load_vehicle(path)          # it must validate
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="5,6,7")
    ap.add_argument("--n", type=int, default=8, help="out-of-library cases drawn per seed (hulls are ids 2002, 2006)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--out", default="")
    a = ap.parse_args(argv)
    nominal = load_vehicle()
    lines = ["| seed | id | kappa | k = rho g V kappa [N/m] | excitation (unseen) | depth [m] | nominal | true term | "
             "ceiling ratio | z, w: nominal -> true term (noise units, RMS) |", "|---|---|---|---|---|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for seed in [int(s) for s in a.seeds.split(",")]:
            for case in draw_out_of_library(a.n, seed):
                eff = case["effects"][0]
                if eff.name != "hull_compression":
                    continue
                cfg = TruthConfig(effects=case["effects"], duration=a.duration, rate=100.0, sensors=case["sensors"],
                                  amplitude=case["amplitude"], depth=case["depth"],
                                  excitation=case["excitation_unseen"], seed=case["seed"] + 1)
                rec = simulate_record(cfg)
                k = nominal.rho_water * G * nominal.volume * eff.values["kappa"]
                veh = with_depth_term(k, case["depth"], Path(tmp) / f"true_{seed}_{case['id']}.yaml")
                e_nom, e_true = kstep_error(None, rec), kstep_error(veh, rec)
                ch_nom, ch_true = per_channel(None, rec), per_channel(veh, rec)
                zi, wi = _STATE_CH.index("z"), _STATE_CH.index("w")
                lines.append(f"| {seed} | {case['id']} | {eff.values['kappa']:.4f} | {k:.3f} | {case['excitation_unseen']} "
                             f"| {case['depth']:.2f} | {e_nom:.4f} | {e_true:.4f} | {e_nom / e_true:.2f} | "
                             f"z {ch_nom[zi]:.3f} -> {ch_true[zi]:.3f}, w {ch_nom[wi]:.3f} -> {ch_true[wi]:.3f} |")
                print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if a.out:
        Path(a.out).write_text(text)
    return 0


def per_channel(vehicle, rec, horizon: float = 0.5) -> np.ndarray:
    """The scorer's k-step error per state channel (RMS in noise units), the same computation as
    :func:`benchmarks.blind.score.kstep_error` kept apart per channel (``vehicle``: a file, None for the shipped
    one, or :class:`~tjff_ocp.params.VehicleParams`). The scorer's number is the RMS over the channels."""
    from tjff_ocp.model import build_model
    from tjff_ocp.params import VehicleParams

    from .score import _rk4
    model = build_model(vehicle if isinstance(vehicle, VehicleParams) else load_vehicle(vehicle))
    t = rec.t
    dt = float(t[1] - t[0])
    n_h = int(round(horizon / dt))
    starts = np.arange(0, t.size - n_h - 1, n_h)
    step = _rk4(model, dt / 2).map(starts.size)
    omega_cmd = np.vstack([rec.columns[f"omega_{i}"] for i in range(1, 5)])
    beta_cmd = np.vstack([rec.columns[f"beta_{i}"] for i in range(1, 5)])
    X = np.zeros((model.nx, starts.size))
    X[:16] = rec.x_true[:16, starts]
    for j, n in enumerate(model.state_names[16:], start=16):
        X[j] = rec.omega_true[int(n[-1]) - 1, starts] if n.startswith("omega_") else beta_cmd[int(n[-1]) - 1, starts]
    sig = np.array([NOISE[c] for c in _STATE_CH])[:, None]
    sq = np.zeros(12)
    for kk in range(n_h):
        idx = starts + kk
        beta_rate = (beta_cmd[:, np.minimum(idx + 1, t.size - 1)] - beta_cmd[:, idx]) / dt
        U = np.vstack([omega_cmd[:, idx], beta_rate])
        for _ in range(2):
            X = np.array(step(X, U))
        err = X[:12] - rec.x_true[:12, idx + 1]
        err[5] = (err[5] + np.pi) % (2 * np.pi) - np.pi
        sq += np.sum((err / sig) ** 2, axis=1)
    return np.sqrt(sq / (n_h * starts.size))


def decompose(augmented: Path, rec, names=("Kt_water", "Kq_water", "dL_surge", "dL_sway", "dL_heave", "dL_yaw")) -> dict:
    """Where an identified vehicle file's k-step error on ``rec`` comes from: the file as written, the same with
    each base parameter of ``names`` (alone, then all) back at its nominal value, and the nominal vehicle with the
    file's generic terms only. ``{label: (total, per-channel)}``."""
    from tjff_ocp.model.parameters import param_entries, params_from_vector

    aug, nom = load_vehicle(augmented), load_vehicle()
    nominal = {e.name: e.get(nom) for e in param_entries(nom)}
    out = {"nominal": per_channel(nom, rec), "as identified": per_channel(aug, rec)}
    for n in names:
        out[f"{n} nominal"] = per_channel(params_from_vector(aug, np.array([nominal[n]]), (n,)), rec)
    out["base nominal, its terms"] = per_channel(params_from_vector(aug, np.array([nominal[n] for n in names]), names), rec)
    return {k: (float(np.sqrt(np.mean(v ** 2))), v) for k, v in out.items()}


if __name__ == "__main__":
    raise SystemExit(main())
