r"""The paper's prescribed-performance controller with a Nussbaum gain (Eqs. 4–6, 11, 16).

With $x_1 = \theta$, $x_2 = \dot\theta$, all angles in radians, with the
paper's typos fixed (README, "The controller"):

.. math::

    \rho_i(t) &= (\rho_i(0) - \rho_i(\infty)) e^{-l_i t} + \rho_i(\infty), \quad i = 1, 2 \\
    z_1 &= x_1/\rho_1, \quad z_2 = (x_2 - \alpha - \mu)/\rho_2 = (x_2 + k_1\varepsilon_1)/\rho_2,
    \quad \varepsilon_i = \ln\frac{1 + z_i}{1 - z_i} \\
    \dot\mu &= -k_\mu \mu + \gamma_1 \tanh(\dot\theta_w), \quad
    \alpha = -k_1 \varepsilon_1 - \mu \\
    \delta_2 &= 2\cosh^2(\varepsilon_2/2), \quad
    \eta = k_2\varepsilon_2 + \frac{\gamma_2 \delta_2 \varepsilon_2}{2\rho_2}
           + \frac{k_\mu \mu \rho_2}{\delta_2} \\
    \dot\zeta &= \frac{\delta_2}{\rho_2}\eta\,\varepsilon_2, \quad
    \tau = N(\zeta)\,\eta, \quad N(\zeta) = \cosh(\zeta)\sin(\zeta)

$\mu$ and $\zeta$ are integrated by forward Euler once per control period, after the
torque has been computed from their current values. The law uses no model parameter.

Where $|z_i| \ge 1$ the envelope is left and $\varepsilon_i$ does not exist: the law
reports a ``z1_envelope_left`` / ``z2_envelope_left`` event and evaluates
$\varepsilon_i$ at $z_i$ saturated to $\pm(1 - 10^{-9})$, so the torque stays finite.
$N(\zeta)$ is evaluated with $|\zeta| \le 100$ (there $|N| \approx 10^{43}$, a torque no run
survives; beyond a few hundred, $\cosh$ would overflow a double and the torque be infinite).
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from segway_mj.controllers.base import CompiledLaw
from segway_mj.controllers.tables import _GAIN_ORDER, PPCGains  # noqa: F401

Z_MAX = 1.0 - 1e-9
ZETA_MAX = 100.0


def rho(rho_0: Any, rho_inf: Any, l: Any, t: Any, exp: Any = np.exp) -> Any:
    r"""Performance function $\rho(t) = (\rho(0) - \rho(\infty)) e^{-l t} + \rho(\infty)$."""
    return (rho_0 - rho_inf) * exp(-l * t) + rho_inf


class Signals(NamedTuple):
    """Every signal of the law at one evaluation, in the order :func:`ppc_step` writes them."""

    rho1: Any
    rho2: Any
    z1: Any
    z2: Any
    eps1: Any
    eps2: Any
    alpha: Any
    mu: Any
    zeta: Any
    nussbaum: Any
    eta: Any
    tau: Any
    mu_dot: Any
    zeta_dot: Any


# The law's memory: μ, ζ, then when and how far |z1| and |z2| first reached 1 (NaN: never).
MU, ZETA, Z1_LEFT_T, Z1_LEFT, Z2_LEFT_T, Z2_LEFT = range(6)
MEMORY_SIZE = 6


@njit(cache=True, nogil=True)
def _clip(v, bound):
    return -bound if v < -bound else bound if v > bound else v


@njit(cache=True, nogil=True)
def ppc_step(t, s, mem, p, out):
    """One control period of the law (module docstring), in the form of every compiled law.

    ``t`` s; ``s`` = (θ, θ', θw, θw') float64[4]; ``mem`` float64[6] (:data:`MU` ...),
    read, then overwritten with the memory after this period; ``p`` the gains in
    ``PPCGains.as_tuple()`` order, then the control period h, s; ``out`` float64[14]
    receives the :class:`Signals`. Returns τ, N·m. Plain arithmetic on floats: numba
    compiles it, and ``ppc_step.py_func`` is the same source run by CPython.
    """
    rho1_0, rho1_inf, l1, rho2_0, rho2_inf, l2 = p[0], p[1], p[2], p[3], p[4], p[5]
    k1, k2, k_mu, gamma1, gamma2 = p[6], p[7], p[8], p[9], p[10]
    theta, theta_dot, wheel_rate = s[0], s[1], s[3]
    mu, zeta = mem[MU], mem[ZETA]
    rho1 = (rho1_0 - rho1_inf) * math.exp(-l1 * t) + rho1_inf
    rho2 = (rho2_0 - rho2_inf) * math.exp(-l2 * t) + rho2_inf
    z1 = theta / rho1
    z1c = _clip(z1, Z_MAX)
    eps1 = math.log((1.0 + z1c) / (1.0 - z1c))
    alpha = -k1 * eps1 - mu
    z2 = (theta_dot - alpha - mu) / rho2
    z2c = _clip(z2, Z_MAX)
    eps2 = math.log((1.0 + z2c) / (1.0 - z2c))
    # 2 cosh²(ε2/2) = 1 + cosh ε2 = 2/(1 - z2²) for ε2 = ln((1 + z2)/(1 - z2)): exact, cheaper.
    delta2 = 2.0 / (1.0 - z2c * z2c)
    eta = k2 * eps2 + gamma2 * delta2 * eps2 / (2.0 * rho2) + k_mu * mu * rho2 / delta2
    zc = _clip(zeta, ZETA_MAX)
    nussbaum = math.cosh(zc) * math.sin(zc)
    tau = nussbaum * eta
    mu_dot = -k_mu * mu + gamma1 * math.tanh(wheel_rate)
    zeta_dot = delta2 / rho2 * eta * eps2
    h = p[11]  # the control period
    mem[MU] = mu + h * mu_dot
    mem[ZETA] = zeta + h * zeta_dot
    if not (-1.0 < z1 < 1.0) and mem[Z1_LEFT_T] != mem[Z1_LEFT_T]:
        mem[Z1_LEFT_T], mem[Z1_LEFT] = t, abs(z1)
    if not (-1.0 < z2 < 1.0) and mem[Z2_LEFT_T] != mem[Z2_LEFT_T]:
        mem[Z2_LEFT_T], mem[Z2_LEFT] = t, abs(z2)
    out[0], out[1], out[2], out[3], out[4], out[5], out[6] = (rho1, rho2, z1, z2, eps1, eps2, alpha)
    out[7], out[8], out[9], out[10], out[11], out[12], out[13] = (
        mu,
        zeta,
        nussbaum,
        eta,
        tau,
        mu_dot,
        zeta_dot,
    )
    return tau


_ppc_py = ppc_step.py_func


def ppc_events(mem: np.ndarray) -> list[tuple[float, str, str]]:
    """The envelope events recorded in the law's final memory."""
    out = []
    for which, (ti, zi) in (("z1", (Z1_LEFT_T, Z1_LEFT)), ("z2", (Z2_LEFT_T, Z2_LEFT))):
        if not math.isnan(mem[ti]):
            bound = "rho1" if which == "z1" else "rho2"
            out.append(
                (
                    float(mem[ti]),
                    f"{which}_envelope_left",
                    f"|{which}| = {float(mem[zi]):.3g} >= 1: left the {bound} envelope",
                )
            )
    return out


class PPC:
    """The paper's controller as a stateful object (state: μ, ζ; see the module docstring).

    Runs :func:`ppc_step`'s source in CPython (``py_func``); :meth:`compiled` hands the
    compiled law to the simulation, which runs it without Python.
    """

    internal_names = Signals._fields

    def __init__(self, gains: PPCGains | None = None, **overrides: float) -> None:
        base = gains or PPCGains()
        self.gains = PPCGains(
            **{**{f.name: getattr(base, f.name) for f in fields(base)}, **overrides}
        )
        self.reset(control_period=0.001)

    def _memory0(self) -> np.ndarray:
        mem = np.full(MEMORY_SIZE, np.nan)
        mem[MU], mem[ZETA] = self.gains.mu0, self.gains.zeta0
        return mem

    def reset(self, *, control_period: float) -> None:
        if not control_period > 0:
            raise ValueError(f"control_period must be > 0, got {control_period!r}")
        self.control_period = float(control_period)
        self._p = np.array([*self.gains.as_tuple(), self.control_period])
        self._mem = self._memory0()
        self._out = np.full(len(Signals._fields), np.nan)
        self._s = np.zeros(4)
        self._called = False

    @property
    def mu(self) -> float:
        return float(self._mem[MU])

    @property
    def zeta(self) -> float:
        return float(self._mem[ZETA])

    def __call__(
        self, t: Any, theta: Any, theta_dot: Any, wheel_angle: Any, wheel_rate: Any
    ) -> float:
        s = self._s
        s[0], s[1], s[2], s[3] = theta, theta_dot, wheel_angle, wheel_rate
        self._called = True
        # The same source as the compiled law, run by CPython (a compiled call from Python
        # costs more than the arithmetic).
        return float(_ppc_py(float(t), s, self._mem, self._p, self._out))

    def compiled(self) -> CompiledLaw:
        """The law, its gains and its initial memory for the compiled loop."""
        return CompiledLaw(
            step=ppc_step,
            params=np.array([*self.gains.as_tuple(), self.control_period]),
            memory=self._memory0(),
            internal_names=Signals._fields,
            events=ppc_events,
            sign_changes_of="nussbaum",
        )

    def internal_values(self) -> tuple[float, ...]:
        if not self._called:
            raise RuntimeError("PPC.internal_values() before the first call")
        return tuple(self._out.tolist())

    def events(self) -> list[tuple[float, str, str]]:
        return ppc_events(self._mem)
