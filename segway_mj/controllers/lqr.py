r"""The LQR baseline: full-state feedback designed on the model linearized at upright.

State $s = (\theta, \dot\theta, \theta_w, \dot\theta_w)$, discrete-time plant
$s_{k+1} = A s_k + B \tau_k$ over one control period (torque held), cost
$\sum_k s_k^\top Q s_k + R \tau_k^2$ with $Q = \mathrm{diag}(q_\theta, q_{\dot\theta},
q_{\theta_w}, q_{\dot\theta_w})$; $\tau = -K s$ with $K = (R + B^\top P B)^{-1} B^\top P A$
and $P$ the solution of the discrete algebraic Riccati equation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit

from segway_mj.controllers.base import CompiledLaw
from segway_mj.errors import ParameterError

# Weights the Riccati solver handles on every plant of the validated ranges' bulk; their
# ratio is what shapes the design, so nine decades of R and eight of Q are plenty.
LQR_RANGES: dict[str, tuple[float, float]] = {
    "q_theta": (0.0, 1e8),
    "q_theta_dot": (0.0, 1e8),
    "q_wheel": (0.0, 1e8),
    "q_wheel_rate": (0.0, 1e8),
    "r": (1e-12, 1e6),
}


@dataclass(frozen=True)
class LQRWeights:
    r"""Weights of the LQR cost (the paper's ref. [22] gives none; these are the project's).

    Bryson's rule for 0.1 rad of tilt, 1 rad/s of tilt rate, 4 rad of wheel angle (~1 m),
    4 rad/s of wheel rate (~1 m/s) and 100 N·m of torque.

    q_theta : weight on θ², 1/rad².             q_theta_dot : on θ'², s²/rad².
    q_wheel : on θw², 1/rad².                   q_wheel_rate : on θw'², s²/rad².
    r : on τ², 1/(N·m)².

    The other quadratic-cost designs (LQI, H∞, MPC) extend it with their own keys.
    """

    q_theta: float = 100.0
    q_theta_dot: float = 1.0
    q_wheel: float = 1.0 / 16.0
    q_wheel_rate: float = 1.0 / 16.0
    r: float = 1e-4

    def __post_init__(self) -> None:
        for f in fields(LQRWeights):  # a design that extends these checks its own keys
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f.name, f"must be a finite number >= 0, got {v!r}")
            if v < 0:
                raise ParameterError(f.name, f"must be a finite number >= 0, got {v!r}")
            if f.name == "r" and not v > 0:
                raise ParameterError("r", f"must be > 0, got {v!r}")
            low, high = LQR_RANGES[f.name]
            if not low <= v <= high:
                raise ParameterError(f.name, f"must be in [{low:g}, {high:g}], got {v!r}")

    @property
    def Q(self) -> np.ndarray:
        return np.diag([self.q_theta, self.q_theta_dot, self.q_wheel, self.q_wheel_rate])


def dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain ``K`` (shape (m, n)) and Riccati solution ``P`` (n, n)."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


@njit(cache=True, nogil=True)
def lqr_step(t, s, mem, p, out):
    """τ = −K·s with K = ``p`` (the :class:`~segway_mj.controllers.base.CompiledLaw` form)."""
    return -(p[0] * s[0] + p[1] * s[1] + p[2] * s[2] + p[3] * s[3])


class LQR:
    """τ = −K·(θ, θ', θw − θw_r, θw' − θw'_r); on floats (and on numpy arrays of a batch
    alike). The reference (θw_r, θw'_r) is the scenario's ``[reference]``, (0, 0) without."""

    def __init__(self, K: np.ndarray) -> None:
        """``K``: the 4 gains, shape (4,) or (1, 4)."""
        K = np.asarray(K, dtype=float).reshape(-1)
        if K.shape != (4,) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must hold 4 finite gains, got {K!r}")
        self.K = K
        self._k = [float(k) for k in K]

    def compiled(self) -> CompiledLaw:
        return CompiledLaw(step=lqr_step, params=self.K.copy(), tracks_reference=True)

    @classmethod
    def design(cls, A: np.ndarray, B: np.ndarray, weights: LQRWeights | None = None) -> LQR:
        w = weights or LQRWeights()
        K, _ = dlqr(A, B, w.Q, np.array([[w.r]]))
        return cls(K)

    def reset(self, *, control_period: float) -> None:
        """Stateless: the gain was designed for the control period already."""

    def __call__(
        self,
        t: Any,
        theta: Any,
        theta_dot: Any,
        wheel_angle: Any,
        wheel_rate: Any,
        *,
        reference: tuple[float, float] = (0.0, 0.0),
    ) -> Any:
        k0, k1, k2, k3 = self._k
        # The wheel's errors from the reference, as the compiled step is given them.
        wheel_angle, wheel_rate = wheel_angle - reference[0], wheel_rate - reference[1]
        return -(k0 * theta + k1 * theta_dot + k2 * wheel_angle + k3 * wheel_rate)
