"""The bench CSV format: reading, validating, writing, and aligning the rate-separate streams.

A bench file is one comma-separated table whose rows follow the force/torque sensor (the fast
stream, e.g. 1000 Hz). The rotor-speed sensor (e.g. 50 Hz) fills its column only on the rows
where it sampled; the other cells of that column are empty. The format is documented in
``docs/thruster_identification.md``:

=================  ========  ===========================================================
column             required  meaning (units accepted in brackets; SI if no unit)
=================  ========  ===========================================================
``t``              yes       force-sensor sample time [s] (or [ms]); strictly increasing
``thrust``         yes       thrust along the propulsion axis [N]; every row
``torque``         yes       reaction torque about the rotor axis [N m]; every row
``omega``          yes       propeller speed [rad/s] (or [rpm], [rev/s]); empty where the
                             speed sensor did not sample
``t_omega``        no        exact time [s] of the speed sample on that row (else ``t``)
``throttle``       no        commanded throttle [-] (fraction) or [%]; empty cells are held
=================  ========  ===========================================================

Lines starting with ``#`` are comments. Other columns (e.g. the remaining axes of a six-axis
sensor) are ignored and listed in :attr:`BenchData.ignored_columns`. Every problem raises
:class:`~tjff_ocp.errors.DataError` naming the file, the line and the column.
"""
from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError

__all__ = ["BenchData", "read_bench_csv", "write_bench_csv", "align_to_force_time", "COLUMNS"]

#: Canonical column -> accepted units and their factor to SI.
COLUMNS: dict[str, dict[str, float]] = {
    "t": {"s": 1.0, "ms": 1e-3},
    "thrust": {"N": 1.0},
    "torque": {"N m": 1.0, "N*m": 1.0, "Nm": 1.0, "N.m": 1.0},
    "omega": {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi},
    "t_omega": {"s": 1.0, "ms": 1e-3},
    "throttle": {"-": 1.0, "1": 1.0, "%": 0.01},
}
_REQUIRED = ("t", "thrust", "torque", "omega")
_SI_UNIT = {"t": "s", "thrust": "N", "torque": "N m", "omega": "rad/s", "t_omega": "s", "throttle": "-"}
_HEADER_RE = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")
#: Largest tolerated gap in the force stream, in median sample intervals.
MAX_GAP_SAMPLES = 20


@dataclass(frozen=True)
class BenchData:
    """One bench recording in SI units, each stream on its own time base.

    Attributes
    ----------
    path
        Source file (for error messages and provenance).
    t
        Force/torque sample times [s], shape (n,), strictly increasing.
    thrust, torque
        Thrust [N] and reaction torque [N m] on ``t``, shape (n,).
    t_omega
        Rotor-speed sample times [s], shape (m,), strictly increasing.
    omega
        Propeller speed [rad/s] on ``t_omega``, shape (m,).
    t_throttle, throttle
        Throttle command [-] and its times [s], or ``None`` if the file has no throttle column.
    ignored_columns
        Header names that are not part of the format.
    lines
        1-based file line of each force row, shape (n,) (used to name rows in errors).
    """

    path: str
    t: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    t_omega: np.ndarray
    omega: np.ndarray
    t_throttle: np.ndarray | None = None
    throttle: np.ndarray | None = None
    ignored_columns: tuple[str, ...] = ()
    lines: np.ndarray | None = field(default=None, repr=False)

    @property
    def fs(self) -> float:
        """Force-stream sample rate [Hz] (from the median sample interval)."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def fs_omega(self) -> float:
        """Rotor-speed sample rate [Hz] (from the median sample interval)."""
        return float(1.0 / np.median(np.diff(self.t_omega)))

    @property
    def duration(self) -> float:
        """Recording length [s]."""
        return float(self.t[-1] - self.t[0])


def _parse_header(path: str, header: list[str], line: int) -> tuple[dict[str, int], dict[str, float], list[str]]:
    """Map canonical column names to indices and SI factors; list ignored columns."""
    index: dict[str, int] = {}
    factor: dict[str, float] = {}
    ignored: list[str] = []
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        raise DataError(path, "expected comma-separated columns (found ';' or tab separators)", line=line)
    for i, raw in enumerate(header):
        m = _HEADER_RE.match(raw)
        if not m:
            raise DataError(path, f"cannot read column header {raw!r}; expected 'name' or 'name [unit]'", line=line)
        name, unit = m.group(1).strip().lower(), m.group(2)
        if name not in COLUMNS:
            ignored.append(raw.strip())
            continue
        if name in index:
            raise DataError(path, "column appears twice", key=name, line=line)
        units = COLUMNS[name]
        if unit is None or unit == "":
            f = 1.0
        else:
            match = [u for u in units if u.lower() == unit.lower()]
            if not match:
                raise DataError(path, f"unit [{unit}] not understood; expected one of "
                                f"{', '.join('[' + u + ']' for u in units)}", key=name, line=line)
            f = units[match[0]]
        index[name] = i
        factor[name] = f
    missing = [name for name in _REQUIRED if name not in index]
    if missing:
        found = ", ".join(h.strip() for h in header) or "none"
        what = ", ".join(f"'{m} [{_SI_UNIT[m]}]'" for m in missing)
        raise DataError(path, f"missing column{'s' if len(missing) > 1 else ''} {what} (found: {found})",
                        key=missing[0], line=line)
    return index, factor, ignored


def _number(path: str, cell: str, name: str, line: int) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DataError(path, f"expected a number, got {cell.strip()!r}", key=name, line=line) from None
    if not math.isfinite(v):
        hint = ("; leave the cell empty where the sensor did not sample"
                if name in ("omega", "t_omega", "throttle") else "")
        raise DataError(path, f"not a finite number ({cell.strip()!r}){hint}", key=name, line=line)
    return v


def _check_increasing(path: str, t: np.ndarray, lines: np.ndarray, name: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(path, f"time must increase strictly: {t[k]:.6g} s follows {t[k - 1]:.6g} s",
                        key=name, line=int(lines[k]))


def read_bench_csv(path: str | Path, gear_ratio: float = 1.0) -> BenchData:
    """Read and validate a bench CSV file (see the module docstring for the format).

    Parameters
    ----------
    path
        The bench file.
    gear_ratio
        Measured speed / propeller speed (use it when the sensor sits on the motor side of a
        gearbox); ``omega`` is divided by it.

    Returns
    -------
    BenchData
        The streams in SI units.

    Raises
    ------
    DataError
        Missing file or columns, unknown units, non-numeric or non-finite cells, missing force
        values, non-increasing time, large gaps in the force stream, or too few speed samples.
    """
    p = str(path)
    if not Path(path).is_file():
        raise DataError(p, "file not found")
    if not gear_ratio > 0:
        raise DataError(p, f"gear ratio must be > 0 (got {gear_ratio})")
    t: list[float] = []
    thrust: list[float] = []
    torque: list[float] = []
    rows: list[int] = []
    t_om: list[float] = []
    om: list[float] = []
    om_rows: list[int] = []
    t_thr: list[float] = []
    thr: list[float] = []
    index: dict[str, int] | None = None
    with open(path, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        try:
            for row in reader:
                line = reader.line_num
                if not row or all(c.strip() == "" for c in row) or row[0].lstrip().startswith("#"):
                    continue
                if index is None:
                    index, factor, ignored = _parse_header(p, row, line)
                    ncol = len(row)
                    i_t, i_T, i_Q, i_w = (index[k] for k in _REQUIRED)
                    i_tw = index.get("t_omega")
                    i_u = index.get("throttle")
                    continue
                if len(row) != ncol:
                    raise DataError(p, f"expected {ncol} comma-separated fields, found {len(row)}", line=line)
                for name, i in (("t", i_t), ("thrust", i_T), ("torque", i_Q)):
                    if row[i].strip() == "":
                        raise DataError(p, "empty cell; the force-sensor channels t, thrust, torque "
                                        "must be given on every row", key=name, line=line)
                ti = _number(p, row[i_t], "t", line) * factor["t"]
                t.append(ti)
                thrust.append(_number(p, row[i_T], "thrust", line) * factor["thrust"])
                torque.append(_number(p, row[i_Q], "torque", line) * factor["torque"])
                rows.append(line)
                if row[i_w].strip() != "":
                    om.append(_number(p, row[i_w], "omega", line) * factor["omega"] / gear_ratio)
                    om_rows.append(line)
                    if i_tw is not None and row[i_tw].strip() != "":
                        t_om.append(_number(p, row[i_tw], "t_omega", line) * factor["t_omega"])
                    elif i_tw is not None:
                        raise DataError(p, "omega is given but t_omega is empty", key="t_omega", line=line)
                    else:
                        t_om.append(ti)
                if i_u is not None and row[i_u].strip() != "":
                    t_thr.append(ti)
                    thr.append(_number(p, row[i_u], "throttle", line) * factor["throttle"])
        except csv.Error as exc:
            raise DataError(p, f"CSV syntax error: {exc}", line=reader.line_num) from None
        except UnicodeDecodeError:
            raise DataError(p, "not a UTF-8 text file") from None
    if index is None:
        raise DataError(p, "no header row; expected columns t [s], omega [rad/s], thrust [N], torque [N m]")
    if len(t) < 2:
        raise DataError(p, f"only {len(t)} data rows; expected a recording")
    ta = np.asarray(t)
    la = np.asarray(rows)
    _check_increasing(p, ta, la, "t")
    dt = np.diff(ta)
    med = float(np.median(dt))
    big = np.flatnonzero(dt > MAX_GAP_SAMPLES * med)
    if big.size:
        k = int(big[0]) + 1
        raise DataError(p, f"gap of {dt[k - 1]:.4g} s in the force stream (median interval {med:.4g} s); "
                        "split the recording or fill the gap", key="t", line=int(la[k]))
    if len(om) < 10:
        raise DataError(p, f"only {len(om)} rotor-speed samples; expected the speed sensor's samples "
                        "on the rows where it sampled", key="omega")
    toa = np.asarray(t_om)
    _check_increasing(p, toa, np.asarray(om_rows), "t_omega" if "t_omega" in index else "t")
    throttle = np.asarray(thr) if thr else None
    t_throttle = np.asarray(t_thr) if thr else None
    return BenchData(path=p, t=ta, thrust=np.asarray(thrust), torque=np.asarray(torque),
                     t_omega=toa, omega=np.asarray(om), t_throttle=t_throttle, throttle=throttle,
                     ignored_columns=tuple(ignored), lines=la)


def write_bench_csv(path: str | Path, data: BenchData, with_t_omega: bool = True, comment: str = "") -> None:
    """Write ``data`` in the bench format (speed samples on the nearest force row).

    Parameters
    ----------
    path
        Output file (overwritten).
    data
        The streams. Each speed sample is written on the force row nearest in time; with
        ``with_t_omega`` its exact time goes into the ``t_omega [s]`` column.
    with_t_omega
        Write the ``t_omega`` column (otherwise the speed sample time is quantized to ``t``).
    comment
        Text written as ``#`` comment lines before the header.
    """
    n = data.t.size
    k = np.clip(np.searchsorted(data.t, data.t_omega), 1, n - 1)
    k = np.where(np.abs(data.t[k - 1] - data.t_omega) <= np.abs(data.t[k] - data.t_omega), k - 1, k)
    if np.unique(k).size != k.size:
        raise ValueError("two speed samples fall on one force row; the speed stream must be slower")
    omega_cells = [""] * n
    tw_cells = [""] * n
    for j, kk in enumerate(k):
        omega_cells[kk] = f"{data.omega[j]:.6g}"
        tw_cells[kk] = f"{data.t_omega[j]:.6f}"
    thr_cells: list[str] | None = None
    if data.throttle is not None and data.t_throttle is not None:
        thr_on_t = np.interp(data.t, data.t_throttle, data.throttle)
        thr_cells = [f"{u:.4g}" for u in thr_on_t]
    header = ["t [s]", "omega [rad/s]"] + (["t_omega [s]"] if with_t_omega else []) + \
        (["throttle [-]"] if thr_cells is not None else []) + ["thrust [N]", "torque [N m]"]
    with open(path, "w", newline="") as fh:
        for c in comment.splitlines():
            fh.write(f"# {c}\n")
        fh.write(",".join(header) + "\n")
        parts = []
        for i in range(n):
            cells = [f"{data.t[i]:.6f}", omega_cells[i]]
            if with_t_omega:
                cells.append(tw_cells[i])
            if thr_cells is not None:
                cells.append(thr_cells[i])
            cells += [f"{data.thrust[i]:.6g}", f"{data.torque[i]:.6g}"]
            parts.append(",".join(cells))
        fh.write("\n".join(parts) + "\n")


def align_to_force_time(data: BenchData) -> tuple[np.ndarray, np.ndarray | None]:
    """Resample the rotor speed (and throttle) onto the force time base.

    The speed is interpolated linearly between its own sample times (held constant before
    the first and after the last sample); the throttle, a piecewise-constant command, is held
    from its last given value.

    Parameters
    ----------
    data
        The bench recording.

    Returns
    -------
    omega_t : ndarray, shape (n,)
        Rotor speed [rad/s] at ``data.t``.
    throttle_t : ndarray, shape (n,) or None
        Throttle [-] at ``data.t``, or ``None``.
    """
    omega_t = np.interp(data.t, data.t_omega, data.omega)
    throttle_t = None
    if data.throttle is not None and data.t_throttle is not None:
        j = np.clip(np.searchsorted(data.t_throttle, data.t, side="right") - 1, 0, data.throttle.size - 1)
        throttle_t = data.throttle[j]
    return omega_t, throttle_t
