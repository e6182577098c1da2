"""The paper's plant (Eq. 1 and its reduced form Eq. 3) in closed form, free of MuJoCo."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from segway_mj.errors import ParameterError

# The physical range of each parameter: wide enough for any Segway-class study (a toy to a
# vehicle, the Moon to Jupiter), narrow enough that MuJoCo and the LQR design stay
# well-posed (tests/test_scenario.py runs every extreme). Outside it a value is a typo.
PLANT_RANGES: dict[str, tuple[float, float, str]] = {
    "m": (1e-3, 1e4, "kg"),
    "M": (1e-3, 1e4, "kg"),
    "l": (1e-3, 1e2, "m"),
    "r": (1e-3, 1e2, "m"),
    "Iw": (1e-6, 1e5, "kg·m²"),
    "Ib": (1e-6, 1e5, "kg·m²"),
    "g": (1e-2, 1e2, "m/s²"),
    "tau_max": (1e-3, 1e9, "N·m"),  # or inf: unlimited
}


@dataclass(frozen=True)
class PlantParams:
    r"""Physical parameters of the planar Segway (README, "The plant"), SI units.

    The nominal values are the project's substitute set: the paper cites
    Younis & Abdelati (2009), whose values are not publicly available.

    Attributes
    ----------
    m : body + rider mass, kg.
    M : mass of the wheels (both together), kg.
    l : distance from the wheel axle to the body's centre of mass, m.
    r : wheel radius, m.
    Iw : wheel inertia about the axle (both wheels), kg·m².
    Ib : body inertia about its centre of mass (pitch axis), kg·m².
    g : gravitational acceleration, m/s².
    tau_max : motor torque limit, N·m; ``inf`` means unlimited (the paper's case).
    """

    m: float = 80.0
    M: float = 10.0
    l: float = 0.90
    r: float = 0.24
    Iw: float = 0.288
    Ib: float = 20.0
    g: float = 9.81
    tau_max: float = math.inf

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ParameterError(f.name, f"must be a number > 0, got {value!r}")
            low, high, unit = PLANT_RANGES[f.name]
            if f.name == "tau_max" and value == math.inf:
                continue  # unlimited: the paper's motor
            if not low <= value <= high:
                raise ParameterError(
                    f.name, f"must be in [{low:g}, {high:g}] {unit}, got {value!r}"
                )

    @property
    def m11(self) -> float:
        r"""$m_{11} = (m + M) r^2 + I_w$."""
        return (self.m + self.M) * self.r**2 + self.Iw

    @property
    def m12(self) -> float:
        r"""$m_{12} = m l r$."""
        return self.m * self.l * self.r

    @property
    def m22(self) -> float:
        r"""$m_{22} = m l^2 + I_b$."""
        return self.m * self.l**2 + self.Ib

    @property
    def Gb(self) -> float:
        r"""$G_b = m g l$."""
        return self.m * self.g * self.l


def b_from_inertia(m11: float, m12: float, m22: float, theta: Any) -> Any:
    r"""$b = (m_{11} + m_{12}\cos\theta)/(m_{11} m_{22} - m_{12}^2\cos^2\theta)$."""
    c = np.cos(theta)
    return (m11 + m12 * c) / (m11 * m22 - m12**2 * c**2)


def b_coefficient(p: PlantParams, theta: Any) -> Any:
    r"""The control coefficient of Eq. 3, $b = (m_{11} + m_{12}\cos\theta)/\bar M > 0$."""
    return b_from_inertia(p.m11, p.m12, p.m22, theta)


def accelerations(
    p: PlantParams, theta: Any, theta_dot: Any, tau: Any, d: Any = 0.0
) -> tuple[Any, Any]:
    r"""Solve Eq. 1 for $(\ddot\theta_w, \ddot\theta)$.

    $\ddot\theta = f - b\,\tau + (m_{11}/\bar M)\,d$ with
    $f = (m_{11} G_b \sin\theta - m_{12}^2 \dot\theta^2 \sin\theta\cos\theta)/\bar M$ and
    $\ddot\theta_w = ((m_{22} + m_{12}\cos\theta)\tau + m_{12} m_{22}\dot\theta^2\sin\theta
    - m_{12} (G_b\sin\theta + d)\cos\theta)/\bar M$; ``d`` is an external pitch torque on
    the body, N·m. Works on scalars and arrays.
    """
    s, c = np.sin(theta), np.cos(theta)
    det = p.m11 * p.m22 - p.m12**2 * c**2
    rhs1 = tau + p.m12 * theta_dot**2 * s
    rhs2 = -tau + p.Gb * s + d
    theta_w_dd = (p.m22 * rhs1 - p.m12 * c * rhs2) / det
    theta_dd = (p.m11 * rhs2 - p.m12 * c * rhs1) / det
    return theta_w_dd, theta_dd


def linearized_upright(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    r"""Continuous-time linearization of Eq. 1 at upright rest.

    State $s = (\theta, \dot\theta, \theta_w, \dot\theta_w)$, input $\tau$:
    $\dot s = A s + B \tau$. Returns ``(A, B)`` of shapes (4, 4) and (4, 1).
    """
    det = p.m11 * p.m22 - p.m12**2
    A = np.zeros((4, 4))
    B = np.zeros((4, 1))
    A[0, 1] = 1.0
    A[1, 0] = p.m11 * p.Gb / det
    A[2, 3] = 1.0
    A[3, 0] = -p.m12 * p.Gb / det
    B[1, 0] = -(p.m11 + p.m12) / det
    B[3, 0] = (p.m22 + p.m12) / det
    return A, B
