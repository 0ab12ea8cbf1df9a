"""Several simulated Crazyflies in one MuJoCo world, stepped by one shared ``mj_step``.

Each :class:`~nanoflie.sim.crazyflie.SimCrazyflie` of a swarm is a full vehicle (airframe,
onboard firmware, radio) on a view of the same ``model`` and ``data``
(:func:`nanoflie.flight.assemble.build_swarm`). :meth:`SwarmStepper.step_until` runs, at every
physics step, what :meth:`SimCrazyflie.step_until` runs before its ``mj_step`` (setpoint arrivals,
the firmware tick, the 100 Hz aero and telemetry tick), for every vehicle in turn, then the
:class:`~nanoflie.sim.downwash.Downwash` update at the aero rate, then one ``mj_step`` for all.
With one vehicle and no downwash the flight is bit for bit that of ``SimCrazyflie.step_until``
(a unit test keeps the two in step).
"""

from __future__ import annotations

from collections.abc import Sequence
from time import perf_counter as _perf_counter

import mujoco

from nanoflie.sim.downwash import Downwash


class SwarmStepper:
    """Steps ``vehicles`` (one world) together; ``downwash``: None for none."""

    def __init__(self, vehicles: Sequence, downwash: Downwash | None = None):
        self.vehicles = list(vehicles)
        if not self.vehicles:
            raise ValueError("a swarm has at least one vehicle")
        v0 = self.vehicles[0]
        for v in self.vehicles[1:]:
            if v.model is not v0.model or v.data is not v0.data:
                raise ValueError("the vehicles of a swarm share one world (model and data)")
            if v._step != v0._step:
                raise ValueError("the vehicles of a swarm start at the same step")
        self.model, self.data, self.dt = v0.model, v0.data, v0.dt
        self.downwash = downwash

    @property
    def t(self) -> float:
        return self.vehicles[0].t

    def step_until(self, t_end: float) -> None:
        """Advance the world and every vehicle's firmware to ``t_end`` (whole physics steps)."""
        w0 = _perf_counter()
        vs = self.vehicles
        v0 = vs[0]
        n = int(round((t_end - v0.t) / self.dt))
        m, d, dt = self.model, self.data, self.dt
        step = mujoco.mj_step
        parts = []
        for v in vs:
            fw, af = v.firmware, v.airframe
            af.sync_battery()
            parts.append(
                (v.radio.uplink, fw.commander, fw.tick, af, v.radio, fw.rate_div, af.aero_div)
            )
        dw = self.downwash
        dw_div = v0.airframe.aero_div
        k = v0._step
        for _ in range(n):
            t = k * dt
            for uplink, commander, tick, af, radio, rate_div, aero_div in parts:
                if uplink.next_arrival() <= t:
                    for sp in uplink.pop_ready(t):
                        commander.receive(sp, t)
                if k % rate_div == 0:
                    tick(k, t)
                if k % aero_div == 0:
                    af.aero_tick(t)
                    radio.telemetry_tick(t)
            if dw is not None and k % dw_div == 0:
                dw.update()
            step(m, d)
            k += 1
        wall = _perf_counter() - w0
        for v in vs:
            v._step = k
            v.t = k * dt
            v.step_wall_s += wall / len(vs)
