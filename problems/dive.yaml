# Dive: hover 1 m above the water, dive through the surface, hover at 1 m depth.
#
# Phases: airborne (air gear, every rotor out of the water) -> entry (surface: water gear; the
# gear change happens at its start while every rotor is still in the air; the units tilt towards
# thrust-down and pull the buoyant hull under) -> submerged (water gear, hover at depth).
# Units: m, s, deg.
name: dive
description: hover 1 m above the surface, dive, hover at 1 m depth
vehicle: vehicles/tjff.yaml
phases:
  - name: airborne
    medium: air
    duration: {min: 0.3, max: 6.0, guess: 1.5}
    roll_max_deg: 30
    pitch_max_deg: 30
    start:
      x: 0
      y: 0
      altitude: 1.0
      roll_deg: 0
      pitch_deg: 0
      yaw_deg: 0
      hover: true
    end:                          # gear change before any rotor touches the water
      rotor_depth: {max: -0.02}
      vertical_speed: {min: 0.0, max: 2.0}   # descending, at most 2 m/s at the surface
      roll_deg: {min: -10, max: 10}
      pitch_deg: {min: -10, max: 10}
  - name: entry
    medium: surface
    duration: {min: 0.15, max: 3.0, guess: 1.0}   # min = dwell for the gear change
    roll_max_deg: 30
    pitch_max_deg: 30
    altitude: {max: 0.15}         # change gear at most 15 cm above the water (no free fall from height)
    end:
      depth: 0.05                 # hull fully submerged
    guess: {depth: [-0.03, 0.05], beta_deg: [90, 90, -90, -90]}
  - name: submerged
    medium: water
    duration: {min: 0.5, max: 6.0, guess: 2.0}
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
  presolve_intervals: 8       # a coarse pre-solve warm-starts the 15 (BENCHMARKS.md, planner speed)
solver:
  ipopt: {max_iter: 1500}
  guess_tilt_offset_deg: 0     # 17 deg (off the mirror-symmetric pattern) cut the shipped file's pre-solve iterations by a third, but over the seed-14 family it reached higher minima more often than lower ones (BENCHMARKS.md, planner speed, round 4): off
