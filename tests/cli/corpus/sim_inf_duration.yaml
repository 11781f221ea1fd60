vehicle: ../../../problems/vehicles/tjff.yaml
duration: .inf
sample_time: 0.02
controls:
  - {t: 0.0, omega: [0, 0, 0, 0]}
