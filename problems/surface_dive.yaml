# Surface dive: floating at rest on the surface, pull under, hover at 1 m depth.
#
# The vehicle floats with its body origin 0.036 m below the surface (B/W = 1.02: 98 % of the hull
# submerged); the rotors are in the water, so the whole maneuver uses the water gear.
# Phases: surface (the hull goes fully under) -> submerged (hover at depth). Units: m, s, deg.
name: surface_dive
description: floating at the surface to a submerged hover at 1 m depth
vehicle: vehicles/tjff.yaml
phases:
  - name: surface
    medium: surface
    duration: {min: 0.2, max: 4.0, guess: 1.0}
    roll_max_deg: 30
    pitch_max_deg: 30
    start:
      x: 0
      y: 0
      depth: 0.036                # floating equilibrium of tjff.yaml (sigma = W/B)
      roll_deg: 0
      pitch_deg: 0
      yaw_deg: 0
      at_rest: true
    end:
      depth: 0.05                 # hull fully submerged
    guess: {depth: [0.036, 0.05], beta_deg: [150, 150, -150, -150]}
  - name: submerged
    medium: water
    duration: {min: 0.5, max: 6.0, guess: 2.0}
    intervals: 40             # 15 re-simulates at 1.3e-2, 40 at 6.6e-4: no refinement round
    roll_max_deg: 30
    pitch_max_deg: 30
    end:
      x: 0
      y: 0
      depth: 1.0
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
  intervals: 15
  presolve_intervals: 6       # a coarse pre-solve warm-starts the 15/40: 6 reaches the lower minimum J = 1.2004 (12: 1.4332), CPU 0.56 x (8: 165 fine iterations; BENCHMARKS.md)
solver:
  ipopt: {max_iter: 1500}
  guess_tilt_offset_deg: 0     # 17 deg (off the mirror-symmetric pattern) cut the shipped file's pre-solve iterations by a third, but over the seed-14 family it reached higher minima more often than lower ones (BENCHMARKS.md, planner speed, round 4): off
