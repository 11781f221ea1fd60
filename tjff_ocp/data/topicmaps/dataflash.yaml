# Topic map for ArduPilot DataFlash logs (.BIN; ArduSub, ArduCopter): message types and fields.
# ATT angles are in degrees, IMU in rad/s and m/s^2, BARO pressure in Pa, RCOU in PWM microseconds.
format: dataflash
description: "ArduPilot DataFlash: ATT, IMU, XKF1, BARO (external depth sensor = instance 1), RCOU"
signals:
  attitude:
    - {topic: ATT, fields: [Roll, Pitch, Yaw], form: euler, scale: 0.017453292519943295, note: "degrees"}
    - {topic: AHR2, fields: [Q1, Q2, Q3, Q4], form: quaternion}
  rates:
    - {topic: IMU, fields: [GyrX, GyrY, GyrZ]}
    - {topic: RATE, fields: [R, P, Y], scale: 0.017453292519943295, note: "controller's rate estimate, deg/s"}
  specific_force:
    - {topic: IMU, fields: [AccX, AccY, AccZ]}
  position:
    - {topic: XKF1, fields: [PN, PE, PD]}
  velocity:
    - {topic: XKF1, fields: [VN, VE, VD]}
  depth:
    - {topic: BARO, instance: 1, fields: [Press], kind: pressure, when_param: SURFACE_DEPTH, note: "ArduSub's external depth sensor (Bar30)"}
    - {topic: CTUN, fields: [Alt], kind: altitude, when_param: SURFACE_DEPTH, note: "ArduSub's depth estimate (negative altitude from the surface)"}
  rotor_command:
    - {topic: ESC, instances: [0, 1, 2, 3], fields: [RPM], kind: rpm, note: "BLHeli telemetry, one instance per ESC"}
    - {topic: RCOU, fields: [C1, C2, C3, C4], kind: pwm, range: [1100.0, 1900.0], note: "servo outputs [us]"}
  tilt: []
  armed:
    - {topic: ARMED, fields: [armed], kind: boolean, note: "ARM messages and arming events"}
surface:
  surface_pressure_param: BARO2_GND_PRESS
  specific_gravity_param: BARO_SPEC_GRAV
