# A plain quadrotor (air only, no tilt servos): a 500 mm class X frame like the Holybro X500 that
# PX4 uses as its reference airframe. Every value with its unit and provenance; "assumed: reason"
# = engineering estimate for this class (no manufacturer data sheet was available offline), so fit
# the thrusters on a stand (fit-thruster) or identify them (identify --fit Kt_air,...) before use.
# The propulsion units do not tilt: import logs with fixed tilts at 0 (beta = 0: thrust straight up,
# -z_b): `--fixed-tilt-deg 0` or `fixed_tilt_deg: [0, 0, 0, 0]` in the topic map. The tilt range
# below only satisfies the schema (a tilt is never commanded).
# Water-side values are placeholders that the model needs but an air vehicle never uses (the
# surface is declared far below: `--surface-z`); they are marked "not used".
# Frames: body FRD, origin at the centre of mass (so r_g = 0); NED earth. Rotor numbering as PX4's
# quad X: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right; 1 and 2 counter-clockwise.
name: quadrotor-x500
environment:
  g: {value: 9.81, unit: m/s^2, source: "assumed: standard gravity"}
  rho_water: {value: 998.0, unit: kg/m^3, source: "assumed: fresh water (not used: air vehicle)"}
  rho_air: {value: 1.225, unit: kg/m^3, source: "assumed: ISA sea level"}
  z_surface: {value: 0.0, unit: m, source: "assumed: convention, still water surface at z = 0 (NED)"}
rigid_body:
  mass: {value: 1.5, unit: kg, source: "assumed: X500-class frame (~0.6 kg) with motors, ESCs, flight controller and a 4S 5000 mAh battery (~0.55 kg)"}
  inertia_cg: {value: [0.016, 0.016, 0.029], unit: kg m^2, source: "assumed: four 0.1 kg motor/arm ends at 0.25 m (x, y axes at 45 deg: 4 * 0.1 * (0.25 sin 45)^2 = 0.0125) plus a 1.1 kg hub 0.15 x 0.15 x 0.10 m (0.003 / 0.004)"}
  r_g: {value: [0.0, 0.0, 0.0], unit: m, source: "assumed: convention, body origin at the centre of mass"}
  r_b: {value: [0.0, 0.0, 0.0], unit: m, source: "assumed: centre of buoyancy at the origin (not used: air vehicle)"}
  volume: {value: 1.0e-4, unit: m^3, source: "assumed: not used (air vehicle); a small positive volume the schema needs"}
hull:
  height: {value: 0.10, unit: m, source: "assumed: frame height ~0.1 m (only scales the surface crossing, not used in air)"}
added_mass:
  matrix:
    value:
      - [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
      - [0.0, 0.1, 0.0, 0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.1, 0.0, 0.0, 0.0]
      - [0.0, 0.0, 0.0, 0.001, 0.0, 0.0]
      - [0.0, 0.0, 0.0, 0.0, 0.001, 0.0]
      - [0.0, 0.0, 0.0, 0.0, 0.0, 0.001]
    unit: SI
    source: "assumed: not used (air vehicle; in air the model scales it by rho_air / rho_water to ~1e-4)"
damping:
  # explicit values are the air values (air_scale 1): rotor drag of a multirotor is roughly linear in
  # the airspeed (about 0.1-0.3 N per m/s per axis for this class), the body's quadratic drag small
  from: explicit
  linear: {value: [0.25, 0.25, 0.30, 0.005, 0.005, 0.003], unit: SI, source: "assumed: rotor drag ~0.06 N s/m per rotor in-plane (blade flapping), more along z (inflow); rotational ~5 mN m s"}
  quadratic: {value: [0.05, 0.05, 0.10, 0.0, 0.0, 0.0], unit: SI, source: "assumed: C_D A ~0.08 m^2 face-on, 0.5 rho C_D A = 0.05 kg/m"}
  air_scale: {value: 1.0, unit: "1", source: "assumed: the explicit values are already the air values"}
thrusters:
  arm_length: {value: 0.25, unit: m, source: "assumed: 500 mm motor-to-motor diagonal (X500), L = 0.25 m"}
  spin: {value: [1, 1, -1, -1], unit: "1", source: "published: PX4 airframe reference, quad X: motors 1, 2 counter-clockwise, 3, 4 clockwise"}
  medium_band: {value: 0.03, unit: m, source: "assumed: as the TJ-FlyingFish (not used: air vehicle)"}
  water:
    K_t: {value: [1.0e-2, 0.0, 0.0], unit: "N s^2, N s, N", source: "assumed: not used (air vehicle); air value times the density ratio"}
    K_q: {value: [1.9e-4, 0.0, 0.0], unit: "N m s^2, N m s, N m", source: "assumed: not used (air vehicle)"}
    omega_min: {value: 5.0, unit: rad/s, source: "assumed: not used (air vehicle)"}
    omega_max: {value: 50.0, unit: rad/s, source: "assumed: not used (air vehicle)"}
  air:
    K_t: {value: [1.29e-5, 0.0, 0.0], unit: "N s^2, N s, N", source: "assumed: 10 x 4.5 in propeller, C_T ~0.10: T = C_T rho D^4 (omega / 2 pi)^2; hover (3.7 N per rotor) at ~530 rad/s"}
    K_q: {value: [2.35e-7, 0.0, 0.0], unit: "N m s^2, N m s, N m", source: "assumed: C_P ~0.045: Q = C_P / (2 pi) rho D^5 (omega / 2 pi)^2"}
    omega_min: {value: 100.0, unit: rad/s, source: "assumed: ESC idle (~1000 rpm)"}
    omega_max: {value: 1000.0, unit: rad/s, source: "assumed: 880 kV motor on 4S under load (~9500 rpm), thrust-to-weight ~3.5"}
actuators:
  tilt_min_deg: {value: -1.0, unit: deg, source: "assumed: schema range only; the rotors do not tilt (fixed tilts at 0 in the topic map)"}
  tilt_max_deg: {value: 1.0, unit: deg, source: "assumed: schema range only; the rotors do not tilt"}
  tilt_rate_max: {value: 1.0, unit: rad/s, source: "assumed: schema value only; no tilt servos"}
