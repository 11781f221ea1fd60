"""PX4 ULog import (pyulog): standard topics mapped onto the identification series.

=============================  ===============================================================
topic                          series
=============================  ===============================================================
``vehicle_attitude``           ``q[0..3]`` (w, x, y, z; body FRD -> NED) -> phi, theta, psi
``vehicle_angular_velocity``   ``xyz[0..2]`` -> p, q, r
``vehicle_local_position``     ``x, y, z`` -> x, y, z; ``vx, vy, vz`` (NED) rotated to u, v, w
``sensor_combined``            ``accelerometer_m_s2[0..2]`` -> ax, ay, az
``esc_status``                 ``esc[i].esc_rpm`` (propeller rpm) -> omega_i [rad/s]; else
``actuator_motors``            ``control[i]`` (normalized 0..1) times ``omega_max`` -> omega_i
``actuator_servos``            ``control[i]`` (normalized -1..1) times pi -> beta_i [rad]
=============================  ===============================================================

All series are resampled by linear interpolation (yaw unwrapped first) onto a uniform grid at
``rate`` over the time span every topic covers, and validated like a CSV.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tjff_ocp.errors import DataError
from tjff_ocp.ident.data import Dataset, dataset_from_columns

__all__ = ["read_ulog"]


def _quat_to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w, x, y, z = q
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return phi, theta, psi


def read_ulog(path: str | Path, rate: float = 50.0, omega_max: float = 50.0) -> Dataset:
    """Read a PX4 ``.ulg`` file into a :class:`Dataset` (see the module docstring for the mapping).

    Parameters
    ----------
    path : the ULog file
    rate : resampling rate [Hz]
    omega_max : propeller speed [rad/s] of a normalized motor command of 1 (``actuator_motors``)

    Raises
    ------
    DataError
        unreadable file, or a required topic/field missing.
    """
    from pyulog import ULog

    path = str(path)
    try:
        ulog = ULog(path)
    except Exception as err:  # pyulog raises bare exceptions on corrupt files
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:120]
        raise DataError(path, f"not a ULog file, or a corrupt one ({first})") from None
    topics = {d.name: d for d in ulog.data_list}

    def series(topic: str, fields: list[str], required: bool = True):
        if topic not in topics:
            if required:
                raise DataError(path, f"ULog topic '{topic}' missing (need vehicle_attitude, vehicle_angular_velocity, "
                                      f"actuator_servos and esc_status or actuator_motors)", key=topic)
            return None
        d = topics[topic].data
        for f in fields:
            if f not in d:
                raise DataError(path, f"field '{f}' missing in topic '{topic}'", key=f"{topic}.{f}")
        ts = d["timestamp"] * 1e-6
        back = np.flatnonzero(np.diff(ts) < 0)
        if back.size:  # a corrupt or reset clock: refuse rather than resample garbage
            k = int(back[0]) + 1
            raise DataError(path, f"time goes backwards in topic '{topic}' at sample {k} "
                                  f"({ts[k - 1]:.6g} s then {ts[k]:.6g} s)", key=f"{topic}.timestamp")
        return ts, np.array([d[f] for f in fields], float)

    t_att, q = series("vehicle_attitude", [f"q[{i}]" for i in range(4)])
    t_rate, w = series("vehicle_angular_velocity", [f"xyz[{i}]" for i in range(3)])
    t_srv, srv = series("actuator_servos", [f"control[{i}]" for i in range(4)])
    esc = series("esc_status", [f"esc[{i}].esc_rpm" for i in range(4)], required=False)
    if esc is not None:
        t_mot, mot = esc[0], esc[1] * 2 * np.pi / 60
    else:
        t_mot, mot = series("actuator_motors", [f"control[{i}]" for i in range(4)])
        mot = mot * omega_max
    pos = series("vehicle_local_position", ["x", "y", "z", "vx", "vy", "vz"], required=False)
    acc = series("sensor_combined", [f"accelerometer_m_s2[{i}]" for i in range(3)], required=False)
    spans = [t_att, t_rate, t_srv, t_mot] + [s[0] for s in (pos, acc) if s is not None]
    t0 = max(s[0] for s in spans)
    t1 = min(s[-1] for s in spans)
    if t1 - t0 < 1.0:
        raise DataError(path, f"topics overlap for only {max(t1 - t0, 0):.2f} s; need at least 1 s")
    from tjff_ocp.limits import check_samples
    too_long = check_samples((t1 - t0) * rate, f"the topics' common span of {t1 - t0:.4g} s at {rate:g} Hz")
    if too_long:
        raise DataError(path, too_long + " (a corrupt timestamp?)")
    t = np.arange(t0, t1, 1.0 / rate)
    phi, theta, psi = _quat_to_euler(q)
    cols = {"t": t - t0, "phi": np.interp(t, t_att, phi), "theta": np.interp(t, t_att, theta),
            "psi": np.angle(np.exp(1j * np.interp(t, t_att, np.unwrap(psi))))}
    for i, c in enumerate("pqr"):
        cols[c] = np.interp(t, t_rate, w[i])
    for i in range(4):
        cols[f"omega_{i + 1}"] = np.interp(t, t_mot, mot[i])
        cols[f"beta_{i + 1}"] = np.interp(t, t_srv, srv[i] * np.pi)
    if pos is not None:
        tp, P = pos
        for i, c in enumerate("xyz"):
            cols[c] = np.interp(t, tp, P[i])
        vn = np.array([np.interp(t, tp, P[3 + i]) for i in range(3)])
        ph, th, ps = cols["phi"], cols["theta"], cols["psi"]
        cph, sph, cth, sth, cps, sps = np.cos(ph), np.sin(ph), np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
        # v_b = R_nb^T v_n (zyx Euler)
        R = np.array([[cps * cth, -sps * cph + cps * sth * sph, sps * sph + cps * cph * sth],
                      [sps * cth, cps * cph + sph * sth * sps, -cps * sph + sth * sps * cph],
                      [-sth, cth * sph, cth * cph]])
        vb = np.einsum("jin,jn->in", R, vn)
        cols["u"], cols["v"], cols["w"] = vb
    if acc is not None:
        ta, A = acc
        for i, c in enumerate(("ax", "ay", "az")):
            cols[c] = np.interp(t, ta, A[i])
    return dataset_from_columns(cols, path)
