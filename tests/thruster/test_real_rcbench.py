"""fit-thruster on a real RCbenchmark export (../shared/real, licence in its README.md).

The file: a 7-inch DALPROP T7056 three-blade propeller in air at 16 V on an RCbenchmark stand, a
throttle staircase of 19 steps up and 2 down; thrust in gf and torque in N m on alternating rows
of a 6.7 Hz load cell, the electrical speed at about 42 Hz, a trailing comma on every line.
Everything this test compares against is recomputed here from the raw rows with the csv module.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import median_filter

from tjff_ocp.thruster import cli
from tjff_ocp.thruster.bench import G0, read_bench
from tjff_ocp.thruster.pipeline import identify

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "real"
FILE = REAL / "rcbench_T7056_2019-11-05.csv"
RHO_AIR = 1.2          # kg/m^3 (indoor air, 1.16-1.23 between 30 and 15 degC)
D_PROP = 7 * 0.0254    # m


def _raw() -> dict[str, np.ndarray]:
    assert FILE.is_file(), f"{FILE} missing: the real test files live in ../shared/real beside the clone"
    with open(FILE, newline="", encoding="utf-8-sig") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]

    def col(name: str) -> np.ndarray:
        j = head.index(name)
        return np.array([float(r[j]) if r[j].strip() else np.nan for r in rows[1:]])

    return {"t": col("Time (s)"), "thrust": col("Thrust (gf)") * G0 * 1e-3, "torque": col("Torque (N·m)"),
            "rpm": col("Motor Electrical Speed (RPM)")}


def _raw_steps(raw: dict[str, np.ndarray]) -> list[tuple[float, float, float]]:
    """The staircase from the raw speed: runs within 1.5% (after a 9-sample median against the
    probe's drop-outs) held at least 1.5 s: (t_start, t_end, median rpm)."""
    t, rpm = raw["t"], raw["rpm"]
    rm = median_filter(rpm, size=9, mode="nearest")
    steps, a = [], 0
    for k in range(1, t.size + 1):
        if k == t.size or abs(rm[k] - rm[a]) > 0.015 * max(rm[a], 100.0):
            if t[k - 1] - t[a] >= 1.5:
                steps.append((float(t[a]), float(t[k - 1]), float(np.median(rpm[a:k]))))
            a = k
    return steps


@pytest.fixture(scope="module")
def raw() -> dict[str, np.ndarray]:
    return _raw()


@pytest.fixture(scope="module")
def ident():  # type: ignore[no-untyped-def]
    return identify(read_bench(FILE), "air")


def test_export_is_read_with_units_and_interleaved_rows(raw) -> None:  # type: ignore[no-untyped-def]
    b = read_bench(FILE)
    assert b.fmt == "rcbench" and b.speed_source.startswith("Motor Electrical Speed (RPM)")
    has_T, has_Q = ~np.isnan(raw["thrust"]), ~np.isnan(raw["torque"])
    assert not np.any(has_T & has_Q)                      # thrust and torque never on the same row
    assert b.t.size == int(has_T.sum()) == 831 and b.torque is not None and b.torque.size == int(has_Q.sum())
    np.testing.assert_allclose(b.thrust, raw["thrust"][has_T], rtol=1e-12)     # gf -> N
    np.testing.assert_allclose(b.t_torque, raw["t"][has_Q])                   # torque at its own times
    assert 6.0 < b.fs < 7.5 and 6.0 < b.fs_torque < 7.5 and 35 < b.fs_omega < 50
    assert b.omega.max() == pytest.approx(np.nanmax(raw["rpm"]) * math.pi / 30, rel=1e-9)   # rpm -> rad/s
    assert any("taken as mechanical rpm" in n for n in b.notes)
    assert any("holds only zeros" in n for n in b.notes)   # the optical column is empty
    assert b.throttle is None                               # 'ESC signal (us)' is empty in this export


def test_segments_are_the_staircase_steps(raw, ident) -> None:  # type: ignore[no-untyped-def]
    steps = [s for s in _raw_steps(raw) if s[2] > 0]
    assert len(steps) == 21
    used = ident.fit_segments
    assert len(used) == 21
    assert [s.direction for s in used] == ["up"] * 19 + ["down"] * 2
    for seg, (a, b, rpm) in zip(used, steps):
        assert a <= seg.t_start < seg.t_stop <= b + 0.1
        assert seg.t_stop - seg.t_start >= 1.0
        assert seg.omega == pytest.approx(rpm * math.pi / 30, rel=0.01)
        assert seg.n_thrust >= 10 and seg.n_torque >= 10    # 6.7 Hz: averaged, not filtered
    assert "thrust" in ident.channels and ident.channels["thrust"].design is None


def test_air_thrust_curve_is_physical(raw, ident) -> None:  # type: ignore[no-untyped-def]
    f = ident.fit
    assert ident.ok and list(ident.fits) == ["forward"]
    # thrust coefficient C_T = T / (rho n^2 D^4): 0.08-0.20 is the range of 2- and 3-blade small
    # propellers in static thrust (UIUC propeller data); the omega^2 term alone is K_t1 (2 pi)^2 / (rho D^4)
    c_t1 = f.thrust.coef[0] * (2 * math.pi) ** 2 / (RHO_AIR * D_PROP ** 4)
    assert 0.10 < c_t1 < 0.20
    for s in ident.fit_segments:
        n = s.omega / (2 * math.pi)
        assert 0.08 < s.thrust / (RHO_AIR * n ** 2 * D_PROP ** 4) < 0.20
    w = np.linspace(f.omega_min, f.omega_max, 200)
    assert np.all(f.thrust.slope(w) > 0) and np.all(f.thrust(w) > 0)     # monotone, positive
    assert np.all(f.torque.slope(w) > 0)
    assert f.thrust.ci95[0, 1] - f.thrust.coef[0] < 0.1 * f.thrust.coef[0]   # K_t1 known to 10%
    # MAPE: the steady means are known to < 0.5% (standard errors of ~20 samples; see below), so the
    # MAPE measures the quadratic's misfit and the hysteresis; the paper reports 4-13% on its own
    # bench. Above 5% the segments would be mixing transients into the steady points.
    assert f.mape["thrust"]["up"] < 5.0 and f.mape["thrust"]["down"] < 5.0
    assert f.mape["torque"]["up"] < 5.0 and f.mape["torque"]["down"] < 5.0


def test_top_step_matches_the_raw_rows(raw, ident) -> None:  # type: ignore[no-untyped-def]
    a, b, rpm = max(_raw_steps(raw), key=lambda s: s[2])
    sel = (raw["t"] >= a + 1.0) & (raw["t"] <= b) & ~np.isnan(raw["thrust"])   # 1 s to settle
    x = raw["thrust"][sel]
    n = x.size
    se = float(np.std(x, ddof=1) / np.sqrt(n))
    drift = abs(float(np.mean(x[: n // 2]) - np.mean(x[n // 2:])))   # change within the step
    top = max(ident.fit_segments, key=lambda s: s.omega)
    # the steady point is the mean of the same rows (a sub-window): within 3 standard errors + drift
    assert top.thrust == pytest.approx(float(np.mean(x)), abs=3 * se + drift)
    # the curve at the step's speed: also allow the curve's own residual scatter (RMS of the fit)
    w_top = rpm * math.pi / 30
    assert float(ident.fit.thrust(w_top)) == pytest.approx(float(np.mean(x)),
                                                          abs=3 * se + drift + 2 * ident.fit.thrust.rmse)
    assert abs(float(ident.fit.thrust(w_top)) / np.mean(x) - 1) < 0.02


def test_command_line_on_the_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import argparse

    parser = argparse.ArgumentParser(prog="tjff-ocp")
    cli.register(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "t7056"
    args = parser.parse_args(["fit-thruster", str(FILE), "--medium", "air", "--out", str(out), "--no-plots"])
    assert args.func(args) == 0
    s = json.loads((out / "fit.json").read_text())
    assert s["status"] == "ok" and s["input"]["format"] == "rcbench" and s["input"]["torque_identified"]
    assert s["filter"]["thrust"]["filtered"] is False and "averaged" in s["filter"]["thrust"]["reason"]
    assert (out / "thruster_air.yaml").exists()
    text = capsys.readouterr()
    assert "forward curve (21 steady points, 20 speed levels)" in text.out
    assert "thrust at 6.63 Hz is not filtered" in text.err
    # --poles divides the electrical speed by the pole pairs: K_t1 scales by (N/2)^2
    out2 = tmp_path / "poles"
    args = parser.parse_args(["fit-thruster", str(FILE), "--medium", "air", "--out", str(out2), "--no-plots",
                              "--quiet", "--poles", "4", "--max-ci", "1"])
    assert args.func(args) == 0
    s2 = json.loads((out2 / "fit.json").read_text())
    k1, k2 = (d["thrust"]["coefficients"]["K_t1"]["value"] for d in (s, s2))
    assert k2 == pytest.approx(4 * k1, rel=1e-6)
