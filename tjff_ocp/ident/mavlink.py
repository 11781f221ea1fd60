"""ArduPilot DataFlash (``.BIN``) and MAVLink telemetry (``.tlog``) readers, through pymavlink.

Both give a :class:`~tjff_ocp.ident.logfile.LogFile` like the ULog reader, so one topic map
(:mod:`tjff_ocp.ident.topicmap`) maps either onto the identification signals:

* DataFlash: every message type (``ATT``, ``IMU``, ``BARO``, ``RCOU``, ``CTUN``, ``XKF1``, ...) is
  a topic; its time is ``TimeUS`` [us]; the instance comes from the ``I`` / ``Instance`` / ``C``
  field where the type has one (``IMU[1]``, ``BARO[1]``, ``XKF1[1]``); ``PARM`` messages are the
  parameters; ``ARM`` messages and the events ``EV`` 10 / 11 (armed / disarmed) give the armed state.
* tlog: every MAVLink message type (``ATTITUDE``, ``SCALED_IMU2``, ``SERVO_OUTPUT_RAW``,
  ``SCALED_PRESSURE``, ``LOCAL_POSITION_NED``, ``HEARTBEAT``, ...) of the vehicle (not the ground
  station, system id 255) is a topic; its time is the autopilot's ``time_boot_ms`` or
  ``time_usec`` where the message carries it, else the log's receive time shifted onto the same
  clock (the median offset between the two over the messages that carry both). Array fields become
  ``name[i]``.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError
from tjff_ocp.ident.logfile import LogFile, Topic

__all__ = ["read_mavlink_topics"]

_INSTANCE_FIELDS = ("I", "Instance", "C", "Inst")
#: ArduPilot event ids of arming and disarming (``LogEvent`` ARMED = 10, DISARMED = 11).
_EV_ARMED, _EV_DISARMED = 10, 11


def _pymavlink():
    try:
        from pymavlink import DFReader, mavutil
    except ImportError:  # pragma: no cover - pymavlink is a dependency
        raise DataError("pymavlink", "the DataFlash/MAVLink reader needs pymavlink (pip install pymavlink)") from None
    return DFReader, mavutil


def _numeric(v) -> float | None:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    return None


def read_mavlink_topics(path: str | Path, fmt: str) -> LogFile:
    """Parse a DataFlash ``.BIN`` (``fmt='dataflash'``) or a MAVLink ``.tlog`` (``fmt='tlog'``).

    Raises
    ------
    DataError
        pymavlink cannot parse the file (one line with its reason).
    """
    path = str(path)
    try:
        if fmt == "dataflash":
            return _read_dataflash(path)
        return _read_tlog(path)
    except DataError:
        raise
    except Exception as exc:  # noqa: BLE001 - a third-party parser on arbitrary bytes: any failure is bad input
        raise DataError(path, f"cannot parse the {fmt} file ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from None


def _collect(rows: dict, times: dict, key: tuple[str, int], t: float, values: dict[str, float]) -> None:
    rows[key].append(values)
    times[key].append(t)


def _topics_from(rows: dict, times: dict, t0: float) -> dict[tuple[str, int], Topic]:
    topics = {}
    for key, recs in rows.items():
        names: list[str] = []
        seen = set()
        for r in recs:
            for k in r:
                if k not in seen:
                    seen.add(k)
                    names.append(k)
        fields = {k: np.array([r.get(k, np.nan) for r in recs], float) for k in names}
        t = np.asarray(times[key], float) - t0
        topics[key] = Topic(key[0], key[1], t, fields)
    return topics


def _read_dataflash(path: str) -> LogFile:
    DFReader, _ = _pymavlink()
    reader = DFReader.DFReader_binary(path, zero_time_base=False)
    rows: dict = defaultdict(list)
    times: dict = defaultdict(list)
    params: dict[str, float] = {}
    info: dict[str, str] = {}
    armed_t: list[float] = []
    armed_v: list[float] = []
    while True:
        msg = reader.recv_msg()
        if msg is None:
            break
        typ = msg.get_type()
        if typ in ("FMT", "FMTU", "UNIT", "MULT", "BAD_DATA"):
            continue
        if typ == "PARM":
            params[str(msg.Name)] = float(msg.Value)
            continue
        if typ == "MSG":
            text = str(getattr(msg, "Message", ""))
            if text.startswith(("ArduSub", "ArduCopter", "ArduPlane", "APM:", "ArduRover")) and "firmware" not in info:
                info["firmware"] = text
            continue
        tus = getattr(msg, "TimeUS", None)
        if tus is None:
            continue
        t = float(tus) * 1e-6
        vals = {}
        for f in msg.get_fieldnames():
            if f == "TimeUS":
                continue
            v = _numeric(getattr(msg, f, None))
            if v is not None:
                vals[f] = v
        inst = 0
        for f in _INSTANCE_FIELDS:
            if f in vals:
                inst = int(vals[f])
                break
        _collect(rows, times, (typ, inst), t, vals)
        if typ == "ARM" and "ArmState" in vals:
            armed_t.append(t)
            armed_v.append(float(vals["ArmState"] != 0))
        elif typ == "EV" and vals.get("Id") in (_EV_ARMED, _EV_DISARMED):
            armed_t.append(t)
            armed_v.append(float(vals["Id"] == _EV_ARMED))
    if not times:
        raise DataError(path, "the DataFlash file holds no timed messages")
    t0 = min(min(v) for v in times.values())
    topics = _topics_from(rows, times, t0)
    if armed_t:
        o = np.argsort(armed_t, kind="stable")
        topics[("ARMED", 0)] = Topic("ARMED", 0, np.asarray(armed_t)[o] - t0, {"armed": np.asarray(armed_v)[o]})
    return LogFile(path, "dataflash", topics, params, info)


def _read_tlog(path: str) -> LogFile:
    _, mavutil = _pymavlink()
    conn = mavutil.mavlink_connection(path, dialect="ardupilotmega", robust_parsing=True)
    raw: list[tuple[str, float, float | None, dict[str, float]]] = []
    params: dict[str, float] = {}
    info: dict[str, str] = {}
    while True:
        msg = conn.recv_msg()
        if msg is None:
            break
        typ = msg.get_type()
        if typ == "BAD_DATA" or msg.get_srcSystem() == 255:
            continue
        if typ == "PARAM_VALUE":
            params[str(msg.param_id)] = float(msg.param_value)
            continue
        d = msg.to_dict()
        boot = None
        if "time_boot_ms" in d:
            boot = float(d["time_boot_ms"]) * 1e-3
        elif "time_usec" in d and 0 < float(d["time_usec"]) < 1e12:
            boot = float(d["time_usec"]) * 1e-6
        vals: dict[str, float] = {}
        for k, v in d.items():
            if k in ("mavpackettype", "time_boot_ms", "time_usec"):
                continue
            if isinstance(v, (list, tuple)):
                for i, x in enumerate(v):
                    xv = _numeric(x)
                    if xv is not None:
                        vals[f"{k}[{i}]"] = xv
            else:
                xv = _numeric(v)
                if xv is not None:
                    vals[k] = xv
        if typ == "HEARTBEAT" and "base_mode" in vals:
            vals["armed"] = float(int(vals["base_mode"]) & 128 != 0)
            if vals.get("autopilot") == 8:        # MAV_AUTOPILOT_INVALID: a ground station or companion
                continue
        raw.append((typ, float(getattr(msg, "_timestamp", 0.0)), boot, vals))
    if not raw:
        raise DataError(path, "the tlog holds no MAVLink messages from a vehicle")
    offs = [rx - b for _, rx, b, _ in raw if b is not None]
    off = float(np.median(offs)) if offs else 0.0
    rows: dict = defaultdict(list)
    times: dict = defaultdict(list)
    for typ, rx, b, vals in raw:
        _collect(rows, times, (typ, 0), b if b is not None else rx - off, vals)
    # telemetry can deliver a message twice or slightly out of order: sort each topic by its time
    for key in list(times):
        o = np.argsort(times[key], kind="stable")
        times[key] = list(np.asarray(times[key])[o])
        rows[key] = [rows[key][i] for i in o]
    t0 = min(min(v) for v in times.values())
    return LogFile(path, "tlog", _topics_from(rows, times, t0), params, info)
