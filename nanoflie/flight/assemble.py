"""The one place that turns options into a compiled world and a simulated vehicle.

The flight loop, the gymnasium envs, ``nanoflie serve`` and ``nanoflie snapshot`` all build
their world here, so that ``vehicle.payload: false`` (the bare Crazyflie), the motor lag and the
pose source's additions to the MJCF mean the same thing everywhere. :func:`build_swarm` puts
several vehicles of one scenario in one world (``nanoflie serve --count N``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from typing import TYPE_CHECKING, Any

from nanoflie.core.errors import ScenarioError
from nanoflie.core.rng import RandomStreams
from nanoflie.sim.crazyflie import SimCrazyflie
from nanoflie.sim.options import VehicleOptions, WorldOptions
from nanoflie.sim.world import World

if TYPE_CHECKING:
    from nanoflie.scenario import Scenario

BARE_CF1_MASS_KG = 0.01846  # thesis Table 7.1: the Crazyflie without the camera payload
PAYLOAD_MODELS = ("crazyflie1_camera",)  # the models whose camera payload can come off


def build_world(
    vehicle: VehicleOptions,
    world: WorldOptions,
    prepare: Callable[[Any], None] | None = None,
    starts: Sequence[Sequence[float]] | None = None,
) -> World:
    """Compile ``world`` with ``vehicle`` standing at ``world.start_p``.

    ``prepare(mjcf_root)`` runs before the compile (a pose source adding its Kinect, marker or
    clutter). The motors get their first-order lag when ``vehicle.motors.lag`` is on, and
    ``vehicle.payload: false`` takes the camera payload's mass off. ``starts``: one vehicle at
    each of these positions instead (a swarm); the World returned names the first, and
    ``World.for_vehicle`` the others.
    """
    from nanoflie.models.world import build_world, vehicle_prefixes

    root = build_world(
        vehicle.model,
        world.room,
        start_pos=world.start_p,
        start_yaw_rad=math.radians(world.start_yaw_deg),
        timestep=world.physics_dt,
        starts=starts,
    )
    prefixes = vehicle_prefixes(1 if starts is None else len(starts))
    if prepare is not None:
        prepare(root)
    mo = vehicle.motors
    compiled = World(
        vehicle.model,
        world,
        mjcf_root=root,
        motor_time_constant_s=mo.time_constant_s if mo.lag else None,
        prefix=prefixes[0],
    )
    if not vehicle.payload:
        if vehicle.model not in PAYLOAD_MODELS:
            raise ScenarioError(
                f"payload: false applies to {', '.join(PAYLOAD_MODELS)} only, not {vehicle.model}",
                key="vehicle.payload",
            )
        for prefix in prefixes[1:]:
            compiled.for_vehicle(prefix).set_vehicle_mass(BARE_CF1_MASS_KG)
        compiled.set_vehicle_mass(BARE_CF1_MASS_KG)
    return compiled


def scenario_world(sc: Scenario, factory: Any = None) -> World:
    """The scenario's world, with ``factory.prepare_mjcf(sc, root)`` run first if it has one."""
    prepare = getattr(factory, "prepare_mjcf", None)
    return build_world(sc.vehicle, sc.world, partial(prepare, sc) if prepare else None)


def build_vehicle(
    sc_or_vehicle: Scenario | VehicleOptions, world: World, streams: RandomStreams
) -> SimCrazyflie:
    """The simulated Crazyflie of a scenario (or of its vehicle options) in ``world``."""
    vehicle = sc_or_vehicle if isinstance(sc_or_vehicle, VehicleOptions) else sc_or_vehicle.vehicle
    return SimCrazyflie(world, vehicle, streams)


def swarm_starts(start_p: Sequence[float], count: int, spacing_m: float) -> list[tuple[float, ...]]:
    """``count`` start positions on a line along world y, ``spacing_m`` apart, centred on
    ``start_p`` (one vehicle: ``start_p`` itself)."""
    x, y, z = (float(c) for c in start_p)
    return [(x, y + (k - 0.5 * (count - 1)) * spacing_m, z) for k in range(count)]


def build_swarm(
    sc: Scenario,
    starts: Sequence[Sequence[float]],
    streams: Sequence[RandomStreams],
    factory: Any = None,
) -> list[SimCrazyflie]:
    """The scenario's vehicle at each of ``starts``, all in one world, each with its streams.

    With one start this is :func:`scenario_world` and :func:`build_vehicle` with the start as
    ``world.start_p``. The vehicles share ``model`` and ``data``: step them together
    (:class:`nanoflie.sim.swarm.SwarmStepper`), never one by one.
    """
    if len(starts) != len(streams):
        raise ValueError(f"{len(starts)} starts but {len(streams)} random streams")
    if len(starts) == 1:
        one = replace(sc, world=replace(sc.world, start_p=tuple(starts[0])))
        return [build_vehicle(one, scenario_world(one, factory), streams[0])]
    prepare = getattr(factory, "prepare_mjcf", None)
    world = build_world(sc.vehicle, sc.world, partial(prepare, sc) if prepare else None, starts)
    from nanoflie.models.world import vehicle_prefixes

    views = [world] + [world.for_vehicle(p) for p in vehicle_prefixes(len(starts))[1:]]
    return [SimCrazyflie(w, sc.vehicle, rs) for w, rs in zip(views, streams, strict=True)]
