vehicle: /etc/passwd
duration: 1.0
sample_time: 0.02
controls:
  - {t: 0.0, omega: [0, 0, 0, 0]}
