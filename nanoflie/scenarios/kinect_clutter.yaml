name: kinect_clutter
description: >
  False positives under the ceiling Kinect (thesis sec. 7.2: "when multiple, small objects were
  in view"). The vehicle hovers at (0, 0, 1) m on the tracking filter while, after the
  background was learned, a person-sized box walks through the view, a ball crosses above the
  vehicle, and two small objects are held into the view beside it. The size filter must reject
  the person, the filter's gate the small objects; the raw detector runs alongside.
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
      detector: {surface_to_centre_m: 0.016}   # top of the battery to the body origin
      filter: {output_lead_s: 0.25}   # the lag compensation of hover_kinect
    clutter:
      # a person (44 x 24 x 160 cm) walking along x beside the vehicle
      - shape: box
        size_m: [0.22, 0.12, 0.8]
        track: [[0.0, -2.8, -0.4, 0.8], [12.0, -2.8, -0.4, 0.8], [20.0, 2.8, -0.4, 0.8]]
        rgba: [0.3, 0.3, 0.5, 1.0]
      # a ball (3 cm radius) crossing 20 cm above the vehicle's altitude
      - shape: sphere
        size_m: [0.03, 0.03, 0.03]
        track: [[0.0, -2.0, -0.3, 1.2], [22.0, -2.0, -0.3, 1.2], [26.0, 2.0, -0.3, 1.2]]
        rgba: [0.8, 0.2, 0.2, 1.0]
      # two small boxes held into the view and taken out again
      - shape: box
        size_m: [0.03, 0.03, 0.03]
        track: [[0.0, 0.4, 2.5, 0.9], [27.0, 0.4, 2.5, 0.9], [28.0, 0.4, 0.35, 0.9],
                [33.0, 0.4, 0.35, 0.9], [34.0, 0.4, 2.5, 0.9]]
        rgba: [0.2, 0.6, 0.2, 1.0]
      - shape: box
        size_m: [0.04, 0.04, 0.02]
        track: [[0.0, -0.5, 2.5, 1.3], [29.0, -0.5, 2.5, 1.3], [30.0, -0.35, 0.2, 1.3],
                [36.0, -0.35, 0.2, 1.3], [37.0, -0.5, 2.5, 1.3]]
        rgba: [0.7, 0.7, 0.2, 1.0]
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 6.0, wait_calibration_s: 1.6}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 30.0, record: hover}
