# A small design sweep (6 cases, seconds each): how the minimum time of a short underwater move
# depends on its length and on the tilt-rate limit. Used by notebooks/07_study.ipynb and the tests.
#   tjff-ocp study problems/studies/small_sweep.yaml --out out/small_sweep
name: small_sweep
description: minimum time of a short move over its length x tilt-rate limit (tiny mesh)
base:
  kind: solve
  spec: small_transit.yaml
vary:
  method: grid
  parameters:
    - key: spec.phases.move.end.x
      name: distance
      values: [0.3, 0.5, 0.7]
    - key: spec.phases.move.tilt_rate_max_deg_s
      name: tilt_rate_max
      values: [60, 120]
outputs: [objective, final_time, resim_error, summary.phase_durations_s.move]
continuation: {enabled: false}
