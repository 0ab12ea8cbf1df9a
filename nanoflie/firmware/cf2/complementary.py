"""The current firmware's complementary estimator (``estimator_complementary.c``) with its
attitude fusion (``sensfusion6.c``, Mahony at 250 Hz) and altitude estimator
(``position_estimator_altitude.c``, 100 Hz on the barometer).

The fusion is the vehicle's :class:`~nanoflie.firmware.mahony.MahonyFilter` (its kernel
and its state array), run on the 250 Hz steps of the 1 kHz loop with the firmware's twoKp
0.8 and twoKi 0.002. Without a positioning deck x and y stay 0 and z follows the barometer
plus the integrated vertical acceleration.
"""

from __future__ import annotations

from nanoflie.firmware.cf2.types import SensorData, State
from nanoflie.firmware.mahony import MahonyFilter, mahony_euler, mahony_kernel

ATTITUDE_UPDATE_RATE_HZ = 250
POS_UPDATE_RATE_HZ = 100
G = 9.81


def _deadband(v: float, threshold: float) -> float:
    if abs(v) < threshold:
        return 0.0
    return v - threshold if v > 0 else v + threshold


class ComplementaryEstimator:
    """``estimatorComplementary``: attitude at 250 Hz, altitude at 100 Hz."""

    def __init__(self, fusion: MahonyFilter):
        self.fusion = fusion
        self.two_kp, self.two_ki = 0.8, 0.002  # sensfusion6.kp / ki (TWO_KP_DEF, TWO_KI_DEF)
        self.base_zacc = 1.0  # sensfusion6.baseZacc
        self.is_calibrated = False
        self.grav = (0.0, 0.0, 1.0)
        # position_estimator_altitude.c
        self.estimated_z = 0.0
        self.velocity_z = 0.0
        self.est_alpha_zrange = 0.90
        self.est_alpha_asl = 0.90
        self.velocity_factor = 1.0
        self.vacc_deadband = 0.04
        self.vel_z_alpha = 0.995
        self.estimated_vz = 0.0
        self._prev_z = 0.0

    def init(self) -> None:
        """``estimatorComplementaryInit`` (``sensfusion6Init`` keeps its state)."""

    def update(self, state: State, sensors: SensorData, step: int) -> None:
        """One stabilizer step: the state fields this estimator owns are updated in place."""
        if step % (1000 // ATTITUDE_UPDATE_RATE_HZ) == 0:
            self._attitude(state, sensors)
        if step % (1000 // POS_UPDATE_RATE_HZ) == 0:
            self._altitude(state, sensors.baro_asl, 1.0 / POS_UPDATE_RATE_HZ)

    def _attitude(self, state: State, s: SensorData) -> None:
        g, a = s.gyro, s.acc
        s_ = self.fusion.s
        mahony_kernel(
            s_,
            g.x,
            g.y,
            g.z,
            a.x,
            a.y,
            a.z,
            1.0 / ATTITUDE_UPDATE_RATE_HZ,
            self.two_kp,
            self.two_ki,
        )
        w, x, y, z = float(s_[0]), float(s_[1]), float(s_[2]), float(s_[3])
        self.grav = (2 * (x * z - w * y), 2 * (w * x + y * z), w * w - x * x - y * y + z * z)
        if not self.is_calibrated:
            self.base_zacc = self._acc_z(a.x, a.y, a.z)
            self.is_calibrated = True
        roll, pitch, yaw = mahony_euler(s_)
        att = state.attitude
        att.roll, att.pitch, att.yaw = float(roll), float(pitch), float(yaw)
        q = state.attitude_quaternion
        q.x, q.y, q.z, q.w = x, y, z, w
        state.acc.z = self._acc_z(a.x, a.y, a.z) - self.base_zacc
        self.velocity_z += _deadband(state.acc.z, self.vacc_deadband) / ATTITUDE_UPDATE_RATE_HZ * G
        self.velocity_z *= self.vel_z_alpha

    def _acc_z(self, ax: float, ay: float, az: float) -> float:
        gx, gy, gz = self.grav
        return ax * gx + ay * gy + az * gz

    def _altitude(self, state: State, asl: float, dt: float) -> None:
        """``positionEstimateInternal`` without a range sensor (no flow deck)."""
        if self.estimated_z == 0.0:
            filtered = asl
        else:
            filtered = self.est_alpha_asl * self.estimated_z + (1.0 - self.est_alpha_asl) * asl
        self.estimated_z = filtered + self.velocity_factor * self.velocity_z * dt
        state.position.x = state.position.y = 0.0
        state.position.z = self.estimated_z
        state.velocity.z = (self.estimated_z - self._prev_z) / dt
        self.estimated_vz = state.velocity.z
        self._prev_z = self.estimated_z
