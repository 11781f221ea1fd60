"""Reading and validating the bench CSV format; one-line errors for bad files."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.thruster.bench import align_to_force_time, read_bench_csv, write_bench_csv
from tjff_ocp.thruster.synth import preset, synth_bench

HEADER = "t [s],omega [rad/s],thrust [N],torque [N m]"


def _write(tmp_path: Path, text: str, name: str = "bench.csv") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _good_rows(n: int = 100, omega_every: int = 5) -> list[str]:
    return [f"{i * 1e-3:.3f},{'20' if i % omega_every == 0 else ''},{1.0 + 0.01 * i:.3f},0.05" for i in range(n)]


def test_round_trip_keeps_streams_and_rates(tmp_path: Path) -> None:
    data = synth_bench(preset("air", seed=3, hold=1.5, n_levels=5))
    p = tmp_path / "air.csv"
    write_bench_csv(p, data, comment="test\nsecond comment line")
    back = read_bench_csv(p)
    assert back.t.size == data.t.size
    assert back.fs == pytest.approx(1000.0, rel=1e-9)
    assert back.fs_omega == pytest.approx(50.0, rel=1e-9)
    np.testing.assert_allclose(back.t_omega, data.t_omega, atol=1e-6)   # exact times via t_omega
    np.testing.assert_allclose(back.omega, data.omega, rtol=1e-5)
    np.testing.assert_allclose(back.thrust, data.thrust, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(back.throttle, data.throttle, atol=1e-4)
    # without t_omega the speed sample is put on the nearest force row: <= half a force interval off
    write_bench_csv(p, data, with_t_omega=False)
    q = read_bench_csv(p)
    assert np.max(np.abs(q.t_omega - data.t_omega)) <= 0.5e-3 + 1e-9
    assert q.lines is not None and q.lines[0] == 2  # header on line 1


def test_units_in_headers_are_converted(tmp_path: Path) -> None:
    rows = [f"{i},{'600' if i % 20 == 0 else ''},{'0.5' if i % 20 == 0 else ''},2.0,0.01,7.7"
            for i in range(400)]
    p = _write(tmp_path, "T [ms], OMEGA [rpm],throttle [%],thrust [N],torque [Nm],Fx [N]\n" + "\n".join(rows) + "\n")
    b = read_bench_csv(p, gear_ratio=2.0)
    assert b.t[1] == pytest.approx(1e-3)                        # ms -> s
    assert b.omega[0] == pytest.approx(600 * 2 * math.pi / 60 / 2.0)  # rpm -> rad/s, through the gearbox
    assert b.throttle[0] == pytest.approx(0.005)                  # % -> fraction
    assert b.ignored_columns == ("Fx [N]",)
    omega_t, thr_t = align_to_force_time(b)
    assert omega_t.shape == b.t.shape and thr_t is not None and thr_t[5] == pytest.approx(0.005)


def test_alignment_interpolates_speed_onto_force_time() -> None:
    data = synth_bench(preset("water", seed=0, hold=1.0, n_levels=4, noise_omega=0.0))
    omega_t, _ = align_to_force_time(data)
    # a speed sample time lies between force samples: the interpolant passes through the samples
    np.testing.assert_allclose(np.interp(data.t_omega, data.t, omega_t), data.omega, rtol=0, atol=0.05)


@pytest.mark.parametrize("text, needles", [
    ("t [s],thrust [N],torque [N m]\n0,1,1\n", ["bench.csv:1: omega: missing column 'omega [rad/s]'"]),
    ("omega [rad/s],thrust [N]\n0,1\n", ["bench.csv:1: t: missing column 't [s]'", "--format table"]),
    ("t,x\n0,1\n", ["bench.csv:1: thrust: missing columns 'thrust [N]' (or 'Thrust (gf)'", "'omega [rad/s]' (or 'RPM'",
                     "(found: t, x)"]),
    ("t [s],omega [furlong/s],thrust [N],torque [N m]\n", ["bench.csv:1: omega [furlong/s]: unit (furlong/s) not "
                                                          "understood; expected one of rad/s, rpm, rev/s"]),
    ("Time (s),Thrust (stone),Motor Electrical Speed (RPM),\n", ["bench.csv:1: Thrust (stone): unit (stone) not understood",
                                                                 "gf", "kgf", "lbf"]),
    ("t [s],omega [rad/s],thrust [N],torque [kN m]\n", ["bench.csv:1: torque [kN m]: unit (kN m)"]),
    ("t [s],omega,thrust,thrust,torque\n", ["bench.csv:1", "thrust", "twice"]),
    ("t;omega;thrust;torque\n", ["bench.csv:1", "comma-separated"]),
    ("# only a comment\n", ["bench.csv", "no header row"]),
])
def test_bad_headers(tmp_path: Path, text: str, needles: list[str]) -> None:
    with pytest.raises(DataError) as err:
        read_bench_csv(_write(tmp_path, text))
    msg = str(err.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg


def _corrupt(rows: list[str], i: int, col: int, value: str) -> list[str]:
    cells = rows[i].split(",")
    cells[col] = value
    out = list(rows)
    out[i] = ",".join(cells)
    return out


@pytest.mark.parametrize("row, col, value, needles", [
    (40, 0, "0.0385", ["bench.csv:43", ": t:", "time must increase strictly", "0.0385 s follows 0.039 s"]),
    (10, 2, "nan", ["bench.csv:13", ": thrust:", "not a finite number ('nan')"]),
    (10, 1, "NaN", ["bench.csv:13", ": omega:", "not a finite number", "leave the cell empty"]),
    (17, 0, "", ["bench.csv:20", ": t:", "empty cell", "every row"]),
    (30, 3, "0.05x", ["bench.csv:33", ": torque:", "expected a number, got '0.05x'"]),
    (50, 1, "20,3", ["bench.csv:53", "expected 4 comma-separated fields, found 5"]),
    (50, 2, "inf", ["bench.csv:53", "thrust", "not a finite number"]),
])
def test_bad_rows_name_file_row_and_column(tmp_path: Path, row: int, col: int, value: str,
                                           needles: list[str]) -> None:
    rows = _corrupt(_good_rows(), row, col, value)
    # line numbers: comment on line 1, header on line 2, data row i on line i + 3
    p = _write(tmp_path, "# bench\n" + HEADER + "\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError) as err:
        read_bench_csv(p)
    msg = str(err.value)
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg


def test_missing_file_gap_and_too_few_speed_samples(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="nope.csv: file not found"):
        read_bench_csv(tmp_path / "nope.csv")
    rows = _good_rows()
    rows[60] = "0.500," + rows[60].split(",", 1)[1]
    rows = rows[:61]
    with pytest.raises(DataError, match=r"bench.csv:63: t: gap of 0.441 s in the thrust stream"):
        read_bench_csv(_write(tmp_path, "# c\n" + HEADER + "\n" + "\n".join(rows) + "\n"))
    with pytest.raises(DataError, match=r"bench.csv: omega: only 2 rotor-speed samples"):
        read_bench_csv(_write(tmp_path, HEADER + "\n" + "\n".join(_good_rows(100, 50)) + "\n"))


def test_speed_time_column_must_increase(tmp_path: Path) -> None:
    rows = [f"{i * 1e-3:.3f},20,{(i * 1e-3 if i != 25 else 0.0):.4f},1.0,0.05" if i % 5 == 0
            else f"{i * 1e-3:.3f},,,1.0,0.05" for i in range(100)]
    p = _write(tmp_path, "t [s],omega [rad/s],t_omega [s],thrust [N],torque [N m]\n" + "\n".join(rows) + "\n")
    with pytest.raises(DataError, match=r"bench.csv:27: t_omega: time must increase strictly"):
        read_bench_csv(p)
