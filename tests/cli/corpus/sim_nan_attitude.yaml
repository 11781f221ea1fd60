vehicle: ../../../problems/vehicles/tjff.yaml
duration: 1.0
sample_time: 0.02
initial:
  attitude_deg: [.nan, 0, 0]
controls:
  - {t: 0.0, omega: [0, 0, 0, 0]}
