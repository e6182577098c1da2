r"""Model-reference adaptive control (MRAC): an LQR baseline whose gains adapt so the Segway
follows a reference model despite a plant that differs from the design.

Continuous-time design on Eq. 1 linearized at upright for the design plant,
$\dot s = A s + B\tau$ (Lavretsky & Wise, *Robust and Adaptive Control*, 2013, §9.3:
state-feedback MRAC; §11.2: σ-modification):

.. math::

    \tau = \hat K^\top s, \qquad
    \dot{\hat K} = -\Gamma\, s\, (e^\top P B) - \sigma_m(\hat K - \hat K_0), \qquad
    e = s - s_m, \qquad \dot s_m = A_m s_m,

with $\hat K_0 = -K$ the continuous LQR gain (the LQR's weights), $A_m = A - BK$ the
reference model (the LQR's closed loop on the design plant), and $P$ the solution of
$A_m^\top P + P A_m = -I$. On the design plant $e$ stays 0 and the law is the LQR; on
another (a lighter rider, a heavier one) the tracking error adapts the gains. The
σ-modification pulls $\hat K$ back toward $\hat K_0$, so it stays bounded under
disturbances and unmodelled dynamics. The reference model starts at the run's first
state and is advanced exactly ($e^{A_m h}$) once per control period; $\hat K$ by forward
Euler.

Defaults: Γ = 10⁴ and σ_m = 0.1 1/s, chosen once over Γ ∈ {0, 10², 10⁴, 10⁶} on the
paper scenarios: at 10⁴ the wheel gains move by about 10 % within the first second on the
paper's lighter rider and the tilt settles sooner than the LQR's (1.60 s vs 1.71 s); at
10⁶ the adaptation destabilizes the loop (the torque diverges on Fig. 2 at 0.07 s).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numba import njit

from segway_mj.controllers.law import LawController
from segway_mj.controllers.lqr import LQRWeights
from segway_mj.controllers.tables import MRAC_RANGES, MRACGains  # noqa: F401
from segway_mj.dynamics import PlantParams, linearized_upright

# Parameter layout: K0 (4), Φ = e^{A_m h} (16), PB (4), Γ, σ, h
_K0, _PHI, _PB, _GAMMA, _SIGMA, _H = 0, 4, 20, 24, 25, 26
# Memory layout: K̂ (4), s_m (4), started flag
_KHAT, _SM, _STARTED = 0, 4, 8


@njit(cache=True, nogil=True)
def mrac_step(t, s, mem, p, out):
    """``out`` = (e_theta, k_theta, k_theta_dot, k_wheel, k_wheel_rate, theta_model)."""
    if mem[_STARTED] == 0.0:
        for i in range(4):
            mem[_SM + i] = s[i]
        mem[_STARTED] = 1.0
    tau = 0.0
    epb = 0.0
    for i in range(4):
        tau += mem[_KHAT + i] * s[i]
        epb += (s[i] - mem[_SM + i]) * p[_PB + i]
    gamma, sigma, h = p[_GAMMA], p[_SIGMA], p[_H]
    out[0] = s[0] - mem[_SM]
    for i in range(4):
        out[1 + i] = mem[_KHAT + i]
    out[5] = mem[_SM]
    for i in range(4):
        k = mem[_KHAT + i]
        mem[_KHAT + i] = k + h * (-gamma * s[i] * epb - sigma * (k - p[_K0 + i]))
    sm0, sm1, sm2, sm3 = mem[_SM], mem[_SM + 1], mem[_SM + 2], mem[_SM + 3]
    for i in range(4):
        row = _PHI + 4 * i
        mem[_SM + i] = p[row] * sm0 + p[row + 1] * sm1 + p[row + 2] * sm2 + p[row + 3] * sm3
    return tau


class MRAC(LawController):
    """The adaptive law of the module docstring, designed on a declared design plant."""

    step = mrac_step
    internal_names = (
        "e_theta",
        "k_theta",
        "k_theta_dot",
        "k_wheel",
        "k_wheel_rate",
        "theta_model",
    )

    def __init__(
        self,
        gains: MRACGains | None = None,
        design: PlantParams | None = None,
        weights: LQRWeights | None = None,
        **overrides: float,
    ) -> None:
        base = gains or MRACGains()
        self.gains = MRACGains(**{**base.__dict__, **overrides})
        self.design_plant = design or PlantParams()
        w = weights or LQRWeights()
        A, B = linearized_upright(self.design_plant)
        R = np.array([[w.r]])
        P_lqr = scipy.linalg.solve_continuous_are(A, B, w.Q, R)
        self.K = np.linalg.solve(R, B.T @ P_lqr).reshape(-1)  # τ = −K s
        self.A_m = A - B @ self.K[None, :]
        self.P = scipy.linalg.solve_continuous_lyapunov(self.A_m.T, -np.eye(4))
        self.PB = (self.P @ B).reshape(-1)
        self.reset(control_period=0.001)

    def params(self, control_period: float) -> np.ndarray:
        phi = scipy.linalg.expm(self.A_m * control_period)
        g = self.gains
        return np.array([*(-self.K), *phi.reshape(-1), *self.PB, g.gamma, g.sigma, control_period])

    def memory0(self) -> np.ndarray:
        mem = np.zeros(9)
        mem[_KHAT : _KHAT + 4] = -self.K
        return mem
