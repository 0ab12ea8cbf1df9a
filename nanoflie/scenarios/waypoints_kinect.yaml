name: waypoints_kinect
description: >
  Thesis fig. 7.20 / Table 7.7: waypoints under the ceiling Kinect (2.5 m, looking down): a
  1 m x 1 m square at 0.6 m (corners at +/-0.5 m), back to the centre, then +0.75 m and -0.75 m
  in altitude. The square sits low so that it fits the view (1.9 m below the Kinect the view
  spans about +/-1.06 m in x and +/-0.79 m in y), and the climb to 1.35 m keeps 1.15 m to the
  Kinect, above its 0.8 m minimum range even with the thesis's 16 cm overshoot. Each goal is
  held 6 s; the moves to the first corner and back to the centre are not scored.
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
    mode: both
    control: filtered
    output_hz: 100           # filter predictions between frames, at the setpoint rate
    tracker:
      background: {n_frames: 45}
      # 1.9 m below the Kinect the body segments into its rotor pods (about 3 px in
      # radius): accept them and merge them into the body centre
      detector: {surface_to_centre_m: 0.016, min_radius_m: 0.007}
      filter: {output_lead_s: 0.25}   # the lag compensation of hover_kinect
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 0.6, ramp_s: 2.0, settle_s: 6.0, wait_calibration_s: 1.6}
  segments:
    - {goal: [-0.5, -0.5, 0.6], duration_s: 6.0}                # to the first corner, unscored
    - {goal: [0.5, -0.5, 0.6], duration_s: 6.0, record: steps}
    - {goal: [0.5, 0.5, 0.6], duration_s: 6.0, record: steps}
    - {goal: [-0.5, 0.5, 0.6], duration_s: 6.0, record: steps}
    - {goal: [-0.5, -0.5, 0.6], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 0.6], duration_s: 6.0}                  # back to the centre, unscored
    - {goal: [0.0, 0.0, 1.35], duration_s: 6.0, record: steps}
    - {goal: [0.0, 0.0, 0.6], duration_s: 6.0, record: steps}
