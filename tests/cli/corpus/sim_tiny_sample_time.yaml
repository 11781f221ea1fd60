vehicle: ../../../problems/vehicles/tjff.yaml
duration: 20.0
sample_time: 1.0e-9
controls:
  - {t: 0.0, omega: [0, 0, 0, 0]}
