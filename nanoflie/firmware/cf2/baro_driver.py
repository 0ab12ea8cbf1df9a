"""The barometer side of the CF2.1's sensor driver (``sensors_bmi088_bmp3xx.c``).

The sensor task runs on every 1 kHz IMU interrupt and reads the BMP3xx on every
``SENSORS_READ_RATE_HZ / SENSORS_READ_BARO_HZ`` = 20th one (50 Hz, the chip's configured
output data rate ``BMP3_ODR_50_HZ``). Each reading is scaled by ``sensorsScaleBaro``:
pressure from Pa to mbar, and an altitude from a fixed reference of 1015.7 mbar at 25 degC,

    asl = ((1015.7 / p_mbar) ** 0.1902630958 - 1) * (25 + 273.15) / 0.0065,

in float32, then queued to the estimator (``MeasurementTypeBarometer``) and kept in
``sensorData.baro`` (the ``baro`` log group). The complementary estimator's altitude filter
uses it; the Kalman estimator drops it (``KALMAN_USE_BARO_UPDATE`` is off in the default
build). The altitude is above that fixed reference, not above the floor: at 1013.25 mbar it
reads about 21 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nanoflie.firmware.cf2.filters import F

SENSORS_READ_RATE_HZ = 1000
SENSORS_READ_BARO_HZ = 50
SENSORS_DELAY_BARO = SENSORS_READ_RATE_HZ // SENSORS_READ_BARO_HZ  # IMU samples per read

_REF_MBAR = F(1015.7)
_EXPONENT = F(0.1902630958)
_KELVIN = F(25.0) + F(273.15)
_LAPSE = F(0.0065)
_PA_TO_MBAR = F(0.01)
_ONE = F(1.0)


@dataclass(frozen=True, slots=True)
class BaroReading:
    """``baro_t``: what the driver hands the estimator (float32 values as Python floats)."""

    asl_m: float
    pressure_mbar: float
    temperature_c: float


def scale_baro(pressure_pa: float, temperature_c: float) -> BaroReading:
    """``sensorsScaleBaro`` on a compensated reading (pressure in Pa, temperature in degC)."""
    mbar = F(pressure_pa) * _PA_TO_MBAR
    ratio = _REF_MBAR / mbar
    power = F(math.pow(float(ratio), float(_EXPONENT)))  # powf, rounded once
    asl = ((power - _ONE) * _KELVIN) / _LAPSE
    return BaroReading(float(asl), float(mbar), float(F(temperature_c)))


def baro_read_due(stabilizer_step: int) -> bool:
    """Whether the sensor task reads the barometer on the 1 kHz step ``stabilizer_step``."""
    return stabilizer_step % SENSORS_DELAY_BARO == 0
