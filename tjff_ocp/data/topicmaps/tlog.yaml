# Topic map for MAVLink telemetry logs (.tlog, e.g. from QGroundControl or Mission Planner).
format: tlog
description: "MAVLink telemetry: ATTITUDE, SCALED_IMU, LOCAL_POSITION_NED, SCALED_PRESSURE2, SERVO_OUTPUT_RAW"
signals:
  attitude:
    - {topic: ATTITUDE, fields: [roll, pitch, yaw], form: euler}
    - {topic: ATTITUDE_QUATERNION, fields: [q1, q2, q3, q4], form: quaternion}
  rates:
    - {topic: ATTITUDE, fields: [rollspeed, pitchspeed, yawspeed]}
  specific_force:
    - {topic: SCALED_IMU2, fields: [xacc, yacc, zacc], scale: 0.00980665, note: "milli-g"}
    - {topic: SCALED_IMU, fields: [xacc, yacc, zacc], scale: 0.00980665, note: "milli-g"}
    - {topic: RAW_IMU, fields: [xacc, yacc, zacc], scale: 0.00980665, note: "milli-g (ArduPilot scales RAW_IMU like SCALED_IMU)"}
  position:
    - {topic: LOCAL_POSITION_NED, fields: [x, y, z]}
  velocity:
    - {topic: LOCAL_POSITION_NED, fields: [vx, vy, vz]}
  depth:
    - {topic: SCALED_PRESSURE2, fields: [press_abs], kind: pressure, scale: 100.0, when_param: SURFACE_DEPTH, note: "hPa; ArduSub's external depth sensor (the parameters must be in the tlog)"}
  rotor_command:
    - {topic: ESC_TELEMETRY_1_TO_4, fields: ["rpm[0]", "rpm[1]", "rpm[2]", "rpm[3]"], kind: rpm}
    - {topic: SERVO_OUTPUT_RAW, fields: [servo1_raw, servo2_raw, servo3_raw, servo4_raw], kind: pwm, range: [1000.0, 2000.0]}
  tilt: []
  armed:
    - {topic: HEARTBEAT, fields: [armed], kind: boolean, note: "base_mode bit 128"}
