name: vislam_eval
description: >
  Thesis sec. 7.3.1 / Table 7.4: the VI-SLAM scored open loop. The vehicle flies one waypoint
  circuit (1 m x steps, 0.5 m z steps, in front of the camera) on 100 Hz motion capture while
  the VI-SLAM runs on the rendered PAL camera (interlacing, noise, corruption on) and is scored
  against ground truth at each frame's capture time (estimator.diagnostics.score). Start
  procedure as the thesis: the first keyframe on the ground, the lift of the take-off, the
  second keyframe after it, scale from the barometer and the reference barometer.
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
    control_from: mocap
    slam:
      init: {min_wait_s: 5.0}   # KF1 once the lift has settled (the baro window sees no motion)
      scale: {method: baro}
controller:
  kind: thesis_pid
mission:
  takeoff: {wait_calibration_s: 2.0, height_m: 1.0, ramp_s: 2.0, settle_s: 4.0}
  segments:
    - {goal: [1.0, 0.0, 1.0], duration_s: 6.0, record: steps}
    - {goal: [1.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.5], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 1.0], duration_s: 6.0, record: steps}
