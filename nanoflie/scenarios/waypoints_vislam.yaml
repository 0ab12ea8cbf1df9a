name: waypoints_vislam
description: >
  Thesis fig. 7.24-7.25 / Table 7.8: waypoints on VI-SLAM poses, a square in the x-z plane in
  front of the camera with 1 m x steps and 0.5 m z steps, flown three times. Each goal is held
  6 s. Start procedure and scale as hover_vislam.
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  camera_powered: true
  regulator: true
  telemetry: {baro_hz: 50}
world:
  room: mocap_lab
pose_source:
  kind: vislam
  mocap: {rate_hz: 100, lag_s: 0.003, noise_std_m: 0.003}
  vislam:
    start_s: 1.4              # the first keyframe: held still, 1 s of barometer before it
    control_from: vislam
    bootstrap: mocap
    slam:
      init: {min_wait_s: 5.0}   # KF1 once the lift has settled (the baro window sees no motion)
      scale: {method: baro}
    # lag compensation (docs/vislam.md): the SLAM's latest position, IMU-propagated from its
    # capture time to now, then 0.24 s ahead at the IMU-aided velocity: the measured delay from
    # a setpoint's send time to the vehicle's acceleration (benchmarks/kinect_table.py
    # --vehicle-delay), the uplink included; delivered on the 100 Hz setpoint clock
    predict: {mode: imu, velocity: filter, lead_s: 0.24, output_hz: 100}
controller:
  kind: thesis_pid
mission:
  takeoff: {wait_calibration_s: 2.0, height_m: 1.0, ramp_s: 2.0, settle_s: 6.0}
  segments:
    - {goal: [1.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: steps}
