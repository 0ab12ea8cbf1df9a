"""MS5611 barometers: the one on the vehicle and a static reference on the ground.

Numbers (docs/facts.md "Barometer"; thesis sec. 3.2.2, 6.6.5, 7.1.3): pressure at about 90 Hz and
temperature at 10 Hz; RMS noise 6.5, 4.2, 2.7, 1.8, 1.2 Pa at OSR 256 ... 4096; output in 1 Pa
(0.01 mbar) steps. Altitude from pressure is the hypsometric approximation of eq. 6.8,
``asl = 44330.76923 * (1 - (p / 101325 Pa) ** 0.190263)``.

Every barometer in the room sees one :class:`Weather`: sea-level pressure that drifts by 0.5 to
1.7 Pa/min and jumps by 5 to 25 Pa when a door opens or the HVAC switches, and a slowly drifting
room temperature. The difference of the flyer's and the reference's altitudes (eq. 6.10) cancels
it. Near the floor the rotor wash raises the pressure under the vehicle, which reads as a dip in
altitude at spin-up (thesis fig. 7.6): ``wash_pa * thrust_ratio * exp(-h_rotor / wash_height_m)``
plus turbulence of ``wash_turbulence`` times that.

Every conversion draws its noise in time order from its own stream, so the sequence of samples
does not depend on who asks when. A sample takes the vehicle state at the moment it is generated
(the first query at or after its conversion time); the flight loop queries at 100 Hz at least.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from nanoflie.core.messages import Baro
from nanoflie.sim.sensors.options import (
    P_STANDARD_PA,
    BaroOptions,
    WeatherOptions,
)

ASL_SCALE_M = 44330.76923
ASL_EXPONENT = 0.190263

PRESSURE_RMS_PA: dict[int, float] = {256: 6.5, 512: 4.2, 1024: 2.7, 2048: 1.8, 4096: 1.2}
TEMPERATURE_RMS_C: dict[int, float] = {
    256: 0.012, 512: 0.008, 1024: 0.005, 2048: 0.003, 4096: 0.002
}


def altitude_asl_m(pressure_pa, p0_pa: float = P_STANDARD_PA):
    """Hypsometric altitude above sea level (eq. 6.8) of a pressure, for scalars or arrays."""
    return ASL_SCALE_M * (1.0 - (np.asarray(pressure_pa, float) / p0_pa) ** ASL_EXPONENT)


def pressure_at_asl_pa(asl_m, p0_pa: float = P_STANDARD_PA):
    """The inverse of :func:`altitude_asl_m`: pressure at ``asl_m`` given sea-level ``p0_pa``."""
    return p0_pa * (1.0 - np.asarray(asl_m, float) / ASL_SCALE_M) ** (1.0 / ASL_EXPONENT)


def compensated_agl_m(flyer: Baro, reference: Baro) -> float:
    """Altitude of the flyer above the reference, immune to the weather (eq. 6.10)."""
    return float(flyer.asl_m - reference.asl_m)








class _Knots:
    """A piecewise-linear random walk in rate, extended lazily in time order."""

    def __init__(self, segment_s: float, lo: float, hi: float, rng: np.random.Generator):
        self.segment_s = segment_s
        self.lo, self.hi = lo, hi
        self.rng = rng
        self.values = [0.0]
        self.rates: list[float] = []  # per second

    def __call__(self, t: float) -> float:
        t = max(0.0, t)
        j = int(t // self.segment_s)
        while len(self.rates) <= j:
            rate = self.rng.uniform(self.lo, self.hi) * (1.0 if self.rng.random() < 0.5 else -1.0)
            self.rates.append(rate / 60.0)
            self.values.append(self.values[-1] + self.rates[-1] * self.segment_s)
        return self.values[j] + self.rates[j] * (t - j * self.segment_s)


class Weather:
    """Sea-level pressure and room temperature over time, shared by all barometers in a room."""

    def __init__(self, options: WeatherOptions, rng: np.random.Generator):
        self.options = o = options
        drift_rng, step_rng, temp_rng = rng.spawn(3)
        self._drift = _Knots(o.drift_segment_s, o.drift_min_pa_min, o.drift_max_pa_min, drift_rng)
        self._temp = _Knots(o.drift_segment_s, 0.0, o.temperature_drift_c_min, temp_rng)
        self._step_rng = step_rng
        self.steps: list[tuple[float, float]] = []  # (t, dp_pa), in time order
        self._steps_until = 0.0

    def _extend_steps(self, t: float) -> None:
        o = self.options
        if o.steps_per_min <= 0.0:
            return
        rng = self._step_rng
        while self._steps_until <= t:
            self._steps_until += rng.exponential(60.0 / o.steps_per_min)
            dp = rng.uniform(o.step_min_pa, o.step_max_pa) * (1.0 if rng.random() < 0.5 else -1.0)
            self.steps.append((self._steps_until, dp))

    def sea_level_pa(self, t: float) -> float:
        self._extend_steps(t)
        p = self.options.sea_level_pa + self._drift(t)
        rise = self.options.step_rise_s
        for t_k, dp in self.steps:
            if t_k >= t:
                break
            p += dp if rise <= 0.0 else dp * min(1.0, (t - t_k) / rise)
        return p

    def temperature_c(self, t: float) -> float:
        return self.options.temperature_c + self._temp(t)


class Ms5611:
    """One MS5611 on its own conversion schedule; call it with a time to get the latest sample.

    ``height_fn()`` is the sensor's height above the floor (m); ``wash_fn()`` the rotor-wash
    overpressure (Pa) at that moment, before turbulence.
    """

    def __init__(
        self,
        osr: int,
        weather: Weather,
        rng: np.random.Generator,
        height_fn: Callable[[], float],
        wash_fn: Callable[[], float] = lambda: 0.0,
        *,
        pressure_hz: float = 90.0,
        temperature_hz: float = 10.0,
        site_asl_m: float = 0.0,
        offset_pa: float = 0.0,
        quantum_pa: float = 1.0,
        quantum_c: float = 0.01,
        wash_turbulence: float = 0.0,
    ):
        self.osr = osr
        self.sigma_pa = PRESSURE_RMS_PA[osr]
        self.sigma_c = TEMPERATURE_RMS_C[osr]
        self.weather = weather
        self._p_rng, self._t_rng = rng.spawn(2)
        self.height_fn = height_fn
        self.wash_fn = wash_fn
        self.pressure_period = 1.0 / pressure_hz
        self.temperature_period = 1.0 / temperature_hz
        self.site_asl_m = site_asl_m
        self.offset_pa = offset_pa
        self.quantum_pa = quantum_pa
        self.quantum_c = quantum_c
        self.wash_turbulence = wash_turbulence
        self._n_p = 0  # conversions generated so far
        self._n_t = 0
        self.last: Baro | None = None
        self._temperature = weather.temperature_c(0.0)

    @property
    def next_conversion_t(self) -> float:
        """Time of the next pressure conversion not yet generated."""
        return self._n_p * self.pressure_period

    def true_pressure_pa(self, t: float, height_m: float) -> float:
        asl = self.site_asl_m + height_m
        return float(pressure_at_asl_pa(asl, self.weather.sea_level_pa(t)))

    def __call__(self, t: float) -> Baro:
        return self.sample(t)

    def sample(self, t: float) -> Baro:
        """Generate every conversion due by ``t``; return the latest (its own timestamp)."""
        while self._n_t * self.temperature_period <= t + 1e-9:
            t_t = self._n_t * self.temperature_period
            temp = self.weather.temperature_c(t_t) + self.sigma_c * self._t_rng.standard_normal()
            self._temperature = _quantise(temp, self.quantum_c)
            self._n_t += 1
        if self.last is not None and self.next_conversion_t > t + 1e-9:
            return self.last
        height = self.height_fn()
        wash = self.wash_fn()
        while self.next_conversion_t <= t + 1e-9:
            t_p = self.next_conversion_t
            noise, turbulence = self._p_rng.standard_normal(2)
            p = (self.true_pressure_pa(t_p, height) + self.offset_pa + self.sigma_pa * noise
                 + wash * (1.0 + self.wash_turbulence * turbulence))
            p = _quantise(p, self.quantum_pa)
            self.last = Baro(t_p, p, self._temperature, float(altitude_asl_m(p)))
            self._n_p += 1
        assert self.last is not None
        return self.last


def _quantise(x: float, q: float) -> float:
    return float(round(x / q) * q) if q > 0.0 else float(x)


class ReferenceBarometer(Ms5611):
    """The base-station barometer: static on the floor, same weather as the flyer."""


class VehicleBarometer(Ms5611):
    """The vehicle's MS5611; ``reference`` is the base station in the same room (or None)."""

    reference: ReferenceBarometer | None = None


def make_barometers(
    options: BaroOptions,
    rng: np.random.Generator,
    height_fn: Callable[[], float],
    rotor_height_fn: Callable[[], float],
    thrust_ratio_fn: Callable[[], float],
) -> VehicleBarometer:
    """The vehicle barometer (with its ``reference``) sharing one :class:`Weather`.

    ``thrust_ratio_fn()`` is the rotor thrust over the weight; ``rotor_height_fn()`` the rotor
    plane's height above the floor.
    """
    weather_rng, vehicle_rng, ref_rng = rng.spawn(3)
    weather = Weather(options.weather, weather_rng)
    o = options

    def wash() -> float:
        ratio = thrust_ratio_fn()
        if ratio <= 0.0 or o.wash_pa <= 0.0:
            return 0.0
        return o.wash_pa * ratio * math.exp(-max(0.0, rotor_height_fn()) / o.wash_height_m)

    common = dict(pressure_hz=o.pressure_hz, temperature_hz=o.temperature_hz,
                  site_asl_m=o.site_asl_m, quantum_pa=o.quantum_pa, quantum_c=o.quantum_c)
    baro = VehicleBarometer(o.osr, weather, vehicle_rng, height_fn, wash,
                            offset_pa=o.offset_pa, wash_turbulence=o.wash_turbulence, **common)
    r = o.reference
    if r.enabled:
        h = float(r.height_m)
        baro.reference = ReferenceBarometer(r.osr, weather, ref_rng, lambda: h,
                                            offset_pa=r.offset_pa, **common)
    return baro
