"""A scripted rendered sequence for tests and benchmarks: the PAL camera moved by a hand.

The vehicle body is placed kinematically (no physics): held on the floor, lifted by ``lift_m``
over ``lift_s``, then moved on a smooth figure with small roll, pitch and yaw. Each frame is
two fields rendered 20 ms apart through :class:`~nanoflie.sim.sensors.pal.PalCamera` with the
scenario defaults (noise, border, corruption). Attitudes are the true ones at 100 Hz, with
optional white noise, as the onboard estimate would send them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from nanoflie.core.messages import Attitude, CameraFrame


@dataclass(frozen=True)
class SequenceOptions:
    duration_s: float = 6.0
    fps: float = 25.0
    start_z_m: float = 0.03
    hold_s: float = 0.5
    lift_m: float = 0.97
    lift_s: float = 2.0
    amplitude_m: tuple[float, float, float] = (0.4, 0.3, 0.2)
    speed: float = 1.0  # multiplies the frequencies of the figure after the lift
    attitude_noise_deg: float = 0.0
    room: str = "mocap_lab"


@dataclass
class Sequence:
    frames: list[CameraFrame]
    truth: list[tuple[float, np.ndarray, np.ndarray]]  # (t_capture, p_BinW, q_WtoB) per frame
    attitudes: list[Attitude]
    camera: object  # the FovCamera of the frames
    p_CinB: tuple[float, float, float]
    options: SequenceOptions


def pose_at(t: float, o: SequenceOptions) -> tuple[np.ndarray, np.ndarray]:
    """(p_BinW, q_WtoB_wxyz) of the scripted motion."""
    z0 = o.start_z_m
    if t < o.hold_s:
        p = np.array([0.0, 0.0, z0])
    elif t < o.hold_s + o.lift_s:
        u = (t - o.hold_s) / o.lift_s
        p = np.array([0.0, 0.0, z0 + o.lift_m * (0.5 - 0.5 * math.cos(math.pi * u))])
    else:
        u = (t - o.hold_s - o.lift_s) * o.speed
        ax, ay, az = o.amplitude_m
        p = np.array([ax * math.sin(0.4 * u), ay * math.sin(0.25 * u),
                      z0 + o.lift_m + az * math.sin(0.3 * u)])
    rpy = np.radians([3.0 * math.sin(1.3 * t), 4.0 * math.sin(0.9 * t), 10.0 * math.sin(0.2 * t)])
    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return p, np.array([w, x, y, z])


def render_sequence(seed: int, options: SequenceOptions | None = None,
                    camera_options=None) -> Sequence:
    """Render the sequence with the PAL camera of ``crazyflie1_camera`` in ``options.room``."""
    import mujoco

    from nanoflie.models.world import build_world
    from nanoflie.sim.sensors.options import PalCameraOptions
    from nanoflie.sim.sensors.pal import PalCamera

    o = options or SequenceOptions()
    rng = np.random.default_rng(seed)
    cam_rng, att_rng = rng.spawn(2)
    root = build_world("crazyflie1_camera", o.room, start_pos=(0.0, 0.0, 0.0))
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    data = mujoco.MjData(model)

    def place(t: float) -> None:
        p, q = pose_at(t, o)
        data.qpos[:3], data.qpos[3:7] = p, q
        mujoco.mj_forward(model, data)

    frames, truth, attitudes = [], [], []
    with PalCamera(model, "cf/pal", camera_options or PalCameraOptions(), cam_rng) as cam:
        dt_field = cam.options.field_dt
        n = int(o.duration_s * o.fps)
        for k in range(n):
            t0 = 0.1 + k / o.fps
            place(t0)
            older = cam.render_field(data, cam.options.older_parity)
            place(t0 + dt_field)
            newer = cam.render_field(data, 1 - cam.options.older_parity)
            frame = cam.compose(older, newer, t_capture=t0 + dt_field, thrust_frac=0.9,
                                vbat_v=4.0, seq=k)
            if frame is not None:
                frames.append(frame)
                p, q = pose_at(t0 + dt_field, o)
                truth.append((t0 + dt_field, p, q))
        intrinsics = cam.intrinsics()
        p_CinB = tuple(float(x) for x in model.cam_pos[model.camera("cf/pal").id])
    for t in np.arange(0.0, o.duration_s + 0.3, 0.01):
        _, q = pose_at(float(t), o)
        if o.attitude_noise_deg > 0:
            dq = Rotation.from_rotvec(att_rng.normal(0.0, math.radians(o.attitude_noise_deg), 3))
            x, y, z, w = (Rotation.from_quat([q[1], q[2], q[3], q[0]]) * dq).as_quat()
            q = np.array([w, x, y, z])
        attitudes.append(Attitude(float(t), q, 0.0, 0.0, 0.0))
    return Sequence(frames, truth, attitudes, intrinsics, p_CinB, o)


def run_sequence(slam, seq: Sequence) -> list:
    """Feed the attitudes (as they would have arrived) and the frames; -> the poses."""
    poses = []
    att = seq.attitudes
    k = 0
    for frame in seq.frames:
        while k < len(att) and att[k].t <= frame.t_receive:
            slam.feed_attitude(att[k])
            k += 1
        poses.extend(slam.feed_frame(frame))
    return poses
