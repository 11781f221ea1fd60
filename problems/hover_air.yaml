# LQR design around a level hover 2 m above the water (tjff-ocp linearize problems/hover_air.yaml --out DIR).
# Air gear, tilts at zero (thrust up), rotor speeds about 600 rad/s.
vehicle: vehicles/tjff.yaml
trim:
  mode: hover_air
  altitude: 2.0           # [m] above the surface
  heading_deg: 0.0
  tilts_deg: [0, 0, 0, 0] # thrust straight up
  level: true
lqr:
  max_deviation:
    x_n: 0.3
    y_n: 0.3
    z_n: 0.2
    phi_deg: 10
    theta_deg: 10
    psi_deg: 15
    u: 0.5
    v: 0.5
    w: 0.3
    p_deg_s: 60
    q_deg_s: 60
    r_deg_s: 60
    beta_deg: 20
  max_input:
    omega: 150.0          # [rad/s] about the ~600 rad/s trim
    beta_dot_deg_s: 170
closed_loop:
  duration: 15.0
  perturbation: {phi_deg: 15, theta_deg: -10, z_n: 0.3, x_n: 0.3, psi_deg: 20}
  settle_fraction: 0.05
  search: {max_scale: 4.0, iterations: 4}
