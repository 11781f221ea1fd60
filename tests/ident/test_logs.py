"""Real logs (../shared/real: PX4 ULog, ArduSub DataFlash) through inspect and the topic map; a
synthetic MAVLink tlog; malformed files refused in one line (issue 13)."""
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from tjff_ocp.cli import main
from tjff_ocp.errors import DataError
from tjff_ocp.ident.inspect import inspect_log
from tjff_ocp.ident.logfile import open_log
from tjff_ocp.ident.topicmap import ImportOptions, TopicMap, build_dataset, load_topic_map

PROJECT_ROOT = Path(__file__).resolve().parents[2]
REAL = PROJECT_ROOT.parent / "shared" / "real"
needs_real = pytest.mark.skipif(not REAL.is_dir(), reason="../shared/real not beside the project")
QUAD = str(PROJECT_ROOT / "problems" / "vehicles" / "quadrotor_x500.yaml")


def _missing(rep):
    return {m["signal"] for m in rep["missing"]}


@needs_real
def test_inspect_px4_vtol_sample_log():
    rep = inspect_log(REAL / "sample_log_small.ulg")
    assert rep["format"] == "ulog" and rep["info"]["ver_hw"] == "CUBEPILOT_CUBEORANGE"
    s = rep["signals"]
    assert s["rates"]["source"].startswith("vehicle_angular_velocity") and s["rates"]["samples"] == 1812
    assert s["attitude"]["samples"] == 1298 and abs(s["attitude"]["rate_hz"] - 199.7) < 0.5
    # no esc_status, no actuator_motors: the PWM of actuator_outputs, 10 Hz, named as a fallback
    assert s["rotor_command"]["source"] == "actuator_outputs.output[0..3]" and s["rotor_command"]["samples"] == 65
    assert len(s["rotor_command"]["tried"]) == 2
    # every missing signal at once, each with its use
    assert _missing(rep) == {"rotor_speed", "tilt", "surface"}
    assert all(m["needed_for"] for m in rep["missing"])
    (a, b), = rep["armed_segments"]
    assert -0.2 < a < 0.0 and 5.4 < b < 5.7
    assert 6.0 < rep["duration_s"] < 8.0


@needs_real
def test_robologs_quadrotor_native_rates():
    opts = ImportOptions(fixed_tilt_deg=(0.0,) * 4, omega_max=1000.0, surface_z=100.0, segments="armed")
    rep = inspect_log(REAL / "robologs_test.ulg", options=opts)
    assert not rep["missing"]
    tried = rep["signals"]["rotor_command"]["tried"]
    assert any("esc_status" in t and "every value is 0" in t for t in tried)
    log = open_log(REAL / "robologs_test.ulg")
    ds = build_dataset(log, load_topic_map(None, "ulog"), opts)
    names = ds.output_names
    native = dict(zip(names, ds.mask.sum(axis=1)))
    # each channel keeps its own samples: position 10 Hz, attitude 20 Hz, rates 50 Hz, accel ~194 Hz grid
    assert abs(1.0 / ds.dt - 194.2) < 1.0
    dur = ds.t[-1] - ds.t[0]
    assert abs(native["z"] / dur - 10.1) < 1.0 and abs(native["phi"] / dur - 20.2) < 1.5
    assert abs(native["p"] / dur - 50.1) < 3.0
    assert native["ax"] == ds.n
    # z from the declared surface 100 m below the local origin: about -100 m (near the ground)
    z = ds.native("z")[1]
    assert np.all((z > -100.2) & (z < -99.8))
    # PWM 1000-1500 us -> 0-500 rad/s
    assert 0.0 <= ds.inputs[:4].min() and ds.inputs[:4].max() <= 500.0 + 1e-9
    assert np.all(ds.inputs[4:] == 0.0)


@needs_real
def test_ardusub_dataflash_depth_from_pressure():
    rep = inspect_log(REAL / "small.BIN")
    assert rep["format"] == "dataflash" and rep["info"]["firmware"].startswith("ArduSub V4.1.0")
    s = rep["signals"]
    assert s["attitude"]["source"] == "ATT.Roll,Pitch,Yaw" and abs(s["attitude"]["rate_hz"] - 10.0) < 0.1
    assert s["rates"]["source"] == "IMU.GyrX,GyrY,GyrZ" and abs(s["rates"]["rate_hz"] - 25.0) < 0.1
    assert s["depth"]["source"] == "BARO[1].Press"
    assert s["rotor_command"]["source"] == "RCOU.C1,C2,C3,C4"
    # the surface from the external sensor's ground pressure (parameter BARO2_GND_PRESS = 97760 Pa)
    assert "97760 Pa" in rep["surface"]
    lo, hi = rep["depth_range_m"]
    assert 0.0 < lo < hi < 0.02                  # on the bench: 1-17 mm of water-column equivalent
    assert rep["armed_segments"] == [] and rep["in_water_segments"] == []
    assert _missing(rep) == {"rotor_speed", "tilt"}


@needs_real
def test_ardusub_import_with_declared_calibration(tmp_path):
    tm = tmp_path / "bluerov.yaml"
    text = (PROJECT_ROOT / "tjff_ocp" / "data" / "topicmaps" / "dataflash.yaml").read_text()
    tm.write_text(text + "fixed_tilt_deg: [90, 90, 90, 90]\nrotor_speed:\n  table: {command: [1100, 1500, 1900], "
                  "omega: [-300, 0, 300]}\n")
    log = open_log(REAL / "small.BIN")
    ds = build_dataset(log, load_topic_map(tm, "dataflash"))
    assert abs(1.0 / ds.dt - 25.0) < 0.01
    assert np.allclose(ds.inputs[4:], np.pi / 2)
    # RCOU 1492-1508 us about the 1500 us neutral: -6..+6 rad/s
    assert np.isclose(ds.inputs[:4].min(), -6.0) and np.isclose(ds.inputs[:4].max(), 6.0)
    native = dict(zip(ds.output_names, ds.mask.sum(axis=1)))
    assert native["phi"] == 237 and native["z"] == 237


@needs_real
def test_ardusub_linear_calibration_points_to_the_bidirectional_neutral(tmp_path, capsys):
    """--omega-max on an ROV's thrusters resting at 1500 us gives half of omega_max on every rotor: the one-line
    refusal names the bidirectional neutral and the table that calibrates it."""
    args = ["identify", str(REAL / "small.BIN"), "--fixed-tilt-deg", "0", "--omega-max", "1000",
            "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "rotor speed up to 510 rad/s" in err[0]
    assert "if the thrusters are bidirectional" in err[0] and "rotor_speed: {table: ...}" in err[0]


@needs_real
def test_ardusub_bench_log_refusals_name_the_channels_to_keep(tmp_path, capsys):
    """With the thrusters calibrated, the bench log's position (no fix) is constant and its 10 Hz roll and pitch
    quantized: each refusal is one line that names the --channels which leave them out."""
    tm = tmp_path / "rov.yaml"
    text = (PROJECT_ROOT / "tjff_ocp" / "data" / "topicmaps" / "dataflash.yaml").read_text()
    tm.write_text(text + "fixed_tilt_deg: [0, 0, 0, 0]\nrotor_speed:\n  table: {command: [1100, 1500, 1900], "
                  "omega: [-50, 0, 50]}\n")
    base = ["identify", str(REAL / "small.BIN"), "--topic-map", str(tm), "--out", str(tmp_path / "o")]
    assert main(base) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "the x, y channel(s) constant over the whole record" in err[0]
    keep = err[0].split("--channels ")[1]
    assert keep == "z,phi,theta,psi,u,v,w,p,q,r,ax,ay,az"
    assert main(base + ["--channels", keep]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "no noise floor for phi, theta" in err[0]
    assert err[0].endswith("leave them out: --channels z,psi,u,v,w,p,q,r,ax,ay,az")


def _tlog(path, n=300, ardusub=True):
    from pymavlink.dialects.v20 import ardupilotmega as mav

    m = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    out = bytearray()
    t_wall = 1_700_000_000_000_000
    for k in range(n):
        tb = 20 * k                                          # 50 Hz attitude, 10 Hz pressure and servos
        msgs = [(m, mav.MAVLink_attitude_message(tb, 0.1 * np.sin(0.02 * k), 0.0, 0.5, 0.2 * np.cos(0.02 * k), 0.0, 0.3)),
                (m, mav.MAVLink_scaled_imu2_message(tb, 0, 0, -1000, 0, 0, 0, 0, 0, 0))]
        if k % 5 == 0:
            msgs += [(m, mav.MAVLink_scaled_pressure2_message(tb, 1013.25 + 98.0 * 0.5, 0.0, 2000)),
                     (m, mav.MAVLink_servo_output_raw_message(tb * 1000, 0, *(1500 + 100 * int(np.sin(0.1 * k + i) > 0)
                                                                               for i in range(4)), 0, 0, 0, 0)),
                     (m, mav.MAVLink_heartbeat_message(12, 3, 128 | 1, 0, 4, 3)),
                     (gcs, mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))]
        if k == 0 and ardusub:          # ArduSub's parameter: the second pressure sensor is the depth sensor
            msgs.append((m, mav.MAVLink_param_value_message(b"SURFACE_DEPTH", -10.0, 9, 1, 0)))
        for src, msg in msgs:
            out += struct.pack(">Q", t_wall + tb * 1000 + 700) + msg.pack(src)
    path.write_bytes(bytes(out))


def test_mavlink_tlog_mapped_like_dataflash(tmp_path):
    p = tmp_path / "dive.tlog"
    _tlog(p)
    log = open_log(p)
    assert log.format == "tlog"
    assert abs(log.get("ATTITUDE").rate - 50.0) < 0.1 and abs(log.get("SERVO_OUTPUT_RAW").rate - 10.0) < 0.1
    assert np.all(log.get("HEARTBEAT").fields["armed"] == 1.0)        # the ground station's heartbeat is dropped
    assert log.params["SURFACE_DEPTH"] == -10.0
    tm = load_topic_map(None, "tlog")
    opts = ImportOptions(fixed_tilt_deg=(0.0,) * 4, omega_max=50.0, surface_pressure=101325.0, water_density=1000.0,
                         segments="armed")
    ds = build_dataset(log, tm, opts)
    # depth from 49 hPa over the surface pressure: 4900 / (1000 * 9.81) = 0.4995 m
    assert np.allclose(ds.native("z")[1], 4900.0 / 9810.0, atol=1e-4)
    assert np.allclose(ds.native("az")[1], -9.80665, atol=1e-4)
    assert np.allclose(ds.native("r")[1], 0.3, atol=1e-6)
    assert abs(1.0 / ds.dt - 50.0) < 0.01
    native = dict(zip(ds.output_names, ds.mask.sum(axis=1)))
    assert abs(native["z"] - native["phi"] / 5) <= 1
    assert set(np.unique(np.round(ds.inputs[:4], 6))) <= {25.0, 30.0}         # PWM 1500 / 1600 of 1000-2000


def test_second_barometer_of_a_copter_is_not_a_depth_sensor(tmp_path):
    p = tmp_path / "copter.tlog"
    _tlog(p, ardusub=False)
    rep = inspect_log(p)
    assert rep["signals"]["depth"]["source"] is None
    assert "only for logs with parameter SURFACE_DEPTH" in rep["signals"]["depth"]["tried"][0]
    assert "surface" in _missing(rep)


@pytest.mark.parametrize("content", [b"", bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)),
                                     b"ULog\x01\x12\x35\x01" + bytes(np.random.default_rng(4).integers(0, 256, 3000, dtype=np.uint8))])
def test_malformed_files_refused_in_one_line(tmp_path, capsys, content):
    p = tmp_path / "flight.BIN"
    p.write_bytes(content)
    rc = main(["inspect", str(p)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and "Traceback" not in err
    rc = main(["identify", str(p), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("tjff-ocp identify: error:")
    if content[:4] != b"ULog":
        assert "not a ULog/DataFlash/MAVLink file" in err[0]


@needs_real
def test_truncated_logs_read_or_refused_in_one_line(tmp_path, capsys):
    for name in ("sample_log_small.ulg", "small.BIN"):
        data = (REAL / name).read_bytes()
        for frac in (0.02, 0.5):
            p = tmp_path / f"cut_{frac}_{name}"
            p.write_bytes(data[:int(frac * len(data))])
            rc = main(["inspect", str(p), "--json", str(tmp_path / "i.json")])
            out = capsys.readouterr()
            if rc == 0:
                rep = json.loads((tmp_path / "i.json").read_text())
                assert rep["duration_s"] < (7.5 if name.endswith("ulg") else 24.0)
            else:
                assert rc == 2 and len(out.err.strip().splitlines()) == 1


def test_topic_map_errors_are_one_line(tmp_path):
    p = tmp_path / "map.yaml"
    p.write_text("format: ulog\nsignals:\n  attitude:\n    - {topic: vehicle_attitude, fields: [a, b, c], form: quaternion}\n")
    with pytest.raises(DataError, match=r"map.yaml:\d+: signals: attitude\[0\]: 4 field\(s\) expected, got 3"):
        load_topic_map(p, "ulog")
    p.write_text("format: ulog\nsignals:\n  attitude: []\n  ratez: []\n")
    with pytest.raises(DataError, match=r"map.yaml:4: signals.ratez: unknown key"):
        load_topic_map(p, "ulog")
    p.write_text("format: dataflash\nsignals:\n  attitude:\n    - {topic: ATT, fields: [Roll, Pitch, Yaw], form: euler}\n")
    with pytest.raises(DataError, match="a topic map for dataflash logs; this log is ulog"):
        load_topic_map(p, "ulog")
    p.write_text("format: ulog\nsignals:\n  attitude:\n    - {topic: ATT, fields: [R, P, Y], form: euler}\n"
                 "rotor_speed: {omega_max: 900, table: {command: [0, 1], omega: [0, 900]}}\n")
    with pytest.raises(DataError, match="give exactly one of omega_max, table"):
        load_topic_map(p, "ulog")


def test_shipped_topic_maps_valid():
    for fmt in ("ulog", "dataflash", "tlog"):
        tm = load_topic_map(None, fmt)
        assert isinstance(tm, TopicMap) and tm.format == fmt and tm.signals.attitude


def test_no_hard_wired_rate_or_rotor_speed():
    """Nothing in the log import is tied to 50 Hz or 50 rad/s (issue 13)."""
    import re
    for mod in ("logfile", "topicmap", "ulog", "mavlink", "inspect"):
        text = (PROJECT_ROOT / "tjff_ocp" / "ident" / f"{mod}.py").read_text()
        assert not re.search(r"(?<![\w.])50(\.0)?(?![\w.])", text), mod


@needs_real
def test_inspect_cli_screen_and_json(tmp_path, capsys):
    log = str(REAL / "robologs_test.ulg")
    assert main(["inspect", log]) == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) <= 40 and "MISSING (3)" in out and "[fallback]" in out
    assert main(["inspect", log, "--json", str(tmp_path / "r.json"), "--fixed-tilt-deg", "0", "--omega-max", "1000",
                 "--surface-z", "100", "--segments", "armed"]) == 0
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["missing"] == [] and rep["dataset"]["sensor_set"] == "full_state"
    assert rep["dataset"]["native_samples"]["z"] == 46 and rep["dataset"]["native_samples"]["p"] == 228
    assert main(["inspect", log, "--fixed-tilt-deg", "0,1"]) == 2
    assert "expected one or four numbers" in capsys.readouterr().err


@needs_real
def test_identify_air_flight_with_default_fit_names_the_medium(tmp_path, capsys):
    """A new user's first declared run on an air flight refits the water thrusters by default: the one-line
    refusal says the record is in air throughout and names the air parameters to fit instead."""
    args = ["identify", str(REAL / "robologs_test.ulg"), "--fixed-tilt-deg", "0", "--omega-max", "1000",
            "--surface-z", "100", "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "too little excitation to identify 'Kt_water'" in err[0]
    assert "in air throughout, z -100 to -100 m" in err[0] and "--fit Kt_air,Kq_air" in err[0]
    assert not (tmp_path / "o" / "report.json").exists()


@pytest.mark.slow
@needs_real
def test_identify_real_quadrotor_refuses_in_one_line(tmp_path, capsys):
    """The free run of a closed-loop multirotor diverges: one line naming k-step acceptance; with k-step
    the base fit on this ground run does not converge: one line, no estimates."""
    base = ["identify", str(REAL / "robologs_test.ulg"), "--vehicle", QUAD, "--fit", "Kt_air,Kq_air",
            "--omega-max", "1000", "--fixed-tilt-deg", "0", "--surface-z", "100", "--segments", "armed",
            "--channels", "phi,theta,psi,p,q,r,ax,ay,az,z"]
    assert main(base + ["--out", str(tmp_path / "a")]) == 1  # fit_failed: a run that did not succeed (docs/identification.md), not bad input
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "free run of the base fit diverges" in err[0] and "--acceptance kstep" in err[0]
    assert main(base + ["--out", str(tmp_path / "b"), "--acceptance", "kstep"]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("tjff-ocp identify: error:")]
    assert len(err) == 1 and "base fit did not converge" in err[0]
    assert not (tmp_path / "b" / "report.json").exists()


def test_out_of_range_values_named_by_log_time(tmp_path):
    """rpm given where rad/s is declared: refused naming the channel and the log time."""
    p = tmp_path / "rpm.tlog"
    _tlog(p)
    log = open_log(p)
    opts = ImportOptions(fixed_tilt_deg=(0.0,) * 4, omega_max=3000.0, surface_pressure=101325.0)
    with pytest.raises(DataError, match=r"rpm\.tlog: omega_1: value 1500 outside .* \(at log time \d+\.\d{3} s\)"):
        build_dataset(log, load_topic_map(None, "tlog"), opts)


def test_inspect_csv(tmp_path):
    from tjff_ocp.ident.synth import SynthConfig, synthesize
    from tjff_ocp.ident.data import write_data_csv
    r = synthesize(SynthConfig(duration=3.0, rate=20.0, sensors="imu_depth", seed=1))
    p = write_data_csv(tmp_path / "d.csv", r.data)
    rep = inspect_log(p)
    assert rep["format"] == "csv" and rep["dataset"]["samples"] == r.data.n and rep["missing"] == []


@needs_real
def test_grid_too_large_refused_before_allocating():
    log = open_log(REAL / "robologs_test.ulg")
    opts = ImportOptions(fixed_tilt_deg=(0.0,) * 4, omega_max=1000.0, surface_z=0.0, rate=1e6)
    with pytest.raises(DataError, match="would be 5531943 samples"):
        build_dataset(log, load_topic_map(None, "ulog"), opts)


def test_fit_thruster_steady_points_as_rotor_calibration(tmp_path):
    """A fit-thruster steady_points.csv calibrates a PWM command (header [us]) on its own scale and a
    fractional or percent throttle as a fraction."""
    from tjff_ocp.ident.topicmap import _fit_thruster_table

    (tmp_path / "pwm").mkdir()
    (tmp_path / "pwm" / "steady_points.csv").write_text(
        "throttle [us],omega [rad/s]\n1100,120\n1300,400\n1500,650\n1700,820\n")
    thr, om, unit = _fit_thruster_table(str(tmp_path / "pwm"))
    assert unit == "us" and thr.tolist() == [1100, 1300, 1500, 1700] and om.tolist() == [120, 400, 650, 820]
    (tmp_path / "pct.csv").write_text("throttle [%],omega [rad/s]\n10,120\n40,400\n70,650\n")
    thr, om, unit = _fit_thruster_table(str(tmp_path / "pct.csv"))
    assert unit == "-" and np.allclose(thr, [0.1, 0.4, 0.7])
