"""Synthetic bench recordings with a known truth, for tests, notebooks and trying the tool.

The generator mimics the paper's experiment (section 5.1): a throttle staircase up and back
down, a first-order rotor-speed response, thrust and torque from known polynomials (eqs. 30-31)
with hysteresis between the up and the down branch, 1000 Hz force/torque samples with white
noise and structural vibration in a band above the filter's stop band, and a 50 Hz rotor-speed
sensor whose samples are offset in time from the force samples (rate mismatch).

Hysteresis: on a step up the steady thrust is ``(1 + hysteresis_thrust)`` times the true curve,
on a step down ``(1 - hysteresis_thrust)`` times (likewise torque); the rotor speed reached at
a throttle level is ``(1 -+ hysteresis_omega)`` times the nominal one. The truth reported is the
middle curve. Each level also gets a random relative offset ``segment_scatter`` (unmodelled
level-to-level variation), so that the residuals of a fit behave like noise.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy import signal

from tjff_ocp.thruster.bench import BenchData

__all__ = ["SynthSpec", "preset", "synth_bench", "staircase"]


@dataclass(frozen=True)
class SynthSpec:
    """Parameters of a synthetic bench recording (SI units).

    Attributes
    ----------
    medium
        ``"water"`` or ``"air"`` (informational).
    K_t, K_q
        True coefficients ``[c1, c2, c3]`` of eqs. 30-31 (``N s^2, N s, N`` and ``N m s^2, N m s, N m``).
    omega_lo, omega_hi
        Rotor speed at the lowest and highest throttle level [rad/s].
    n_levels
        Throttle levels on the way up (the way down revisits all but the top one).
    throttle_lo, throttle_hi
        Throttle of the lowest and highest level [-] (the paper caps PWM at 70%).
    hold, rest
        Duration of each level and of the rest at both ends [s].
    tau_rotor
        Rotor-speed time constant [s].
    hysteresis_thrust, hysteresis_torque, hysteresis_omega
        Relative up/down hysteresis (see the module docstring) [-].
    segment_scatter
        Relative random offset of each level's force [-].
    noise_thrust, noise_torque
        White-noise standard deviation at the force rate [N], [N m].
    vibration
        Vibration amplitude relative to the current thrust/torque level [-].
    vibration_band
        Frequencies of the vibration components [Hz] (spread evenly over the band).
    vibration_floor
        Vibration amplitude present even at rest, relative to the largest level [-].
    noise_omega
        Relative white noise of the speed sensor [-].
    fs_force, fs_omega
        Sample rates [Hz].
    omega_phase
        Time of the first speed sample after the first force sample [s].
    offset_thrust, offset_torque
        Sensor zero offsets [N], [N m] (a force sensor that was not tared).
    seed
        Random seed.
    """

    medium: str
    K_t: tuple[float, float, float]
    K_q: tuple[float, float, float]
    omega_lo: float
    omega_hi: float
    n_levels: int = 8
    throttle_lo: float = 0.2
    throttle_hi: float = 0.7
    hold: float = 2.5
    rest: float = 2.0
    tau_rotor: float = 0.1
    hysteresis_thrust: float = 0.03
    hysteresis_torque: float = 0.02
    hysteresis_omega: float = 0.02
    segment_scatter: float = 0.005
    noise_thrust: float = 0.3
    noise_torque: float = 0.005
    vibration: float = 0.2
    vibration_band: tuple[float, float] = (60.0, 120.0)
    vibration_floor: float = 0.01
    noise_omega: float = 0.002
    fs_force: float = 1000.0
    fs_omega: float = 50.0
    omega_phase: float = 0.0073
    offset_thrust: float = 0.0
    offset_torque: float = 0.0
    seed: int = 0

    def thrust(self, omega: np.ndarray) -> np.ndarray:
        """True (middle) thrust curve [N]."""
        w = np.asarray(omega, dtype=float)
        return self.K_t[0] * w * np.abs(w) + self.K_t[1] * w + self.K_t[2]

    def torque(self, omega: np.ndarray) -> np.ndarray:
        """True (middle) torque curve [N m]."""
        w = np.asarray(omega, dtype=float)
        return self.K_q[0] * w * np.abs(w) + self.K_q[1] * w + self.K_q[2]


def preset(medium: str, **changes: object) -> SynthSpec:
    """The project's assumed propulsion unit (vehicle-facts) in ``"water"`` or ``"air"``.

    Parameters
    ----------
    medium
        ``"water"``: ``T = 9.0e-3 omega^2``, ``Q = 1.4e-4 omega^2``, 10-50 rad/s, slow rotor;
        ``"air"``: ``T = 1.11e-5 omega^2``, ``Q = 1.72e-7 omega^2``, 200-900 rad/s.
    **changes
        Fields of :class:`SynthSpec` to override.
    """
    if medium == "water":
        spec = SynthSpec(medium="water", K_t=(9.0e-3, 0.0, 0.0), K_q=(1.4e-4, 0.0, 0.0), omega_lo=10.0,
                         omega_hi=50.0, tau_rotor=0.15, noise_thrust=0.5, noise_torque=0.01)
    elif medium == "air":
        spec = SynthSpec(medium="air", K_t=(1.11e-5, 0.0, 0.0), K_q=(1.72e-7, 0.0, 0.0), omega_lo=200.0,
                         omega_hi=900.0, tau_rotor=0.05, noise_thrust=0.2, noise_torque=0.004)
    else:
        raise ValueError(f"medium must be 'water' or 'air' (got {medium!r})")
    return replace(spec, **changes)  # type: ignore[arg-type]


def staircase(spec: SynthSpec) -> tuple[np.ndarray, np.ndarray]:
    """Throttle levels and step directions of the up-and-down staircase.

    Returns
    -------
    throttle : ndarray, shape (n_steps,)
        Level of each hold, starting and ending with the rest level 0.
    direction : ndarray, shape (n_steps,)
        +1 for a level reached by a step up, -1 by a step down (0 for the rests).
    """
    up = np.linspace(spec.throttle_lo, spec.throttle_hi, spec.n_levels)
    throttle = np.concatenate(([0.0], up, up[-2::-1], [0.0]))
    direction = np.concatenate(([0], np.ones(up.size), -np.ones(up.size - 1), [0]))
    return throttle, direction


def synth_bench(spec: SynthSpec, path: str = "<synthetic>") -> BenchData:
    """Generate a bench recording.

    Parameters
    ----------
    spec
        The truth and the experiment (see :class:`SynthSpec`).
    path
        Name stored in :attr:`BenchData.path`.

    Returns
    -------
    BenchData
        Force/torque at ``spec.fs_force``, rotor speed at ``spec.fs_omega`` (offset by
        ``spec.omega_phase``), throttle on the force time base.
    """
    rng = np.random.default_rng(spec.seed)
    levels, dirs = staircase(spec)
    durations = np.array([spec.rest] + [spec.hold] * (levels.size - 2) + [spec.rest])
    edges = np.concatenate(([0.0], np.cumsum(durations)))
    dt = 1.0 / spec.fs_force
    t = np.arange(0.0, edges[-1], dt)
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, levels.size - 1)
    u = levels[k]
    d = dirs[k]
    span = spec.throttle_hi - spec.throttle_lo
    w_nom = np.where(u > 0, spec.omega_lo + (spec.omega_hi - spec.omega_lo) * (u - spec.throttle_lo) / span, 0.0)
    w_cmd = w_nom * (1.0 - d * spec.hysteresis_omega)
    a = np.exp(-dt / spec.tau_rotor)
    omega = signal.lfilter([1.0 - a], [1.0, -a], w_cmd, zi=[a * w_cmd[0]])[0]
    scatter = 1.0 + spec.segment_scatter * rng.standard_normal(levels.size)
    thrust_clean = spec.thrust(omega) * (1.0 + d * spec.hysteresis_thrust) * scatter[k]
    torque_clean = spec.torque(omega) * (1.0 + d * spec.hysteresis_torque) * scatter[k]

    def vib(level: np.ndarray, top: float) -> np.ndarray:
        f = np.linspace(spec.vibration_band[0], spec.vibration_band[1], 4)
        ph = rng.uniform(0.0, 2.0 * np.pi, f.size)
        wave = np.sum(np.sin(2.0 * np.pi * f[:, None] * t[None, :] + ph[:, None]), axis=0) / np.sqrt(f.size)
        return (spec.vibration * np.abs(level) + spec.vibration_floor * top) * wave

    T_top = float(np.max(np.abs(thrust_clean)))
    Q_top = float(np.max(np.abs(torque_clean)))
    thrust = thrust_clean + vib(thrust_clean, T_top) + spec.noise_thrust * rng.standard_normal(t.size) \
        + spec.offset_thrust
    torque = torque_clean + vib(torque_clean, Q_top) + spec.noise_torque * rng.standard_normal(t.size) \
        + spec.offset_torque
    t_omega = np.arange(spec.omega_phase, t[-1], 1.0 / spec.fs_omega)
    omega_s = np.interp(t_omega, t, omega)
    omega_s = omega_s * (1.0 + spec.noise_omega * rng.standard_normal(t_omega.size))
    return BenchData(path=path, t=t, thrust=thrust, torque=torque, t_omega=t_omega, omega=omega_s,
                     t_throttle=t, throttle=u)
