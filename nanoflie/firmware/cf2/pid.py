"""The firmware's PID regulator (``pid.c``), in float32 as the C computes it.

Quirks kept from the C, on purpose:

- the derivative is taken on the *measurement* (``-(measured - prevMeasured) / dt``), not
  on the error, so a setpoint step gives no derivative kick;
- :meth:`Pid.reset` sets ``prevMeasured`` to the value it is given. The attitude rate PIDs
  are reset with 0, so the first update after a reset with the vehicle already rotating
  sees the whole gyro reading as one step: a derivative spike of ``kd * gyro / dt``;
- the derivative low-pass (``lpf2p``), when enabled, filters ``delta / dt`` only (the
  ``CONFIG_CONTROLLER_PID_FILTER_ALL`` build, off by default, filters the whole output:
  ``filter_all=True``); a reset does not clear the filter's delay elements;
- an ``iLimit`` or ``outputLimit`` of 0 means no limit; a NaN derivative becomes 0;
- for a yaw angle the error and the measurement step wrap into [-180, 180] degrees.
"""

from __future__ import annotations

import math

import numpy as np

from nanoflie.firmware.cf2.filters import ZERO, F, Lpf2p, constrain

DEFAULT_PID_INTEGRATION_LIMIT = F(5000.0)
DEFAULT_PID_OUTPUT_LIMIT = F(0.0)

_180 = F(180.0)
_360 = F(360.0)


class Pid:
    """``PidObject``. Attributes carry the C field names (``integ``, ``prevMeasured`` ...).

    Constructed as a zero-initialised static struct with the given gains (how the firmware
    declares its PIDs); :meth:`init` is ``pidInit``.
    """

    def __init__(
        self,
        kp: float = 0.0,
        ki: float = 0.0,
        kd: float = 0.0,
        kff: float = 0.0,
        dt: float = 0.0,
        filter_all: bool = False,
    ) -> None:
        self.desired = ZERO
        self.error = ZERO
        self.prevMeasured = ZERO
        self.integ = ZERO
        self.deriv = ZERO
        self.kp = F(kp)
        self.ki = F(ki)
        self.kd = F(kd)
        self.kff = F(kff)
        self.outP = self.outI = self.outD = self.outFF = ZERO
        self.iLimit = ZERO
        self.outputLimit = ZERO
        self.dt = F(dt)
        self.dFilter = Lpf2p()
        self.enableDFilter = False
        self.filter_all = filter_all

    def init(
        self,
        desired: float,
        kp: float,
        ki: float,
        kd: float,
        kff: float,
        dt: float,
        sampling_rate: float,
        cutoff_freq: float,
        enable_d_filter: bool,
    ) -> None:
        """``pidInit``."""
        self.error = ZERO
        self.prevMeasured = ZERO
        self.integ = ZERO
        self.deriv = ZERO
        self.desired = F(desired)
        self.kp, self.ki, self.kd, self.kff = F(kp), F(ki), F(kd), F(kff)
        self.iLimit = DEFAULT_PID_INTEGRATION_LIMIT
        self.outputLimit = DEFAULT_PID_OUTPUT_LIMIT
        self.dt = F(dt)
        self.enableDFilter = bool(enable_d_filter)
        if self.enableDFilter:
            self.dFilter.init(sampling_rate, cutoff_freq)

    def filter_reset(self, sampling_rate: float, cutoff_freq: float, enable_d_filter: bool) -> None:
        """``filterReset``."""
        self.enableDFilter = bool(enable_d_filter)
        if self.enableDFilter:
            self.dFilter.init(sampling_rate, cutoff_freq)

    def reset(self, actual: float) -> None:
        """``pidReset``: error, integral and derivative to 0, ``prevMeasured`` to ``actual``."""
        self.error = ZERO
        self.prevMeasured = F(actual)
        self.integ = ZERO
        self.deriv = ZERO

    def set_integral_limit(self, limit: float) -> None:
        self.iLimit = F(limit)

    def set_desired(self, desired: float) -> None:
        self.desired = F(desired)

    def is_active(self) -> bool:
        """``pidIsActive``."""
        eps = F(0.0001)
        return not (self.kp < eps and self.ki < eps and self.kd < eps)

    def update(self, measured: np.float32, is_yaw_angle: bool) -> np.float32:
        """``pidUpdate``: one step; returns the (limited) output."""
        measured = F(measured)
        error = self.desired - measured
        if is_yaw_angle:
            if error > _180:
                error -= _360
            elif error < -_180:
                error += _360
        self.error = error
        self.outP = self.kp * error
        output = self.outP

        delta = -(measured - self.prevMeasured)
        if is_yaw_angle:
            if delta > _180:
                delta -= _360
            elif delta < -_180:
                delta += _360
        if self.enableDFilter and not self.filter_all:
            self.deriv = self.dFilter.apply(delta / self.dt)
        else:
            self.deriv = delta / self.dt
        if math.isnan(self.deriv):
            self.deriv = ZERO
        self.outD = self.kd * self.deriv
        output = output + self.outD

        self.integ = self.integ + error * self.dt
        if self.iLimit != ZERO:
            self.integ = constrain(self.integ, -self.iLimit, self.iLimit)
        self.outI = self.ki * self.integ
        output = output + self.outI

        self.outFF = self.kff * self.desired
        output = output + self.outFF

        if self.filter_all:
            if self.enableDFilter:
                output = self.dFilter.apply(output)
            if math.isnan(output):
                output = ZERO
        if self.outputLimit != ZERO:
            output = constrain(output, -self.outputLimit, self.outputLimit)
        self.prevMeasured = measured
        return output
