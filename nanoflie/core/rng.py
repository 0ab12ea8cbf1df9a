"""The random streams of one run: one independent generator per noise source, by name.

Every random draw in a flight goes through one of these generators, so the same scenario and
seed give the same metrics, and adding draws to one source (say, more camera noise) leaves
every other source's sequence unchanged. The streams are spawned from one seed in the fixed
order of the fields below; never reorder them (the regression baselines depend on it), only
append.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RandomStreams:
    """Independent generators, one per source of randomness."""

    vehicle: np.random.Generator  # per-motor imbalance, the gyro bias at power-on
    disturbance: np.random.Generator  # wind gusts and pushes
    imu: np.random.Generator
    uplink: np.random.Generator  # radio delay and loss, host to vehicle
    downlink: np.random.Generator  # radio delay and loss, vehicle to host
    pose: np.random.Generator  # motion capture noise and drops
    camera: np.random.Generator  # the PAL camera's noise, interference and corruption
    kinect: np.random.Generator  # the Kinect's depth noise
    baro: np.random.Generator  # both barometers
    estimator: np.random.Generator  # RANSAC and the other estimators' own draws

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def spawn(cls, seed: int | np.random.SeedSequence) -> RandomStreams:
        """The streams of a run with ``seed`` (an int, or a SeedSequence to spawn from)."""
        seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        children = seq.spawn(len(cls.names()))
        return cls(*(np.random.default_rng(s) for s in children))

    @classmethod
    def from_generator(cls, rng: np.random.Generator) -> RandomStreams:
        """Streams seeded from draws of ``rng`` (a Gymnasium env's ``np_random``)."""
        return cls.spawn(int(rng.integers(0, 2**63 - 1)))
