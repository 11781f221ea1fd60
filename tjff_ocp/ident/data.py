"""Measured data for identification: the CSV format, validation, and the :class:`Dataset`.

The CSV format (documented in ``docs/identification.md``) has one row per sample and a header row
of column names, each optionally followed by its unit in brackets (``t [s]``):

========================  ===========  ====================================================
column                    unit         meaning
========================  ===========  ====================================================
``t``                     s            time, strictly increasing, uniformly sampled
``x, y, z``               m            NED position (z down, water surface at z = 0)
``phi, theta, psi``       rad          zyx Euler angles (required)
``u, v, w``               m/s          body-frame (FRD) velocity
``p, q, r``               rad/s        body-frame angular rate
``omega_1`` .. ``omega_4``  rad/s      commanded propeller speed (required)
``beta_1`` .. ``beta_4``    rad        commanded tilt angle (required; 0 = thrust up)
``ax, ay, az``            m/s^2        IMU specific force, body frame (optional)
========================  ===========  ====================================================

Which output columns are present defines the sensor set: ``full_state`` (all twelve of x..r) or
``imu_depth`` (phi, theta, psi, p, q, r, ax, ay, az, z). Extra columns are ignored with a notice.
Arrays inside are shaped (n_signals, n_points), SI units and radians.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from tjff_ocp.errors import DataError

__all__ = [
    "Dataset", "read_data_csv", "write_data_csv", "validate_dataset", "OUTPUT_CHANNELS", "CHANNEL_UNITS",
    "INPUT_COLUMNS", "FULL_STATE", "IMU_DEPTH", "CHANNEL_DOF", "CHANNEL_STATE", "noise_floor", "decimate",
    "dataset_noise_floor",
]

#: Output channels the identification knows, in canonical order.
OUTPUT_CHANNELS = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r", "ax", "ay", "az")
#: SI unit of each known column.
CHANNEL_UNITS = {"t": "s", "x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad",
                 "u": "m/s", "v": "m/s", "w": "m/s", "p": "rad/s", "q": "rad/s", "r": "rad/s",
                 "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2",
                 **{f"omega_{i}": "rad/s" for i in range(1, 5)}, **{f"beta_{i}": "rad" for i in range(1, 5)}}
#: Commanded inputs as logged: rotor speeds and tilt angles.
INPUT_COLUMNS = tuple(f"omega_{i}" for i in range(1, 5)) + tuple(f"beta_{i}" for i in range(1, 5))
#: The two supported sensor sets.
FULL_STATE = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
IMU_DEPTH = ("z", "phi", "theta", "psi", "p", "q", "r", "ax", "ay", "az")
#: Degree of freedom each channel belongs to (for per-DOF tables).
CHANNEL_DOF = {"x": "surge", "u": "surge", "ax": "surge", "y": "sway", "v": "sway", "ay": "sway",
               "z": "heave", "w": "heave", "az": "heave", "phi": "roll", "p": "roll",
               "theta": "pitch", "q": "pitch", "psi": "yaw", "r": "yaw"}
#: Model state measured by each state channel (specific force channels map to a model output).
CHANNEL_STATE = {"x": "x_n", "y": "y_n", "z": "z_n", "phi": "phi", "theta": "theta", "psi": "psi",
                 "u": "u", "v": "v", "w": "w", "p": "p", "q": "q", "r": "r"}

# Physical plausibility limits (radians expected; degrees would exceed them).
_ANGLE_LIMIT = {"phi": np.pi + 1e-6, "theta": np.pi / 2 + 1e-6, "psi": 2 * np.pi + 1e-6,
                **{f"beta_{i}": np.pi + 1e-6 for i in range(1, 5)}}
_RATE_LIMIT = 35.0        # rad/s: a 2000 deg/s gyro range; larger values are deg/s
_OMEGA_LIMIT = 1200.0     # rad/s: above the air gear's maximum; larger values are rpm
_SPEED_LIMIT = 10.0       # m/s: far beyond this vehicle's speed
_ACCEL_LIMIT = 160.0      # m/s^2: a 16 g accelerometer range


@dataclass(frozen=True)
class Dataset:
    """A validated, uniformly sampled record.

    Attributes
    ----------
    t : (N,) time [s]
    inputs : (8, N) commanded omega_1..4 [rad/s] and beta_1..4 [rad]
    outputs : (ny, N) measured channels, in the order of ``output_names`` (SI units)
    output_names : measured channel names (subset of :data:`OUTPUT_CHANNELS`)
    source : file the data came from (for error messages and reports)
    first_line : file line of the first sample (for row numbers in messages)
    mask : (ny, N) bool or None: True where the output sample is a native measurement of its sensor
        (a log import puts channels of different rates on one grid; the other grid points are
        interpolated for initial guesses only and never compared with the model). None: every
        sample is measured (a CSV).
    """

    t: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray
    output_names: tuple[str, ...]
    source: str = "<memory>"
    first_line: int = 2
    notices: tuple[str, ...] = field(default=())
    omega_hold: np.ndarray | None = None
    mask: np.ndarray | None = None
    #: (8, (N - 1) q + 1) the commands at their native rate when the record was decimated by q
    #: (:func:`decimate`): the fit integrates each fit interval over its q native command samples
    inputs_fine: np.ndarray | None = None

    @property
    def input_substeps(self) -> int:
        """Native command samples per sample interval (1 unless decimated with the commands kept)."""
        if self.inputs_fine is None or self.n < 2:
            return 1
        return int(round((self.inputs_fine.shape[1] - 1) / (self.n - 1)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample interval [s] (median)."""
        return float(np.median(np.diff(self.t)))

    @property
    def sensor_set(self) -> str:
        """``full_state``, ``imu_depth`` or ``custom`` according to the measured channels."""
        names = set(self.output_names)
        if set(FULL_STATE) <= names:
            return "full_state"
        if set(IMU_DEPTH) <= names:
            return "imu_depth"
        return "custom"

    def channel(self, name: str) -> np.ndarray:
        """One measured channel (or input column) by name."""
        if name in self.output_names:
            return self.outputs[self.output_names.index(name)]
        if name in INPUT_COLUMNS:
            return self.inputs[INPUT_COLUMNS.index(name)]
        raise KeyError(f"channel '{name}' not in the data (has {', '.join(self.output_names)})")

    def segment(self, i0: int, i1: int) -> "Dataset":
        """Samples ``i0 <= i < i1`` as a new Dataset."""
        q = self.input_substeps
        return Dataset(self.t[i0:i1], self.inputs[:, i0:i1], self.outputs[:, i0:i1], self.output_names,
                       self.source, self.first_line + i0, self.notices,
                       None if self.omega_hold is None else self.omega_hold[:, i0:i1],
                       None if self.mask is None else self.mask[:, i0:i1],
                       None if self.inputs_fine is None else self.inputs_fine[:, i0 * q:(max(i1, i0 + 1) - 1) * q + 1])

    def select(self, channels: Sequence[str]) -> "Dataset":
        """Keep only some output channels (e.g. reduce full state to the IMU + depth set)."""
        idx = [self.output_names.index(c) for c in channels]
        return Dataset(self.t, self.inputs, self.outputs[idx], tuple(channels), self.source, self.first_line,
                       self.notices, self.omega_hold, None if self.mask is None else self.mask[idx], self.inputs_fine)

    @property
    def weights(self) -> np.ndarray:
        """(ny, N) 1.0 where an output sample is measured, 0.0 where it only fills the grid."""
        return np.ones(self.outputs.shape) if self.mask is None else self.mask.astype(float)

    def native(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Times and values of the measured samples of one output channel."""
        y = self.channel(name)
        if self.mask is None:
            return self.t, y
        m = self.mask[self.output_names.index(name)]
        return self.t[m], y[m]


def _parse_header(path: str, header: str) -> tuple[list[str], dict[str, str]]:
    names, units = [], {}
    for cell in header.split(","):
        cell = cell.strip()
        if cell.endswith("]") and "[" in cell:
            n, u = cell[:-1].split("[", 1)
            n, u = n.strip(), u.strip()
        else:
            n, u = cell, ""
        if not n:
            raise DataError(path, "empty column name in the header", line=1)
        if n in units:
            raise DataError(path, "duplicate column", key=n, line=1)
        names.append(n)
        units[n] = u
    return names, units


def read_data_csv(path: str | Path, verbose: bool = True) -> Dataset:
    """Read and validate a measured-data CSV (see the module docstring for the format).

    Raises
    ------
    DataError
        One line naming the file, row and column: missing required columns, a wrong unit in the
        header, non-numeric or non-finite cells, time not strictly increasing, degrees where
        radians are expected, and similar.
    """
    path = str(path)
    p = Path(path)
    if not p.is_file():
        raise DataError(path, "file not found")
    from tjff_ocp.yamlio import read_text_file
    lines = read_text_file(p, DataError, kind="data CSV (or a PX4 .ulg, ArduPilot .BIN or MAVLink .tlog log)").splitlines()
    if not lines:
        raise DataError(path, "empty file; expected a header row and samples")
    names, units = _parse_header(path, lines[0])
    for n, u in units.items():
        want = CHANNEL_UNITS.get(n)
        if u and want and u.replace(" ", "") != want.replace(" ", ""):
            raise DataError(path, f"unit '{u}' in the header; expected '{want}' (SI, radians)", key=n, line=1)
    rows: list[list[float]] = []
    line_of_row: list[int] = []
    for ln, text in enumerate(lines[1:], start=2):
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        cells = text.split(",")
        if len(cells) != len(names):
            raise DataError(path, f"{len(cells)} cells; the header has {len(names)} columns", line=ln)
        vals = []
        for n, c in zip(names, cells):
            try:
                vals.append(float(c))
            except ValueError:
                raise DataError(path, f"not a number: {c.strip()!r}", key=n, line=ln) from None
        rows.append(vals)
        line_of_row.append(ln)
    if not rows:
        raise DataError(path, "no samples after the header")
    arr = np.array(rows).T
    cols = {n: arr[i] for i, n in enumerate(names)}
    lines_arr = np.array(line_of_row)
    return dataset_from_columns(cols, path, lines_arr, verbose=verbose)


def dataset_from_columns(cols: Mapping[str, np.ndarray], source: str = "<memory>", lines: np.ndarray | None = None,
                         verbose: bool = False) -> Dataset:
    """Build and validate a :class:`Dataset` from named columns (SI units, radians).

    ``lines`` gives the file line of each sample for error messages (default: row + 2).
    """
    missing = [c for c in ("t",) + INPUT_COLUMNS + ("phi", "theta", "psi") if c not in cols]
    if missing:
        raise DataError(source, f"missing required column(s) {', '.join(missing)} (need t, omega_1..4, "
                                f"beta_1..4 and the attitude phi, theta, psi)", key=missing[0])
    n = len(cols["t"])
    lines = np.arange(2, n + 2) if lines is None else np.asarray(lines)
    extra = [c for c in cols if c not in CHANNEL_UNITS]
    notices = []
    if extra:
        notices.append(f"{source}: ignoring column(s) not used by identification: {', '.join(extra)}")
        if verbose:
            print(f"notice: {notices[-1]}", file=sys.stderr)
    outs = tuple(c for c in OUTPUT_CHANNELS if c in cols)
    ds = Dataset(np.asarray(cols["t"], float), np.array([cols[c] for c in INPUT_COLUMNS], float),
                 np.array([cols[c] for c in outs], float), outs, source, int(lines[0]), tuple(notices))
    validate_dataset(ds, lines)
    return ds


def validate_dataset(ds: Dataset, lines: np.ndarray | None = None) -> None:
    """Check a dataset and raise :class:`DataError` naming the first offending row and column.

    Checks: finite values, at least 50 samples, strictly increasing and uniform time, physical
    ranges (radians, rad/s, m/s^2: degrees, rpm or g units are caught), and that the inputs vary.
    """
    src = ds.source
    lines = np.arange(ds.first_line, ds.first_line + ds.n) if lines is None else np.asarray(lines)
    allcols = {"t": ds.t, **{c: ds.inputs[i] for i, c in enumerate(INPUT_COLUMNS)},
               **{c: ds.outputs[i] for i, c in enumerate(ds.output_names)}}
    for c, v in allcols.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DataError(src, f"non-finite value {v[bad[0]]} (NaN or inf); fill or cut the gap", key=c, line=int(lines[bad[0]]))
    if ds.n < 50:
        raise DataError(src, f"only {ds.n} samples; need at least 50 for identification")
    dt = np.diff(ds.t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = bad[0] + 1
        raise DataError(src, f"time not strictly increasing ({ds.t[k - 1]!r} then {ds.t[k]!r})", key="t", line=int(lines[k]))
    med = np.median(dt)
    bad = np.flatnonzero(np.abs(dt - med) > 0.05 * med)
    if bad.size:
        k = bad[0] + 1
        raise DataError(src, f"non-uniform sampling (step {dt[bad[0]]:.4g} s, median {med:.4g} s); resample to a "
                             f"uniform grid first (the ULog import does)", key="t", line=int(lines[k]))

    def _check(c: str, limit: float, hint: str) -> None:
        if c not in allcols:
            return
        v = allcols[c]
        bad = np.flatnonzero(np.abs(v) > limit)
        if bad.size:
            raise DataError(src, f"value {v[bad[0]]:.6g} outside the physical range |{c}| <= {limit:.4g}; {hint}",
                            key=c, line=int(lines[bad[0]]))

    for c, lim in _ANGLE_LIMIT.items():
        _check(c, lim, "degrees where radians are expected?")
    for c in ("p", "q", "r"):
        _check(c, _RATE_LIMIT, "deg/s where rad/s is expected?")
    for c in ("u", "v", "w"):
        _check(c, _SPEED_LIMIT, "mm/s or cm/s where m/s is expected?")
    for c in ("ax", "ay", "az"):
        _check(c, _ACCEL_LIMIT, "expected m/s^2")
    for c in INPUT_COLUMNS[:4]:
        _check(c, _OMEGA_LIMIT, "rpm where rad/s is expected?")
    if all(c in allcols for c in ("ax", "ay", "az")):
        mag = np.median(np.sqrt(allcols["ax"] ** 2 + allcols["ay"] ** 2 + allcols["az"] ** 2))
        if mag < 3.0:
            raise DataError(src, f"median specific-force magnitude {mag:.3g}; expected about 9.8 m/s^2 "
                                 f"(data in g units? multiply by 9.81)", key="az")
    if np.all(np.std(ds.inputs, axis=1) < 1e-9):
        raise DataError(src, "too little excitation: all commanded rotor speeds and tilts are constant; "
                             "identification needs varying inputs (multisine or chirp)", key="omega_1")


def write_data_csv(path: str | Path, ds: Dataset, overwrite: bool = False) -> Path:
    """Write a dataset in the documented CSV format (units in the header). Refuses to overwrite."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise DataError(str(path), "file exists; refusing to overwrite it (choose another path)")
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = [("t", ds.t)] + [(c, ds.outputs[i]) for i, c in enumerate(ds.output_names)] + \
           [(c, ds.inputs[i]) for i, c in enumerate(INPUT_COLUMNS)]
    header = ",".join(f"{c} [{CHANNEL_UNITS[c]}]" for c, _ in cols)
    body = np.column_stack([v for _, v in cols])
    lines = [header] + [",".join(f"{x:.9g}" for x in row) for row in body]
    path.write_text("\n".join(lines) + "\n")
    return path


def noise_floor(y: np.ndarray) -> np.ndarray:
    """Robust white-noise standard deviation of each row of ``y`` (n_signals, n_points).

    Uses the third difference (which removes smooth signal content up to quadratic trends) and the
    median absolute deviation: sigma = 1.4826 MAD(d3) / sqrt(20).
    """
    y = np.atleast_2d(y)
    d3 = np.diff(y, n=3, axis=1)
    mad = np.median(np.abs(d3 - np.median(d3, axis=1, keepdims=True)), axis=1)
    return 1.4826 * mad / np.sqrt(20.0)


def dataset_noise_floor(ds: Dataset) -> np.ndarray:
    """:func:`noise_floor` of each output channel on its measured samples only (a channel logged
    slower than the grid is not judged on interpolated points, which would make its noise 0)."""
    if ds.mask is None:
        return noise_floor(ds.outputs)
    out = np.zeros(len(ds.output_names))
    for i, c in enumerate(ds.output_names):
        _, y = ds.native(c)
        out[i] = noise_floor(y[None])[0] if y.size > 8 else np.nan
    return out


def decimate(ds: Dataset, q: int) -> Dataset:
    """Keep every ``q``-th sample for fitting: outputs are sampled (no filter, so no phase or gain
    error), rotor-speed commands are averaged over each new interval (their zero-order hold),
    tilt commands are sampled (their ramps stay ramps). The native commands are kept
    (``inputs_fine``): the fit integrates each interval over them, so that decimating does not
    shift the commands' timing (a zero-order-hold rotor command averaged over 40 ms turned an exact
    95 ms rotor lag into a fitted 93.6 ms).

    With a native-sample mask, every new grid point takes the measured sample nearest to it
    within half a new interval (so a channel slower than the new grid keeps all its samples),
    and is marked unmeasured if there is none."""
    if q <= 1:
        return ds
    n = (ds.n - 1) // q * q + 1
    idx = np.arange(0, n, q)
    inputs = ds.inputs[:, idx].copy()
    hold = inputs[:4].copy()
    w = ds.inputs[:4, :n - 1].reshape(4, -1, q)
    m = np.mean(w * np.abs(w), axis=2)           # thrust and torque go with omega|omega|
    hold[:, :-1] = np.sign(m) * np.sqrt(np.abs(m))
    fine = ds.inputs[:, :n].copy() if ds.inputs_fine is None else None
    if ds.mask is None:
        return Dataset(ds.t[idx], inputs, ds.outputs[:, idx], ds.output_names, ds.source, ds.first_line, ds.notices,
                       hold, None, fine)
    Y, mask = ds.outputs[:, idx].copy(), np.zeros((len(ds.output_names), idx.size), bool)
    for i in range(len(ds.output_names)):
        k_old = np.flatnonzero(ds.mask[i, :n])
        k_new = np.rint(k_old / q).astype(np.int64)
        k_old, k_new = k_old[k_new < idx.size], k_new[k_new < idx.size]
        o = np.lexsort((np.abs(k_old - k_new * q), k_new))
        k_old, k_new = k_old[o], k_new[o]
        first = np.concatenate([[True], np.diff(k_new) > 0]) if k_new.size else np.zeros(0, bool)
        Y[i, k_new[first]] = ds.outputs[i, k_old[first]]
        mask[i, k_new[first]] = True
    return Dataset(ds.t[idx], inputs, Y, ds.output_names, ds.source, ds.first_line, ds.notices, hold, mask, fine)
