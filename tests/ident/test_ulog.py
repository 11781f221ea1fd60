"""PX4 ULog import: a minimal ULog writer (header, format, add-logged and data messages) makes
small synthetic .ulg files that pyulog reads; the import maps them onto the identification series."""
import struct

import numpy as np
import pytest

from tjff_ocp.errors import DataError
from tjff_ocp.ident.ulog import read_ulog

_TYPES = {"uint64_t": "Q", "float": "f"}


def _msg(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def write_ulog(path, topics: dict[str, tuple[list[tuple[str, str, int]], np.ndarray, np.ndarray]]) -> None:
    """topics: name -> (fields [(type, name, array_len)], timestamps [us], values (n_fields_flat, N))."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", 0))
    out += _msg(b"B", bytes(8) + bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))
    for name, (fields, _, _) in topics.items():
        fmt = ";".join(f"{t}[{n}] {f}" if n > 1 else f"{t} {f}" for t, f, n in fields) + ";"
        out += _msg(b"F", f"{name}:uint64_t timestamp;{fmt}".encode())
    for mid, name in enumerate(topics):
        out += _msg(b"A", struct.pack("<BH", 0, mid) + name.encode())
    for mid, (name, (fields, ts, vals)) in enumerate(topics.items()):
        code = "<Q" + "".join(_TYPES[t] * n for t, _, n in fields)
        for k in range(ts.size):
            out += _msg(b"D", struct.pack("<H", mid) + struct.pack(code, int(ts[k]), *vals[:, k]))
    path.write_bytes(bytes(out))


def _record(path, with_servos=True):
    t = np.arange(0, 4.0, 0.01)
    ts = (t * 1e6 + 1e6).astype(np.int64)
    phi = 0.1 * np.sin(t)
    psi = 0.5 * t
    q = np.vstack([np.cos(psi / 2) * np.cos(phi / 2), np.cos(psi / 2) * np.sin(phi / 2),
                   np.sin(psi / 2) * np.sin(phi / 2), np.sin(psi / 2) * np.cos(phi / 2)])
    topics = {
        "vehicle_attitude": ([("float", "q", 4)], ts, q),
        "vehicle_angular_velocity": ([("float", "xyz", 3)], ts + 3000, np.vstack([0.1 * np.cos(t), 0 * t, 0.5 + 0 * t])),
        "actuator_motors": ([("float", "control", 4)], ts, np.vstack([0.4 + 0.1 * np.sin(3 * t + i) for i in range(4)])),
        "vehicle_local_position": ([("float", "x", 1), ("float", "y", 1), ("float", "z", 1), ("float", "vx", 1),
                                    ("float", "vy", 1), ("float", "vz", 1)], ts,
                                   np.vstack([0 * t, 0 * t, 1 + 0 * t, 0.2 + 0 * t, 0 * t, 0 * t])),
    }
    if with_servos:
        topics["actuator_servos"] = ([("float", "control", 4)], ts, np.vstack([0.5 + 0.05 * np.sin(t + i) for i in range(4)]))
    write_ulog(path, topics)
    return phi, psi


def test_ulog_import_maps_topics(tmp_path):
    p = tmp_path / "run.ulg"
    _record(p)
    ds = read_ulog(p, rate=50.0)
    assert ds.sensor_set == "full_state"
    assert abs(ds.dt - 0.02) < 1e-9
    assert np.allclose(ds.channel("phi"), 0.1 * np.sin(ds.t), atol=2e-3)
    assert np.allclose(ds.channel("r"), 0.5, atol=1e-6)
    assert np.allclose(ds.channel("omega_1"), 50 * (0.4 + 0.1 * np.sin(3 * ds.t)), atol=0.1)
    assert np.allclose(ds.channel("beta_2"), np.pi * (0.5 + 0.05 * np.sin(ds.t + 1)), atol=2e-3)
    # NED velocity (0.2, 0, 0) rotated into the body: u = 0.2 cos(psi) roughly
    psi = ds.channel("psi")
    assert np.allclose(ds.channel("u"), 0.2 * np.cos(psi), atol=0.01)


def test_ulog_missing_topic(tmp_path):
    p = tmp_path / "bad.ulg"
    _record(p, with_servos=False)
    with pytest.raises(DataError, match="actuator_servos"):
        read_ulog(p)
