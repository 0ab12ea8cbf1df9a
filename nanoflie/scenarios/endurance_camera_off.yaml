name: endurance_camera_off
description: >
  Flight time with the camera payload unpowered (thesis fig. 7.3: 5:29). Hover on mocap at 1 m until
  the battery can no longer hold altitude; metrics.json reports flight_time_s and the hover
  throttle at the start and the end.
seed: 0
vehicle:
  model: crazyflie1_camera
  firmware: cf1_2014
  camera_powered: false
world:
  room: mocap_lab
pose_source:
  kind: mocap
controller:
  kind: thesis_pid
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 3.0}
  until_battery_empty: true
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 600.0, record: hover}
