"""The runs the paper's figures and the reproduction report are drawn from, and the Fig. 2
closed loop integrated from Eq. 1 directly."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from segway_mj import scenario as scenario_mod
from segway_mj.controllers.ppc import ppc_step
from segway_mj.dynamics import accelerations
from segway_mj.progress import Progress
from segway_mj.scenario import Scenario
from segway_mj.sim import RunResult, simulate

DEG = 180.0 / math.pi
ZETA0_SWEEP = (0.0, 0.5, 1.0, 2.0, 3.0)
FAST_DURATION, FAST_DURATION_FIG7 = 5.0, 17.0  # s, the runs of ``--fast``
DISTURBANCE_SWEEP = (0.0, 100.0, 200.0, 400.0, 800.0)


@dataclass
class Runs:
    """Every run the figures need, keyed by (scenario name, controller) or a sweep label."""

    fast: bool
    runs: dict[tuple[str, str], RunResult] = field(default_factory=dict)
    zeta0: dict[float, RunResult] = field(default_factory=dict)
    disturbance: dict[tuple[float, str], RunResult] = field(default_factory=dict)

    def get(self, name: str, controller: str = "ppc") -> RunResult:
        return self.runs[(name, controller)]


PAPER_RUNS = [
    ("paper-fig2", "ppc"),
    ("paper-fig3", "ppc"),
    ("paper-fig5-rider", "ppc"),
    ("paper-fig6a", "ppc"),
    ("paper-fig6a", "lqr"),
    ("paper-fig6b", "ppc"),
    ("paper-fig6b", "lqr"),
    ("paper-fig7a", "ppc"),
    ("paper-fig7a", "lqr"),
    ("paper-fig7b", "ppc"),
    ("paper-fig7b", "lqr"),
    ("tilt45-zeta1", "ppc"),
]


def _load(name: str, controller: str, fast: bool, *extra: str) -> Scenario:
    overrides = list(extra)
    if fast:  # long enough to show each figure's point, short enough for a test
        overrides.append(f"duration_s={FAST_DURATION_FIG7 if 'fig7' in name else FAST_DURATION:g}")
    return scenario_mod.load(name, overrides, controller=controller)


def run_all(*, fast: bool = False, progress: bool = True) -> Runs:
    """Simulate every scenario and sweep the figures and the report use."""
    jobs: list[tuple[str, Callable[[], None]]] = []
    out = Runs(fast=fast)
    for name, ctrl in PAPER_RUNS:

        def job(name: str = name, ctrl: str = ctrl) -> None:
            out.runs[(name, ctrl)] = simulate(_load(name, ctrl, fast))

        jobs.append((f"{name} {ctrl}", job))
    for z in ZETA0_SWEEP:

        def zjob(z: float = z) -> None:
            out.zeta0[z] = simulate(_load("paper-fig2", "ppc", fast, f"controller.ppc.zeta0={z}"))

        jobs.append((f"zeta0 = {z:g}", zjob))
    for d in DISTURBANCE_SWEEP:
        for ctrl in ("ppc", "lqr"):

            def djob(d: float = d, ctrl: str = ctrl) -> None:
                sc = _load("paper-fig7a", ctrl, fast, f"disturbance.0.torque_nm={d}")
                out.disturbance[(d, ctrl)] = simulate(sc)

            jobs.append((f"pulse {d:g} N·m {ctrl}", djob))
    bar = Progress(len(jobs), enabled=progress, unit="runs")
    for label, fn in jobs:
        fn()
        bar.step(label)
    return out


# ---------------------------------------------------------------- Eq. 1 directly (scipy)


def integrate_eq1(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The PPC closed loop on the paper's Eq. 1 by ``solve_ivp`` (LSODA, rtol 1e-9), with the
    law in continuous time (μ, ζ integrated with the plant). Returns (t, θ) at the log's times.
    """
    from scipy.integrate import solve_ivp

    g = sc.controller.ppc
    p = sc.plant
    gains = np.array([*g.as_tuple(), 0.0])  # h = 0: the law's memory is not stepped here
    mem, out = np.full(6, np.nan), np.zeros(14)

    def rhs(t: float, y: np.ndarray) -> list[float]:
        _, th, thw_d, th_d, mu, zeta = y
        mem[0], mem[1] = mu, zeta
        tau = ppc_step(t, np.array([th, th_d, 0.0, thw_d]), mem, gains, out)
        a_w, a = accelerations(p, th, th_d, tau)
        return [thw_d, th_d, a_w, a, out[12], out[13]]

    ini = sc.initial
    y0 = [ini.x / p.r, ini.theta, ini.v / p.r, ini.theta_dot, g.mu0, g.zeta0]
    t = np.arange(0, sc.steps, sc.hold) * sc.timestep  # the log's control-step times
    sol = solve_ivp(
        rhs, (0.0, float(t[-1])), y0, method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True
    )
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    return t, sol.sol(t)[1]
