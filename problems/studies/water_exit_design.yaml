# Design sweep of the water exit (problems/water_exit.yaml): how the minimum exit time depends on the
# tilt servo's rate limit and on the start depth. 4 x 5 = 20 solves at the maneuver's own mesh
# (30 intervals per phase, refined until the re-simulation error is below 1e-3).
#   tjff-ocp study problems/studies/water_exit_design.yaml --out out/water_exit_design
# Each case starts from its nearest solved neighbour's solution (continuation); --no-continuation
# starts every case cold. Plots: final time and objective over (tilt rate, depth), success-rate map.
name: water_exit_design
description: minimum water-exit time over the tilt-rate limit x the start depth
base:
  kind: solve
  spec: ../water_exit.yaml
  set: {outputs.plots: false}
vary:
  method: grid
  parameters:
    - key: vehicle.actuators.tilt_rate_max       # the servo limit of every unit (vehicle file) [rad/s]
      name: tilt_rate_max
      values: [1.0, 2.0, 3.0, 4.0]
    - key: spec.phases.submerged.start.depth      # the hover depth the exit starts from [m]
      name: start_depth
      values: [0.6, 0.8, 1.0, 1.2, 1.4]
outputs: [final_time, objective, resim_error, summary.phase_durations_s.submerged,
          summary.phase_durations_s.breach, summary.phase_durations_s.airborne]
plots:
  - {kind: response, x: tilt_rate_max, y: start_depth, z: final_time}
  - {kind: response, x: tilt_rate_max, y: start_depth, z: objective}
  - {kind: success, x: tilt_rate_max, y: start_depth}
  - {kind: response, x: start_depth, z: final_time}
