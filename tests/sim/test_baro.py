"""MS5611 barometer model: noise per OSR, hypsometric altitude, weather, reference, rotor wash."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nanoflie.sim.sensors.baro import (
    PRESSURE_RMS_PA,
    TEMPERATURE_RMS_C,
    Ms5611,
    Weather,
    altitude_asl_m,
    compensated_agl_m,
    make_barometers,
    pressure_at_asl_pa,
)
from nanoflie.sim.sensors.options import CONVERSION_S, BaroOptions, WeatherOptions

pytestmark = pytest.mark.unit

CALM = WeatherOptions(drift_min_pa_min=0.0, drift_max_pa_min=0.0, steps_per_min=0.0,
                      temperature_drift_c_min=0.0)


def _samples(baro: Ms5611, t_end: float) -> list:
    out = []
    t = 0.0
    while t <= t_end:
        s = baro(t)
        if not out or s.t != out[-1].t:
            out.append(s)
        t += baro.pressure_period
    return out


@pytest.mark.parametrize("osr", sorted(PRESSURE_RMS_PA))
def test_pressure_and_temperature_std_match_the_datasheet_per_osr(osr: int) -> None:
    weather = Weather(CALM, np.random.default_rng(1))
    baro = Ms5611(osr, weather, np.random.default_rng(osr), lambda: 1.0, quantum_pa=0.0,
                  quantum_c=0.0, pressure_hz=90.0, temperature_hz=90.0)
    s = _samples(baro, 60.0)
    p = np.array([x.pressure_pa for x in s])
    temp = np.array([x.temperature_c for x in s])
    assert len(p) == pytest.approx(60 * 90 + 1, abs=1)
    # 5400 samples: the std of the std is about 1 %
    assert np.std(p) == pytest.approx(PRESSURE_RMS_PA[osr], rel=0.05)
    assert np.mean(p) == pytest.approx(float(pressure_at_asl_pa(1.0)), abs=0.2)
    assert np.std(temp) == pytest.approx(TEMPERATURE_RMS_C[osr], rel=0.05)


def test_quantisation_to_one_pascal_adds_its_variance() -> None:
    weather = Weather(CALM, np.random.default_rng(1))
    baro = Ms5611(4096, weather, np.random.default_rng(2), lambda: 0.3, quantum_pa=1.0)
    p = np.array([x.pressure_pa for x in _samples(baro, 60.0)])
    assert np.all(p == np.round(p))
    assert np.std(p) == pytest.approx(np.hypot(1.2, 1.0 / np.sqrt(12.0)), rel=0.05)


def test_hypsometric_altitude_round_trips_and_matches_eq_6_8() -> None:
    h = np.linspace(-100.0, 3000.0, 57)
    assert np.allclose(altitude_asl_m(pressure_at_asl_pa(h)), h, atol=1e-7)
    assert float(pressure_at_asl_pa(0.0)) == pytest.approx(101325.0)
    # eq. 6.8 written in mmHg: 44330.76923 * (1 - (p / 760) ** 0.190263)
    p_pa = 95000.0
    p_mmhg = p_pa / 133.322368
    assert float(altitude_asl_m(p_pa)) == pytest.approx(
        44330.76923 * (1 - (p_mmhg / 760.0) ** 0.190263), rel=1e-6)
    # docs/facts.md "Barometer": about 12 Pa per metre near sea level
    assert float(pressure_at_asl_pa(0.0) - pressure_at_asl_pa(1.0)) == pytest.approx(12.0, abs=0.3)


def test_weather_drift_and_steps_are_within_the_configured_ranges() -> None:
    opts = WeatherOptions(steps_per_min=2.0, drift_segment_s=60.0)
    w = Weather(opts, np.random.default_rng(5))
    t = np.arange(0.0, 1800.0, 0.5)
    p = np.array([w.sea_level_pa(x) for x in t])
    assert len(w.steps) >= 30  # about 60 expected in 30 min
    step_sum = np.zeros_like(t)
    for t_k, dp in w.steps:
        assert 5.0 <= abs(dp) <= 25.0
        step_sum += dp * np.clip((t - t_k) / opts.step_rise_s, 0.0, 1.0)
    drift = p - opts.sea_level_pa - step_sum
    rate = np.abs(np.diff(drift)) / 0.5 * 60.0  # Pa/min
    assert rate.min() >= 0.5 - 1e-6 and rate.max() <= 1.7 + 1e-6
    # the process is a function of time, not of the order of queries
    w2 = Weather(opts, np.random.default_rng(5))
    assert w2.sea_level_pa(1000.0) == pytest.approx(p[2000], abs=1e-9)
    assert w2.sea_level_pa(3.0) == pytest.approx(p[6], abs=1e-9)


def test_reference_barometer_removes_the_weather_drift() -> None:
    weather = dataclasses.replace(BaroOptions().weather, drift_min_pa_min=1.5,
                                  drift_max_pa_min=1.7, steps_per_min=0.5)
    opts = BaroOptions(weather=weather)
    z = 1.2
    baro = make_barometers(opts, np.random.default_rng(11), lambda: z, lambda: z, lambda: 1.0)
    ref = baro.reference
    assert ref is not None
    raw, comp = [], []
    for t in np.arange(0.0, 600.0, 1.0 / 90.0):
        s, r = baro(t), ref(t)
        raw.append(s.asl_m)
        comp.append(compensated_agl_m(s, r))
    raw_1s = np.array(raw[: len(raw) // 90 * 90]).reshape(-1, 90).mean(axis=1)
    comp_1s = np.array(comp[: len(comp) // 90 * 90]).reshape(-1, 90).mean(axis=1)
    expected = z - opts.reference.height_m
    raw_err = np.abs(raw_1s - z)
    comp_err = np.abs(comp_1s - expected)
    assert raw_err.max() > 0.8  # 10 min at 1.5+ Pa/min plus steps: over a metre of drift
    assert comp_err.max() < 0.15  # noise of two 1-s means plus 1 Pa quantisation


def test_rotor_wash_dips_the_altitude_near_the_floor_only() -> None:
    opts = BaroOptions(weather=CALM, wash_turbulence=0.0)
    state = {"h": 0.02, "thrust": 0.0}
    baro = make_barometers(opts, np.random.default_rng(3), lambda: state["h"],
                           lambda: state["h"], lambda: state["thrust"])

    def mean_alt(t0: float) -> float:
        return float(np.mean([baro(t).asl_m for t in t0 + np.arange(0, 2.0, 1 / 90)]))

    idle = mean_alt(0.0)
    state["thrust"] = 0.95  # spin-up on the floor
    spin = mean_alt(2.0)
    expected_dip = opts.wash_pa * 0.95 * np.exp(-0.02 / opts.wash_height_m) / 12.0
    assert idle - spin == pytest.approx(expected_dip, rel=0.15)
    assert idle - spin > 0.5
    state["h"] = 1.02  # airborne: the wash no longer reaches the sensor's pressure
    high = mean_alt(4.0)
    assert high - idle == pytest.approx(1.0, abs=0.1)


def test_conversion_budget_is_checked() -> None:
    assert (90 + 10) * CONVERSION_S[4096] < 1.0
    with pytest.raises(ValueError, match="do not fit"):
        BaroOptions(pressure_hz=200.0, temperature_hz=100.0)
