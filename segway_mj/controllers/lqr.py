r"""The LQR baseline: full-state feedback designed on the model linearized at upright.

State $s = (\theta, \dot\theta, \theta_w, \dot\theta_w)$, discrete-time plant
$s_{k+1} = A s_k + B \tau_k$ over one control period (torque held), cost
$\sum_k s_k^\top Q s_k + R \tau_k^2$ with $Q = \mathrm{diag}(q_\theta, q_{\dot\theta},
q_{\theta_w}, q_{\dot\theta_w})$; $\tau = -K s$ with $K = (R + B^\top P B)^{-1} B^\top P A$
and $P$ the solution of the discrete algebraic Riccati equation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from segway_mj.controllers.base import CompiledLaw
from segway_mj.controllers.tables import LQR_RANGES, LQRWeights  # noqa: F401


def dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain ``K`` (shape (m, n)) and Riccati solution ``P`` (n, n)."""
    import scipy.linalg  # here: a run of another law does not pay for importing SciPy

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
