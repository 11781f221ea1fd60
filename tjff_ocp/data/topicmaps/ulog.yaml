# Topic map for PX4 ULog files (.ulg): which topic and field becomes which identification signal.
# Each signal lists sources in order of preference; the first one the log holds (with usable
# values) is taken. The defaults are those of current PX4 (v1.13+), with fallbacks for older logs.
# Units: a source's values are multiplied by `scale` and `offset` is added, to give SI units.
format: ulog
description: "PX4 ULog: current topics, with fallbacks for older logs (rates in vehicle_attitude, PWM in actuator_outputs)"
signals:
  attitude:
    - {topic: vehicle_attitude, fields: ["q[0]", "q[1]", "q[2]", "q[3]"], form: quaternion}
  rates:
    - {topic: vehicle_angular_velocity, fields: ["xyz[0]", "xyz[1]", "xyz[2]"]}
    - {topic: vehicle_attitude, fields: [rollspeed, pitchspeed, yawspeed], note: "PX4 before v1.10"}
    - {topic: sensor_combined, fields: ["gyro_rad[0]", "gyro_rad[1]", "gyro_rad[2]"], note: "raw gyro, not bias-corrected"}
    - {topic: sensor_combined, fields: ["gyro_rad_s[0]", "gyro_rad_s[1]", "gyro_rad_s[2]"], note: "PX4 before v1.6"}
  specific_force:
    - {topic: sensor_combined, fields: ["accelerometer_m_s2[0]", "accelerometer_m_s2[1]", "accelerometer_m_s2[2]"]}
    - {topic: vehicle_acceleration, fields: ["xyz[0]", "xyz[1]", "xyz[2]"]}
  position:
    - {topic: vehicle_local_position, fields: [x, y, z]}
  velocity:
    - {topic: vehicle_local_position, fields: [vx, vy, vz]}
  depth: []
  rotor_command:
    - {topic: esc_status, fields: ["esc[0].esc_rpm", "esc[1].esc_rpm", "esc[2].esc_rpm", "esc[3].esc_rpm"], kind: rpm, note: "measured rotor speed"}
    - {topic: actuator_motors, fields: ["control[0]", "control[1]", "control[2]", "control[3]"], kind: normalized, range: [0.0, 1.0]}
    - {topic: actuator_outputs, fields: ["output[0]", "output[1]", "output[2]", "output[3]"], kind: pwm, range: [1000.0, 2000.0], note: "PWM [us]; older PX4 and any log"}
  tilt:
    - {topic: actuator_servos, fields: ["control[0]", "control[1]", "control[2]", "control[3]"], kind: normalized, scale: 3.141592653589793, note: "normalized -1..1 -> -pi..pi"}
  armed:
    - {topic: actuator_armed, fields: [armed], kind: boolean}
    - {topic: vehicle_status, fields: [arming_state], kind: boolean, equals: 2.0, note: "ARMING_STATE_ARMED = 2"}
