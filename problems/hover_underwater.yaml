# LQR design around a level hover 1 m under water (tjff-ocp linearize problems/hover_underwater.yaml --out DIR).
# The vehicle is 0.36 N buoyant and the water gear's slowest speed gives 0.9 N per unit, so the
# minimum-power trim tilts the units past horizontal: beta = (b, b, -b, -b), b = 95.7 deg.
vehicle: vehicles/tjff.yaml
trim:
  mode: hover_water
  depth: 1.0              # [m] below the surface (hull fully submerged below 0.05 m)
  heading_deg: 0.0
  tilts_deg: null         # chosen by the solver (minimum rotor power); or [b1, b2, b3, b4]
  level: true
lqr:
  # Bryson's rule: Q_ii = 1 / (max deviation)^2, R_jj = 1 / (max input change)^2
  max_deviation:
    x_n: 0.2              # [m]
    y_n: 0.2
    z_n: 0.1
    phi_deg: 10
    theta_deg: 10
    psi_deg: 15
    u: 0.3                # [m/s]
    v: 0.3
    w: 0.3
    p_deg_s: 45
    q_deg_s: 45
    r_deg_s: 45
    beta_deg: 30          # all four tilts
  max_input:
    omega: 20.0           # [rad/s] about the trim
    beta_dot_deg_s: 170   # about the servo limit (3 rad/s)
closed_loop:
  duration: 20.0          # [s]
  perturbation: {phi_deg: 15, theta_deg: -10, z_n: 0.3, x_n: 0.3, psi_deg: 20}
  settle_fraction: 0.05
  search: {max_scale: 6.0, iterations: 5}
