r"""PID cascade: a PD (optionally PID) tilt loop inside a PI loop on wheel speed.

The outer loop commands the tilt reference from the wheel's speed and angle (a PI on
speed: its integral is the angle, so the Segway stops where it started),

.. math::

    \theta_r = \operatorname{clip}\big(-(k_v(\dot\theta_w - \dot\theta_{w,r})
        + k_x(\theta_w - \theta_{w,r})),\ \pm\theta_{r,\max}\big),

with $(\theta_{w,r}, \dot\theta_{w,r})$ the scenario's reference in wheel coordinates
(:mod:`segway_mj.controllers.reference`; zero without one: the law's input ``s[2:4]`` is
the wheel's error from it), and the inner loop drives the tilt to it,
$\tau = k_p(\theta - \theta_r) + k_i\!\int(\theta - \theta_r)\,dt + k_d\dot\theta$
(the integral by forward Euler once per control period). Leaning toward $-x$ is what
accelerates the Segway toward $-x$, hence the outer loop's sign.

Default gains: pole placement on Eq. 1 linearized at upright, nominal plant
(:func:`segway_mj.controllers.design.cascade_gains`): the tilt pair at 6 rad/s with damping
0.8, the wheel pair at 1.5 rad/s with damping 0.9, rounded to three digits; $k_i = 0$
(a tilt integrator fights the outer loop); $\theta_{r,\max}$ = 10°.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from segway_mj.controllers.law import LawController
from segway_mj.controllers.tables import PID_RANGES, PIDGains  # noqa: F401


@njit(cache=True, nogil=True)
def pid_step(t, s, mem, p, out):
    """``p`` = (kp, ki, kd, kv, kx, θr_max rad, h); ``mem`` = (∫(θ − θr),);
    ``out`` = (theta_ref, error, integral)."""
    kp, ki, kd, kv, kx, ref_max, h = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    ref = -(kv * s[3] + kx * s[2])
    ref = -ref_max if ref < -ref_max else ref_max if ref > ref_max else ref
    e = s[0] - ref
    integral = mem[0]
    out[0], out[1], out[2] = ref, e, integral
    mem[0] = integral + h * e
    return kp * e + ki * integral + kd * s[1]


class PID(LawController):
    """The cascade of the module docstring."""

    step = pid_step
    internal_names = ("theta_ref", "error", "integral")
    tracks_reference = True

    def __init__(self, gains: PIDGains | None = None, **overrides: float) -> None:
        base = gains or PIDGains()
        self.gains = PIDGains(**{**base.__dict__, **overrides})
        self.reset(control_period=0.001)

    def params(self, control_period: float) -> np.ndarray:
        g = self.gains
        ref_max = math.radians(g.theta_ref_max_deg)
        return np.array([g.kp, g.ki, g.kd, g.kv, g.kx, ref_max, control_period])

    def memory0(self) -> np.ndarray:
        return np.zeros(1)
