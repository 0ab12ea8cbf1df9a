"""The shared part of the env docstrings (spaces, rewards, episodes, arguments), one template.

Gymnasium's template puts the spaces in each env's docstring; the three envs share them, so
each class docstring is its own summary and description plus :func:`env_doc`.
"""

from __future__ import annotations

import textwrap

_TEMPLATE = """
## Action Space

An ``ndarray`` of shape ``(4,)``, dtype ``float32``, every component in [-1, 1] (values
outside are clipped). Its meaning depends on ``action_level`` (limits from
``config.actions``, defaults shown):

| Index | setpoint | rates | motors | Min | Max |
|-------|----------|-------|--------|-----|-----|
| 0 | roll, +-20 deg, + right side down | roll rate omega_x, +-200 deg/s | M1 PWM | -1 | 1 |
| 1 | pitch, +-20 deg, + nose down | pitch rate omega_y, +-200 deg/s | M2 PWM | -1 | 1 |
| 2 | yaw rate, +-90 deg/s, + clockwise | yaw rate omega_z, +-90 deg/s | M3 PWM | -1 | 1 |
| 3 | thrust, -1..1 to 0..60000 | thrust, -1..1 to 0..60000 | M4 PWM | -1 | 1 |

- ``setpoint``: a cflib ``send_setpoint`` over the simulated radio (latency), through the
  commander (thrust under 1000 is 0, capped at 60000, watchdog) and the firmware's
  attitude and rate PIDs.
- ``rates``: body rates (B: x forward, y left, z up) and collective thrust over the same
  radio and commander; the attitude PID is bypassed and the rates go straight into the
  firmware's rate PID (the vehicle's ``rates`` command mode).
- ``motors``: PWM 0..65535 per motor (M1 front right, M2 rear right, M3 rear left, M4
  front left), applied at the next 500 Hz tick; radio, commander and PIDs are bypassed.

One step lasts ``1 / config.control_hz`` s (default 50 Hz); physics (500 Hz), IMU, fusion
and the PIDs run at their own rates underneath.

## Observation Space

An ``ndarray`` of shape ``(26,)``, dtype ``float32``, clipped to the bounds below. The pose
part (indices 0-9) comes from ``observation_source``: ``ideal`` (the true state) or
``mocap`` (``config.mocap``: rate, lag and noise; the latest sample that has arrived).
Gyro and accelerometer are the firmware's IMU readings; the onboard attitude is the
firmware's Mahony estimate as ZYX Euler angles (+roll right side down, +pitch nose down,
+yaw counter-clockwise). W: world, Z up; B: body, x forward, y left, z up.

| Index | Name | Description | Unit | Frame | Min | Max |
|-------|------|-------------|------|-------|-----|-----|
| 0 | p_BinW[x] | position x (pose source) | m | W | -20 | 20 |
| 1 | p_BinW[y] | position y (pose source) | m | W | -20 | 20 |
| 2 | p_BinW[z] | position z (pose source) | m | W | -20 | 20 |
| 3 | v_BinW[x] | velocity x (ideal: true; mocap: differenced) | m/s | W | -20 | 20 |
| 4 | v_BinW[y] | velocity y (ideal: true; mocap: differenced) | m/s | W | -20 | 20 |
| 5 | v_BinW[z] | velocity z (ideal: true; mocap: differenced) | m/s | W | -20 | 20 |
| 6 | q_WtoB_wxyz[w] | attitude quaternion w (pose source) | 1 | W to B | -1 | 1 |
| 7 | q_WtoB_wxyz[x] | attitude quaternion x (pose source) | 1 | W to B | -1 | 1 |
| 8 | q_WtoB_wxyz[y] | attitude quaternion y (pose source) | 1 | W to B | -1 | 1 |
| 9 | q_WtoB_wxyz[z] | attitude quaternion z (pose source) | 1 | W to B | -1 | 1 |
| 10 | gyro_B[x] | gyro x, bias-corrected (firmware) | rad/s | B | -34.9066 | 34.9066 |
| 11 | gyro_B[y] | gyro y, bias-corrected (firmware) | rad/s | B | -34.9066 | 34.9066 |
| 12 | gyro_B[z] | gyro z, bias-corrected (firmware) | rad/s | B | -34.9066 | 34.9066 |
| 13 | acc_B[x] | accelerometer x (specific force) | m/s^2 | B | -156.9064 | 156.9064 |
| 14 | acc_B[y] | accelerometer y (specific force) | m/s^2 | B | -156.9064 | 156.9064 |
| 15 | acc_B[z] | accelerometer z (specific force) | m/s^2 | B | -156.9064 | 156.9064 |
| 16 | attitude_rpy_onboard[roll] | onboard Mahony roll | rad | W to B | -3.1416 | 3.1416 |
| 17 | attitude_rpy_onboard[pitch] | onboard Mahony pitch | rad | W to B | -3.1416 | 3.1416 |
| 18 | attitude_rpy_onboard[yaw] | onboard Mahony yaw | rad | W to B | -3.1416 | 3.1416 |
| 19 | goal_p_BinW[x] | goal position x | m | W | -20 | 20 |
| 20 | goal_p_BinW[y] | goal position y | m | W | -20 | 20 |
| 21 | goal_p_BinW[z] | goal position z | m | W | -20 | 20 |
| 22 | goal_v_BinW[x] | goal velocity x | m/s | W | -20 | 20 |
| 23 | goal_v_BinW[y] | goal velocity y | m/s | W | -20 | 20 |
| 24 | goal_v_BinW[z] | goal velocity z | m/s | W | -20 | 20 |
| 25 | goal_yaw | goal heading (+CCW) | rad | W | -3.1416 | 3.1416 |

## Rewards

Per step, from the true state: ``alive - pos_weight |p - p_goal| - vel_weight |v - v_goal|
- rate_weight |omega_B| - action_weight |a|^2`` (defaults 1, 1 per m, 0.1 per m/s,
0.02 per rad/s, 0){reward_extra}; ``crash_penalty`` (10) is subtracted on termination.

## Starting State

In the air and hovering, as if it had calibrated on the ground and taken off: uniformly
in a box of half-size ``config.start.box_half_m`` (0.1 m) around {start_near}, roll and
pitch up to 3 deg, yaw up to 10 deg, speed up to 0.05 m/s per axis and body rates up to
5 deg/s; the rotors spin at hover thrust, the commander holds a hover setpoint, the gyro bias
is calibrated and the onboard attitude equals the true one.

Domain randomisation (``config.randomization`` or ``options["randomization"]``): uniform
ranges for the mass scale, the motor thrust scale, the motor time constant, the mocap lag
and noise and the battery's initial state of charge, drawn from ``self.np_random``. Every
random stream of the episode (start, randomisation, IMU, radio, mocap) is seeded from it,
so the same ``reset(seed=...)`` gives the same episode bit for bit.

## Episode End

The episode is *terminated* (a crash) when the true state is non-finite, leaves the room
(``nanoflie.models.room_bounds``), tilts more than ``config.crash.max_tilt_deg`` (75 deg),
goes under ``config.crash.floor_z_m`` (3 cm) or touches anything (any MuJoCo contact). It
is *truncated* after ``config.episode_s`` (default 10 s, i.e. 500 steps at 50 Hz).

## Arguments

```python
import gymnasium as gym
import nanoflie  # registers the envs
env = gym.make("{env_id}", action_level="setpoint", observation_source="ideal",
               render_mode=None, render_camera="chase", config={{"control_hz": 50}})
```

- ``action_level``: ``"setpoint"`` (default), ``"rates"`` or ``"motors"``.
- ``observation_source``: ``"ideal"`` (default) or ``"mocap"``.
- ``render_mode``: ``None`` or ``"rgb_array"`` (MuJoCo offscreen through EGL).
- ``render_camera``: ``"chase"`` (follows the vehicle) or ``"cf/pal"`` (the onboard
  camera, pinhole).
- ``config``: an ``EnvOptions`` or a mapping loaded into one (``nanoflie.envs.options``):
  ``control_hz``, ``episode_s``, ``room``, ``vehicle``, ``mocap``, ``actions``, ``start``,
  ``crash``, ``randomization``, ``reward``, ``{task_key}`` and render size.

``reset(seed=..., options=...)`` accepts ``options={{"randomization": {{...}}, "start": {{...}},
"start_p_BinW": (x, y, z)}}`` for one episode.

## Version History

- v0: initial version.
"""


def env_doc(
    summary: str, description: str, *, env_id: str, task_key: str, start_near: str,
    reward_extra: str = "",
) -> str:
    """The full docstring of one env: its summary and description, then the shared sections."""
    return (
        f"{summary}\n\n## Description\n\n{textwrap.dedent(description).strip()}\n"
        + _TEMPLATE.format(
            env_id=env_id, task_key=task_key, start_near=start_near, reward_extra=reward_extra
        )
    )
