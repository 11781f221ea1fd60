vehicle: vehicles/tjff.yaml
duration: !seconds 10
sample_time: 0.02
controls:
  - {t: 0, omega: [0, 0, 0, 0]}
