# Water exit (the default maneuver): hover at 1 m depth, breach the surface, hover 1 m above it.
#
# Phases: submerged (water gear) -> breach (surface: water gear, the vehicle crosses on its upward
# momentum, buoyancy and water-gear thrust; its minimum duration is the dwell for the gear change)
# -> airborne (air gear, every rotor out of the water). Units: m, s, deg.
name: water_exit
description: hover at 1 m depth, breach, hover 1 m above the surface
vehicle: vehicles/tjff.yaml
phases:
  - name: submerged
    medium: water
    duration: {min: 0.5, max: 6.0, guess: 2.0}
    roll_max_deg: 30
    pitch_max_deg: 30
    start:
      x: 0
      y: 0
      depth: 1.0
      roll_deg: 0
      pitch_deg: 0
      yaw_deg: 0
      hover: true            # at rest, zero accelerations: the solver picks the underwater trim
    end:                     # the breach event: hull top at the surface, rising, nearly level
      depth: 0.05
      vertical_speed: {max: -0.8}
      roll_deg: {min: -10, max: 10}
      pitch_deg: {min: -10, max: 10}
  - name: breach
    medium: surface
    duration: {min: 0.15, max: 1.5, guess: 0.3}   # min = dwell for the gear change
    intervals: 40             # the crossing needs the finer mesh: 30 re-simulates at 1.9e-3, 40 at 6.7e-4
    roll_max_deg: 20
    pitch_max_deg: 20
    end:
      rotor_depth: {max: -0.02}   # every rotor clear of the water before the air gear engages
    guess: {depth: [0.05, -0.08]}
  - name: airborne
    medium: air
    duration: {min: 0.5, max: 6.0, guess: 2.0}
    roll_max_deg: 30
    pitch_max_deg: 30
    end:
      x: 0
      y: 0
      altitude: 1.0
      roll_deg: 0
      pitch_deg: 0
      hover: true
objective:
  min_time: 1.0
  control_effort: 0.05
  control_rate: 0.01
transcription:
  method: radau
  degree: 3
  intervals: 30               # submerged and airborne (8.1e-4, 3.8e-4 < 1e-3); the breach sets its own 40: no refinement round
  presolve_intervals: 10      # solve on 10 per phase first, warm-start the 30/40/30 from it (12: CPU 1.2 x, the same minimum; 8: another; BENCHMARKS.md)
solver:
  # MUMPS's default scaling: without it (mumps_scaling 0) the fine mesh's IPOPT takes 0.93 x the CPU with the same
  # iterates, but the elastic diagnosis of infeasible variants of this file, which inherits these options, took
  # 24.4 s instead of 17.8 s (BENCHMARKS.md, after the merge of 18 Dec, noon)
  ipopt: {max_iter: 1500}
  warm_predictor: homotopy    # --warm-start after a small change: 7 changes, 0-2 IPOPT iterations after the homotopy's two QP steps (tangent: 1-10, stretch: 3-18; BENCHMARKS.md, warm re-solve round 8)
  guess_library: true         # from the nearest solved neighbour (water_exit[14], built by continuation from this file's cold optimum): the cold J 1.99972354 (its 180-degree twin) in 31 instead of 68 IPOPT iterations (BENCHMARKS.md, main job, round 6)
