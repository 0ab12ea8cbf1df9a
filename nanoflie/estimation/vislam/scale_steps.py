"""The scale and the map's life cycle in the VI-SLAM, as a part of its manager.

:class:`ScaleSteps` holds the manager's steps that change the map as a whole: the IMU scale on
each tracked frame (the first alignment, then the re-scales of the local map;
vislam/imu_scale.py), the realignment it gives (scale and, with gravity found, the turn that
makes S gravity aligned, the held poses with them) and the new map after a loss. They act on
the manager's state (``VisualInertialSlam`` in vislam/manager.py, which inherits them); the
algorithms are in the modules they call.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from nanoflie.core.messages import PoseEstimate
from nanoflie.estimation.vislam.imu_scale import InertialScale, Realignment
from nanoflie.estimation.vislam.map import SlamMap
from nanoflie.estimation.vislam.optimiser import merge
from nanoflie.estimation.vislam.tracker import Frame


class ScaleSteps:
    """Mixed into VisualInertialSlam (module docstring)."""

    def _new_inertial(self) -> InertialScale | None:
        o = self.options
        if o.scale.method != "imu":
            return None
        return InertialScale(o.scale, self.imu, self.p_CinB, gravity_known=o.rotation == "prior")

    def _imu_scale(self, fr: Frame, st, R_CtoS, p_CinS) -> list[PoseEstimate]:
        """The IMU scale's step on a tracked frame: its pose (and the held ones once the
        alignment succeeded), or none while poses are held."""
        ins = self.inertial
        if ins is not None and ins.refining:
            ins.add(fr.t, R_CtoS @ self.R_CtoB.T, p_CinS)
            k = ins.try_refine(fr.t) if ins.refine_due(fr.t) else None
            if k is not None:
                self._rescale_about(k, p_CinS)
        if ins is None or not ins.pending:
            return [self._pose_estimate(fr.t, R_CtoS, p_CinS)]
        ins.add(fr.t, R_CtoS @ self.R_CtoB.T, p_CinS)
        self._held.append((fr.t, R_CtoS, np.array(p_CinS, float)))
        if ins.due(fr.t):
            re = ins.try_align(fr.t)
            if self.gyro is not None:
                self.gyro.bias = re.gyro_bias
            if re.scale is not None:
                self._realign(re)
            elif ins.gave_up:
                self.scale = dataclasses.replace(
                    self.scale, method=f"{self.scale.method} (imu not observable)")
        if ins.pending and self.options.scale.imu_hold_poses:
            st.state = "scale_pending"
            return []
        held, self._held = self._held, []
        if not (self.options.scale.imu_hold_poses and self.options.scale.imu_emit_held):
            held = held[-1:]
        return [self._pose_estimate(t, R, p) for t, R, p in held]

    def _rescale_about(self, k: float, c: np.ndarray) -> None:
        """The map, the nodes and the motion state scaled by ``k`` about the camera ``c``."""
        if self.ba.busy:
            self.ba.close()
            result = self.ba.poll()
            if result is not None:
                merge(self.map, result, self.options.map.cull_max_error_deg)
        c = np.array(c, float)
        self.map.transform(k, np.eye(3), c)
        self.inertial.scale_nodes_about(k, c)
        self._last_p = c + k * (self._last_p - c)
        self._v = k * self._v

    def _realign(self, re: Realignment) -> None:
        """Scale the map and the motion state by ``re.scale`` and turn them by ``re.R_fix``
        (gravity found), the held poses with them; a BA in flight is merged first."""
        if self.ba.busy:
            self.ba.close()
            result = self.ba.poll()
            if result is not None:
                merge(self.map, result, self.options.map.cull_max_error_deg)
        k, Rf = float(re.scale), re.R_fix
        self.map.transform(k, Rf)
        self.inertial.transform_nodes(k, Rf)
        self._held = [(t, Rf @ R, k * (Rf @ p)) for t, R, p in self._held]
        self._last_R = Rf @ self._last_R
        self._last_p = k * (Rf @ self._last_p)
        self._v = k * (Rf @ self._v)
        if self.gyro is not None:
            self.gyro.turn(Rf)
        first = self.map.keyframes[min(self.map.keyframes)]
        self._anchor(first.R_CtoS, first.p_CinS)
        self.scale = dataclasses.replace(self.scale, scale=self.scale.scale * k, method="imu")

    def _new_map(self, t: float) -> list[PoseEstimate]:
        """Drop the lost map and start again (module docstring); the new map's world frame
        is anchored at the last pose given, the best guess of where the vehicle was. A map
        lost while its IMU scale was pending gets a last try on the nodes it has (at least
        half of ``imu_window_s``): its held poses, when the scale is observable."""
        out = self._last_try(t)
        self.ba.close()
        self.ba.poll()
        self.segments.end(self._t_lost, "new map")
        self.segments.current.scale = self.scale_summary()
        self.map = SlamMap(self.options.map)
        self.initialiser.reset()
        self.inertial = self._new_inertial()
        self.state, self.scale, self._held, self._lost_run = "init", None, [], 0
        self._map_index += 1
        self._last_p, self._v, self._last_kf_t = None, np.zeros(3), -math.inf
        return out

    def _last_try(self, t: float) -> list[PoseEstimate]:
        ins = self.inertial
        if ins is None or not ins.pending or len(ins.nodes) < 4:
            return []
        if ins.nodes[-1].t - ins.nodes[0].t < 0.5 * self.options.scale.imu_window_s:
            return []
        re = ins.try_align(t)
        if self.gyro is not None:
            self.gyro.bias = re.gyro_bias
        if re.scale is None:
            return []
        self._realign(re)
        held, self._held = self._held, []
        return [self._pose_estimate(tt, R, p) for tt, R, p in held]

    def scale_summary(self) -> dict:
        """The current map's scale: method, value and the IMU's try, for JSON."""
        if self.scale is None:
            return {}
        out = {"method": self.scale.method, "scale": self.scale.scale,
               "dz_baro_m": self.scale.dz_baro_m}
        if self.inertial is not None:
            out["imu"] = self.inertial.summary()
        return out
