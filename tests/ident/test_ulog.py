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
    ds = read_ulog(p, rate=50.0, omega_max=50.0, surface_z=0.0)
    assert ds.sensor_set == "full_state"
    assert abs(ds.dt - 0.02) < 1e-9
    t = ds.t - 1.0                      # the log's clock: the record starts at 1 s
    assert np.allclose(ds.channel("phi"), 0.1 * np.sin(t), atol=2e-3)
    assert np.allclose(ds.channel("r"), 0.5, atol=1e-6)
    # rotor commands are held (zero-order hold of the 100 Hz command), not interpolated
    assert np.allclose(ds.channel("omega_1"), 50 * (0.4 + 0.1 * np.sin(3 * t)), atol=0.2)
    assert np.allclose(ds.channel("beta_2"), np.pi * (0.5 + 0.05 * np.sin(t + 1)), atol=2e-3)
    # NED velocity (0.2, 0, 0) rotated into the body: u = 0.2 cos(psi) roughly
    psi = ds.channel("psi")
    assert np.allclose(ds.channel("u"), 0.2 * np.cos(psi), atol=0.01)


def test_ulog_missing_topic(tmp_path):
    p = tmp_path / "bad.ulg"
    _record(p, with_servos=False)
    with pytest.raises(DataError, match="actuator_servos"):
        read_ulog(p)


def test_every_missing_signal_named_at_once(tmp_path):
    """No tilt servos, no rotor calibration, no surface: one error naming all three with their use."""
    p = tmp_path / "bad.ulg"
    _record(p, with_servos=False)
    with pytest.raises(DataError) as err:
        read_ulog(p)
    msg = str(err.value)
    assert "\n" not in msg
    for what in ("rotor_speed: needed for", "tilt: needed for", "surface: needed for", "actuator_servos"):
        assert what in msg


def test_fixed_tilts_and_declared_surface(tmp_path):
    """A vehicle without tilt servos: fixed tilts; z from the declared surface, not the origin."""
    p = tmp_path / "quad.ulg"
    _record(p, with_servos=False)
    ds = read_ulog(p, omega_max=80.0, fixed_tilt_deg=(0.0, 0.0, 0.0, 0.0), surface_z=-3.0)
    assert np.all(ds.inputs[4:] == 0.0)
    assert np.allclose(ds.channel("z"), 1.0 + 3.0)                   # logged z = 1 m, surface at z = -3 m
    assert np.allclose(ds.channel("omega_1").max(), 80 * 0.5, atol=0.5)


def test_rates_fall_back_to_vehicle_attitude(tmp_path):
    """Older PX4: the rates in vehicle_attitude.rollspeed/pitchspeed/yawspeed."""
    t = np.arange(0, 3.0, 0.01)
    ts = (t * 1e6 + 1e6).astype(np.int64)
    one = np.ones_like(t)
    topics = {"vehicle_attitude": ([("float", "q", 4), ("float", "rollspeed", 1), ("float", "pitchspeed", 1),
                                    ("float", "yawspeed", 1)], ts,
                                   np.vstack([one, 0 * t, 0 * t, 0 * t, 0.2 * np.sin(t), 0 * t, 0.3 * one])),
              "actuator_outputs": ([("float", "output", 4)], ts, np.vstack([1400 + 100 * np.sin(2 * t + i) for i in range(4)])),
              "vehicle_local_position": ([("float", "x", 1), ("float", "y", 1), ("float", "z", 1)], ts,
                                         np.vstack([0 * t, 0 * t, -2 + 0 * t]))}
    p = tmp_path / "old.ulg"
    write_ulog(p, topics)
    ds = read_ulog(p, omega_max=900.0, fixed_tilt_deg=(0,) * 4, surface_z=0.0)
    assert np.allclose(ds.channel("r"), 0.3, atol=1e-6)
    assert np.allclose(ds.channel("p"), 0.2 * np.sin(ds.t - 1.0), atol=1e-3)
    # PWM 1000..2000 us -> 0..900 rad/s
    assert np.allclose(ds.channel("omega_1"), 900 * (0.4 + 0.1 * np.sin(2 * (ds.t - 1.0))), atol=2.0)
    assert any("fallback" in n for n in ds.notices)


def test_corrupt_timestamp_refused_without_allocating(tmp_path):
    """A timestamp near 2^63 us (about 292,000 years) must not become a grid of petabytes."""
    t = np.arange(0, 2.0, 0.01)
    ts = (t * 1e6 + 1e6).astype(np.uint64)
    ts[-1] = np.uint64(2 ** 62)
    q = np.vstack([np.ones_like(t), 0 * t, 0 * t, 0 * t])
    p = tmp_path / "corrupt.ulg"
    write_ulog(p, {"vehicle_attitude": ([("float", "q", 4)], ts, q)})
    with pytest.raises(DataError, match="jumps forward"):
        read_ulog(p)


def test_timestamps_jumping_back_refused(tmp_path):
    t = np.arange(0, 2.0, 0.01)
    ts = (t * 1e6 + 1e6).astype(np.int64)
    ts[100:] -= 500_000
    p = tmp_path / "back.ulg"
    write_ulog(p, {"vehicle_attitude": ([("float", "q", 4)], ts, np.vstack([np.ones_like(t), 0 * t, 0 * t, 0 * t]))})
    with pytest.raises(DataError, match="jump back by 0.49"):
        read_ulog(p)
