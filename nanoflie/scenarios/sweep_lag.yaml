# Thesis Table 7.5 as a sweep: hover at (0, 0, 1) m for 60 s on motion capture with the thesis
# controller, over pose lag x rate x noise and 5 seeds. The thesis flew 3 ms / 100 Hz / 0.3 cm
# (stable, 7.0 cm), 75 ms / 25 Hz / 10 cm (stable, 22.2 cm) and 100 ms / 25 Hz / 10 cm
# (oscillated out of control, 63 cm). Noise follows hover_mocap*.yaml: 0.3 cm per axis, and
# 10 cm 3-D RMS (5.77 cm per axis).
#   nanoflie sweep scenarios/sweep_lag.yaml [--jobs 2] [--ray auto]
name: sweep_lag
description: Hover RMSE and stability against mocap lag, rate and noise (thesis Table 7.5).
scenario: hover_mocap
overrides:
  - controller.kind=thesis_pid
axes:
  pose_source.mocap.lag_s: [0.003, 0.025, 0.05, 0.075, 0.1, 0.125]
  pose_source.mocap.rate_hz: [25, 100]
  pose_source.mocap.noise_std_m: [0.003, 0.0577]
seeds: [0, 1, 2, 3, 4]
unstable_rmse_cm: 40.0
