name: hover_mocap_lag100
description: >
  Thesis Table 7.5, degraded motion capture: 100 ms lag, 25 Hz, 10 cm Gaussian noise (3-D RMS, 5.77 cm per axis),
  hover at (0, 0, 1) m for 60 s with the thesis-style gains tuned on hover_mocap.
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
  mocap: {rate_hz: 25, lag_s: 0.1, noise_std_m: 0.0577}
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 8.0}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 60.0, record: hover}
