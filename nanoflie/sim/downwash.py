"""Inter-vehicle downwash: the air a hovering Crazyflie blows down onto a vehicle below it.

The jet of a vehicle is an axisymmetric turbulent round jet along world -z, started from the
momentum-theory wake of its rotors (docs/models.md, "Swarms", has the derivation and sources):

- momentum theory: a rotor of disk area A giving thrust T accelerates the air to ``2 v_h``
  (``v_h = sqrt(T / (2 rho A))``) in a fully contracted wake of area ``A / 2``; the wake
  carries the momentum flux ``T``;
- a self-similar round jet (Pope 2000, ch. 5; Hussein, Capp and George 1994) keeps that
  momentum flux while it spreads linearly, with a near-Gaussian radial profile:
  ``u(z, r) = U_c(z) exp(-r^2 / (2 sigma(z)^2))``, ``sigma(z) = sigma_0 + k z`` with
  ``k = S / sqrt(2 ln 2)`` (``S``: the half-velocity radius's spreading rate, 0.094), and
  ``U_c(z) = sqrt(T / (rho pi sigma(z)^2))`` (momentum flux ``rho pi sigma^2 U_c^2 = T``);
- the four rotors' jets are taken as one (Bauersfeld et al. 2025 measure that the combined
  flow below a quadrotor is a round jet from about 2.5 motor distances down): ``sigma_0`` is
  the Gaussian with the contracted wakes' area, ``pi sigma_0^2 = n A / 2``, so that at the
  rotor plane the jet is the momentum-theory wake (``U_c(0) = 2 v_h``).

A vehicle in the jet feels, on each of its rotor disks, the drag of a flat disc normal to the
flow, ``F = 1/2 rho C_D A u^2`` downwards (``C_D = 1.17``, Hoerner 1965), applied at the rotor
(so that a vehicle half in the jet also rolls). The model is the time-averaged mean flow: no
turbulence, no swirl, no ground, no reaction on the upper vehicle, the jet axis vertical.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from nanoflie.core.config import bounded

AIR_DENSITY_KG_M3 = 1.204  # dry air at 20 C and 1013.25 hPa (ISA-like, as the barometer)
ROUND_JET_SPREAD = 0.094  # d r_1/2 / dz of a round jet (Hussein, Capp and George 1994; Pope)
DISC_DRAG_COEFFICIENT = 1.17  # a flat disc normal to the flow (Hoerner, Fluid-Dynamic Drag)
_GAUSS_PER_HALF = 1.0 / math.sqrt(2.0 * math.log(2.0))  # sigma / r_1/2 of a Gaussian


@dataclass(frozen=True)
class DownwashOptions:
    enabled: bool = True
    air_density_kg_m3: float = bounded(AIR_DENSITY_KG_M3, 0.5, 1.5)
    spread_rate: float = bounded(ROUND_JET_SPREAD, 0.01, 0.5, "half-width growth per metre")
    drag_coefficient: float = bounded(DISC_DRAG_COEFFICIENT, 0.0, 3.0, "per rotor disk")


def jet_sigma0(rotor_radius_m: float, rotors: int = 4) -> float:
    """The jet's Gaussian width at the rotor plane: the contracted wakes' area ``n A / 2``."""
    return math.sqrt(rotors * rotor_radius_m * rotor_radius_m / 2.0)


def jet_velocity(
    thrust_n: float,
    depth_m: float | np.ndarray,
    radius_m: float | np.ndarray,
    sigma0_m: float,
    options: DownwashOptions = DownwashOptions(),
) -> float | np.ndarray:
    """Mean downward air speed (m/s) ``depth_m`` below the rotor plane, ``radius_m`` off axis.

    Zero above the rotor plane (``depth_m <= 0``) and for no thrust.
    """
    depth = np.asarray(depth_m, float)
    r = np.asarray(radius_m, float)
    if thrust_n <= 0.0:
        return np.zeros(np.broadcast(depth, r).shape) if depth.ndim or r.ndim else 0.0
    k = options.spread_rate * _GAUSS_PER_HALF
    sigma = sigma0_m + k * np.maximum(depth, 0.0)
    uc = np.sqrt(thrust_n / (options.air_density_kg_m3 * math.pi * sigma * sigma))
    u = np.where(depth > 0.0, uc * np.exp(-0.5 * (r / sigma) ** 2), 0.0)
    return float(u) if u.ndim == 0 else u


def disk_force(
    speed_m_s: float | np.ndarray,
    rotor_radius_m: float,
    options: DownwashOptions = DownwashOptions(),
) -> float | np.ndarray:
    """Downward force (N) of air at ``speed_m_s`` on one rotor disk (flat-disc drag)."""
    area = math.pi * rotor_radius_m * rotor_radius_m
    return 0.5 * options.air_density_kg_m3 * options.drag_coefficient * area * np.square(speed_m_s)


class Downwash:
    """Applies each vehicle's jet to the vehicles below it, as ``qfrc_applied`` on their bodies.

    ``vehicles``: the :class:`~nanoflie.sim.crazyflie.SimCrazyflie` of one world (shared
    ``model`` and ``data``). Call :meth:`update` after the airframes' aero ticks: it reads each
    vehicle's rotor thrust and rotor positions and replaces ``data.qfrc_applied``.
    """

    def __init__(self, vehicles: Sequence, options: DownwashOptions | None = None):
        from nanoflie.models.specs import vehicle_spec

        self.options = options or DownwashOptions()
        self.vehicles = list(vehicles)
        self.model, self.data = self.vehicles[0].model, self.vehicles[0].data
        self._sites = []
        self._radius = []
        for v in self.vehicles:
            w = v.world
            self._sites.append(
                [
                    mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, f"{w.prefix}rotor{i}")
                    for i in range(1, 5)
                ]
            )
            self._radius.append(vehicle_spec(v.options.model).prop_radius_m)
        self._qfrc = np.zeros(self.model.nv)
        self.force_n = np.zeros(len(self.vehicles))  # the last downward force on each vehicle
        self._zero = np.zeros(3)

    def update(self) -> None:
        d, o = self.data, self.options
        qfrc = self._qfrc
        qfrc[:] = 0.0
        self.force_n[:] = 0.0
        if o.enabled:
            rotors = [d.site_xpos[s] for s in self._sites]
            for i, v in enumerate(self.vehicles):
                thrust = float(sum(v.airframe.rotor_thrust))
                if thrust > 0.0:
                    self._blow(i, thrust, np.mean(rotors[i], axis=0), rotors)
        d.qfrc_applied[:] = qfrc

    def _blow(self, i: int, thrust: float, centre: np.ndarray, rotors: list) -> None:
        """Vehicle ``i``'s jet (``thrust`` N from its rotor centre) on every other vehicle."""
        o = self.options
        sigma0 = jet_sigma0(self._radius[i])
        for j, v in enumerate(self.vehicles):
            if j == i:
                continue
            p = rotors[j]
            depth = centre[2] - p[:, 2]
            if not np.any(depth > 0.0):
                continue
            r = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1])
            f = disk_force(jet_velocity(thrust, depth, r, sigma0, o), self._radius[j], o)
            body = v.world.vehicle_force_body
            for point, fz in zip(p, f, strict=True):
                if fz > 0.0:
                    mujoco.mj_applyFT(
                        self.model,
                        self.data,
                        np.array([0.0, 0.0, -fz]),
                        self._zero,
                        point.copy(),
                        body,
                        self._qfrc,
                    )
            self.force_n[j] += float(np.sum(f))
