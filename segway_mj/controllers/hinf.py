r"""H∞ state feedback: the robust design against a pitch-torque disturbance.

$\tau = -K s$ minimizes the worst case of
$\sum_k (s_k^\top Q s_k + r\tau_k^2) - \gamma^2\sum_k w_k^2$ over disturbances $w$ entering
as a pitch torque on the body (the paper's disturbance, Figs. 6–7): the discrete-time game
Riccati equation (Başar & Bernhard, *H∞-Optimal Control and Related Minimax Design
Problems*, 2nd ed., Ch. 3), solved by :func:`segway_mj.controllers.design.hinf_gain`.
Designed on MuJoCo's linearization of the design plant over one control period, with the
disturbance's input from Eq. 1 (zero-order hold).

Defaults: the LQR's weights (Bryson's rule, :class:`~segway_mj.controllers.lqr.LQRWeights`)
and γ = 2γ* (γ* the smallest level achievable, by bisection): closer to γ* the gain grows
without bound, at γ → ∞ the design is the LQR.
"""

from __future__ import annotations

import numpy as np

from segway_mj.controllers.design import hinf_gain
from segway_mj.controllers.law import LawController
from segway_mj.controllers.lqr import lqr_step
from segway_mj.controllers.tables import HINF_RANGES, HInfWeights  # noqa: F401


class HInf(LawController):
    """τ = −K·(θ, θ', θw, θw') with the H∞ gain of the module docstring (no outer loop: a
    reference is ignored)."""

    step = lqr_step

    def __init__(self, K: np.ndarray, gamma: float = float("nan"), gamma_min: float = float("nan")):
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.shape != (4,) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must hold 4 finite gains, got {K!r}")
        self.K, self.gamma, self.gamma_min = K, gamma, gamma_min
        self.reset(control_period=0.001)

    @classmethod
    def design(
        cls,
        A: np.ndarray,
        B: np.ndarray,
        B1: np.ndarray,
        weights: HInfWeights | None = None,
    ) -> HInf:
        """``B1``: how the disturbance enters over one period
        (:func:`segway_mj.controllers.design.pitch_disturbance_input`)."""
        w = weights or HInfWeights()
        K, gamma, gamma_min = hinf_gain(A, B, B1, w.Q, w.r, w.gamma_factor)
        return cls(K, gamma, gamma_min)

    def params(self, control_period: float) -> np.ndarray:
        return self.K.copy()
