r"""Sliding-mode control of the tilt, with a boundary layer (Slotine & Li, *Applied
Nonlinear Control*, 1991, §7.1–7.2).

With Eq. 3's tilt and wheel rows, $\ddot\theta = f - b\,\tau$ and
$\ddot\theta_w = g_w + b_w\tau$, the sliding variable

.. math::

    \sigma = \dot\theta + \lambda\theta + c_x\theta_w + c_v\dot\theta_w

is driven to zero by the equivalent control plus a switching term,

.. math::

    \tau = \frac{\hat f + \lambda\dot\theta + c_x\dot\theta_w + c_v\hat g_w
            + k\,\operatorname{sat}(\sigma/\phi)}{\hat b - c_v\hat b_w},

so that $\dot\sigma = -k\,\mathrm{sat}(\sigma/\phi)$ on the design plant (hats: Eq. 3's
expressions for the *design* plant, the nominal one unless the scenario declares another).
On the true plant the model error enters $\dot\sigma$ and $k$ must exceed it for σ to
reach zero (the reaching condition). Inside the boundary layer $|\sigma| < \phi$ the
switching term is linear, so the torque does not chatter at the control rate. The wheel
terms make the Segway stop where it started: with $c_x = c_v = 0$ the law controls the
tilt alone, and the Segway rolls on after it recovers (1.8 m/s on Fig. 2).

Default gains: the surface from :func:`segway_mj.controllers.design.sliding_surface`
(sliding motion with poles at 3 rad/s, damping 0.9, and −0.8 1/s, on the nominal plant),
rounded to three digits; $k = 2$ rad/s², above the model error of the paper's lighter
rider (m = 40 kg, l = 0.75 m: $|f - \hat f| < 1.2$ rad/s² for |θ| ≤ 20°,
|θ'| ≤ 1 rad/s); $\phi = 0.2$ rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from segway_mj.controllers.law import LawController
from segway_mj.controllers.tables import SMC_RANGES, SMCGains  # noqa: F401
from segway_mj.dynamics import PlantParams


@njit(cache=True, nogil=True)
def smc_step(t, s, mem, p, out):
    """``p`` = (λ, c_x, c_v, k, φ, m11, m12, m22, Gb) of the design plant; no memory;
    ``out`` = (sigma, f_hat, b_hat)."""
    lam, c_x, c_v, k, phi = p[0], p[1], p[2], p[3], p[4]
    m11, m12, m22, gb = p[5], p[6], p[7], p[8]
    theta, theta_dot, wheel_rate = s[0], s[1], s[3]
    sn, c = math.sin(theta), math.cos(theta)
    det = m11 * m22 - m12 * m12 * c * c
    f = (m11 * gb * sn - m12 * m12 * theta_dot * theta_dot * sn * c) / det
    b = (m11 + m12 * c) / det
    g_w = (m12 * m22 * theta_dot * theta_dot * sn - m12 * gb * sn * c) / det
    b_w = (m22 + m12 * c) / det
    sigma = theta_dot + lam * theta + c_x * s[2] + c_v * wheel_rate
    ratio = sigma / phi
    sat = -1.0 if ratio < -1.0 else 1.0 if ratio > 1.0 else ratio
    out[0], out[1], out[2] = sigma, f, b
    return (f + lam * theta_dot + c_x * wheel_rate + c_v * g_w + k * sat) / (b - c_v * b_w)


class SMC(LawController):
    """The sliding-mode law of the module docstring, on a declared design plant."""

    step = smc_step
    internal_names = ("sigma", "f_hat", "b_hat")

    def __init__(
        self, gains: SMCGains | None = None, design: PlantParams | None = None, **overrides: float
    ) -> None:
        base = gains or SMCGains()
        self.gains = SMCGains(**{**base.__dict__, **overrides})
        self.design_plant = design or PlantParams()
        self.reset(control_period=0.001)

    def params(self, control_period: float) -> np.ndarray:
        g, d = self.gains, self.design_plant
        return np.array([g.lam, g.c_x, g.c_v, g.k, g.phi, d.m11, d.m12, d.m22, d.Gb])
