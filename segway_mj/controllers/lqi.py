r"""LQR with integral action on position (LQI): the Segway returns to where it started.

The plant is augmented with $\xi_{k+1} = \xi_k + h\,\theta_{w,k}$ (the integral of the wheel
angle, so of the position $x = r\theta_w$), and the LQR of the augmented plant gives
$\tau_k = -K s_k - k_i \xi_k$ (Franklin, Powell & Workman, *Digital Control of Dynamic
Systems*, 3rd ed., §8.5); with a reference, the wheel's errors from it stand for
$\theta_w$ and $\dot\theta_w$ in $s_k$ and in $\xi$. Designed, like the LQR, on MuJoCo's
linearization of the design plant over one control period.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from segway_mj.controllers.design import lqi_gain
from segway_mj.controllers.law import LawController
from segway_mj.controllers.tables import LQI_RANGES, LQIWeights  # noqa: F401


@njit(cache=True, nogil=True)
def lqi_step(t, s, mem, p, out):
    """τ = −K·s − k_i·ξ, then ξ += h·θw; ``p`` = (K (4), k_i, h), ``mem`` = (ξ,),
    ``out`` = (xi,)."""
    xi = mem[0]
    out[0] = xi
    tau = -(p[0] * s[0] + p[1] * s[1] + p[2] * s[2] + p[3] * s[3] + p[4] * xi)
    mem[0] = xi + p[5] * s[2]
    return tau


class LQI(LawController):
    """τ = −K·(θ, θ', θw, θw') − k_i·∫θw dt, designed for one control period."""

    step = lqi_step
    internal_names = ("xi",)
    tracks_reference = True

    def __init__(self, K: Any, control_period: float) -> None:
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.shape != (5,) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must hold 5 finite gains, got {K!r}")
        self.K, self.design_period = K, float(control_period)
        self.reset(control_period=control_period)

    @classmethod
    def design(
        cls, A: np.ndarray, B: np.ndarray, control_period: float, weights: LQIWeights | None = None
    ) -> LQI:
        w = weights or LQIWeights()
        return cls(lqi_gain(A, B, control_period, w.Q, w.r, w.q_int), control_period)

    def params(self, control_period: float) -> np.ndarray:
        if abs(control_period - self.design_period) > 1e-12 * self.design_period:
            raise ValueError(
                f"designed for a {self.design_period!r} s control period, run at "
                f"{control_period!r} s: design it for this period"
            )
        return np.array([*self.K, control_period])

    def memory0(self) -> np.ndarray:
        return np.zeros(1)
