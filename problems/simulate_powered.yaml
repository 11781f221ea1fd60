# Powered underwater run: from floating, units pointing down (tilt 180 deg) pull the vehicle
# under; at 3 s units 1 and 2 tilt towards 135 deg and 3, 4 towards -135 deg, at 6 s back.
vehicle: vehicles/tjff.yaml
duration: 10.0
sample_time: 0.02
initial:
  position_n: [0.0, 0.0, 0.056]
  tilt_deg: [180.0, 180.0, -180.0, -180.0]
controls:
  - {t: 0.0, omega: [14.0, 14.0, 14.0, 14.0], tilt_rate_deg_s: [0, 0, 0, 0]}
  - {t: 3.0, omega: [14.0, 14.0, 14.0, 14.0], tilt_rate_deg_s: [-45, -45, 45, 45]}
  - {t: 4.0, omega: [12.0, 12.0, 12.0, 12.0], tilt_rate_deg_s: [0, 0, 0, 0]}
  - {t: 6.0, omega: [10.0, 10.0, 10.0, 10.0], tilt_rate_deg_s: [45, 45, -45, -45]}
  - {t: 7.0, omega: [10.0, 10.0, 10.0, 10.0], tilt_rate_deg_s: [0, 0, 0, 0]}
