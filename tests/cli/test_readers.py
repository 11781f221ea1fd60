"""Reader guards of issue 16 that the corpus cannot build as files: ULog clocks (pyulog writes
messages sorted by time, so a corrupt clock is simulated with a stand-in for ``pyulog.ULog``)."""
from __future__ import annotations

import types

import numpy as np
import pytest

from tjff_ocp.errors import DataError


def _fake_ulog(monkeypatch, stamps: dict[str, np.ndarray]):  # type: ignore[no-untyped-def]
    fields = {"vehicle_attitude": [f"q[{i}]" for i in range(4)],
              "vehicle_angular_velocity": [f"xyz[{i}]" for i in range(3)],
              "actuator_servos": [f"control[{i}]" for i in range(4)],
              "actuator_motors": [f"control[{i}]" for i in range(4)]}
    data_list = []
    for name, flds in fields.items():
        ts = stamps.get(name, np.arange(0, 10_000_000, 20_000, dtype=np.uint64))
        d = {"timestamp": ts, **{f: np.full(ts.size, 1.0 if f == "q[0]" else 0.0) for f in flds}}
        data_list.append(types.SimpleNamespace(name=name, data=d))

    class FakeULog:
        def __init__(self, path):  # type: ignore[no-untyped-def]
            self.data_list = data_list

    import pyulog
    monkeypatch.setattr(pyulog, "ULog", FakeULog)


def test_ulog_time_going_backwards_is_refused(monkeypatch):
    from tjff_ocp.ident.ulog import read_ulog

    ts = np.arange(0, 10_000_000, 20_000, dtype=np.uint64)
    ts[250:] -= np.uint64(3_000_000)  # the clock jumps back 3 s
    _fake_ulog(monkeypatch, {"vehicle_angular_velocity": ts})
    with pytest.raises(DataError) as exc:
        read_ulog("log.ulg")
    msg = str(exc.value)
    assert "log.ulg" in msg and "vehicle_angular_velocity.timestamp" in msg and "\n" not in msg


def test_ulog_one_corrupt_timestamp_is_refused_without_allocating(monkeypatch):
    from tjff_ocp.ident.ulog import read_ulog

    ts = np.arange(0, 10_000_000, 20_000, dtype=np.uint64)
    ts[-1] = np.uint64(2**60)  # the last sample: no backward step, a span of 36 000 years
    stamps = {t: ts.copy() for t in ("vehicle_attitude", "vehicle_angular_velocity", "actuator_servos",
                                     "actuator_motors")}
    _fake_ulog(monkeypatch, stamps)
    with pytest.raises(DataError) as exc:
        read_ulog("log.ulg")
    assert "memory budget" in str(exc.value) and "log.ulg" in str(exc.value)
