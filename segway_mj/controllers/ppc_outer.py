r"""The paper's PPC–Nussbaum law, unchanged on the tilt, with a slow outer loop on the wheel.

The paper's law drives θ to 0 and lets the Segway roll (5.6 m on Fig. 2). Here a PI on
wheel speed (as in the PID cascade, :mod:`segway_mj.controllers.pid`) moves the tilt
reference,

.. math::

    \theta_r = \operatorname{clip}\big(-(k_v(\dot\theta_w - \dot\theta_{w,r})
        + k_x(\theta_w - \theta_{w,r})),\ \pm\theta_{r,\max}\big),
    \qquad \bar\theta_r \mathrel{+}= \frac{h}{T}(\theta_r - \bar\theta_r),

with $(\theta_{w,r}, \dot\theta_{w,r})$ the scenario's reference in wheel coordinates (zero
without one: the law's input ``s[2:4]`` is the wheel's error from it, which the PPC's
$\tanh(\dot\theta_w)$ then sees too), and the PPC law
(:func:`segway_mj.controllers.ppc.ppc_step`, gains and envelope unchanged)
sees $\theta - \bar\theta_r$ as its tilt. The reference is low-pass filtered (time constant
$T$) so it moves far slower than the PPC's envelope; the envelope the run is held to is
still the one on θ itself. Model-free like the paper's law: no plant parameter enters.

Default outer gains: $k_x = 0.005$, $k_v = 0.02$ rad per rad (per rad/s) of the wheel,
$T = 0.5$ s, $\theta_{r,\max} = 5°$: tuned once on `paper-fig2` over a grid
($k_x \in \{0.005, 0.01\}$, $k_v \in \{0.02, 0.04, 0.08\}$, $T \in \{0.5, 2\}$ s) for the
Segway back within 0.1 m of its start at 20 s with the settle time and peak torque inside
the scenario's bounds (measured: 0.09 m, 3.45 s, 352 N·m; the paper's law: 5.59 m).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from segway_mj.controllers.base import CompiledLaw
from segway_mj.controllers.law import LawController
from segway_mj.controllers.ppc import MEMORY_SIZE, PPC, PPCGains, Signals, ppc_events, ppc_step
from segway_mj.controllers.tables import OUTER_RANGES, OuterGains  # noqa: F401

N_PPC_PAR = 12  # the PPC's gains and the control period
N_SIGNALS = len(Signals._fields)


@njit(cache=True, nogil=True)
def ppc_outer_step(t, s, mem, p, out):
    """``p`` = (the PPC's 12 parameters, kx, kv, T, θr_max rad); ``mem`` = (the PPC's 6,
    filtered θr); ``out`` = (the PPC's 14 signals, theta_ref)."""
    kx, kv, tf, ref_max, h = p[12], p[13], p[14], p[15], p[11]
    ref = -(kx * s[2] + kv * s[3])
    ref = -ref_max if ref < -ref_max else ref_max if ref > ref_max else ref
    filtered = mem[6]
    shifted = np.empty(4)
    shifted[0], shifted[1], shifted[2], shifted[3] = s[0] - filtered, s[1], s[2], s[3]
    tau = ppc_step(t, shifted, mem[:6], p[:12], out[:14])
    out[14] = filtered
    mem[6] = filtered + h / tf * (ref - filtered)
    return tau


class PPCOuter(LawController):
    """The PPC–Nussbaum law with the outer wheel loop of the module docstring."""

    step = ppc_outer_step
    internal_names = (*Signals._fields, "theta_ref")
    tracks_reference = True

    def __init__(
        self, gains: PPCGains | None = None, outer: OuterGains | None = None, **overrides: float
    ) -> None:
        self.ppc = PPC(gains)
        base = outer or OuterGains()
        self.outer = OuterGains(**{**base.__dict__, **overrides})
        self.reset(control_period=0.001)

    def params(self, control_period: float) -> np.ndarray:
        o = self.outer
        ref_max = math.radians(o.theta_ref_max_deg)
        return np.array(
            [*self.ppc.gains.as_tuple(), control_period, o.kx, o.kv, o.filter_s, ref_max]
        )

    def memory0(self) -> np.ndarray:
        mem = np.zeros(MEMORY_SIZE + 1)
        mem[:MEMORY_SIZE] = self.ppc._memory0()
        return mem

    def compiled(self) -> CompiledLaw:
        law = super().compiled()
        return CompiledLaw(
            step=law.step,
            params=law.params,
            memory=law.memory,
            internal_names=law.internal_names,
            events=lambda mem: ppc_events(mem[:MEMORY_SIZE]),
            sign_changes_of="nussbaum",
            tracks_reference=True,
        )

    def events(self) -> list[tuple[float, str, str]]:
        return ppc_events(self._mem[:MEMORY_SIZE])
