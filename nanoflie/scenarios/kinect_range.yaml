name: kinect_range
description: >
  Detection against range (thesis sec. 7.2: stable to 3 m, failing beyond 4 m). A Kinect on a
  table (0.8 m, looking along +x from x = -2 m) watches the vehicle while ideal motion capture
  flies it along the optical axis: it takes off 1 m in front of the Kinect (below the view, so
  the floor background is learned without it), holds there, then moves away to 5 m in 0.5 m
  steps, 4 s each. Taking off at the near end keeps the sweep outside the Kinect's 0.8 m
  minimum range: an approach step from 2 m to 1 m overshoots by about 0.3 m under the thesis
  PID and brought the vehicle inside it. Seen from the side the bare vehicle is thinner than the
  Kinect's 9 x 9 correlation window beyond about 2 m, so it carries a 7 cm paper cube (thesis
  fig. 6.7). The tracker only observes: estimator.diagnostics.detection.by_depth gives the
  detection rate and the wrong positions per range bin.
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  camera_powered: true
  regulator: true
world:
  room: mocap_lab
  start_p: [-1.0, 0.0, 0.0]   # 1 m in front of the Kinect
pose_source:
  kind: kinect
  mocap: {rate_hz: 100, lag_s: 0.003, noise_std_m: 0.003}
  kinect:
    mount: table
    height_m: 0.8
    xy_m: [-2.0, 0.0]
    mode: both
    control: truth
    marker: {size_m: 0.07, offset_m: [0.0, 0.0, 0.04]}   # a 7 cm paper cube on the battery
    tracker:
      background: {n_frames: 45}
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 0.8, ramp_s: 2.0, settle_s: 6.0, wait_calibration_s: 1.6}
  segments:
    - {goal: [-0.5, 0.0, 0.8], duration_s: 4.0}
    - {goal: [0.0, 0.0, 0.8], duration_s: 4.0}
    - {goal: [0.5, 0.0, 0.8], duration_s: 4.0}
    - {goal: [1.0, 0.0, 0.8], duration_s: 4.0}
    - {goal: [1.5, 0.0, 0.8], duration_s: 4.0}
    - {goal: [2.0, 0.0, 0.8], duration_s: 4.0}
    - {goal: [2.5, 0.0, 0.8], duration_s: 4.0}
    - {goal: [3.0, 0.0, 0.8], duration_s: 4.0}
