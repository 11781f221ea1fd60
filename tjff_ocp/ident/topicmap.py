"""The topic map: which log topic and field becomes which identification signal, and the import.

A topic map is a YAML file (``docs/real_logs.md`` has the reference; the shipped defaults are
``tjff_ocp/data/topicmaps/{ulog,dataflash,tlog}.yaml``). For each signal it lists sources in order
of preference; the first one the log holds with usable values is taken:

=================  =====================================  =====================================
signal             identification channels                needed for
=================  =====================================  =====================================
``attitude``       phi, theta, psi (quaternion or Euler)  required: the restoring moments, thrust
                                                          direction in the earth frame
``rates``          p, q, r                                the rotational dynamics (rotor moments,
                                                          damping)
``specific_force`` ax, ay, az                             thrust and drag per axis (IMU + depth)
``position``       x, y, z (NED)                          the full-state sensor set
``velocity``       u, v, w (NED velocity, rotated)        translational damping (full state)
``depth``          z (pressure, depth or altitude)        z from the water surface
``rotor_command``  omega_1..4 (rpm, rad/s, normalized,    required: the thrust and torque of each
                   PWM, with a calibration)               rotor
``tilt``           beta_1..4 (or ``fixed_tilt_deg``)      required: the thrust direction of each
                                                          rotor (fixed on a plain multirotor)
``armed``          the armed segments                     ``window.segments: armed``
=================  =====================================  =====================================

The depth reference: z (down from the still water surface) comes from a ``depth`` source (a
pressure with the surface pressure and water density stated, a depth, or an altitude) or from
the position's z with the surface declared (``surface.z_m``), never silently from the estimator's
origin.

Native rates: every output channel keeps its own samples. The import puts them on one time grid
(default: the rate of the fastest channel) and marks in ``Dataset.mask`` which grid points hold a
native sample (the nearest grid point of each sample, at most half a grid step away); the other
points are interpolated for the initial guesses only and never compared with the model.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from tjff_ocp.errors import DataError
from tjff_ocp.ident.data import OUTPUT_CHANNELS, Dataset, validate_dataset
from tjff_ocp.ident.logfile import LogFile
from tjff_ocp.yamlio import StrictModel, load_yaml_model

__all__ = ["TopicMap", "SourceSpec", "ImportOptions", "Resolution", "load_topic_map", "default_map_path",
           "resolve", "build_dataset", "missing_message", "armed_intervals", "depth_series", "SIGNALS", "NEEDED_FOR",
           "MAX_GRID_SAMPLES"]

#: Signals of a topic map, in the order they are reported.
SIGNALS = ("attitude", "rates", "specific_force", "position", "velocity", "depth", "rotor_command", "tilt", "armed")
#: What each signal is needed for (named with every missing signal).
NEEDED_FOR = {
    "attitude": "phi, theta, psi: the restoring moments and the thrust direction in the earth frame (required)",
    "rates": "p, q, r: the rotational dynamics, moments of the rotors and rotational damping (required)",
    "specific_force": "ax, ay, az: thrust and drag along each body axis (the IMU + depth sensor set)",
    "position": "x, y, z: the full-state sensor set",
    "velocity": "u, v, w: the translational damping (the full-state sensor set)",
    "depth": "z below the water surface: the medium (air or water) of the hull and each rotor, buoyancy",
    "rotor_command": "omega_1..4: the thrust and torque of each rotor (required)",
    "rotor_speed": "the calibration of the rotor command to rotor speed [rad/s] (rotor_speed in the map: "
                   "omega_max, a table, or a fit-thruster steady_points.csv; or --omega-max)",
    "tilt": "beta_1..4: the thrust direction of each rotor (required; fixed_tilt_deg / --fixed-tilt-deg for "
            "a vehicle without tilt servos)",
    "armed": "the armed segments (window 'armed')",
    "surface": "the water surface for z: a depth source with its surface pressure and water density, or "
               "surface.z_m declared for the position's z (--surface-z)",
}
#: Grid samples above which the import refuses (a corrupt timestamp or a far too high rate).
MAX_GRID_SAMPLES = 2_000_000
_COUNTS = {"rates": 3, "specific_force": 3, "position": 3, "velocity": 3, "depth": 1, "rotor_command": 4, "tilt": 4,
           "armed": 1}
_SHIPPED = Path(__file__).resolve().parent.parent / "data" / "topicmaps"


class SourceSpec(StrictModel):
    """One source of a signal: a topic (instance) and its fields, with a unit conversion."""

    topic: str
    fields: list[str] = Field(min_length=1)
    instance: int = Field(default=0, ge=0)
    #: one field per motor from consecutive instances (e.g. DataFlash ``ESC`` messages 0..3)
    instances: list[int] | None = None
    scale: float = 1.0
    offset: float = 0.0
    #: attitude: ``quaternion`` (w, x, y, z; body FRD -> NED) or ``euler`` (zyx roll, pitch, yaw)
    form: Literal["quaternion", "euler"] | None = None
    #: rotor: rpm | rad_s | normalized | pwm; tilt: rad | normalized; depth: pressure | depth | altitude;
    #: armed: boolean
    kind: Literal["rpm", "rad_s", "normalized", "pwm", "rad", "pressure", "depth", "altitude", "boolean"] | None = None
    #: command range (normalized or PWM) that ``rotor_speed.omega_max`` maps linearly onto 0..omega_max
    range: tuple[float, float] | None = None
    #: armed: the value meaning armed (default: non-zero)
    equals: float | None = None
    #: use the source only if the log has this parameter (e.g. ArduSub's SURFACE_DEPTH: a second barometer
    #: of an ArduCopter is not a depth sensor)
    when_param: str | None = None
    note: str = ""

    def label(self) -> str:
        """``topic[instance].field, ...`` for messages."""
        import re
        inst = f"[{','.join(map(str, self.instances))}]" if self.instances else (f"[{self.instance}]" if self.instance else "")
        f = self.fields
        m = [re.fullmatch(r"(.*)\[(\d+)\](.*)", x) for x in f]
        if len(f) > 1 and all(m) and len({(a.group(1), a.group(3)) for a in m}) == 1:
            fs = f"{m[0].group(1)}[{m[0].group(2)}..{m[-1].group(2)}]{m[0].group(3)}"
        else:
            fs = ",".join(f)
        return f"{self.topic}{inst}.{fs}"


class CalibrationTable(StrictModel):
    """Rotor speed [rad/s] against the raw command (interpolated linearly, held beyond the ends)."""

    command: list[float] = Field(min_length=2)
    omega: list[float] = Field(min_length=2)

    @model_validator(mode="after")
    def _check(self) -> "CalibrationTable":
        if len(self.command) != len(self.omega):
            raise ValueError(f"command and omega need equal lengths (got {len(self.command)} and {len(self.omega)})")
        if np.any(np.diff(self.command) <= 0):
            raise ValueError("command must be strictly increasing")
        return self


class RotorSpeed(StrictModel):
    """Calibration of the rotor command to rotor speed: exactly one of the keys."""

    omega_max: float | None = Field(default=None, gt=0)
    table: CalibrationTable | None = None
    tables: list[CalibrationTable] | None = Field(default=None, min_length=4, max_length=4)
    fit_thruster: str | None = None

    @model_validator(mode="after")
    def _one(self) -> "RotorSpeed":
        given = [k for k in ("omega_max", "table", "tables", "fit_thruster") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of omega_max, table, tables, fit_thruster (got {', '.join(given) or 'none'})")
        return self


class Surface(StrictModel):
    """The water surface for z (see the module docstring)."""

    #: the surface lies at this z [m] (NED, down) of the position source's frame
    z_m: float | None = None
    #: pressure at the surface [Pa] for a pressure depth source, or the log parameter holding it
    surface_pressure_pa: float | None = Field(default=None, gt=0)
    surface_pressure_param: str | None = None
    water_density: float = Field(default=998.0, gt=0)
    #: log parameter with the specific gravity of the water (times 1000 kg/m^3 gives the density)
    specific_gravity_param: str | None = None
    g: float = Field(default=9.81, gt=0)
    #: depth sensor below the body origin [m] (subtracted from its depth)
    sensor_offset_m: float = 0.0


class Window(StrictModel):
    """Which part of the log is imported: a time window [s of log time] and/or segments."""

    start_s: float | None = None
    end_s: float | None = None
    segments: Literal["all", "armed", "in_water"] = "all"
    #: depth of the body origin [m] beyond which the vehicle counts as in the water
    in_water_depth_m: float = Field(default=0.05, ge=0)


class Signals(StrictModel):
    """Sources per signal, in order of preference."""

    attitude: list[SourceSpec] = Field(min_length=1)
    rates: list[SourceSpec] = []
    specific_force: list[SourceSpec] = []
    position: list[SourceSpec] = []
    velocity: list[SourceSpec] = []
    depth: list[SourceSpec] = []
    rotor_command: list[SourceSpec] = []
    tilt: list[SourceSpec] = []
    armed: list[SourceSpec] = []

    @model_validator(mode="after")
    def _counts(self) -> "Signals":
        for name in ("attitude",) + tuple(_COUNTS):
            for i, s in enumerate(getattr(self, name)):
                want = (4 if s.form == "quaternion" else 3) if name == "attitude" else _COUNTS[name]
                if name == "attitude" and s.form is None:
                    raise ValueError(f"{name}[{i}]: form (quaternion or euler) is required")
                n = len(s.fields) * (len(s.instances) if s.instances else 1)
                if n != want:
                    raise ValueError(f"{name}[{i}]: {want} field(s) expected, got {n}")
                if name == "rotor_command" and s.kind not in ("rpm", "rad_s", "normalized", "pwm"):
                    raise ValueError(f"{name}[{i}]: kind must be rpm, rad_s, normalized or pwm")
                if name == "tilt" and s.kind not in (None, "rad", "normalized"):
                    raise ValueError(f"{name}[{i}]: kind must be rad or normalized")
                if name == "depth" and s.kind not in ("pressure", "depth", "altitude"):
                    raise ValueError(f"{name}[{i}]: kind must be pressure, depth or altitude")
        return self


class TopicMap(StrictModel):
    """A topic map file (see the module docstring and ``docs/real_logs.md``)."""

    format: Literal["ulog", "dataflash", "tlog"]
    description: str = ""
    signals: Signals
    rotor_speed: RotorSpeed | None = None
    fixed_tilt_deg: list[float] | None = Field(default=None, min_length=4, max_length=4)
    surface: Surface = Surface()
    window: Window = Window()
    #: common grid rate [Hz] (default: the native rate of the fastest mapped output channel)
    rate_hz: float | None = Field(default=None, gt=0)


@dataclass(frozen=True)
class ImportOptions:
    """Command-line overrides of a topic map (``None``: as the map says)."""

    rate: float | None = None
    start: float | None = None
    end: float | None = None
    segments: str | None = None
    fixed_tilt_deg: tuple[float, ...] | None = None
    omega_max: float | None = None
    surface_z: float | None = None
    surface_pressure: float | None = None
    water_density: float | None = None


def default_map_path(fmt: str) -> Path:
    """The shipped topic map of a log format."""
    return _SHIPPED / f"{fmt}.yaml"


def load_topic_map(path: str | Path | None, fmt: str) -> TopicMap:
    """Load and validate a topic map (``None``: the shipped default of ``fmt``).

    Raises
    ------
    DataError
        one line ``file:line: key.path: message``; also when the map is for another format.
    """
    p = default_map_path(fmt) if path is None else Path(path)
    tm = load_yaml_model(p, TopicMap, error=DataError)
    if tm.format != fmt:
        raise DataError(str(p), f"a topic map for {tm.format} logs; this log is {fmt}", key="format")
    if tm.rotor_speed is not None and tm.rotor_speed.fit_thruster is not None:
        fp = Path(tm.rotor_speed.fit_thruster)
        if not fp.is_absolute():
            fp = p.parent / fp
        object.__setattr__(tm.rotor_speed, "fit_thruster", str(fp))
    return tm


# ---- resolution -------------------------------------------------------------------------------
@dataclass
class Resolution:
    """Which source each signal takes from a log, and what is missing.

    Attributes
    ----------
    chosen : signal -> the source taken (absent if none)
    tried : signal -> [(source label, why not taken)]
    missing : [(signal, what it is needed for, what was tried)] for the required ones
    notes : other remarks (fallbacks taken, optional signals absent)
    """

    chosen: dict[str, SourceSpec] = field(default_factory=dict)
    tried: dict[str, list[tuple[str, str]]] = field(default_factory=dict)
    missing: list[tuple[str, str, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    surface: str = ""
    calibration: str = ""
    tilt: str = ""


def _columns(log: LogFile, s: SourceSpec) -> list[tuple[np.ndarray, np.ndarray]] | str:
    """Per column (times, values in SI after scale/offset), or the reason the source is unusable."""
    if s.when_param is not None and s.when_param not in log.params:
        return f"only for logs with parameter {s.when_param}"
    out = []
    insts = s.instances or [s.instance]
    for inst in insts:
        tp = log.get(s.topic, inst)
        if tp is None:
            others = sorted({k[1] for k in log.topics if k[0] == s.topic})
            return f"topic not in the log" + (f" (instances {others})" if others else "")
        miss = [f for f in s.fields if f not in tp.fields]
        if miss:
            return f"field {miss[0]} missing"
        if tp.n < 2:
            return f"only {tp.n} sample"
        for f in s.fields:
            v = tp.fields[f]
            ok = np.isfinite(v) & np.isfinite(tp.t)
            if ok.sum() < 2:
                return f"{f}: no finite values"
            t, y = tp.t[ok], v[ok] * s.scale + s.offset
            # repeated time stamps (a topic published twice in one cycle): keep the last
            keep = np.concatenate([np.diff(t) > 0, [True]])
            out.append((t[keep], y[keep]))
    return out


def _usable(name: str, s: SourceSpec, cols) -> str:
    if isinstance(cols, str):
        return cols
    if name == "rotor_command" and all(np.all(y == 0) for _, y in cols):
        return "every value is 0 (not logged by this ESC)"
    if name == "attitude" and s.form == "quaternion":
        norm = np.sqrt(sum(y ** 2 for _, y in cols))
        if np.median(np.abs(norm - 1)) > 0.05:
            return f"not a unit quaternion (median norm {np.median(norm):.3g})"
    return ""


def resolve(log: LogFile, tm: TopicMap, opts: ImportOptions = ImportOptions()) -> tuple[Resolution, dict]:
    """Pick a source per signal and list every missing signal at once.

    Returns the :class:`Resolution` and the columns of the chosen sources
    (signal -> [(t, y)] per column, SI units after the map's scale and offset).
    """
    res = Resolution()
    data: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for name in SIGNALS:
        res.tried[name] = []
        for s in getattr(tm.signals, name):
            cols = _columns(log, s)
            why = _usable(name, s, cols)
            if why:
                res.tried[name].append((s.label(), why))
                continue
            res.chosen[name] = s
            data[name] = cols
            if res.tried[name]:
                res.notes.append(f"{name}: fallback {s.label()} ({'; '.join(f'{a}: {b}' for a, b in res.tried[name])})")
            break

    def tried(name: str) -> str:
        t = res.tried.get(name) or []
        return "tried " + "; ".join(f"{a}: {b}" for a, b in t) if t else "no source in the topic map"

    for name in ("attitude", "rates", "rotor_command"):
        if name not in res.chosen:
            res.missing.append((name, NEEDED_FOR[name], tried(name)))
    # rotor speed calibration
    rc = res.chosen.get("rotor_command")
    if rc is not None:
        if rc.kind in ("rpm", "rad_s"):
            res.calibration = "rpm -> rad/s" if rc.kind == "rpm" else "rad/s as logged"
        elif opts.omega_max is not None:
            res.calibration = f"linear, {rc.range or (0, 1)} -> 0..{opts.omega_max:g} rad/s (--omega-max)"
        elif tm.rotor_speed is not None:
            rs = tm.rotor_speed
            res.calibration = ("linear to omega_max {:g} rad/s".format(rs.omega_max) if rs.omega_max else
                               "table" if rs.table else "per-motor tables" if rs.tables else f"fit-thruster {rs.fit_thruster}")
        else:
            res.missing.append(("rotor_speed", NEEDED_FOR["rotor_speed"], f"the rotor command is {rc.kind} ({rc.label()})"))
    # tilt
    fixed = opts.fixed_tilt_deg if opts.fixed_tilt_deg is not None else tm.fixed_tilt_deg
    if "tilt" in res.chosen:
        res.tilt = res.chosen["tilt"].label()
    elif fixed is not None:
        res.tilt = f"fixed {list(fixed)} deg"
    else:
        res.missing.append(("tilt", NEEDED_FOR["tilt"], tried("tilt")))
    # depth reference
    sf = tm.surface
    z_decl = opts.surface_z if opts.surface_z is not None else sf.z_m
    d = res.chosen.get("depth")
    if d is not None and d.kind == "pressure":
        p_s = opts.surface_pressure or sf.surface_pressure_pa or (log.params.get(sf.surface_pressure_param)
                                                                  if sf.surface_pressure_param else None)
        if p_s is None or not p_s > 0:
            res.notes.append(f"depth: {d.label()} is a pressure but no surface pressure is stated "
                             f"(surface.surface_pressure_pa or surface_pressure_param{' ' + sf.surface_pressure_param + ' not in the log' if sf.surface_pressure_param else ''})")
            del res.chosen["depth"]
            d = None
        else:
            rho = _density(log, sf, opts)
            res.surface = f"pressure {d.label()}: z = (p - {p_s:.6g} Pa) / ({rho:.6g} kg/m^3 * {sf.g:g}) - {sf.sensor_offset_m:g} m"
    elif d is not None:
        res.surface = f"{d.kind} {d.label()}" + (f", sensor offset {sf.sensor_offset_m:g} m" if sf.sensor_offset_m else "")
    if d is None:
        if "position" in res.chosen and z_decl is not None:
            res.surface = f"declared: the surface at z = {z_decl:g} m of {res.chosen['position'].label()}"
        else:
            why = tried("depth")
            if "position" in res.chosen:
                why += f"; position z ({res.chosen['position'].label()}) is relative to the estimator's origin, not the surface"
            res.missing.append(("surface", NEEDED_FOR["surface"], why))
    for name in ("specific_force", "position", "velocity"):
        if name not in res.chosen:
            res.notes.append(f"{name} not found ({tried(name)}): {NEEDED_FOR[name]}")
    seg = opts.segments or tm.window.segments
    if seg == "armed" and "armed" not in res.chosen:
        res.missing.append(("armed", NEEDED_FOR["armed"], tried("armed")))
    return res, data


def _density(log: LogFile, sf: Surface, opts: ImportOptions) -> float:
    if opts.water_density is not None:
        return float(opts.water_density)
    if sf.specific_gravity_param and sf.specific_gravity_param in log.params and log.params[sf.specific_gravity_param] > 0:
        return 1000.0 * float(log.params[sf.specific_gravity_param])
    return float(sf.water_density)


def missing_message(res: Resolution) -> str:
    """One line naming every missing signal with what it is needed for."""
    return "missing signal(s): " + " | ".join(f"{n}: needed for {why} ({tr})" for n, why, tr in res.missing)


# ---- conversion -------------------------------------------------------------------------------
def _quat_to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w, x, y, z = q
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def _calibrate(log: LogFile, tm: TopicMap, opts: ImportOptions, s: SourceSpec, i: int, y: np.ndarray) -> np.ndarray:
    """Rotor command -> rotor speed [rad/s] for motor ``i``."""
    if s.kind == "rpm":
        return y * 2 * np.pi / 60
    if s.kind == "rad_s":
        return y
    lo, hi = s.range or ((0.0, 1.0) if s.kind == "normalized" else (1000.0, 2000.0))
    rs = tm.rotor_speed
    if opts.omega_max is not None or (rs is not None and rs.omega_max is not None):
        w = opts.omega_max if opts.omega_max is not None else rs.omega_max
        return w * np.clip((y - lo) / (hi - lo), 0.0, None)
    if rs.table is not None or rs.tables is not None:
        tab = rs.table if rs.table is not None else rs.tables[i]
        return np.interp(y, tab.command, tab.omega)
    thr, om, unit = _fit_thruster_table(rs.fit_thruster)
    if unit == "us":                 # the stand logged the PWM pulse width itself: same scale as y
        return np.interp(y, thr, om)
    return np.interp(np.clip((y - lo) / (hi - lo), 0.0, 1.0), thr, om)


def _fit_thruster_table(path: str) -> tuple[np.ndarray, np.ndarray, str]:
    """(throttle, omega, throttle unit) of the steady points of a ``fit-thruster`` result
    (``steady_points.csv``): the throttle as a fraction, or as a PWM pulse width when its header
    says ``[us]``."""
    from tjff_ocp.results import read_csv

    p = Path(path)
    if p.is_dir():
        p = p / "steady_points.csv"
    if not p.is_file():
        raise DataError(str(p), "fit-thruster result not found (expected its steady_points.csv)", key="rotor_speed.fit_thruster")
    cols, units = read_csv(p)
    if "throttle" not in cols or "omega" not in cols:
        raise DataError(str(p), "needs the columns throttle [-] and omega [rad/s] of fit-thruster's steady points")
    try:
        thr = np.asarray(cols["throttle"], float)
        om = np.asarray(cols["omega"], float)
    except ValueError:
        raise DataError(str(p), "the steady points have no throttle (the bench recording had no throttle column)") from None
    ok = np.isfinite(thr) & np.isfinite(om)
    thr, om = thr[ok], om[ok]
    o = np.argsort(thr)
    thr, om = thr[o], om[o]
    u, idx = np.unique(thr, return_index=True)
    if u.size < 2:
        raise DataError(str(p), "fewer than 2 distinct throttle levels in the steady points")
    om = np.array([np.mean(om[thr == v]) for v in u])
    unit = units.get("throttle", "")
    if unit == "us":
        return u, om, "us"
    if unit == "%" or (unit in ("", "-") and np.nanmax(u) > 1.5):          # percent
        u = u / 100.0
    return u, om, "-"


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True: [(i0, i1)] with i1 exclusive."""
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def armed_intervals(res: Resolution, data: dict, t_end: float) -> list[tuple[float, float]]:
    """Armed time intervals [s] from the chosen ``armed`` source."""
    if "armed" not in data:
        return []
    s = res.chosen["armed"]
    t, y = data["armed"][0]
    on = (y == s.equals) if s.equals is not None else (y != 0)
    out = []
    for i0, i1 in _segments(on):
        out.append((float(t[i0]), float(t[i1]) if i1 < t.size else float(t_end)))
    return out


def depth_series(log: LogFile, tm: TopicMap, opts: ImportOptions, res: Resolution, data: dict
                 ) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, z) below the water surface [m] (NED, down) as the map's depth reference defines it."""
    sf = tm.surface
    if "depth" in res.chosen:
        s = res.chosen["depth"]
        t, y = data["depth"][0]
        if s.kind == "pressure":
            p_s = opts.surface_pressure or sf.surface_pressure_pa or log.params.get(sf.surface_pressure_param)
            z = (y - p_s) / (_density(log, sf, opts) * sf.g)
        elif s.kind == "altitude":
            z = -y
        else:
            z = y
        return t, z - sf.sensor_offset_m
    z_decl = opts.surface_z if opts.surface_z is not None else sf.z_m
    if "position" in res.chosen and z_decl is not None:
        t, y = data["position"][2]
        return t, y - z_decl
    return None


def _native_outputs(log: LogFile, tm: TopicMap, opts: ImportOptions, res: Resolution, data: dict
                    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Output channels at their native sample times (SI, radians)."""
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    s = res.chosen["attitude"]
    cols = data["attitude"]
    t_att = cols[0][0]
    if s.form == "quaternion":
        n = min(c[1].size for c in cols)
        phi, theta, psi = _quat_to_euler(np.array([c[1][:n] for c in cols]))
        t_att = t_att[:n]
    else:
        phi, theta, psi = (np.interp(t_att, c[0], c[1]) for c in cols)
    out["phi"], out["theta"], out["psi"] = (t_att, phi), (t_att, theta), (t_att, _wrap(psi))
    for name, chans in (("rates", ("p", "q", "r")), ("specific_force", ("ax", "ay", "az"))):
        if name in data:
            for c, (t, y) in zip(chans, data[name]):
                out[c] = (t, y)
    if "position" in data:
        for c, (t, y) in zip("xy", data["position"][:2]):
            out[c] = (t, y)
    zs = depth_series(log, tm, opts, res, data)
    if zs is not None:
        out["z"] = zs
    if "velocity" in data:
        tv = data["velocity"][0][0]
        vn = np.array([np.interp(tv, t, y) for t, y in data["velocity"]])
        psi_u = np.unwrap(psi)
        ph, th, ps = np.interp(tv, t_att, phi), np.interp(tv, t_att, theta), np.interp(tv, t_att, psi_u)
        cph, sph, cth, sth, cps, sps = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
        R = np.array([[cps * cth, -sps * cph + cps * sth * sph, sps * sph + cps * cph * sth],
                      [sps * cth, cps * cph + sph * sth * sps, -cps * sph + sth * sps * cph],
                      [-sth, cth * sph, cth * cph]])
        vb = np.einsum("jin,jn->in", R, vn)          # v_b = R_nb^T v_n
        for c, v in zip("uvw", vb):
            out[c] = (tv, v)
    return out


def _window(log: LogFile, tm: TopicMap, opts: ImportOptions, res: Resolution, data: dict,
            outs: dict, inputs: dict) -> tuple[float, float, str]:
    """The imported time span [s]: the overlap of every used series, cut to the window and segments."""
    spans = [(t[0], t[-1]) for t, _ in outs.values()] + [(t[0], t[-1]) for cols in inputs.values() for t, _ in cols]
    lo, hi = max(a for a, _ in spans), min(b for _, b in spans)
    how = f"overlap of the used topics {lo:.3f}-{hi:.3f} s"
    w = tm.window
    start = opts.start if opts.start is not None else w.start_s
    end = opts.end if opts.end is not None else w.end_s
    if start is not None:
        lo = max(lo, start)
    if end is not None:
        hi = min(hi, end)
    if start is not None or end is not None:
        how += f", window {start if start is not None else '-'}..{end if end is not None else '-'} s"
    seg = opts.segments or w.segments
    if seg == "armed":
        iv = [(max(a, lo), min(b, hi)) for a, b in armed_intervals(res, data, log.t_end)]
        iv = [(a, b) for a, b in iv if b > a]
        if not iv:
            raise DataError(log.path, f"no armed segment within {lo:.3f}-{hi:.3f} s", key="window.segments")
        lo, hi = max(iv, key=lambda ab: ab[1] - ab[0])
        how += f", longest armed segment {lo:.3f}-{hi:.3f} s"
    elif seg == "in_water":
        if "z" not in outs:
            raise DataError(log.path, "window 'in_water' needs the depth reference (z below the surface)", key="window.segments")
        tz, z = outs["z"]
        sel = (tz >= lo) & (tz <= hi)
        tz, z = tz[sel], z[sel]
        runs = [(tz[a], tz[b - 1]) for a, b in _segments(z > w.in_water_depth_m) if b - a > 1]
        if not runs:
            raise DataError(log.path, f"the vehicle is never in the water (z > {w.in_water_depth_m:g} m) within {lo:.3f}-{hi:.3f} s "
                                      f"(z {np.min(z):.3g}..{np.max(z):.3g} m)", key="window.segments")
        lo, hi = max(runs, key=lambda ab: ab[1] - ab[0])
        how += f", longest in-water segment {lo:.3f}-{hi:.3f} s"
    if not hi - lo >= 1.0:
        raise DataError(log.path, f"the imported span is {max(hi - lo, 0.0):.3f} s ({how}); need at least 1 s")
    return float(lo), float(hi), how


def build_dataset(log: LogFile, tm: TopicMap, opts: ImportOptions = ImportOptions(), verbose: bool = False) -> Dataset:
    """Import a log through a topic map into a validated :class:`Dataset` with native-sample masks.

    Raises
    ------
    DataError
        one line naming every missing signal with what it is needed for; or an empty window, a
        grid too large, values out of physical range (as for a CSV).
    """
    res, data = resolve(log, tm, opts)
    if res.missing:
        raise DataError(log.path, missing_message(res))
    outs = _native_outputs(log, tm, opts, res, data)
    inputs = {"rotor_command": data["rotor_command"]}
    if "tilt" in data:
        inputs["tilt"] = data["tilt"]
    lo, hi, how = _window(log, tm, opts, res, data, outs, inputs)
    rate = opts.rate or tm.rate_hz or max(_mean_rate(t) for t, _ in outs.values())
    n = int(np.floor((hi - lo) * rate + 1e-9)) + 1
    if n > MAX_GRID_SAMPLES:
        raise DataError(log.path, f"{hi - lo:.6g} s at {rate:.6g} Hz would be {n} samples (limit {MAX_GRID_SAMPLES}); "
                                  f"choose a lower --rate or a --start/--end window")
    t = lo + np.arange(n) / rate
    names = tuple(c for c in OUTPUT_CHANNELS if c in outs)
    Y = np.zeros((len(names), n))
    mask = np.zeros((len(names), n), bool)
    for i, c in enumerate(names):
        tc, yc = outs[c]
        yi = np.unwrap(yc) if c == "psi" else yc
        Y[i] = np.interp(t, tc, yi)
        if c == "psi":
            Y[i] = _wrap(Y[i])
        k = np.rint((tc - lo) * rate).astype(np.int64)
        ok = (k >= 0) & (k < n)
        k, tk, yk = k[ok], tc[ok], yc[ok]
        err = np.abs(tk - t[k])
        o = np.lexsort((err, k))                # per grid point, the nearest native sample first
        k, yk = k[o], yk[o]
        first = np.concatenate([[True], np.diff(k) > 0])
        Y[i, k[first]] = yk[first]
        mask[i, k[first]] = True
    U = np.zeros((8, n))
    rc = res.chosen["rotor_command"]
    for j, (tc, yc) in enumerate(data["rotor_command"]):
        w = _calibrate(log, tm, opts, rc, j, yc)
        # a rotor command is held until the next one (zero-order hold), not interpolated
        idx = np.clip(np.searchsorted(tc, t, side="right") - 1, 0, tc.size - 1)
        U[j] = w[idx]
    if "tilt" in data:
        for j, (tc, yc) in enumerate(data["tilt"]):
            U[4 + j] = np.interp(t, tc, yc)
    else:
        fixed = opts.fixed_tilt_deg if opts.fixed_tilt_deg is not None else tm.fixed_tilt_deg
        U[4:] = np.deg2rad(np.asarray(fixed, float))[:, None]
    notices = tuple(res.notes) + (f"import: {how}; grid {rate:.6g} Hz, {n} samples; native samples per channel: "
                                  + ", ".join(f"{c} {int(m.sum())} ({_mean_rate(outs[c][0]):.3g} Hz)"
                                              for c, m in zip(names, mask)),)
    ds = Dataset(t, U, Y, names, log.path, 0, notices, mask=mask)
    try:
        validate_dataset(ds, np.arange(n))
    except DataError as err:          # a grid sample index means nothing to the user: name the log time
        where = f" (at log time {t[err.line]:.3f} s)" if err.line is not None and 0 <= err.line < n else ""
        raise DataError(log.path, err.message + where, key=err.key) from None
    if verbose:
        import sys
        for msg in notices:
            print(f"notice: {msg}", file=sys.stderr)
    return ds


def _mean_rate(t: np.ndarray) -> float:
    """Samples per second over the span of ``t`` (robust to the jitter of logged topics)."""
    return float((t.size - 1) / (t[-1] - t[0])) if t.size > 1 and t[-1] > t[0] else 0.0


def _median_rate(t: np.ndarray) -> float:
    dt = np.diff(t)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else 0.0

