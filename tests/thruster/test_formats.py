"""Bench layouts other than the project's own: RCbenchmark-style exports, steady-point tables,
thrust-only data, reverse curves, units, and the refusals (too few speed levels, wide intervals)."""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.thruster import cli
from tjff_ocp.thruster.bench import G0, SteadyTable, read_bench
from tjff_ocp.thruster.pipeline import IdentifyOptions, identify

K_AIR = 1.11e-5        # N s^2 (the preset's air curve)
KQ_AIR = 1.72e-7       # N m s^2
RPM = math.pi / 30     # rpm -> rad/s
LBF = 4.4482216152605


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def _rcbench_csv(path: Path, levels_rpm: list[float], hold: float = 4.0, f_load: float = 6.7, f_row: float = 42.0,
                 thrust_unit: str = "gf", torque_unit: str = "N·m", torque: bool = True, noise: float = 0.01,
                 seed: int = 0, bom: bool = True) -> Path:
    """A synthetic RCbenchmark export: rows at f_row with speed, thrust and torque alternating on the
    load-cell rows at f_load, units in parentheses, a trailing comma on every line."""
    rng = np.random.default_rng(seed)
    to_unit = {"gf": 1 / (G0 * 1e-3), "kgf": 1 / G0, "N": 1.0, "lbf": 1 / LBF}[thrust_unit]
    q_unit = {"N·m": 1.0, "N mm": 1e3, "lbf in": 1 / (LBF * 0.0254)}[torque_unit]
    seq = [0.0] + list(levels_rpm) + [0.0]
    t_end = hold * len(seq)
    t = np.arange(0.0, t_end, 1 / f_row) + rng.uniform(0, 0.3 / f_row, int(np.ceil(t_end * f_row)))[: int(np.ceil(t_end * f_row))]
    t = np.sort(t)
    k = np.minimum((t // hold).astype(int), len(seq) - 1)
    w_cmd = np.array(seq)[k] * RPM
    tau = 0.08
    w = np.empty_like(w_cmd)
    w[0] = w_cmd[0]
    for i in range(1, t.size):
        a = math.exp(-(t[i] - t[i - 1]) / tau)
        w[i] = a * w[i - 1] + (1 - a) * w_cmd[i]
    T = K_AIR * w ** 2
    Q = KQ_AIR * w ** 2
    load_every = int(round(f_row / (2 * f_load)))   # thrust and torque alternate: each at f_load
    head = ["Time (s)", "ESC signal (µs)", "Torque (" + torque_unit + ")" if torque else "Voltage (V)",
            f"Thrust ({thrust_unit})", "Motor Electrical Speed (RPM)", "Motor Optical Speed (RPM)", "App message", ""]
    lines = [",".join(head)]
    for i in range(t.size):
        q_cell = T_cell = ""
        if i % load_every == 0:
            if (i // load_every) % 2 == 0:
                T_cell = f"{(T[i] + noise * rng.standard_normal()) * to_unit:.6g}"
            elif torque:
                q_cell = f"{(Q[i] + noise * 0.015 * rng.standard_normal()) * q_unit:.6g}"
        if not torque:
            q_cell = "16.0"
        lines.append(f"{t[i]:.5f},,{q_cell},{T_cell},{w[i] / RPM:.0f},0,,")
    path.write_text(("\ufeff" if bom else "") + "\n".join(lines) + "\n", encoding="utf-8")
    return path


LEVELS = [3000, 4500, 6000, 7000, 8000, 8600, 6500, 4000]


def test_rcbench_style_export_with_interleaved_rows_at_6_7_hz(tmp_path: Path) -> None:
    """Thrust and torque alternate on the 6.7 Hz load-cell rows: read at their own times, averaged
    unfiltered over the steps, the truth recovered."""
    p = _rcbench_csv(tmp_path / "Log.csv", LEVELS)
    b = read_bench(p)
    assert b.fmt == "rcbench" and b.t_torque is not None and not np.intersect1d(b.t, b.t_torque).size
    assert 6.0 < b.fs < 8.0 and 6.0 < b.fs_torque < 8.0 and 35 < b.fs_omega < 45
    r = identify(b, "air")
    assert r.ok and r.channels["thrust"].design is None and r.channels["torque"].design is None
    f = r.fit
    assert sum(f.n_points.values()) == len(LEVELS) and f.n_levels == len(LEVELS)
    assert [s.direction for s in r.fit_segments] == ["up"] * 6 + ["down"] * 2
    w = np.linspace(f.omega_min, f.omega_max, 50)
    np.testing.assert_allclose(f.thrust(w), K_AIR * w ** 2, rtol=0.02, atol=0.02)
    np.testing.assert_allclose(f.torque(w), KQ_AIR * w ** 2, rtol=0.03, atol=5e-4)
    assert f.mape["thrust"]["up"] < 1.0


@pytest.mark.parametrize("unit", ["gf", "kgf", "N", "lbf"])
def test_thrust_units_from_the_header(tmp_path: Path, unit: str) -> None:
    p = _rcbench_csv(tmp_path / f"{unit}.csv", LEVELS, thrust_unit=unit, noise=0.0)
    ref = read_bench(_rcbench_csv(tmp_path / "ref.csv", LEVELS, thrust_unit="N", noise=0.0))
    b = read_bench(p)
    np.testing.assert_allclose(b.thrust, ref.thrust, rtol=2e-5, atol=1e-6)   # 6 significant digits written
    assert b.thrust.max() == pytest.approx(K_AIR * (8600 * RPM) ** 2, rel=0.01)


@pytest.mark.parametrize("unit, factor", [("N·m", 1.0), ("N mm", 1e-3), ("lbf in", LBF * 0.0254)])
def test_torque_units_from_the_header(tmp_path: Path, unit: str, factor: float) -> None:
    text = f"Time (s),Thrust (N),Torque ({unit}),RPM\n" + "\n".join(
        f"{0.1 * i:.1f},1.0,{2.5:.6g},1000" for i in range(20)) + "\n"
    b = read_bench(_write(tmp_path / "q.csv", text))
    assert b.torque is not None and b.torque[0] == pytest.approx(2.5 * factor, rel=1e-12)
    assert b.omega[0] == pytest.approx(1000 * RPM)                # a bare 'RPM' header is rpm


def test_unknown_units_and_unnamed_columns_are_one_line_errors(tmp_path: Path) -> None:
    p = _write(tmp_path / "u.csv", "Time (s),Thrust (slug),RPM,\n0,1,1000,\n")
    with pytest.raises(DataError, match=r"^.*u.csv:1: Thrust \(slug\): unit \(slug\) not understood; expected one "
                                        r"of N, mN, gf, g, kgf, lbf, ozf$"):
        read_bench(p)
    p = _write(tmp_path / "v.csv", "Time (s),Thrust (N),RPM,\n0,1,1000,\n0.1,1,1000,7\n")
    with pytest.raises(DataError, match=r"v.csv:3: column 4: this column has no header but holds data \('7'\)"):
        read_bench(p)
    p = _write(tmp_path / "z.csv", "Time (s),Thrust (gf),Motor Electrical Speed (RPM),\n" + "\n".join(
        f"{0.1 * i:.1f},{i},0," for i in range(20)) + "\n")
    with pytest.raises(DataError, match=r"z.csv: Motor Electrical Speed \(RPM\): the rotor-speed column holds only zeros"):
        read_bench(p)
    p = _write(tmp_path / "w.csv", "t [s],omega [rad/s],thrust [N]\n" + "\n".join(f"{i},1,1" for i in range(20)))
    with pytest.raises(DataError, match=r"w.csv:1: does not look like an RCbenchmark export"):
        read_bench(p, fmt="rcbench")


def test_thrust_only_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = _rcbench_csv(tmp_path / "thrust_only.csv", LEVELS, torque=False)
    b = read_bench(p)
    assert b.torque is None and any("no torque column" in n for n in b.notes)
    r = identify(b, "air")
    assert r.ok and r.fit.torque is None and np.isnan(r.fit.mape["torque"]["up"])
    assert r.fit.thrust.coef[0] == pytest.approx(K_AIR, rel=0.15)
    parser = argparse.ArgumentParser(prog="tjff-ocp")
    cli.register(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "o"
    args = parser.parse_args(["fit-thruster", str(p), "--medium", "air", "--out", str(out), "--quiet"])
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "torque             not identified (no torque column)" in text
    assert "no vehicle-file fragment written: torque not identified" in text
    assert sorted(x.name for x in out.iterdir()) == ["fit.json", "fit_thrust.png", "signals.png", "steady_points.csv"]
    s = json.loads((out / "fit.json").read_text())
    assert s["torque"] is None and s["input"]["torque_identified"] is False and s["status"] == "ok"


def _t200_table(path: Path, signed: bool, k_fwd: float = 2.0e-3, k_rev: float = 1.5e-3, step_us: int = 4,
                torque: bool = False, scatter: float = 0.0, seed: int = 0) -> Path:
    """A manufacturer-style steady-point table: PWM 1100-1900 us, a dead band at 1470-1530 us,
    RPM (signed or magnitude only), thrust in kgf (negative in reverse)."""
    rng = np.random.default_rng(seed)
    pwm = np.arange(1100, 1901, step_us)
    mag = np.clip(np.abs(pwm - 1500) - 30, 0, None) * 9.0           # rpm
    sgn = np.sign(pwm - 1500)
    w = sgn * mag * RPM
    T = np.where(w >= 0, k_fwd, k_rev) * w * np.abs(w) * (1 + scatter * rng.standard_normal(w.size))
    head = " PWM (µs),RPM,Current (A),Force (Kg f)" + (",Torque (N·m)" if torque else "")
    rows = [f"{u},{(m * s if signed else m):.0f},1.0,{x / G0:.6g}" + (f",{1e-2 * x:.6g}" if torque else "")
            for u, m, s, x in zip(pwm, mag, sgn, T)]
    return _write(path, head + "\n" + "\n".join(rows) + "\n")


@pytest.mark.parametrize("signed", [True, False])
def test_steady_point_table_with_forward_and_reverse_curves(tmp_path: Path, signed: bool) -> None:
    """Rows 4 us apart stay separate points (no segmenting); reverse thrust gets its own curve."""
    p = _t200_table(tmp_path / "t200.csv", signed=signed)
    tab = read_bench(p)
    assert isinstance(tab, SteadyTable) and tab.throttle_unit == "us" and tab.torque is None
    assert tab.thrust.min() == pytest.approx(-1.5e-3 * (370 * 9 * RPM) ** 2, rel=1e-4)   # kgf -> N
    r = identify(tab, "water")
    assert r.ok and set(r.fits) == {"forward", "reverse"}
    mag = np.clip(np.abs(np.arange(1100, 1901, 4) - 1500) - 30, 0, None)
    n_rest = int(np.sum(mag <= 0.05 * mag.max()))          # --rest-frac 0.05: dead band and near it
    assert len(r.segments) == 201 and sum(s.direction == "rest" for s in r.segments) == n_rest
    assert sum(sum(f.n_points.values()) for f in r.fits.values()) == len(r.fit_segments) == 201 - n_rest
    fw, rv = r.fits["forward"], r.fits["reverse"]
    assert fw.thrust.coef[0] == pytest.approx(2.0e-3, rel=1e-3) and rv.thrust.coef[0] == pytest.approx(1.5e-3, rel=1e-3)
    assert rv.omega_max < 0 and rv.omega_min == pytest.approx(-370 * 9 * RPM, rel=1e-6)
    w = np.linspace(rv.omega_min, rv.omega_max, 20)
    assert np.all(rv.thrust(w) < 0)
    assert all(s.line > 1 for s in r.segments)                         # rows name their file line
    if not signed:
        assert any("taken as reverse rotation" in n for n in r.notes)


def test_table_cli_writes_reverse_curve_in_fit_json(tmp_path: Path) -> None:
    p = _t200_table(tmp_path / "t200.csv", signed=True, torque=True)
    parser = argparse.ArgumentParser(prog="tjff-ocp")
    cli.register(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "o"
    args = parser.parse_args(["fit-thruster", str(p), "--format", "table", "--medium", "water", "--out", str(out),
                              "--quiet"])
    assert args.func(args) == 0
    s = json.loads((out / "fit.json").read_text())
    assert s["input"]["format"] == "table" and set(s["branches"]) == {"forward", "reverse"}
    assert s["branches"]["reverse"]["thrust"]["coefficients"]["K_t1"]["value"] == pytest.approx(1.5e-3, rel=1e-3)
    assert s["branches"]["reverse"]["omega_range_rad_s"][1] < 0
    frag = (out / "thruster_water.yaml").read_text()
    assert "reverse curve was fitted too" in frag
    assert "signals.png" not in [x.name for x in out.iterdir()]
    only = tmp_path / "fwd"
    args = parser.parse_args(["fit-thruster", str(p), "--medium", "water", "--out", str(only), "--quiet",
                              "--no-plots", "--branches", "forward"])
    assert args.func(args) == 0
    assert set(json.loads((only / "fit.json").read_text())["branches"]) == {"forward"}


def test_fewer_than_three_speed_levels_is_refused(tmp_path: Path) -> None:
    """Six steps at two speeds (the case that once gave K_t1 +-538%): one line, no fit."""
    p = _rcbench_csv(tmp_path / "two.csv", [5000, 8000, 5000, 8000, 5000, 8000])
    with pytest.raises(DataError) as err:
        identify(read_bench(p), "air")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{p}: forward: the 6 steady points span only 2 distinct speed levels")
    assert "a quadratic needs at least 4 (3 with --no-constant)" in msg
    with pytest.raises(DataError, match="span only 2 distinct speed levels .* needs at least 3$"):
        identify(read_bench(p), "air", IdentifyOptions(constant=False))
    # a table whose rows repeat two speeds is refused the same way
    tab = _write(tmp_path / "tab.csv", "RPM,Thrust (N)\n" + "\n".join(
        f"{r},{K_AIR * (r * RPM) ** 2:.5g}" for r in [4000, 4010, 8000, 8020, 4005, 7990]) + "\n")
    with pytest.raises(DataError, match=r"tab.csv: forward: the 6 steady points span only 2 distinct speed levels"):
        identify(read_bench(tab), "air")


def test_wide_coefficient_intervals_are_refused(tmp_path: Path) -> None:
    p = _t200_table(tmp_path / "noisy.csv", signed=True, step_us=40, scatter=0.6, seed=3)
    r = identify(read_bench(p), "water", IdentifyOptions(branches="forward"))
    assert not r.ok
    assert any(x.startswith("thrust: K_t1 = ") and "(95% CI, limit +-50%, --max-ci)" in x for x in r.problems), r.problems
    loose = identify(read_bench(p), "water", IdentifyOptions(branches="forward", max_ci=50.0))
    assert not any("--max-ci" in x for x in loose.problems)


def test_help_names_formats_units_and_examples(capsys: pytest.CaptureFixture[str]) -> None:
    parser = argparse.ArgumentParser(prog="tjff-ocp")
    cli.register(parser.add_subparsers(dest="command", required=True))
    with pytest.raises(SystemExit):
        parser.parse_args(["fit-thruster", "--help"])
    text = " ".join(capsys.readouterr().out.split())    # argparse wraps the lines
    for needle in ("example:", "--format table", "Thrust (gf)", "[rad/s]", "--poles N", "--branches",
                   "--max-ci FRAC", "not filtered", "95% confidence"):
        assert needle in text, needle


def test_optical_probe_preferred_and_poles_convert_electrical_speed(tmp_path: Path) -> None:
    """Both probes: the optical one (mechanical) is used and the electrical/optical ratio noted;
    --speed electrical with --poles 14 divides the commutation rpm by 7 and gives the same speeds."""
    rows = [f"{0.05 * i:.2f},{1.0 + 0.01 * i:.3f},{7 * (3000 + 10 * i)},{3000 + 10 * i}," for i in range(40)]
    p = _write(tmp_path / "both.csv", "Time (s),Thrust (N),Motor Electrical Speed (RPM),Motor Optical Speed (RPM),\n"
               + "\n".join(rows) + "\n")
    opt = read_bench(p)
    assert opt.speed_source == "Motor Optical Speed (RPM)"
    assert any("electrical / optical speed = 7 (median)" in n for n in opt.notes)
    ele = read_bench(p, speed="electrical", poles=14)
    np.testing.assert_allclose(ele.omega, opt.omega, rtol=1e-12)
    assert ele.omega[0] == pytest.approx(3000 * RPM)
    with pytest.raises(DataError, match="--poles must be an even number"):
        read_bench(p, speed="electrical", poles=7)


def test_each_channel_filtered_at_its_own_rate() -> None:
    """1000 Hz thrust is filtered (3rd order at 1000 Hz); torque logged at 9.7 Hz on other rows is
    averaged unfiltered; both curves recovered. (9.7 Hz, not 10 Hz: the synthetic vibration lines
    at 60-120 Hz are multiples of 10 Hz and would alias to a constant offset per step, as they would
    on any load cell sampled without an anti-alias filter at a submultiple of the vibration.)"""
    from dataclasses import replace

    from tjff_ocp.thruster.synth import preset, synth_bench

    spec = preset("air", seed=1, hysteresis_thrust=0.0, hysteresis_torque=0.0, hysteresis_omega=0.0)
    d = synth_bench(spec)
    k = np.arange(3, d.t.size, 103)                    # 9.7 Hz, offset from the thrust rows
    slow = replace(d, torque=d.torque[k], t_torque=d.t[k] + 2e-4)
    r = identify(slow, "air")
    assert r.channels["thrust"].design is not None and r.channels["thrust"].design.order == 3
    assert r.channels["thrust"].design.fs == pytest.approx(1000.0)
    assert r.channels["torque"].design is None and r.channels["torque"].fs == pytest.approx(1000 / 103)
    assert r.ok
    assert r.fit.thrust.coef[0] == pytest.approx(spec.K_t[0], rel=0.03)
    w = np.linspace(0.5 * (r.fit.omega_min + r.fit.omega_max), r.fit.omega_max, 20)
    np.testing.assert_allclose(r.fit.torque(w), spec.torque(w), rtol=0.03)
    assert all(s.n_torque >= 10 for s in r.fit_segments)


def test_windows_1252_export_is_read_and_binary_files_refused(tmp_path: Path) -> None:
    rows = [f"{0.1 * i:.1f},,{100 + i},{3000 + 10 * i}," for i in range(20)]
    p = tmp_path / "cp.csv"
    p.write_bytes(("Time (s),ESC signal (µs),Thrust (gf),Motor Electrical Speed (RPM),\n" + "\n".join(rows)
                   + "\n").encode("cp1252"))
    b = read_bench(p)
    assert "not UTF-8: decoded as Windows-1252" in b.notes and b.thrust[0] == pytest.approx(0.1 * G0)
    q = tmp_path / "log.BIN"
    q.write_bytes(b"\xa3\x95\x80\x80\x00\x00" * 100)
    with pytest.raises(DataError, match=r"log.BIN: binary file, not a CSV table"):
        read_bench(q)


def test_project_format_round_trip_without_torque(tmp_path: Path) -> None:
    from dataclasses import replace

    from tjff_ocp.thruster.bench import write_bench_csv
    from tjff_ocp.thruster.synth import preset, synth_bench

    d = replace(synth_bench(preset("water", seed=2, n_levels=5, hold=3.0)), torque=None)
    p = tmp_path / "no_torque.csv"
    write_bench_csv(p, d)
    assert "torque" not in p.read_text().splitlines()[0]
    b = read_bench(p)
    assert b.fmt == "timeseries" and b.torque is None and b.t.size == d.t.size
    np.testing.assert_allclose(b.thrust, d.thrust, rtol=1e-5, atol=1e-6)
    r = identify(b, "water")
    assert r.ok and r.fit.torque is None
    w = np.linspace(0.5 * r.fit.omega_max, r.fit.omega_max, 10)       # +-3% hysteresis in this preset
    np.testing.assert_allclose(r.fit.thrust(w), 9.0e-3 * w ** 2, rtol=0.05)


def test_spreadsheet_title_line_above_the_header_is_skipped(tmp_path: Path) -> None:
    rows = "\n".join(f"{1500 + 10 * i},{100 * i},{0.001 * i * i:.4f}" for i in range(10))
    p = _write(tmp_path / "t.csv", "T200 performance at 16 V,,\n\n PWM (µs),RPM,Force (Kg f)\n" + rows + "\n")
    tab = read_bench(p)
    assert isinstance(tab, SteadyTable) and tab.lines[0] == 4 and tab.omega.size == 10
    assert "title line above the header skipped: T200 performance at 16 V" in tab.notes
    q = _write(tmp_path / "xy.csv", "A title\nx,y\n0,1\n")
    with pytest.raises(DataError, match=r"xy.csv:2: thrust: missing columns .* \(found: x, y\)$"):
        read_bench(q)
