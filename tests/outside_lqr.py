"""Another project's LQR, written as an outside law (``outside_lqr:LQR``): it imports nothing of
segway-mj and designs its gain from the design plant it is handed at ``reset``, with SciPy's
``solve_discrete_are``, on the built-in LQR's weights (Bryson's rule)."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are


class LQR:
    """τ = −K·(θ, θ', θw − θw_r, θw' − θw'_r), K designed on ``plant.linearization()``."""

    def __init__(
        self,
        q_theta: float = 100.0,
        q_theta_dot: float = 1.0,
        q_wheel: float = 1.0 / 16.0,
        q_wheel_rate: float = 1.0 / 16.0,
        r: float = 1e-4,
    ) -> None:
        self.Q = np.diag([q_theta, q_theta_dot, q_wheel, q_wheel_rate])
        self.R = np.array([[r]])
        self.k: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
        self.designed_on: Any = None

    def reset(self, *, control_period: float, plant: Any) -> None:
        A, B = plant.linearization()
        P = solve_discrete_are(A, B, self.Q, self.R)
        K = np.linalg.solve(self.R + B.T @ P @ B, B.T @ P @ A)
        self.k = tuple(float(x) for x in K.reshape(-1))
        self.designed_on = plant

    def __call__(
        self,
        t: float,
        theta: float,
        theta_dot: float,
        wheel_angle: float,
        wheel_rate: float,
        *,
        reference: tuple[float, float] = (0.0, 0.0),
    ) -> float:
        k0, k1, k2, k3 = self.k
        wheel_angle, wheel_rate = wheel_angle - reference[0], wheel_rate - reference[1]
        return -(k0 * theta + k1 * theta_dot + k2 * wheel_angle + k3 * wheel_rate)
