"""Discovery beyond the library (ident/discovery.py): effects the library has no term for.

The records are simulated by :func:`tjff_ocp.ident.synth.synthesize` (closed-loop multisine, full
state) with the truth vehicle carrying the effect as generic terms of the model
(:mod:`tjff_ocp.model.generic`): a tether spring toward an anchor 1 m north, and a damaged
propeller (rotor 3 at 75 % of its thrust and torque). The discovery regresses on the *nominal*
model and must name the feature, the target and the coefficient (and the anchor), and find
nothing on records without an effect. Default cases: 12 s at 25 Hz; the loop end to end is slow.
"""
import json

import numpy as np
import pytest

from tjff_ocp.cli import main
from tjff_ocp.ident.data import write_data_csv
from tjff_ocp.ident.discovery import DiscoveryOptions, dictionary, discover, select_stable
from tjff_ocp.ident.pipeline import DEFAULT_FREE, IdentOptions, identify, split_segments
from tjff_ocp.ident.synth import SynthConfig, synthesize
from tjff_ocp.model import build_model
from tjff_ocp.model.generic import FEATURES, GenericTerm
from tjff_ocp.params import DEFAULT_VEHICLE, generic_terms_dict, load_vehicle

TETHER = (GenericTerm("x_n", "x_n", -1.1, 1.0),)
#: the truth of the damaged propeller in the form of the issue (thrust and torque each at 75 %), not the
#: discovery's single rotor_unit column
ROTOR3 = (GenericTerm("rotor_3", "thrust_3", -0.25), GenericTerm("rotor_torque_3", "torque_3", -0.25))
FAST = {"duration": 12.0, "rate": 25.0}


def record(terms=(), seed=1, rec=FAST):
    p0 = load_vehicle()
    r = synthesize(SynthConfig(duration=rec["duration"], rate=rec["rate"], seed=seed), params=p0.replace(generic_terms=terms))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    return r, sig


def run_discover(terms, seed=1, rec=FAST):
    r, sig = record(terms, seed, rec)
    m = build_model(load_vehicle())
    tr, ho = split_segments(r.data.n, 0.3)
    return r, discover(m, r.data, m.p_nominal, tr, ho, sig, DEFAULT_FREE)


def test_dictionary_is_documented():
    cols = dictionary()
    assert len({c.name for c in cols}) == len(cols) > 200
    assert all(c.feature in FEATURES for c in cols if c.kind == "model")
    assert {"x_n x x_n", "x_n x 1", "rotor_unit_3 x 1", "surge x u|u|", "yaw x t", "rotor_2 x thrust_rate_2"} \
        <= {c.name for c in cols}


def test_tether_is_named_with_its_anchor():
    r, res = run_discover(TETHER)
    assert res.status == "discovered", res.reason
    assert len(res.terms) == 1, res.words
    t = res.terms[0]
    assert (t.target, t.feature) == ("x_n", "x_n")
    assert t.coefficient == pytest.approx(-1.1, rel=0.1)
    assert t.anchor == pytest.approx(1.0, abs=0.1)
    a = res.accepted[0]
    assert a["ci95"][0] < -1.1 < a["ci95"][1]
    assert "spring or tether pulling toward x_n" in a["words"] and "N/m" in a["words"]
    assert res.explained_train > 0.5 and res.explained_holdout > 0.5


def test_damaged_rotor_is_named_per_rotor():
    r, res = run_discover(ROTOR3)
    assert res.status == "discovered", res.reason
    named = {(t.target, t.feature): t.coefficient for t in res.terms}
    assert ("rotor_unit_3", "1") in named, res.words
    assert named[("rotor_unit_3", "1")] == pytest.approx(-0.25, abs=0.02)
    # no other rotor and no body term takes a share of it
    assert all(k[0].endswith("_3") for k in named), res.words
    assert "rotor 3 thrust and torque 0.7" in res.words and "damaged or fouled propeller" in res.words


@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.slow), pytest.param(3, marks=pytest.mark.slow),
                                  pytest.param(4, marks=pytest.mark.slow)])
def test_no_effect_finds_nothing(seed):
    r, res = run_discover((), seed)
    assert res.status == "not_explained", res.words
    assert res.terms == [] and res.accepted == []


def test_collinear_features_are_not_claimed():
    """Two columns that the data cannot tell apart (correlation 0.999) share the selection: neither is
    claimed, each is reported with the other as an alternative; an independent real term is claimed."""
    rng = np.random.default_rng(0)
    n = 1200
    t = np.arange(n) * 0.04
    a = np.sin(0.7 * t) + 0.3 * rng.standard_normal(n)
    b = a + 0.05 * rng.standard_normal(n)            # collinear twin
    c = np.cos(1.3 * t) * np.sign(np.sin(0.2 * t))   # independent, real
    noise = [rng.standard_normal(n) for _ in range(20)]
    X = np.column_stack([a, b, c] + noise)
    y = 1.0 * a + 0.8 * c + 0.5 * rng.standard_normal(n)
    X = X / np.linalg.norm(X, axis=0)
    names = ["a", "b", "c"] + [f"n{i}" for i in range(20)]
    pi, stable, rejected, C = select_stable(X, y, (t // 2.0).astype(int), names)
    assert C[0, 1] > 0.99
    assert [names[k] for k in stable] == ["c"]
    rej = {r["term"]: r for r in rejected}
    assert pi[0] + pi[1] > 0.9 and min(pi[0], pi[1]) > DiscoveryOptions().alternative_threshold
    for me, other in (("a", "b"), ("b", "a")):
        assert rej[me]["reason"].startswith(("ambiguous", "unstable"))
        assert other in [x["term"] for x in rej[me]["alternatives"]]


def test_evaluate_uses_the_generic_term(tmp_path):
    """`tjff-ocp evaluate` with a vehicle file carrying the tether: the held-out errors drop to noise."""
    import yaml
    r, sig = record(TETHER, seed=5, rec={"duration": 6.0, "rate": 20.0})
    data = write_data_csv(tmp_path / "tether.csv", r.data)
    d = yaml.safe_load(DEFAULT_VEHICLE.read_text())
    d.setdefault("effects", {})["generic_terms"] = generic_terms_dict(TETHER, "assumed: test tether")
    veh = tmp_path / "tether.yaml"
    veh.write_text(yaml.safe_dump(d, sort_keys=False))
    out = {}
    for name, v in (("nominal", str(DEFAULT_VEHICLE)), ("tether", str(veh))):
        # the console script's entry point, in process (tests/ident/test_cli.py runs it as a subprocess)
        assert main(["evaluate", str(data), "--vehicle", v, "--out", str(tmp_path / name)]) == 0
        e = json.loads((tmp_path / name / "errors.json").read_text())["errors"]["channels"]
        out[name] = {c["channel"]: c["factor_free_run"] for c in e}
    assert out["tether"]["x"] < 3.0 < out["nominal"]["x"]
    assert out["tether"]["u"] < 0.5 * out["nominal"]["u"]


@pytest.mark.slow
def test_identify_names_the_tether_and_writes_it(tmp_path):
    """The loop end to end: no library effect explains the tether; the discovery names it, the
    held-out error drops, and the augmented vehicle file carries the term and reloads."""
    from tjff_ocp.ident.report import write_report
    r, sig = record(TETHER, rec={"duration": 16.0, "rate": 25.0})
    res = identify(r.data, load_vehicle(), IdentOptions(), sigma=sig)
    assert res.verdict == "effect_found", res.log
    disc = [a for a in res.accepted if a["name"].startswith("discovered: ")]
    assert disc and "tether" in disc[0]["name"], [a["name"] for a in res.accepted]
    k = next(p for p in disc[0]["parameters"] if p["name"].endswith("gen_1") or p["name"] == "gen_1")
    assert k["ci95"][0] < -1.1 < k["ci95"][1] or k["estimate"] == pytest.approx(-1.1, rel=0.1)
    files = write_report(tmp_path / "out", res, "tether.csv", None)
    pv = load_vehicle(files["vehicle"])
    assert [(t.target, t.feature) for t in pv.generic_terms] == [("x_n", "x_n")]
    assert pv.generic_terms[0].anchor == pytest.approx(1.0, abs=0.1)


@pytest.mark.slow
def test_identify_names_the_damaged_rotor():
    r, sig = record(ROTOR3, rec={"duration": 16.0, "rate": 25.0})
    res = identify(r.data, load_vehicle(), IdentOptions(), sigma=sig)
    assert res.verdict == "effect_found", res.log
    names = [a["name"] for a in res.accepted]
    # the library's per-rotor efficiency (issue 12 item 4) describes this fault exactly and is screened
    # before discovery; a discovered rotor-3 term is the other right answer
    if "rotor_efficiency" in names:
        eta = {p["name"]: p["estimate"] for a in res.accepted if a["name"] == "rotor_efficiency"
               for p in a["parameters"]}
        others = np.mean([eta["eta_1"], eta["eta_2"], eta["eta_4"]])
        assert eta["eta_3"] / others == pytest.approx(0.75, abs=0.03), eta
        assert all(abs(eta[f"eta_{i}"] / others - 1.0) < 0.03 for i in (1, 2, 4)), eta
    else:
        assert any(n.startswith("discovered: rotor 3 thrust and torque 0.7") for n in names), names


# ---------------------------------------------------------------------------------------------
# IMU + depth (attitude, rates, specific force, depth): what discovery can see and what it cannot
# ---------------------------------------------------------------------------------------------
IMU_REC = {"duration": 24.0, "rate": 25.0}
#: a twisting cable: a yaw spring about the vertical toward psi0 = 0.1 rad
YAW_SPRING = (GenericTerm("yaw_n", "psi", -0.12, 0.1),)
TETHER_XY = (GenericTerm("x_n", "x_n", -1.1, 1.0), GenericTerm("y_n", "y_n", -1.1, 0.0))


def run_discover_imu(terms, seed=1, rec=IMU_REC):
    p0 = load_vehicle()
    r = synthesize(SynthConfig(duration=rec["duration"], rate=rec["rate"], seed=seed, sensors="imu_depth"),
                   params=p0.replace(generic_terms=terms))
    assert r.data.sensor_set == "imu_depth"
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    m = build_model(load_vehicle())
    tr, ho = split_segments(r.data.n, 0.3)
    return discover(m, r.data, m.p_nominal, tr, ho, sig, DEFAULT_FREE)


def test_observability_of_the_dictionary_by_sensor_set():
    from tjff_ocp.ident.discovery import observability
    dofs, why = observability(("z", "phi", "theta", "psi", "p", "q", "r", "ax", "ay", "az"))
    assert dofs == {"heave", "roll", "pitch", "yaw"}
    assert why["x_n x x_n"] == why["y_n x y_n"] == "horizontal_position"
    assert why["x_n x xdot_n"] == why["surge x u"] == why["pitch x v*q"] == "horizontal_velocity"
    assert why["x_n x 1"] == why["surge x t"] == why["sway x g_y"] == "horizontal_force"
    # what attitude, rates and depth give stays: a yaw spring, a spring in depth, heave damping, the rotors
    for name in ("yaw_n x psi", "yaw_n x 1", "z_n x z_n", "z_n x zdot_n", "heave x w", "yaw x r|r|", "rotor_unit_3 x 1", "heave x t"):
        assert name not in why, name
    dofs_f, why_f = observability(("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r"))
    assert len(dofs_f) == 6 and why_f == {}


def test_yaw_spring_is_discovered_on_imu_depth_within_20_percent():
    res = run_discover_imu(YAW_SPRING)
    assert res.status == "discovered", res.reason
    assert [(t.target, t.feature) for t in res.terms] == [("yaw_n", "psi")], res.words
    assert res.terms[0].coefficient == pytest.approx(-0.12, rel=0.2)
    # the constant on yaw is the spring's anchor (psi0 0.1 rad), taken although a rotor's torque change is
    # collinear with it (selected less often)
    assert res.terms[0].anchor == pytest.approx(0.1, abs=0.05)
    assert "twisting cable or a yaw spring turning back" in res.words and "N m/rad" in res.words
    # the horizontal springs it could not have seen are stated as such
    assert "not observable with these sensors" in res.reason
    assert any("horizontal spring or tether" in o["physics"] for o in res.not_observable)


def test_horizontal_tether_on_imu_depth_is_not_observable_never_a_wrong_name():
    res = run_discover_imu(TETHER_XY)
    assert res.status == "not_explained", res.words
    assert res.terms == [] and res.accepted == []
    assert "not observable with these sensors" in res.reason
    assert "horizontal spring or tether" in res.reason
    assert not any(k.startswith(("x_n", "y_n", "surge", "sway")) for k in res.inclusion)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3])
def test_imu_depth_yaw_spring_and_no_effect_more_seeds(seed):
    res = run_discover_imu(YAW_SPRING, seed)
    assert res.status == "discovered" and res.terms[0].coefficient == pytest.approx(-0.12, rel=0.2), res.reason
    res0 = run_discover_imu((), seed)
    assert res0.status == "not_explained" and res0.terms == [], res0.words


@pytest.mark.slow
def test_run_away_base_fit_is_not_the_start_and_the_refit_stays_plausible():
    """discovery_step on a base fit that ran away (thrust x0.07 of nominal, as on a twisting-cable record on IMU +
    depth): the regression starts from nominal, the yaw spring is found, and the output-error refit with it keeps
    every base parameter within its plausible range (acceptance.PLAUSIBLE_FACTOR)."""
    from types import SimpleNamespace

    from tjff_ocp.ident import acceptance
    from tjff_ocp.ident.discovery import discovery_step
    from tjff_ocp.ident.residual import error_table
    p0 = load_vehicle()
    r = synthesize(SynthConfig(duration=24.0, rate=25.0, seed=1, sensors="imu_depth"),
                   params=p0.replace(generic_terms=YAW_SPRING))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    m = build_model(p0)
    tr, ho = split_segments(r.data.n, 0.3)
    p_bad = m.p_nominal.copy()
    p_bad[m.param_names.index("Kt_water")] *= 0.07
    p_bad[m.param_names.index("dL_yaw")] *= 30.0
    tab, _, _ = error_table(m, r.data, m.p_nominal, ho, sig, 0.5)
    ho_cost = float(np.sum(tab.whitened_mse_free))
    out = discovery_step(m, SimpleNamespace(p=p_bad, free=DEFAULT_FREE), r.data, tr, ho, sig, ho_cost, 0.5, 0.05)
    rep = out["report"]
    assert set(rep["base_started_at_nominal"]) == {"Kt_water", "dL_yaw"}
    assert rep["status"] == "discovered" and "twisting cable" in rep["accepted"][0]["words"]
    assert out["accepted"], rep.get("decision")
    # the physics in words is the accepted entry's description too (what a report reader, and the blind scorer, read)
    assert "twisting cable or a yaw spring turning back" in out["entry"]["description"]
    f = out["fit"]
    nom = dict(zip(m.param_names, m.p_nominal))
    vals = [f.p[out["model"].param_names.index(n)] for n in DEFAULT_FREE]
    assert acceptance.implausible(list(DEFAULT_FREE), vals, nom) == {}
    k = f.estimate[f.free.index("gen_1")]
    assert k == pytest.approx(-0.12, rel=0.2)


def test_tether_vertical_part_is_reported_with_what_the_record_determines():
    """A claimed horizontal tether spring comes with the spring along z_n fitted beside it (``vertical_part``): on
    a record whose tether has no vertical part (depth std 20 cm) its interval holds zero and excludes the horizontal
    stiffness, never a made-up stiffness; with a vertical spring as stiff as the horizontal one, either discovery
    claims it or the fitted value's interval holds the truth and excludes zero."""
    r, res = run_discover(TETHER)
    vp = res.vertical_part
    assert vp and vp["unit"] == "N/m" and vp["horizontal_coefficient"] == pytest.approx(-1.1, rel=0.1)
    lo, hi = vp["ci95"]
    assert lo <= 0.0 <= hi and vp["determined"] and hi - lo < 0.5, vp
    assert "no vertical spring" in vp["words"] and vp["depth_std_m"] > 0.1
    r, res = run_discover(TETHER + (GenericTerm("z_n", "z_n", -1.1, 1.0),))
    claimed = {(t.target, t.feature) for t in res.terms}
    assert ("x_n", "x_n") in claimed, res.words
    if ("z_n", "z_n") in claimed:
        assert res.vertical_part == {}
    else:
        lo, hi = res.vertical_part["ci95"]
        assert lo <= -1.1 <= hi and hi < 0, res.vertical_part
        assert "in the data" in res.vertical_part["words"]


def depth_record(k: float = 0.9, effects: dict | None = None):
    """The depth probe's IMU + depth record (20 s at 25 Hz, seed 3) with a force along z_n of ``k`` N/m per
    m of depth below z_n = 1 m (none for ``k = 0``) and the truth's ``effects``; with its noise sigmas, the
    nominal model and the 70/30 split."""
    p0 = load_vehicle()
    terms = (GenericTerm("z_n", "z_n", k, 1.0),) if k else ()
    r = synthesize(SynthConfig(duration=20.0, rate=25.0, seed=3, sensors="imu_depth", effects=effects or {}),
                   params=p0.replace(generic_terms=terms))
    sig = np.array([r.noise_sigma[c] for c in r.data.output_names])
    m = build_model(p0)
    tr, ho = split_segments(r.data.n, 0.3)
    return r, sig, m, tr, ho


@pytest.mark.parametrize("k_true", [0.9, 0.0])
def test_depth_probe_names_buoyancy_lost_with_depth_and_nothing_without(k_true):
    """The depth probe (discovery.depth_probe): a force along z_n growing with depth (k > 0: a hull losing
    buoyancy deeper) on an IMU + depth record is fitted by output error from zero, within 15 % of the truth, and
    lowers the held-out cost of the 3 s predictions; on the same record without it the coefficient is not
    significant or the held-out cost does not drop: no candidate."""
    from types import SimpleNamespace

    from tjff_ocp.ident.discovery import DEPTH_PROBE_HORIZON, depth_probe

    r, sig, m, tr, ho = depth_record(k_true)
    got = depth_probe(m, SimpleNamespace(p=m.p_nominal, free=()), r.data, tr, ho, sig, 1.0, 0.5, 0.05,
                      lambda tab: tab.whitened_mse_free)
    rep = got["report"]
    assert rep["measure"] == f"{DEPTH_PROBE_HORIZON:g} s predictions"
    if k_true:
        assert got["accepted"], rep
        assert rep["coefficient"] == pytest.approx(k_true, rel=0.15)
        assert rep["heldout_cost_after"] < 0.95 * rep["heldout_cost_before"]
        assert "pushing away from z_n" in got["entry"]["description"] and "compressible hull" in got["entry"]["description"]
        assert [t.target for t in got["model"].params.generic_terms] == ["z_n"]
    else:
        assert not got["accepted"], rep
        assert abs(rep["coefficient"]) < 0.2


def test_depth_probe_stops_a_refit_far_from_the_noise_floor():
    """``stop_cost`` (the pipeline passes DEPTH_PROBE_STOP_FACTOR x the verdict's threshold per residual): on the
    hull record whose anchor (1 m) is 22 cm off the mean depth the first refit (anchor at the mean) is still at 52
    per residual after DEPTH_PROBE_STOP_ITER iterations; it stops there, the anchor's refit from there reaches the
    floor, and the term is accepted with the unstopped probe's coefficient (within its interval) and anchor. With a rotor lag and a CG shift
    missing beside the depth force both refits stay far above the floor: Not_Competitive, no candidate."""
    from types import SimpleNamespace

    from tjff_ocp.ident.discovery import DEPTH_PROBE_STOP_FACTOR, DEPTH_PROBE_STOP_ITER, depth_probe

    r, sig, m, tr, ho = depth_record(0.9)
    args = (m, SimpleNamespace(p=m.p_nominal, free=()), r.data, tr, ho, sig, 1.0, 0.5, 0.05,
            lambda tab: tab.whitened_mse_free)
    kept = depth_probe(*args, stop_cost=DEPTH_PROBE_STOP_FACTOR * 1.6)
    assert kept["accepted"] and kept["report"]["anchor_fit"] == "Solve_Succeeded", kept["report"]
    # the unstopped probe on this record: 0.899 [0.8953, 0.9028] N/m, anchor 1.0 m
    assert kept["report"]["coefficient"] == pytest.approx(0.899, abs=0.004)
    assert kept["model"].params.generic_terms[0].anchor == pytest.approx(1.0, abs=0.01)
    n_res = len(r.data.output_names) * sum(i1 - i0 for i0, i1 in tr)
    assert kept["report"]["stop_above"]["cost"] == pytest.approx(16.0 * n_res)
    # more than a depth force missing (a rotor lag and a CG shift beside it): the refit crawls far above the floor
    r2 = depth_record(0.9, effects={"rotor_lag": (0.15,), "cg_offset": (0.003, -0.003)})[0]
    stopped = depth_probe(m, SimpleNamespace(p=m.p_nominal, free=()), r2.data, tr, ho, sig, 1.0, 0.5, 0.05,
                          lambda tab: tab.whitened_mse_free, stop_cost=DEPTH_PROBE_STOP_FACTOR * 1.6)
    assert not stopped["accepted"]
    assert stopped["report"]["status"] == "Not_Competitive", stopped["report"]
    assert f"after {DEPTH_PROBE_STOP_ITER} iterations" in stopped["report"]["decision"]


def test_depth_probe_holds_a_run_away_heave_damping_at_nominal():
    """With the heave damping run away (x5, as the base fit does against the unstable spring) and held at nominal
    (``hold_nominal``), the probe still finds the force growing with depth within 5 % and keeps dL_heave out of
    the refit. Its refits run ahead in another process (``depth_probe_fits``, as the pipeline runs them beside
    discovery) give the same report to the bit."""
    from types import SimpleNamespace

    from tjff_ocp.ident.discovery import depth_probe, depth_probe_fits
    from tjff_ocp.ident.fit import _SMOOTH_CACHE, ParallelCalls

    r, sig, m, tr, ho = depth_record(0.9)
    i = m.param_names.index("dL_heave")
    p = m.p_nominal.copy()
    p[i] *= 5.0
    fit = SimpleNamespace(p=p, free=("dL_heave",))
    hold = {"dL_heave": float(m.p_nominal[i])}
    # the refits ahead in a forked process, as the pipeline starts them beside discovery
    ahead = ParallelCalls([(depth_probe_fits, (m, fit, r.data, tr, sig, hold), {})], background=True)
    _SMOOTH_CACHE.clear()           # both probes' error tables from the same smoother starts
    got = depth_probe(m, fit, r.data, tr, ho, sig, 1.0, 0.5, 0.05, lambda tab: tab.whitened_mse_free, hold_nominal=hold)
    assert got["accepted"] and got["report"]["held_at_nominal"] == ["dL_heave"], got["report"]
    assert got["report"]["coefficient"] == pytest.approx(0.9, rel=0.05)
    assert "dL_heave" not in got["fit"].free
    assert got["fit"].p[got["model"].param_names.index("dL_heave")] == pytest.approx(m.p_nominal[i])
    fits = ahead.result()[0]
    assert np.array_equal(fits["fit"].p, got["fit"].p)
    _SMOOTH_CACHE.clear()
    same = depth_probe(m, fit, r.data, tr, ho, sig, 1.0, 0.5, 0.05, lambda tab: tab.whitened_mse_free,
                       hold_nominal=hold, fits=fits)
    assert same["report"] == got["report"]                                   # every number to the bit
    assert np.array_equal(same["fit"].p, got["fit"].p) and same["cost"] == got["cost"]


def test_discovery_refit_beside_its_error_table_equals_the_serial_order(monkeypatch):
    """discovery_step runs the output-error refit of the discovered terms in a forked process while it computes the
    equation-error model's error table (a smoother); the refit does not touch the smoothers' starts, so the report,
    the refit and the held-out table are those of the serial order (one fit worker) to the bit."""
    from types import SimpleNamespace

    from tjff_ocp.ident import fit as fitmod
    from tjff_ocp.ident.discovery import discovery_step
    from tjff_ocp.ident.residual import error_table

    r, sig = record(TETHER)
    m = build_model(load_vehicle())
    tr, ho = split_segments(r.data.n, 0.3)
    tab, _, _ = error_table(m, r.data, m.p_nominal, ho, sig, 0.5)
    ho_cost = float(np.sum(tab.whitened_mse_free))
    out = {}
    for workers in (1, 2):
        monkeypatch.setattr(fitmod, "FIT_WORKERS", workers)
        fitmod._SMOOTH_CACHE.clear()
        out[workers] = discovery_step(m, SimpleNamespace(p=m.p_nominal, free=DEFAULT_FREE), r.data, tr, ho, sig,
                                      ho_cost, 0.5, 0.05)
    assert out[1]["accepted"] and out[1]["report"]["status"] == "discovered", out[1]["report"].get("decision")
    assert out[2]["report"] == out[1]["report"]
    assert np.array_equal(out[2]["fit"].p, out[1]["fit"].p) and out[2]["cost"] == out[1]["cost"]
