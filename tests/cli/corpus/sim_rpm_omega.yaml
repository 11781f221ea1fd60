vehicle: ../../../problems/vehicles/tjff.yaml
duration: 1.0
sample_time: 0.02
controls:
  - {t: 0.0, omega: [3000, 3000, 3000, 3000]}
