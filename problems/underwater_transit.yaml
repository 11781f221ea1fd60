# Underwater transit: hover at 1 m depth, move 3 m north, hover again, with the tilt range
# limited to +-120 deg and the tilt rate to 120 deg/s. One water phase (water gear). Units: m, s, deg.
name: underwater_transit
description: point to point at 1 m depth under tilt limits
vehicle: vehicles/tjff.yaml
phases:
  - name: transit
    medium: water
    duration: {min: 0.5, max: 10.0, guess: 3.0}
    tilt_min_deg: -120
    tilt_max_deg: 120
    tilt_rate_max_deg_s: 120
    roll_max_deg: 20
    pitch_max_deg: 20
    depth: {min: 0.3, max: 2.0}
    start:
      x: 0
      y: 0
      depth: 1.0
      roll_deg: 0
      pitch_deg: 0
      yaw_deg: 0
      hover: true
    end:
      x: 3.0
      y: 0
      depth: 1.0
      roll_deg: 0
      pitch_deg: 0
      yaw_deg: 0
      hover: true
objective:
  min_time: 1.0
  control_effort: 0.05
  control_rate: 0.01
transcription:
  method: radau
  degree: 3
  intervals: 20
  presolve_intervals: 12      # a coarse pre-solve warm-starts the 20 (BENCHMARKS.md, planner speed)
solver:
  ipopt: {max_iter: 1500}
  guess_tilt_offset_deg: 0     # 17 deg (off the mirror-symmetric pattern) cut the shipped file's pre-solve iterations by a third, but over the seed-14 family it reached higher minima more often than lower ones (BENCHMARKS.md, planner speed, round 4): off
