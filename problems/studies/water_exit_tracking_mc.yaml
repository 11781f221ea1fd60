# Monte-Carlo campaign: TVLQR tracking of the planned water exit under parameter uncertainty.
# The exit (problems/water_exit.yaml) is planned once on the nominal vehicle, with a 15 % rotor-speed
# margin below each gear's maximum, and a TVLQR is designed along it; every case then flies the
# tracking controller on a vehicle drawn from: damping x (1 +- 20 %), added mass x (1 +- 20 %),
# displaced volume x (1 +- 1 %), and a horizontal water current of up to 0.1 m/s in each axis.
# A case is "tracked" if the worst position error stays below 0.1 m. Outputs: success rate and
# quantiles of the tracking error (summary.json), histograms, success rate over damping x volume.
#   tjff-ocp study problems/studies/water_exit_tracking_mc.yaml --out out/water_exit_mc
name: water_exit_tracking_mc
description: TVLQR tracking of the planned water exit under +-20 % damping, +-1 % volume, 0.1 m/s current
base:
  kind: track
  spec: ../water_exit.yaml
  set: {outputs.plots: false}
tracking:
  omega_margin: 0.85
  max_position_error: 0.1
  open_loop: true
vary:
  method: lhs
  samples: 64
  seed: 2024
  parameters:
    - {key: vehicle.damping.scale, name: damping_scale, distribution: {kind: relative, percent: 20}}
    - {key: vehicle.added_mass.scale, name: added_mass_scale, distribution: {kind: relative, percent: 20}}
    - {key: vehicle.rigid_body.volume, name: volume, distribution: {kind: relative, percent: 1}}
    - {key: "vehicle.effects.current_n[0]", name: current_north, distribution: {kind: uniform, min: -0.1, max: 0.1}}
    - {key: "vehicle.effects.current_n[1]", name: current_east, distribution: {kind: uniform, min: -0.1, max: 0.1}}
outputs: [tracking_error, final_position_error, open_loop_error, saturated_fraction, summary.max_error_per_axis_m.z_n]
plots:
  - {kind: histogram, x: tracking_error}
  - {kind: histogram, x: open_loop_error}
  - {kind: success, x: damping_scale, y: volume, bins: 4}
  - {kind: success, x: current_north, y: current_east, bins: 4}
  - {kind: response, x: damping_scale, y: volume, z: tracking_error}
