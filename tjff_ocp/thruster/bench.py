"""Bench files: reading, validating, writing, and aligning the rate-separate streams.

Three layouts are read (``docs/thruster_identification.md`` is the user's guide):

* **time series** (the project's own format): one comma-separated table with a time column. Each
  channel (thrust, torque, rotor speed, command) fills its cells only on the rows where its
  sensor sampled; the other cells are empty. Every channel keeps its own sample times, so a
  1000 Hz force sensor and a 50 Hz speed sensor, or a 6.7 Hz load cell whose thrust and torque
  come on different rows, are all read as they were measured.
* **RCbenchmark / Tyto exports**: a time series with the stand software's column names and units
  in parentheses (``Time (s)``, ``Thrust (gf)``, ``Torque (N·m)``, ``Motor Electrical Speed (RPM)``,
  ``Motor Optical Speed (RPM)``, ``ESC signal (µs)``), a trailing comma on every line (an empty
  last header), a UTF-8 byte-order mark.
* **steady-point tables** (a manufacturer's table such as the T200's): one row per steady point
  (command, rotor speed, thrust, optional torque), no time column. Read into :class:`SteadyTable`.

Columns are recognised by name (case-insensitive; ``name [unit]`` or ``name (unit)``):

==================  =====================================  ==========================================
channel             header names                            units (SI if none)
==================  =====================================  ==========================================
time                ``t``, ``time``                         s, ms, us
thrust              ``thrust``, ``force``                   N, mN, gf (g), kgf (kg, Kg f), lbf, ozf
torque (optional)   ``torque``                              N m (N·m, Nm, N*m, N.m), N mm, mN m,
                                                            kgf cm, gf cm, lbf in, lbf ft, ozf in
rotor speed         ``omega``, ``speed``, ``rpm``,          rad/s, rpm, rev/s
                    ``motor speed``, ``rotation speed``
electrical speed    ``motor electrical speed``              rpm (see ``poles``)
optical speed       ``motor optical speed``                 rpm
speed sample time   ``t_omega``                             s, ms
command (optional)  ``throttle``, ``esc signal``, ``esc``,  fraction (-, 1), %, us
                    ``pwm``, ``command``
==================  =====================================  ==========================================

Lines starting with ``#`` are comments. Other columns are ignored and listed in
``ignored_columns``. A header cell may be empty only if its column holds no data (the trailing
comma of RCbenchmark exports). Every problem raises :class:`~tjff_ocp.errors.DataError` naming
the file, the line and the column, in one line.
"""
from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError

__all__ = ["BenchData", "SteadyTable", "read_bench", "read_bench_csv", "write_bench_csv",
           "align_to_force_time", "COLUMNS", "FORMATS", "G0"]

#: Standard gravity [m/s^2] (gram-force and kilogram-force to newtons).
G0 = 9.80665
_LBF = 4.4482216152605
_OZF = _LBF / 16.0
_INCH = 0.0254
#: File layouts understood by :func:`read_bench`.
FORMATS = ("auto", "timeseries", "rcbench", "table")

#: Canonical channel -> {normalized unit: factor to SI}. ``throttle`` keeps its unit (see
#: :attr:`BenchData.throttle_unit`): a fraction, a percentage (-> fraction) or microseconds.
COLUMNS: dict[str, dict[str, float]] = {
    "t": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "thrust": {"n": 1.0, "mn": 1e-3, "gf": G0 * 1e-3, "g": G0 * 1e-3, "kgf": G0, "kg": G0,
               "lbf": _LBF, "lb": _LBF, "ozf": _OZF, "oz": _OZF},
    "torque": {"nm": 1.0, "nmm": 1e-3, "mnm": 1e-3, "kgfcm": G0 * 1e-2, "gfcm": G0 * 1e-5,
               "lbfin": _LBF * _INCH, "inlbf": _LBF * _INCH, "lbfft": _LBF * 12 * _INCH,
               "ftlbf": _LBF * 12 * _INCH, "ozfin": _OZF * _INCH, "ozin": _OZF * _INCH},
    "omega": {"rad/s": 1.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi},
    "omega_electrical": {"rpm": 2.0 * math.pi / 60.0},
    "omega_optical": {"rpm": 2.0 * math.pi / 60.0, "rad/s": 1.0},
    "t_omega": {"s": 1.0, "ms": 1e-3},
    "throttle": {"-": 1.0, "1": 1.0, "%": 0.01, "us": 1.0},
}
#: Units shown in error messages.
_SHOWN = {"t": "s, ms, us", "thrust": "N, mN, gf, g, kgf, lbf, ozf",
          "torque": "N m (N·m, Nm), N mm, mN m, kgf cm, gf cm, lbf in, lbf ft, ozf in",
          "omega": "rad/s, rpm, rev/s", "omega_electrical": "RPM", "omega_optical": "RPM, rad/s",
          "t_omega": "s, ms", "throttle": "- (fraction), %, us (PWM)"}
#: Header name (lower case, single spaces) -> canonical channel.
_ALIASES = {"t": "t", "time": "t", "thrust": "thrust", "force": "thrust", "torque": "torque",
            "omega": "omega", "speed": "omega", "rotor speed": "omega", "propeller speed": "omega",
            "rpm": "omega", "motor speed": "omega", "rotation speed": "omega",
            "motor electrical speed": "omega_electrical", "electrical speed": "omega_electrical",
            "motor optical speed": "omega_optical", "optical speed": "omega_optical",
            "t_omega": "t_omega", "throttle": "throttle", "esc signal": "throttle", "esc": "throttle",
            "pwm": "throttle", "command": "throttle"}
#: Unit implied by a header name without a unit.
_IMPLIED_UNIT = {"rpm": "rpm", "pwm": "us", "esc": "us", "motor electrical speed": "rpm", "electrical speed": "rpm",
                 "motor optical speed": "rpm", "optical speed": "rpm"}
#: Columns only the RCbenchmark / Tyto software writes (for format detection).
_RCBENCH_NAMES = ("motor electrical speed", "motor optical speed", "esc signal")
_HEADER_RE = re.compile(r"^\s*(?P<name>[^\[\](]*?)\s*(?:[\[(]\s*(?P<unit>[^\])]*?)\s*[\])])?\s*$")
#: Largest tolerated gap in the thrust stream, in median sample intervals.
MAX_GAP_SAMPLES = 20


def _norm_unit(unit: str) -> str:
    u = unit.strip().lower().replace("µ", "u").replace("μ", "u")
    if u in ("-", "%"):
        return u
    return re.sub(r"[\s·*.\-⋅]", "", u)


@dataclass(frozen=True)
class BenchData:
    """One bench time series in SI units, each channel on its own sample times.

    Attributes
    ----------
    path
        Source file (for error messages and provenance).
    t
        Thrust sample times [s], shape (n,), strictly increasing.
    thrust
        Thrust along the propulsion axis [N] at ``t``, shape (n,).
    torque
        Reaction torque [N m], shape (k,), at ``t_torque`` (or at ``t`` when ``t_torque`` is
        ``None``); ``None`` when the file has no torque (thrust-only data).
    t_omega
        Rotor-speed sample times [s], shape (m,), strictly increasing.
    omega
        Propeller speed [rad/s] at ``t_omega``, shape (m,).
    t_throttle, throttle
        Command and its times [s], or ``None`` without a command column.
    ignored_columns
        Header names that are not part of the format.
    lines
        1-based file line of each thrust sample, shape (n,) (used to name rows in errors).
    t_torque
        Torque sample times [s] when they differ from ``t`` (interleaved rows), else ``None``.
    throttle_unit
        ``"-"`` (fraction) or ``"us"`` (PWM pulse width).
    fmt
        The layout read: ``"timeseries"`` or ``"rcbench"``.
    speed_source
        The column the rotor speed came from and how it was converted.
    notes
        Assumptions and conversions a user should know about (written to ``fit.json``).
    """

    path: str
    t: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray | None
    t_omega: np.ndarray
    omega: np.ndarray
    t_throttle: np.ndarray | None = None
    throttle: np.ndarray | None = None
    ignored_columns: tuple[str, ...] = ()
    lines: np.ndarray | None = field(default=None, repr=False)
    t_torque: np.ndarray | None = None
    throttle_unit: str = "-"
    fmt: str = "timeseries"
    speed_source: str = "omega"
    notes: tuple[str, ...] = ()

    @property
    def has_torque(self) -> bool:
        """True when the recording has a torque channel."""
        return self.torque is not None

    @property
    def torque_times(self) -> np.ndarray | None:
        """Torque sample times [s] (``t`` unless the torque has its own rows)."""
        if self.torque is None:
            return None
        return self.t if self.t_torque is None else self.t_torque

    @property
    def fs(self) -> float:
        """Thrust sample rate [Hz] (from the median sample interval)."""
        return float(1.0 / np.median(np.diff(self.t)))

    @property
    def fs_torque(self) -> float:
        """Torque sample rate [Hz] (``nan`` without torque)."""
        tq = self.torque_times
        return float("nan") if tq is None else float(1.0 / np.median(np.diff(tq)))

    @property
    def fs_omega(self) -> float:
        """Rotor-speed sample rate [Hz] (from the median sample interval)."""
        return float(1.0 / np.median(np.diff(self.t_omega)))

    @property
    def duration(self) -> float:
        """Recording length [s] (of the thrust stream)."""
        return float(self.t[-1] - self.t[0])


@dataclass(frozen=True)
class SteadyTable:
    """A table of steady points (one row each), in SI units.

    Attributes
    ----------
    path
        Source file.
    omega
        Propeller speed [rad/s], shape (n,).
    thrust
        Thrust [N], shape (n,).
    torque
        Reaction torque [N m], shape (n,), or ``None`` (thrust-only table).
    throttle
        Command per row, shape (n,), or ``None``; unit ``throttle_unit``.
    lines
        1-based file line of each row, shape (n,).
    throttle_unit
        ``"-"`` (fraction) or ``"us"``.
    ignored_columns, speed_source, notes
        As in :class:`BenchData`.
    """

    path: str
    omega: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray | None
    throttle: np.ndarray | None
    lines: np.ndarray
    throttle_unit: str = "-"
    ignored_columns: tuple[str, ...] = ()
    speed_source: str = "omega"
    notes: tuple[str, ...] = ()
    fmt: str = "table"

    @property
    def has_torque(self) -> bool:
        """True when the table has a torque column."""
        return self.torque is not None


@dataclass
class _Header:
    index: dict[str, int]
    factor: dict[str, float]
    label: dict[str, str]
    ignored: list[str]
    unnamed: list[int]
    ncol: int
    rcbench: bool
    throttle_unit: str


def _parse_header(path: str, header: list[str], line: int) -> _Header:
    """Map canonical channels to column indices and SI factors; list ignored and unnamed columns."""
    if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
        raise DataError(path, "expected comma-separated columns (found ';' or tab separators)", line=line)
    index: dict[str, int] = {}
    factor: dict[str, float] = {}
    label: dict[str, str] = {}
    ignored: list[str] = []
    unnamed: list[int] = []
    rcbench = False
    throttle_unit = "-"
    for i, raw in enumerate(header):
        if raw.strip() == "":
            unnamed.append(i)
            continue
        m = _HEADER_RE.match(raw)
        if not m or not m.group("name"):
            raise DataError(path, f"cannot read column header {raw.strip()!r}; expected 'name', 'name [unit]' "
                            "or 'name (unit)'", key=f"column {i + 1}", line=line)
        name = " ".join(m.group("name").lower().split())
        unit = m.group("unit")
        rcbench |= name in _RCBENCH_NAMES
        chan = _ALIASES.get(name)
        if chan is None:
            ignored.append(raw.strip())
            continue
        if chan in index:
            raise DataError(path, f"column appears twice ({header[index[chan]].strip()!r} and {raw.strip()!r})",
                            key=chan, line=line)
        units = COLUMNS[chan]
        if unit is None or unit.strip() == "":
            implied = _IMPLIED_UNIT.get(name)
            f = units[implied] if implied else 1.0
            u = implied or ""
        else:
            u = _norm_unit(unit)
            if u not in units:
                raise DataError(path, f"unit ({unit}) not understood; expected one of {_SHOWN[chan]}",
                                key=raw.strip(), line=line)
            f = units[u]
        if chan == "throttle":
            throttle_unit = "us" if u == "us" else "-"
        index[chan] = i
        factor[chan] = f
        label[chan] = raw.strip()
    return _Header(index=index, factor=factor, label=label, ignored=ignored, unnamed=unnamed,
                   ncol=len(header), rcbench=rcbench, throttle_unit=throttle_unit)


def _number(path: str, cell: str, name: str, line: int) -> float:
    try:
        v = float(cell)
    except ValueError:
        raise DataError(path, f"expected a number, got {cell.strip()!r}", key=name, line=line) from None
    if not math.isfinite(v):
        raise DataError(path, f"not a finite number ({cell.strip()!r}); leave the cell empty where the "
                        "sensor did not sample", key=name, line=line)
    return v


def _check_increasing(path: str, t: np.ndarray, lines: np.ndarray, name: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(path, f"time must increase strictly: {t[k]:.6g} s follows {t[k - 1]:.6g} s",
                        key=name, line=int(lines[k]))


def _merge_same_times(t: np.ndarray, x: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Average samples of one channel that carry the same time stamp (a logging artefact)."""
    if t.size < 2 or np.all(np.diff(t) > 0):
        return t, x, lines, 0
    tu, first, inv = np.unique(t, return_index=True, return_inverse=True)
    xs = np.bincount(inv, weights=x) / np.bincount(inv)
    return tu, xs, lines[first], int(t.size - tu.size)


def _decode(path: str, p: Path) -> tuple[str, str | None]:
    """The file's text: UTF-8 (with or without byte-order mark), else Windows-1252 (noted)."""
    raw = p.read_bytes()
    if b"\x00" in raw[:65536]:
        raise DataError(path, "binary file, not a CSV table (a bench export, or a table of steady points, is "
                        "comma-separated text)")
    try:
        return raw.decode("utf-8-sig"), None
    except UnicodeDecodeError:
        return raw.decode("cp1252", errors="replace"), "not UTF-8: decoded as Windows-1252"


def _read_rows(path: str, p: Path) -> tuple[_Header | None, list[tuple[int, list[str]]], int, list[str]]:
    """The header, the data rows ``(line, cells)``, the header's line, and notes on the decoding."""
    rows: list[tuple[int, list[str]]] = []
    header: _Header | None = None
    header_line = 0
    text, enc = _decode(path, p)
    notes = [enc] if enc else []
    reader = csv.reader(io.StringIO(text, newline=""))
    titles: list[tuple[int, list[str]]] = []
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(c.strip() == "" for c in row) or row[0].lstrip().startswith("#"):
                continue
            if header is None:
                hd = _parse_header(path, row, line)
                if not hd.index and not _numeric_row(row):
                    titles.append((line, row))   # a spreadsheet's title line above the header?
                    continue
                if not hd.index and titles:      # data follows: the last such line was the header
                    header_line, title_row = titles.pop()
                    header = _parse_header(path, title_row, header_line)
                    rows.append((line, row))
                    continue
                header, header_line = hd, line
                continue
            rows.append((line, row))
    except csv.Error as exc:
        raise DataError(path, f"CSV syntax error: {exc}", line=reader.line_num) from None
    if header is None and titles:
        header, header_line = _parse_header(path, titles[0][1], titles[0][0]), titles[0][0]
        rows = titles[1:] + rows
    elif titles:
        shown = " | ".join(",".join(c.strip() for c in r if c.strip()) for _, r in titles)
        notes.append(f"title line{'s' if len(titles) > 1 else ''} above the header skipped: {shown[:80]}")
    return header, rows, header_line, notes


def _numeric_row(row: list[str]) -> bool:
    """True if every non-empty cell is a number (a data row, not a title)."""
    try:
        return all(float(c) is not None for c in row if c.strip())
    except ValueError:
        return False


def _missing(path: str, hd: _Header, header_cells: str, need_time: bool, line: int) -> None:
    missing = []
    if need_time and "t" not in hd.index:
        missing.append("'t [s]' (or 'Time (s)'; a table of steady points has none: use --format table)")
    if "thrust" not in hd.index:
        missing.append("'thrust [N]' (or 'Thrust (gf)', 'Force (kgf)', ...)")
    if not any(k in hd.index for k in ("omega", "omega_optical", "omega_electrical")):
        missing.append("'omega [rad/s]' (or 'RPM', 'Motor Electrical Speed (RPM)', ...)")
    if missing:
        key = "t" if missing[0].startswith("'t ") else "thrust" if missing[0].startswith("'thrust") else "omega"
        raise DataError(path, f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                        f"(found: {header_cells or 'none'})", key=key, line=line)


def read_bench(path: str | Path, fmt: str = "auto", gear_ratio: float = 1.0, poles: int | None = None,
               speed: str = "auto") -> BenchData | SteadyTable:
    """Read and validate a bench file in any of the accepted layouts (see the module docstring).

    Parameters
    ----------
    path
        The bench file.
    fmt
        ``"auto"`` (a file with a time column is a time series, an RCbenchmark export when it has
        the stand software's columns; without a time column a steady-point table),
        ``"timeseries"``, ``"rcbench"`` or ``"table"`` (one row per steady point even if the file
        has a time column).
    gear_ratio
        Measured speed / propeller speed (a sensor on the motor side of a gearbox); the speed is
        divided by it.
    poles
        Magnet poles of the motor. Only used when the speed comes from an electrical-speed column:
        given, the column is taken as commutation rpm and divided by ``poles / 2``; ``None``
        (default), the column is taken as mechanical rpm, as the RCbenchmark software writes it
        after dividing by the pole count set in its own setup (this assumption is recorded in
        ``notes``).
    speed
        Which speed column to use when several are present: ``"auto"`` (``omega``, else a
        non-zero optical column, else electrical), ``"omega"``, ``"optical"`` or ``"electrical"``.

    Returns
    -------
    BenchData or SteadyTable

    Raises
    ------
    DataError
        Missing file or columns, unknown units, non-numeric or non-finite cells, data under an
        empty header, decreasing time, large gaps in the thrust stream, or too few samples.
    """
    p = str(path)
    if fmt not in FORMATS:
        raise ValueError(f"fmt must be one of {FORMATS} (got {fmt!r})")
    if not Path(path).is_file():
        raise DataError(p, "file not found")
    if not gear_ratio > 0:
        raise DataError(p, f"gear ratio must be > 0 (got {gear_ratio})")
    if poles is not None and (poles < 2 or poles % 2):
        raise DataError(p, f"--poles must be an even number >= 2 (magnets on the rotor), got {poles}")
    hd, rows, hline, read_notes = _read_rows(p, Path(path))
    if hd is None:
        raise DataError(p, "no header row; expected columns t [s], omega [rad/s], thrust [N] (torque [N m] "
                        "optional), an RCbenchmark export, or a table of steady points")
    cells = ", ".join([hd.label[k] for k in hd.index] + hd.ignored)
    is_table = fmt == "table" or (fmt == "auto" and "t" not in hd.index)
    if fmt == "rcbench" and not hd.rcbench:
        raise DataError(p, "does not look like an RCbenchmark export (no 'Motor Electrical Speed', "
                        "'Motor Optical Speed' or 'ESC signal' column); use --format timeseries", line=hline)
    _missing(p, hd, cells, need_time=not is_table, line=hline)
    # the speed column
    present = [k for k in ("omega", "omega_optical", "omega_electrical") if k in hd.index]
    want = {"auto": None, "omega": "omega", "optical": "omega_optical", "electrical": "omega_electrical"}[speed]
    if want is not None and want not in hd.index:
        raise DataError(p, f"--speed {speed}: no such column (found speed columns: "
                        f"{', '.join(hd.label[k] for k in present)})", line=hline)
    # collect every recognised channel's non-empty cells
    data: dict[str, list[float]] = {k: [] for k in hd.index}
    tcol: dict[str, list[float]] = {k: [] for k in hd.index}
    lcol: dict[str, list[int]] = {k: [] for k in hd.index}
    i_t = hd.index.get("t")
    prev_t = -math.inf
    named_max = max(hd.index.values(), default=0)
    for line, row in rows:
        if len(row) > hd.ncol:
            if any(c.strip() for c in row[hd.ncol:]):
                raise DataError(p, f"expected {hd.ncol} comma-separated fields, found {len(row)}", line=line)
        if len(row) <= named_max or len(row) < hd.ncol - len(hd.unnamed):
            raise DataError(p, f"expected {hd.ncol} comma-separated fields, found {len(row)}", line=line)
        for i in hd.unnamed:
            if i < len(row) and row[i].strip():
                raise DataError(p, f"this column has no header but holds data ({row[i].strip()!r}); "
                                "name it or remove it", key=f"column {i + 1}", line=line)
        ti = math.nan
        if i_t is not None and not is_table:
            if row[i_t].strip() == "":
                raise DataError(p, "empty cell; the time column must be given on every row", key="t", line=line)
            ti = _number(p, row[i_t], "t", line) * hd.factor["t"]
            if ti < prev_t:
                raise DataError(p, f"time must increase strictly: {ti:.6g} s follows {prev_t:.6g} s",
                                key="t", line=line)
            prev_t = ti
        for chan, i in hd.index.items():
            if chan == "t":
                continue
            cell = row[i]
            if cell.strip() == "":
                continue
            data[chan].append(_number(p, cell, chan, line) * hd.factor[chan])
            tcol[chan].append(ti)
            lcol[chan].append(line)
    notes: list[str] = list(read_notes)
    # choose the speed source
    if want is None:
        if "omega" in hd.index:
            want = "omega"
        elif "omega_optical" in hd.index and any(v != 0 for v in data["omega_optical"]):
            want = "omega_optical"
        elif "omega_electrical" in hd.index:
            want = "omega_electrical"
        else:
            want = "omega_optical"
    w_factor = 1.0 / gear_ratio
    source = hd.label[want]
    if want == "omega_electrical":
        if poles is None:
            source += " taken as mechanical rpm (no --poles)"
            notes.append(f"rotor speed from '{hd.label[want]}' taken as mechanical rpm: the RCbenchmark software "
                         "writes this column after dividing by the motor-pole count set in its setup; give "
                         "--poles N if the column holds commutation (electrical) rpm")
        else:
            w_factor /= poles / 2
            source += f" / {poles // 2} pole pairs (--poles {poles})"
            notes.append(f"rotor speed = '{hd.label[want]}' / {poles // 2} (--poles {poles})")
        if "omega_optical" in hd.index and "omega_optical" != want:
            if not any(v != 0 for v in data["omega_optical"]):
                notes.append(f"'{hd.label['omega_optical']}' holds only zeros (no optical probe): not used")
    elif want == "omega_optical" and "omega_electrical" in hd.index:
        eo = np.asarray(data["omega_electrical"])
        op = np.asarray(data["omega_optical"])
        if eo.size == op.size and eo.size:
            both = (eo > 0) & (op > 0)
            if np.any(both):
                notes.append(f"rotor speed from the optical probe '{hd.label[want]}'; electrical / optical speed "
                             f"= {float(np.median(eo[both] / op[both])):.3g} (median)")
    if gear_ratio != 1.0:
        source += f" / gear ratio {gear_ratio:g}"
    if not data[want]:
        raise DataError(p, "the rotor-speed column is empty", key=hd.label[want])
    if not any(v != 0 for v in data[want]):
        raise DataError(p, "the rotor-speed column holds only zeros (no speed probe connected?); the curves are "
                        "fitted against the propeller speed", key=hd.label[want])
    torque_col = "torque" in hd.index and len(data["torque"]) > 0
    if "torque" in hd.index and not torque_col:
        notes.append(f"'{hd.label['torque']}' is empty: torque not identified")
    elif "torque" not in hd.index:
        notes.append("no torque column: torque not identified")
    ignored = tuple(hd.ignored)
    if is_table:
        return _table(p, hd, data, lcol, want, w_factor, torque_col, ignored, source, notes, rows)
    return _series(p, hd, data, tcol, lcol, want, w_factor, torque_col, ignored, source, notes)


def _table(p: str, hd: _Header, data: dict[str, list[float]], lcol: dict[str, list[int]], want: str,
           w_factor: float, torque_col: bool, ignored: tuple[str, ...], source: str, notes: list[str],
           rows: list[tuple[int, list[str]]]) -> SteadyTable:
    """A steady-point table: every row must give speed and thrust (and torque if the column exists)."""
    all_lines = [ln for ln, _ in rows]
    need = ["thrust", want] + (["torque"] if torque_col else [])
    for chan in need:
        have = set(lcol[chan])
        for ln in all_lines:
            if ln not in have:
                raise DataError(p, "empty cell; a steady-point table needs a value on every row",
                                key=hd.label[chan], line=ln)
    if len(all_lines) < 3:
        raise DataError(p, f"only {len(all_lines)} rows; a steady-point table needs one row per steady point")
    thr = np.asarray(data["throttle"]) if "throttle" in hd.index and len(data["throttle"]) == len(all_lines) else None
    if "throttle" in hd.index and thr is None:
        notes.append(f"'{hd.label['throttle']}' has empty cells: the command is not used")
    return SteadyTable(path=p, omega=np.asarray(data[want]) * w_factor, thrust=np.asarray(data["thrust"]),
                       torque=np.asarray(data["torque"]) if torque_col else None, throttle=thr,
                       lines=np.asarray(all_lines), throttle_unit=hd.throttle_unit, ignored_columns=ignored,
                       speed_source=source, notes=tuple(notes))


def _series(p: str, hd: _Header, data: dict[str, list[float]], tcol: dict[str, list[float]],
            lcol: dict[str, list[int]], want: str, w_factor: float, torque_col: bool,
            ignored: tuple[str, ...], source: str, notes: list[str]) -> BenchData:
    """A time series: each channel on its own sample times."""
    def channel(chan: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t, x, ln, n = _merge_same_times(np.asarray(tcol[chan]), np.asarray(data[chan]), np.asarray(lcol[chan]))
        if n:
            notes.append(f"{hd.label[chan]}: {n} sample{'s' if n > 1 else ''} with a repeated time stamp averaged")
        return t, x, ln

    t, thrust, la = channel("thrust")
    if t.size < 10:
        raise DataError(p, f"only {t.size} thrust samples; expected a recording", key=hd.label["thrust"])
    dt = np.diff(t)
    med = float(np.median(dt))
    big = np.flatnonzero(dt > MAX_GAP_SAMPLES * med)
    if big.size:
        k = int(big[0]) + 1
        raise DataError(p, f"gap of {dt[k - 1]:.4g} s in the thrust stream (median interval {med:.4g} s); "
                        "split the recording or fill the gap", key="t", line=int(la[k]))
    t_om, om, lo = channel(want)
    if "t_omega" in hd.index:
        have = dict(zip(lcol["t_omega"], data["t_omega"]))
        missing = [ln for ln in lcol[want] if ln not in have]
        if missing:
            raise DataError(p, "omega is given but t_omega is empty", key="t_omega", line=missing[0])
        t_om = np.asarray([have[ln] for ln in lcol[want]])
        om = np.asarray(data[want])
        lo = np.asarray(lcol[want])
        _check_increasing(p, t_om, lo, "t_omega")
    if om.size < 10:
        raise DataError(p, f"only {om.size} rotor-speed samples; expected the speed sensor's samples "
                        "on the rows where it sampled", key="omega")
    torque = t_torque = None
    if torque_col:
        t_q, torque, _ = channel("torque")
        if torque.size < 10:
            raise DataError(p, f"only {torque.size} torque samples", key=hd.label["torque"])
        same = t_q.size == t.size and np.array_equal(t_q, t)
        t_torque = None if same else t_q
        if not same:
            notes.append(f"thrust ({t.size} samples, {1 / med:.3g} Hz) and torque ({t_q.size} samples, "
                         f"{1 / float(np.median(np.diff(t_q))):.3g} Hz) on different rows: each kept at its own times")
    t_thr = thr = None
    if "throttle" in hd.index and data["throttle"]:
        t_thr, thr, _ = channel("throttle")
    elif "throttle" in hd.index:
        notes.append(f"'{hd.label['throttle']}' is empty: up/down directions from the rotor speed")
    fmt = "rcbench" if hd.rcbench else "timeseries"
    return BenchData(path=p, t=t, thrust=thrust, torque=torque, t_omega=t_om, omega=om * w_factor,
                     t_throttle=t_thr, throttle=thr, ignored_columns=ignored, lines=la, t_torque=t_torque,
                     throttle_unit=hd.throttle_unit, fmt=fmt, speed_source=source, notes=tuple(notes))


def read_bench_csv(path: str | Path, gear_ratio: float = 1.0, poles: int | None = None) -> BenchData:
    """Read a bench time series (the project's format or an RCbenchmark export).

    Parameters
    ----------
    path
        The bench file.
    gear_ratio, poles
        See :func:`read_bench`.

    Returns
    -------
    BenchData

    Raises
    ------
    DataError
        As :func:`read_bench`, and when the file has no time column.
    """
    out = read_bench(path, fmt="timeseries", gear_ratio=gear_ratio, poles=poles)
    assert isinstance(out, BenchData)
    return out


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
    if data.t_torque is not None:
        raise ValueError("write_bench_csv writes torque on the thrust rows; this recording has separate torque times")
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
        (["throttle [-]"] if thr_cells is not None else []) + ["thrust [N]"] + \
        (["torque [N m]"] if data.torque is not None else [])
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
            cells.append(f"{data.thrust[i]:.6g}")
            if data.torque is not None:
                cells.append(f"{data.torque[i]:.6g}")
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
