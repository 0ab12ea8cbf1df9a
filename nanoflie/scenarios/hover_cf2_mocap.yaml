name: hover_cf2_mocap
description: >
  A Crazyflie 2.1 (29 g, Förster 2015 thrust curve, 250 mAh battery, camera deck unpowered) on
  the current cf2 firmware, flown on motion-capture poses (3 ms lag, 100 Hz, 0.3 cm noise) by
  the thesis PD/PID with the CF2's hover thrust. Take off, settle, then record 60 s of hover at
  (0, 0, 1) m. It hovers near 37,000 PWM (about 56 % throttle).
seed: 0
vehicle:
  model: crazyflie21
  firmware: cf2
  camera_powered: false
  battery: {capacity_mah: 250}
world:
  room: mocap_lab
pose_source:
  kind: mocap
  mocap: {rate_hz: 100, lag_s: 0.003, noise_std_m: 0.003}
controller:
  kind: thesis_pid
  thesis_pid: {hover_thrust_pwm: 35000}
mission:
  takeoff: {height_m: 1.0, ramp_s: 2.0, settle_s: 8.0}
  segments:
    - {goal: [0.0, 0.0, 1.0], duration_s: 60.0, record: hover}
