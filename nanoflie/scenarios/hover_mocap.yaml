name: hover_mocap
description: >
  Thesis Table 7.5, first row. Take off, settle, then record 60 s of hover at (0, 0, 1) m on
  motion-capture poses (3 ms lag, 100 Hz, 0.3 cm noise), cf1_2014 firmware, thesis PD/PID.
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  camera_powered: true
  regulator: true
world:
  room: mocap_lab
pose_source:
  kind: mocap
  mocap: {rate_hz: 100, lag_s: 0.003, noise_std_m: 0.003}
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 8.0}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 60.0, record: hover}
