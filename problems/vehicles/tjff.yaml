# TJ-FlyingFish aerial-aquatic quadrotor: every parameter with its unit and provenance.
# Sources: "paper ..." = the modelling paper (shared/seed, Dou et al., Control Eng. of China 2023);
# "published" = news releases on the vehicle (2023); "assumed: reason" = engineering estimate
# (shared/reference/vehicle-facts.md). Frames: body FRD, origin at the centre of buoyancy; NED earth.
name: TJ-FlyingFish
environment:
  g: {value: 9.81, unit: m/s^2, source: "assumed: standard gravity"}
  rho_water: {value: 998.0, unit: kg/m^3, source: "assumed: fresh water (test pool); use 1025 for sea water"}
  rho_air: {value: 1.225, unit: kg/m^3, source: "assumed: ISA sea level"}
  z_surface: {value: 0.0, unit: m, source: "assumed: convention, still water surface at z = 0 (NED)"}
rigid_body:
  mass: {value: 1.63, unit: kg, source: "published: 1.63 kg"}
  inertia_cg: {value: [0.013, 0.013, 0.023], unit: kg m^2, source: "assumed: four ~0.13 kg pods at 0.19 m plus a ~1.1 kg hub"}
  r_g: {value: [0.0, 0.0, 0.015], unit: m, source: "assumed: battery and ESCs below the dome (paper sec. 3.1); roll/pitch restoring ~3.3 rad/s"}
  r_b: {value: [0.0, 0.0, 0.0], unit: m, source: "assumed: convention, body origin at the centre of buoyancy (paper: x_B = y_B = 0)"}
  volume: {value: 1.67e-3, unit: m^3, source: "assumed: B/W = 1.02, +0.3 N net buoyancy (it floats); plausible 1.63-1.72 L"}
hull:
  height: {value: 0.10, unit: m, source: "assumed: dome plus pods, 0.08-0.12 m"}
added_mass:
  # Paper eq. 35 (already the positive matrix, errata 1). The printed (2,4) = +0.042 and
  # (4,2) = -0.042 are inconsistent (errata 5): we take (2,4) = (4,2) = -0.042, the sign pattern of
  # a rigid-body CG offset below the origin; (1,5) = (5,1) = +0.012 as printed. Symmetric, PD.
  matrix:
    value:
      - [0.966, 0.0,    0.0,   0.0,    0.012, 0.0]
      - [0.0,   1.424,  0.0,  -0.042,  0.0,   0.0]
      - [0.0,   0.0,    1.131, 0.0,    0.0,   0.0]
      - [0.0,  -0.042,  0.0,   0.008,  0.0,   0.0]
      - [0.012, 0.0,    0.0,   0.0,    0.005, 0.0]
      - [0.0,   0.0,    0.0,   0.0,    0.0,   0.010]
    unit: SI
    source: "paper eq. 35 (CFD transient runs), symmetrized per errata 5"
damping:
  # Fitted at load time from paper Tables 3 and 4 by tjff_ocp.damping.fit_damping (errata 8).
  from: cfd_tables
  air_scale: {value: 1.227e-3, unit: "1", source: "assumed: same drag coefficients scaled by rho_air / rho_water"}
thrusters:
  arm_length: {value: 0.19, unit: m, source: "published: 380 mm wheelbase, L = 0.19 m"}
  spin: {value: [1, 1, -1, -1], unit: "1", source: "paper eqs. 27-29 (errata 6): rotors 1, 2 spin one way, 3, 4 the other"}
  medium_band: {value: 0.03, unit: m, source: "assumed: a rotor's air/water switch is smoothed over +-3 cm of its depth (about a blade chord)"}
  water:
    K_t: {value: [9.0e-3, 0.0, 0.0], unit: "N s^2, N s, N", source: "assumed: air coefficients scaled by the density ratio (vehicle-facts)"}
    K_q: {value: [1.4e-4, 0.0, 0.0], unit: "N m s^2, N m s, N m", source: "assumed: air coefficients scaled by the density ratio"}
    omega_min: {value: 10.0, unit: rad/s, source: "assumed: slow gear, 0.9 N per unit at the low end"}
    omega_max: {value: 50.0, unit: rad/s, source: "assumed: slow gear, 22 N per unit"}
  air:
    K_t: {value: [1.11e-5, 0.0, 0.0], unit: "N s^2, N s, N", source: "assumed: C_T ~ 0.11 for a 9.4 in propeller; hover at ~600 rad/s"}
    K_q: {value: [1.72e-7, 0.0, 0.0], unit: "N m s^2, N m s, N m", source: "assumed: C_P ~ 0.045"}
    omega_min: {value: 150.0, unit: rad/s, source: "assumed: fast gear idle"}
    omega_max: {value: 950.0, unit: rad/s, source: "assumed: thrust-to-weight ~2.5"}
actuators:
  tilt_min_deg: {value: -180.0, unit: deg, source: "published: each unit tilts +-180 deg"}
  tilt_max_deg: {value: 180.0, unit: deg, source: "published: each unit tilts +-180 deg"}
  tilt_rate_max: {value: 3.0, unit: rad/s, source: "assumed: hobby servo 0.07-0.16 s per 60 deg, slowed by water load"}
sensors:
  # accelerometer position in the body frame (FRD, from the body origin); its specific force gains
  # omega_dot x r + omega x (omega x r). Identification of IMU + depth records uses it.
  imu_lever_arm: {value: [0.0, 0.0, 0.0], unit: m, source: "assumed: IMU at the body origin (centre of buoyancy); measure it on the vehicle"}
