"""Flight in simulation: the scenario's world, vehicle and pose source on the sim clock.

:func:`fly` assembles the parts and hands them to the one flight loop
(:class:`nanoflie.flight.loop.FlightLoop`), the same loop that flies hardware
(:mod:`nanoflie.flight.hil`): the simulated vehicle as the link, its true pose at 100 Hz as the
ground truth, and the sim clock, which steps the physics to the next event. The run is
deterministic for a given scenario and seed: every random stream is spawned from the seed
(:mod:`nanoflie.core.rng`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from nanoflie.control.position import ThesisPositionController
from nanoflie.control.predictive import PredictivePositionController
from nanoflie.core.rng import RandomStreams
from nanoflie.flight.assemble import build_vehicle, scenario_world
from nanoflie.flight.loop import (
    FlightLoop,
    FlightResult,
    LoopOptions,
    SimClock,
    SimLink,
    SimTruth,
)
from nanoflie.flight.mission import Timeline
from nanoflie.pose_sources import source_factory
from nanoflie.pose_sources.context import FlightContext, FlightObserver
from nanoflie.scenario import Scenario
from nanoflie.sim.world import World

__all__ = ["build_world", "fly", "make_controller", "spawn_rngs"]


def spawn_rngs(seed: int) -> RandomStreams:
    return RandomStreams.spawn(seed)


def make_controller(sc: Scenario):
    c = sc.controller
    if c.kind == "predictive":
        return PredictivePositionController(c.predictive)
    return ThesisPositionController(c.thesis_pid)


def build_world(sc: Scenario, factory=None) -> World:
    """Compile the scenario's world, letting the pose source add what it needs first."""
    return scenario_world(sc, factory)


def fly(
    sc: Scenario,
    seed: int | None = None,
    duration_s: float | None = None,
    progress: Callable[[float, float], None] | None = None,
    observers: list[FlightObserver] | tuple[FlightObserver, ...] = (),
) -> FlightResult:
    """Fly ``sc`` in simulation and return the log (no files written).

    ``observers`` watch the flight (and may render sensors on their own schedule); they are
    told about every log tick, telemetry message, pose, setpoint and controller step.
    """
    seed = sc.seed if seed is None else seed
    rngs = spawn_rngs(seed)
    factory = source_factory(sc.pose_source.kind)
    world = build_world(sc, factory)
    vehicle = build_vehicle(sc, world, rngs)
    timeline = Timeline.from_scenario(sc, np.array(sc.world.start_p, dtype=float))
    t_end = timeline.t_end if duration_s is None else min(duration_s, timeline.t_end)
    if sc.mission.until_battery_empty:
        t_end = duration_s if duration_s is not None else 900.0

    def truth():
        s = vehicle.truth()
        return s.t, s.p_BinW, s.q_WtoB_wxyz

    observers = list(observers)
    ctx = FlightContext(sc, world, vehicle, rngs, truth, observers)
    source = factory(ctx)
    for obs in observers:
        obs.start(ctx)
    options = LoopOptions(t_end=t_end, until_battery_empty=sc.mission.until_battery_empty)
    loop = FlightLoop(
        sc,
        timeline,
        SimClock(vehicle),
        SimLink(vehicle),
        SimTruth(truth),
        source,
        make_controller(sc),
        observers,
        options,
    )
    result = None
    wall0 = time.perf_counter()
    try:
        loop.run(progress)
        wall = time.perf_counter() - wall0
        result = loop.result(
            seed, source, vehicle, vehicle.t, wall, source.diagnostics(), loop.flight_time
        )
    finally:
        source.close()
        for obs in observers:
            obs.finish(result)
    return result
