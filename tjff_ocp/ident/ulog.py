"""PX4 ULog reader (pyulog): every logged topic with its own sample times.

:func:`read_ulog_topics` turns a ``.ulg`` file into a :class:`~tjff_ocp.ident.logfile.LogFile`
(times in seconds since the log's start timestamp, each multi-instance topic under its instance).
Which topics become which identification signals is the topic map's business
(:mod:`tjff_ocp.ident.topicmap`; the PX4 defaults are ``tjff_ocp/data/topicmaps/ulog.yaml``, with
fallbacks for older logs). :func:`read_ulog` does both in one call.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError
from tjff_ocp.ident.logfile import LogFile, Topic

__all__ = ["read_ulog_topics", "read_ulog"]


def read_ulog_topics(path: str | Path) -> LogFile:
    """Parse a PX4 ULog file into topics (numeric fields only).

    Raises
    ------
    DataError
        pyulog cannot parse the file (one line with pyulog's reason).
    """
    from pyulog import ULog

    path = str(path)
    try:
        ulog = ULog(path)
    except Exception as exc:  # noqa: BLE001 - a third-party parser on arbitrary bytes: any failure is bad input
        raise DataError(path, f"cannot parse the ULog ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                        ) from None
    t0 = float(ulog.start_timestamp)
    topics: dict[tuple[str, int], Topic] = {}
    for d in ulog.data_list:
        ts = d.data.get("timestamp")
        if ts is None or ts.size == 0:
            continue
        t = ts.astype(np.float64)
        # one clock for every topic: the log's start timestamp is t = 0 (a topic never published since
        # boot can carry timestamp 0 and so a negative time)
        t = (t - t0) * 1e-6
        fields = {k: np.asarray(v, float) for k, v in d.data.items()
                  if k != "timestamp" and np.asarray(v).dtype.kind in "fiub"}
        topics[(d.name, int(d.multi_id))] = Topic(d.name, int(d.multi_id), t, fields)
    params = {k: float(v) for k, v in ulog.initial_parameters.items() if isinstance(v, (int, float))}
    info = {k: str(v) for k, v in ulog.msg_info_dict.items() if k in ("sys_name", "ver_hw", "ver_sw_branch",
                                                                     "sys_os_name", "ver_sw_release")}
    if getattr(ulog, "file_corruption", False):
        info["corruption"] = "pyulog reported corrupt data; the readable part is used"
    return LogFile(path, "ulog", topics, params, info)


def read_ulog(path: str | Path, rate: float | None = None, topic_map: str | Path | None = None, **options):
    """Read a PX4 ``.ulg`` file into a :class:`~tjff_ocp.ident.data.Dataset` through a topic map.

    Parameters
    ----------
    path : the log
    rate : sample rate [Hz] of the common time grid (default: the fastest mapped output channel)
    topic_map : a topic-map YAML file (default: the shipped PX4 map)
    options : further :class:`~tjff_ocp.ident.topicmap.ImportOptions` fields (window, fixed tilts,
        rotor-speed calibration)
    """
    from tjff_ocp.ident.logfile import open_log
    from tjff_ocp.ident.topicmap import ImportOptions, build_dataset, load_topic_map

    log = open_log(path)
    if log.format != "ulog":
        raise DataError(str(path), f"a {log.format} file, not a ULog")
    return build_dataset(log, load_topic_map(topic_map, log.format), ImportOptions(rate=rate, **options))
