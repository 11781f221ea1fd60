# A deliberately small maneuver for quick studies (the notebook and the tests): a short move at
# 1 m depth, hover to hover, on a 4-interval mesh. The re-simulation tolerance is loose (1.0; the 4-interval mesh re-simulates at 0.3-0.6): this
# file exercises the study machinery in seconds, it is not an accurate plan (use the shipped
# maneuvers with their meshes for that). Units: m, s, deg.
name: small_transit
description: 0.5 m north at 1 m depth, hover to hover, tiny mesh
vehicle: ../vehicles/tjff.yaml
phases:
  - name: move
    medium: water
    duration: {min: 0.3, max: 8.0, guess: 1.5}
    tilt_rate_max_deg_s: 120
    start: {x: 0, y: 0, depth: 1.0, roll_deg: 0, pitch_deg: 0, yaw_deg: 0, hover: true}
    end: {x: 0.5, y: 0, depth: 1.0, roll_deg: 0, pitch_deg: 0, yaw_deg: 0, hover: true}
objective: {min_time: 1.0, control_effort: 0.05}
transcription: {method: radau, degree: 3, intervals: 4, resim_tol: 1.0, refine: false}
solver: {ipopt: {max_iter: 200}}
outputs: {plots: false}
