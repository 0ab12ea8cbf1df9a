name: hover_vislam
description: >
  Thesis Table 7.5, last row: hover for 60 s at (0, 0, 1) m on VI-SLAM poses from the onboard
  PAL camera (interlacing, noise, corruption on). Start procedure as the thesis (sec. 6.6.4):
  the first keyframe on the ground, the lift (here the take-off ramp, flown on motion capture as
  the hand that holds the vehicle), the second keyframe after it with the baseline's height from
  the barometer and the reference barometer; from then on the controller flies on the SLAM.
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
  takeoff: {wait_calibration_s: 2.0, height_m: 1.0, ramp_s: 2.0, settle_s: 8.0}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 60.0, record: hover}
