"""End-to-end identification on synthetic bench data with a known truth (section 5.1)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.thruster.bench import BenchData, read_bench_csv
from tjff_ocp.thruster.pipeline import IdentifyOptions, identify
from tjff_ocp.thruster.synth import preset, synth_bench

NO_HYSTERESIS = dict(hysteresis_thrust=0.0, hysteresis_torque=0.0, hysteresis_omega=0.0)


def _covers(fit, truth) -> bool:  # type: ignore[no-untyped-def]
    return all(fit.ci95[i, 0] <= truth[i] <= fit.ci95[i, 1] for i in range(3) if fit.free[i])


@pytest.mark.parametrize("medium", ["water", "air"])
def test_coefficients_recovered_without_hysteresis(medium: str) -> None:
    """Noise + vibration + rate mismatch only: K_t1, K_q1 within 3%, CIs cover the truth, MAPE < 1%."""
    spec = preset(medium, seed=1, **NO_HYSTERESIS)
    r = identify(synth_bench(spec), medium)
    f = r.fit
    assert f.ok
    assert f.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.03)
    assert f.torque.coef[0] == pytest.approx(spec.K_q[0], rel=0.03)
    assert _covers(f.thrust, spec.K_t) and _covers(f.torque, spec.K_q)
    w = np.linspace(f.omega_min, f.omega_max, 100)
    assert np.max(np.abs(f.thrust(w) / spec.thrust(w) - 1)) < 0.03
    assert np.max(np.abs(f.torque(w) / spec.torque(w) - 1)) < 0.03
    for q in ("thrust", "torque"):
        assert 0.0 < f.mape[q]["up"] < 1.0 and 0.0 < f.mape[q]["down"] < 1.0
    # the fitted range is the range of the held levels
    assert f.omega_min == pytest.approx(spec.omega_lo, rel=0.03)
    assert f.omega_max == pytest.approx(spec.omega_hi, rel=0.03)


@pytest.mark.parametrize("medium", ["water", "air"])
def test_hysteresis_recording_read_from_csv(bench_files: dict[str, Path], medium: str) -> None:
    """+-3% thrust hysteresis: MAPE about 3% on each branch, up/down fits 6% apart, CIs cover the middle curve."""
    spec = preset(medium, seed=1)
    r = identify(read_bench_csv(bench_files[medium]), medium)
    f = r.fit
    assert f.ok
    assert f.n_points == {"up": spec.n_levels, "down": spec.n_levels - 1}
    h = spec.hysteresis_thrust
    for k in ("up", "down"):
        assert 0.7 * 100 * h < f.mape["thrust"][k] < 1.5 * 100 * h
        assert 0.7 * 100 * spec.hysteresis_torque < f.mape["torque"][k] < 1.5 * 100 * spec.hysteresis_torque
    w_mid = 0.5 * (f.omega_min + f.omega_max)
    ratio = f.by_direction["up"]["thrust"](w_mid) / f.by_direction["down"]["thrust"](w_mid)
    assert ratio == pytest.approx((1 + h) / (1 - h), abs=0.01)
    assert _covers(f.thrust, spec.K_t) and _covers(f.torque, spec.K_q)
    assert f.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.10)
    w = np.linspace(f.omega_min, f.omega_max, 100)
    t_max = spec.thrust(f.omega_max)
    assert np.max(np.abs(f.thrust(w) - spec.thrust(w))) < 0.02 * t_max   # within 2% of full scale
    upper = w > w_mid
    assert np.max(np.abs(f.thrust(w[upper]) / spec.thrust(w[upper]) - 1)) < h + 0.015


def test_no_constant_fit_with_hysteresis() -> None:
    spec = preset("water", seed=1)
    f = identify(synth_bench(spec), "water", IdentifyOptions(constant=False)).fit
    assert f.thrust.coef[2] == 0.0 and f.torque.coef[2] == 0.0
    assert f.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.03)
    assert f.torque.coef[0] == pytest.approx(spec.K_q[0], rel=0.03)


def test_untared_sensor_is_refused_and_tare_fixes_it() -> None:
    spec = preset("air", seed=4, **NO_HYSTERESIS, offset_thrust=0.8, offset_torque=0.0)
    data = synth_bench(spec)
    f = identify(data, "air").fit
    assert not f.ok
    assert any("thrust: K_t3 = 0.7" in p and "at zero rotor speed" in p for p in f.problems), f.problems
    r = identify(data, "air", IdentifyOptions(tare=True))
    assert r.fit.ok
    assert r.tare[0] == pytest.approx(0.8, abs=0.02)
    assert r.fit.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.03)


def test_reversed_torque_axis() -> None:
    spec = preset("water", seed=1, **NO_HYSTERESIS)
    data = synth_bench(spec)
    flipped = replace(data, torque=-data.torque)
    f = identify(flipped, "water").fit
    assert any("torque: negative curvature K_q1" in p for p in f.problems)
    g = identify(flipped, "water", IdentifyOptions(torque_sign=-1.0)).fit
    assert g.ok and g.torque.coef[0] == pytest.approx(spec.K_q[0], rel=0.03)


def test_unusable_recordings_are_data_errors() -> None:
    t = np.arange(0.0, 20.0, 1e-3)
    t_w = np.arange(0.005, 20.0, 0.02)
    sweep = 30 + 20 * np.sin(2 * np.pi * 0.2 * t)
    data = BenchData(path="sweep.csv", t=t, thrust=9e-3 * sweep ** 2, torque=1.4e-4 * sweep ** 2,
                     t_omega=t_w, omega=30 + 20 * np.sin(2 * np.pi * 0.2 * t_w))
    with pytest.raises(DataError, match=r"^sweep.csv: no steady-state segments found"):
        identify(data, "water")
    # a 50 Hz force stream cannot carry the 40 Hz stop band: it is averaged unfiltered (still a sweep)
    slow = BenchData(path="slow.csv", t=t[::20], thrust=data.thrust[::20], torque=data.torque[::20],
                     t_omega=t_w, omega=data.omega)
    with pytest.raises(DataError, match=r"^slow.csv: no steady-state segments found"):
        identify(slow, "water")
    few = synth_bench(preset("water", n_levels=2))
    with pytest.raises(DataError, match=r"^<synthetic>: forward: the 3 steady points span only 2 distinct speed levels "
                                        r"\(10, 49.0\d rad/s; .*\); a quadratic needs at least 4 \(3 with --no-constant\)$"):
        identify(few, "water")
    with pytest.raises(DataError, match="--tare needs a rest segment"):
        identify(synth_bench(preset("water", rest=0.3)), "water", IdentifyOptions(tare=True))


def test_jittered_force_time_base_is_resampled() -> None:
    spec = preset("water", seed=1, **NO_HYSTERESIS)
    data = synth_bench(spec)
    rng = np.random.default_rng(0)
    jitter = replace(data, t=data.t + rng.uniform(-2e-4, 2e-4, data.t.size))
    r = identify(jitter, "water")
    assert np.ptp(np.diff(r.t)) < 1e-9  # uniform after resampling
    assert r.fit.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.03)


def test_up_only_recording_reports_no_down_mape() -> None:
    """Only the way up: the fit follows the up branch ((1 + h) times the middle curve), MAPE down is n/a."""
    spec = preset("air", seed=1)
    d = synth_bench(spec)
    n = int(np.searchsorted(d.t, spec.rest + spec.n_levels * spec.hold))
    keep = d.t_omega < d.t[n - 1]
    up_only = replace(d, t=d.t[:n], thrust=d.thrust[:n], torque=d.torque[:n], t_throttle=d.t[:n],
                      throttle=d.throttle[:n], t_omega=d.t_omega[keep], omega=d.omega[keep])
    f = identify(up_only, "air").fit
    assert f.n_points == {"up": spec.n_levels, "down": 0}
    assert np.isnan(f.mape["thrust"]["down"]) and f.mape["thrust"]["up"] < 1.0
    w = np.linspace(f.omega_min, f.omega_max, 50)[25:]
    np.testing.assert_allclose(f.thrust(w) / spec.thrust(w), 1 + spec.hysteresis_thrust, atol=0.015)
