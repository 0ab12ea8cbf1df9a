name: hover_kinect
description: >
  Thesis sec. 7.4.2 / Table 7.5, Kinect row: a Kinect on the ceiling at 2.5 m looking down,
  30 Hz depth, about 20 ms from capture to pose. The background (the floor) is learned while
  the vehicle stands below the Kinect; it takes off on the start pose until the tracker first
  sees it, then hovers 60 s at (0, 0, 1) m in the centre of the view. The raw thesis detector
  and the tracking filter run on the same frames; the filter feeds the controller, predicted
  0.25 s past arrival and delivered at 100 Hz (set pose_source.kinect.control=raw for the
  thesis detector).
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  camera_powered: true
  regulator: true
world:
  room: mocap_lab
pose_source:
  kind: kinect
  kinect:
    mount: ceiling
    height_m: 2.5
    rate_hz: 30
    lag_s: 0.02
    mode: both
    control: filtered
    output_hz: 100           # filter predictions between frames, at the setpoint rate
    tracker:
      background: {n_frames: 45}
      detector: {surface_to_centre_m: 0.016}   # top of the battery to the body origin
      # predict 0.25 s past arrival: the setpoint's wait and radio uplink (~10 ms) plus the
      # vehicle's response, measured at about 0.24 s from commanded tilt to acceleration
      # (docs/kinect.md, "Lag compensation")
      filter: {output_lead_s: 0.25}
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 8.0, wait_calibration_s: 1.6}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 60.0, record: hover}
