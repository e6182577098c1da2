r"""A scripted position or speed reference: a sum of profiles, evaluated in the compiled loop.

A reference of kind ``position`` is $x_r(t) = \sum_i f_i(t)$ (m, absolute: without a
reference the laws hold $x = 0$) with $v_r = \sum_i f_i'(t)$; one of kind ``speed`` is
$v_r(t) = \sum_i f_i(t)$ (m/s) with $x_r = \sum_i \int_0^t f_i$, the position a law with a
position state needs. Each profile $f_i$ and its derivative and integral are closed forms:

- ``step`` (value $a$ at $t_0$): $f = a\,[t \ge t_0]$, $f' = 0$, $\int f = a\max(0, t - t_0)$;
- ``ramp`` (rate $c$ from $t_0$ to $t_1$): $f = c\,\operatorname{clip}(t - t_0, 0, t_1 - t_0)$;
- ``min_jerk`` (value $a$ from $t_0$ over $D$; Flash & Hogan, *J. Neurosci.* 5(7), 1985):
  $f = a(10s^3 - 15s^4 + 6s^5)$, $s = \operatorname{clip}((t - t_0)/D, 0, 1)$: zero speed
  and acceleration at both ends.

The laws see it in wheel coordinates, $(\theta_{w,r}, \dot\theta_{w,r}) = (x_r, v_r)/r$.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from segway_mj.controllers.tables import KINDS, MAX_SEGMENTS, PROFILES, Reference, Segment  # noqa: F401

STEP, RAMP, MIN_JERK = 1, 2, 3
SIGNALS = ("x_ref", "v_ref")
UNITS = ("m", "m/s")
# The region: kind (1 position, 2 speed), wheel radius, segment count, then per segment
# (profile, a, t0, t1) with a the value or rate and t1 the end time.
KIND, RADIUS, N_SEGMENTS, SEGMENTS = 0, 1, 2, 3
SEGMENT_WIDTH = 4


def region(ref: Reference, wheel_radius: float) -> np.ndarray:
    """The compiled stage's region for ``ref`` (the layout of the module's constants)."""
    out = np.zeros(SEGMENTS + SEGMENT_WIDTH * len(ref.segments))
    out[KIND], out[RADIUS], out[N_SEGMENTS] = (
        KINDS.index(ref.kind) + 1,
        wheel_radius,
        len(ref.segments),
    )
    for i, s in enumerate(ref.segments):
        code = PROFILES.index(s.profile) + 1
        a = s.rate if code == RAMP else s.value
        at = SEGMENTS + SEGMENT_WIDTH * i
        out[at : at + SEGMENT_WIDTH] = (code, a, s.start, s.end)
    return out


@njit(cache=True, nogil=True)
def _profile(code: float, a: float, t0: float, t1: float, t: float) -> tuple[float, float, float]:
    """(f, f', ∫₀ᵗ f) of one profile at ``t``."""
    if code == STEP:
        if t < t0:
            return 0.0, 0.0, 0.0
        return a, 0.0, a * (t - t0)
    if code == RAMP:
        if t < t0:
            return 0.0, 0.0, 0.0
        d = t1 - t0
        if t < t1:
            u = t - t0
            return a * u, a, 0.5 * a * u * u
        return a * d, 0.0, 0.5 * a * d * d + a * d * (t - t1)
    d = t1 - t0  # MIN_JERK
    if t <= t0:
        return 0.0, 0.0, 0.0
    if t >= t1:
        return a, 0.0, 0.5 * a * d + a * (t - t1)
    s = (t - t0) / d
    s2 = s * s
    s3 = s2 * s
    f = a * s3 * (10.0 - 15.0 * s + 6.0 * s2)
    df = a / d * 30.0 * s2 * (1.0 - 2.0 * s + s2)
    big_f = a * d * s3 * s * (2.5 - 3.0 * s + s2)
    return f, df, big_f


@njit(cache=True, nogil=True)
def reference_at(p: np.ndarray, t: float) -> tuple[float, float]:
    """(x_r m, v_r m/s) at ``t`` s of the reference laid out in ``p`` (:func:`region`)."""
    x, v = 0.0, 0.0
    speed = p[KIND] == 2.0
    for i in range(int(p[N_SEGMENTS])):
        at = SEGMENTS + SEGMENT_WIDTH * i
        f, df, big_f = _profile(p[at], p[at + 1], p[at + 2], p[at + 3], t)
        if speed:
            v += f
            x += big_f
        else:
            x += f
            v += df
    return x, v


def wheel_reference(p: np.ndarray, t: float) -> tuple[float, float]:
    """(θw_r rad, θw'_r rad/s) at ``t``: what a law's outer loop is given (zeros if empty)."""
    if len(p) == 0:
        return 0.0, 0.0
    x, v = reference_at(p, t)
    r = p[RADIUS]
    return x / r, v / r
