# Free floating: released at 1 m depth with a 15 deg roll and -10 deg pitch, rotors off.
# The vehicle rises (B/W = 1.02), rights itself (CG 1.5 cm below CB) and floats at the surface.
vehicle: vehicles/tjff.yaml
duration: 12.0
sample_time: 0.02
initial:
  position_n: [0.0, 0.0, 1.0]
  attitude_deg: [15.0, -10.0, 0.0]
  tilt_deg: [180.0, 180.0, 180.0, 180.0]
controls:
  - {t: 0.0, omega: [0.0, 0.0, 0.0, 0.0]}
