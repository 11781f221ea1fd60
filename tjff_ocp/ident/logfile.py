"""A flight log as named topics of timed fields, whatever the format it came from.

:func:`open_log` recognises the format from the file's first bytes (not its name) and returns a
:class:`LogFile`: PX4 ULog (``.ulg``, :mod:`tjff_ocp.ident.ulog`), ArduPilot DataFlash (``.BIN``)
and MAVLink telemetry logs (``.tlog``) (both :mod:`tjff_ocp.ident.mavlink`, through pymavlink).
Any other file is refused in one line ("not a ULog/DataFlash/MAVLink file").

Every topic keeps its own sample times in seconds since the start of the log; they are checked
once here (finite, never jumping back, no forward jump longer than :data:`MAX_GAP_S`), so that a
corrupt timestamp cannot make a later resampling allocate a grid over centuries.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError

__all__ = ["Topic", "LogFile", "open_log", "sniff_format", "MAX_GAP_S", "FORMATS"]

#: Longest forward jump between two samples of one topic [s] (longer: a corrupt timestamp).
MAX_GAP_S = 3600.0
#: Formats :func:`open_log` reads.
FORMATS = ("ulog", "dataflash", "tlog")
_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DATAFLASH_HEAD = b"\xa3\x95\x80"          # message header + FMT message id


@dataclass
class Topic:
    """One topic (PX4) or message type (ArduPilot, MAVLink) of one instance.

    Attributes
    ----------
    name : topic or message name (``vehicle_attitude``, ``ATT``, ``ATTITUDE``)
    instance : multi-instance index (PX4 multi id; ArduPilot ``I``/``Instance``/``C`` field)
    t : (n,) sample times [s] since the start of the log, non-decreasing
    fields : numeric fields, each (n,) float
    """

    name: str
    instance: int
    t: np.ndarray
    fields: dict[str, np.ndarray]

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.size)

    @property
    def rate(self) -> float:
        """Mean sample rate [Hz] over the topic's span (0 with fewer than two distinct times)."""
        if self.n < 2 or not self.t[-1] > self.t[0]:
            return 0.0
        return float((self.n - 1) / (self.t[-1] - self.t[0]))

    @property
    def key(self) -> str:
        """``name`` or ``name[instance]`` for instances above 0."""
        return self.name if self.instance == 0 else f"{self.name}[{self.instance}]"


@dataclass
class LogFile:
    """A parsed log: its topics, parameters, and where it came from.

    Attributes
    ----------
    path : the file
    format : one of :data:`FORMATS`
    topics : (name, instance) -> :class:`Topic`
    params : logged parameters (name -> value), if the format carries them
    info : free-form header information (system name, firmware version)
    t_end : last time of any topic [s]
    """

    path: str
    format: str
    topics: dict[tuple[str, int], Topic]
    params: dict[str, float] = field(default_factory=dict)
    info: dict[str, str] = field(default_factory=dict)

    @property
    def t_end(self) -> float:
        """Last sample time of any topic with two samples or more [s]."""
        return max((float(tp.t[-1]) for tp in self.topics.values() if tp.n > 1), default=0.0)

    @property
    def t_start(self) -> float:
        """First sample time of any topic with two samples or more [s] (a topic published once, before
        the log started, does not count)."""
        return min((float(tp.t[0]) for tp in self.topics.values() if tp.n > 1), default=0.0)

    def get(self, name: str, instance: int = 0) -> Topic | None:
        """The topic, or ``None`` if the log does not hold it."""
        return self.topics.get((name, instance))

    def series(self, name: str, fields: list[str] | tuple[str, ...], instance: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """Times (n,) [s] and values (len(fields), n) of some fields of one topic.

        Raises
        ------
        DataError
            the topic or a field is missing.
        """
        tp = self.get(name, instance)
        if tp is None:
            raise DataError(self.path, f"topic '{name}' instance {instance} not in the log", key=name)
        miss = [f for f in fields if f not in tp.fields]
        if miss:
            raise DataError(self.path, f"field(s) {', '.join(miss)} missing in topic '{tp.key}'", key=f"{name}.{miss[0]}")
        return tp.t, np.array([tp.fields[f] for f in fields], float)


def sniff_format(path: str | Path) -> str:
    """The log format of a file from its first bytes: ``ulog``, ``dataflash`` or ``tlog``.

    Raises
    ------
    DataError
        the file is missing, empty, or none of these ("not a ULog/DataFlash/MAVLink file").
    """
    p = Path(path)
    if not p.is_file():
        raise DataError(str(path), "file not found")
    with p.open("rb") as fh:
        head = fh.read(64)
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DATAFLASH_HEAD):
        return "dataflash"
    # a tlog record: 8-byte big-endian microsecond time stamp, then a MAVLink v1 (0xFE) or v2 (0xFD) frame
    if len(head) >= 17 and head[8] in (0xFE, 0xFD):
        t_us = int.from_bytes(head[:8], "big")
        if 0 < t_us < 2 ** 62:
            return "tlog"
    raise DataError(str(path), "not a ULog/DataFlash/MAVLink file (first bytes "
                               f"{head[:8].hex(' ') or 'none: empty file'}); expected a PX4 .ulg, an ArduPilot "
                               "DataFlash .BIN or a MAVLink .tlog, or use the identification CSV")


def check_times(path: str, name: str, t: np.ndarray) -> None:
    """Refuse non-finite times, times jumping back, and forward jumps over :data:`MAX_GAP_S`."""
    if t.size == 0:
        return
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise DataError(path, f"non-finite timestamp at sample {bad[0]}", key=name)
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if back.size:
        k = int(back[0])
        raise DataError(path, f"timestamps jump back by {-dt[k]:.6g} s at sample {k + 1} "
                              f"({t[k]:.6f} s then {t[k + 1]:.6f} s): a corrupt or concatenated log", key=name)
    fwd = np.flatnonzero(dt > MAX_GAP_S)
    if fwd.size:
        k = int(fwd[0])
        raise DataError(path, f"timestamp jumps forward by {dt[k]:.4g} s at sample {k + 1} (more than "
                              f"{MAX_GAP_S:g} s between two samples): a corrupt timestamp", key=name)


def open_log(path: str | Path) -> LogFile:
    """Read a log of any supported format (see the module docstring).

    Raises
    ------
    DataError
        one line: unknown format, a file the reader cannot parse, corrupt timestamps.
    """
    fmt = sniff_format(path)
    if fmt == "ulog":
        from tjff_ocp.ident.ulog import read_ulog_topics
        log = read_ulog_topics(path)
    else:
        from tjff_ocp.ident.mavlink import read_mavlink_topics
        log = read_mavlink_topics(path, fmt)
    for tp in log.topics.values():
        check_times(log.path, tp.key, tp.t)
    if not log.topics:
        raise DataError(log.path, f"the {fmt} file holds no data messages")
    return log
