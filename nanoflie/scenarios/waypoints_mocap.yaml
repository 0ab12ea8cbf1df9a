name: waypoints_mocap
description: >
  Thesis fig. 7.15 / Table 7.6: waypoints in the motion-capture studio with 2.5 m steps in the
  plane and 1 m altitude steps, on 100 Hz mocap, thesis PD/PID. Each goal is held 8 s.
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  payload: false          # the thesis flew its mocap experiments without the camera (fig. 7.11)
  camera_powered: false
world:
  room: mocap_lab
pose_source:
  kind: mocap
  mocap: {rate_hz: 100, lag_s: 0.003, noise_std_m: 0.003}
controller:
  kind: thesis_pid
  thesis_pid: {hover_thrust_pwm: 46000}   # the bare vehicle hovers near 70-75 % (fig. 7.2)
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 6.0}
  segments:
    - {goal: [-1.25, -1.25, 1.0], duration_s: 8.0, record: steps}
    - {goal: [1.25, -1.25, 1.0], duration_s: 8.0, record: steps}
    - {goal: [1.25, -1.25, 2.0], duration_s: 8.0, record: steps}
    - {goal: [1.25, 1.25, 2.0], duration_s: 8.0, record: steps}
    - {goal: [1.25, 1.25, 1.0], duration_s: 8.0, record: steps}
    - {goal: [-1.25, 1.25, 1.0], duration_s: 8.0, record: steps}
    - {goal: [-1.25, 1.25, 2.0], duration_s: 8.0, record: steps}
    - {goal: [-1.25, -1.25, 2.0], duration_s: 8.0, record: steps}
    - {goal: [-1.25, -1.25, 1.0], duration_s: 8.0, record: steps}
