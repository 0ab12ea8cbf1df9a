"""The firmware's filters (``filter.c``) and the float32 scalar helpers the cf2 ports share.

The firmware computes in IEEE float32 (``FLT_EVAL_METHOD`` 0, no fused multiply-add), so
every port in this package keeps its state as :class:`numpy.float32` scalars and never mixes
a Python float into an expression: a float32 op float32 in numpy rounds exactly as the C
does. Transcendentals go through :mod:`math` in double and are rounded once to float32,
which is what a correctly rounded ``cosf``/``tanf`` gives (glibc's are within an ulp of
that); see docs/firmware.md for how close this comes to the C.
"""

from __future__ import annotations

import math

import numpy as np

F = np.float32

ZERO = F(0.0)
ONE = F(1.0)
TWO = F(2.0)
M_PI_F = F(3.14159265358979323846)
INT16_MAX_F = F(32767.0)


def f32(x: float) -> np.float32:
    """A C ``float`` from a Python number (round to nearest, as an assignment casts)."""
    return F(x)


def cosf(x: np.float32) -> np.float32:
    return F(math.cos(float(x)))


def sinf(x: np.float32) -> np.float32:
    return F(math.sin(float(x)))


def tanf(x: np.float32) -> np.float32:
    return F(math.tan(float(x)))


def atan2f(y: np.float32, x: np.float32) -> np.float32:
    return F(math.atan2(float(y), float(x)))


def asinf(x: np.float32) -> np.float32:
    v = float(x)
    return F(math.asin(v)) if -1.0 <= v <= 1.0 else F(math.nan)


def sqrtf(x: np.float32) -> np.float32:
    v = float(x)
    return F(math.sqrt(v)) if v >= 0.0 else F(math.nan)  # sqrt is correctly rounded


def cbrtf(x: np.float32) -> np.float32:
    return F(math.cbrt(float(x)))


def fmaxf(a: np.float32, b: np.float32) -> np.float32:
    """C ``fmaxf``: a NaN argument yields the other one."""
    if a != a:
        return b
    if b != b:
        return a
    return a if a >= b else b


def fminf(a: np.float32, b: np.float32) -> np.float32:
    if a != a:
        return b
    if b != b:
        return a
    return a if a <= b else b


def constrain(value: np.float32, lo: np.float32, hi: np.float32) -> np.float32:
    """``num.c`` ``constrain``: ``fminf(hi, fmaxf(lo, value))`` (a NaN value becomes lo)."""
    return fminf(hi, fmaxf(lo, value))


def isfinite(x: np.float32) -> bool:
    return math.isfinite(float(x))


class Lpf2p:
    """``lpf2pData``: the second-order Butterworth low-pass (biquad, bilinear transform).

    :meth:`init` is ``lpf2pInit`` (which leaves the filter untouched for a cutoff <= 0, as
    the C does), :meth:`apply` is ``lpf2pApply``, :meth:`reset` ``lpf2pReset``.
    """

    __slots__ = ("a1", "a2", "b0", "b1", "b2", "delay_element_1", "delay_element_2")

    def __init__(self) -> None:
        # a zero-initialised struct, as a static one in the firmware
        self.a1 = self.a2 = self.b0 = self.b1 = self.b2 = ZERO
        self.delay_element_1 = self.delay_element_2 = ZERO

    def init(self, sample_freq: float, cutoff_freq: float) -> None:
        cutoff = F(cutoff_freq)
        if cutoff <= ZERO:
            return
        self.set_cutoff_freq(sample_freq, cutoff)

    def set_cutoff_freq(self, sample_freq: float, cutoff_freq: float) -> None:
        fr = F(sample_freq) / F(cutoff_freq)
        ohm = tanf(M_PI_F / fr)
        cos45 = cosf(M_PI_F / F(4.0))
        c = ONE + TWO * cos45 * ohm + ohm * ohm
        self.b0 = ohm * ohm / c
        self.b1 = TWO * self.b0
        self.b2 = self.b0
        self.a1 = TWO * (ohm * ohm - ONE) / c
        self.a2 = (ONE - TWO * cos45 * ohm + ohm * ohm) / c
        self.delay_element_1 = ZERO
        self.delay_element_2 = ZERO

    def apply(self, sample: np.float32) -> np.float32:
        d0 = sample - self.delay_element_1 * self.a1 - self.delay_element_2 * self.a2
        if not isfinite(d0):
            d0 = sample  # the C keeps a bad value from propagating
        out = d0 * self.b0 + self.delay_element_1 * self.b1 + self.delay_element_2 * self.b2
        self.delay_element_2 = self.delay_element_1
        self.delay_element_1 = d0
        return out

    def reset(self, sample: np.float32) -> np.float32:
        dval = sample / (self.b0 + self.b1 + self.b2)
        self.delay_element_1 = dval
        self.delay_element_2 = dval
        return self.apply(sample)
