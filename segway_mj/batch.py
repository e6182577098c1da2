"""Many runs at once: MuJoCo's batch stepping threads, the controllers on numpy arrays.

A sweep's runs share one loop: at every control step the law is evaluated once for all of
them (it works on arrays), and ``mujoco.batch.Batch`` steps every plant on a thread pool.
Each run keeps its own compiled model (its own masses and lengths), initial state,
disturbance windows and gains. Results are the same at any thread count.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from mujoco.batch import Batch

from segway_mj.controllers import LQR
from segway_mj.controllers.ppc import PPC
from segway_mj.plant import Plant
from segway_mj.scenario import Scenario
from segway_mj.sim import FALL_ANGLE, TORQUE_DIVERGED, _wrench_schedule


@dataclass(frozen=True)
class RunSummary:
    """What a sweep keeps of one run (SI units, angles in rad; NaN where not defined)."""

    status: str
    reason: str
    failure_time: float
    envelope_kept: bool
    first_violation: float
    settle_time: float
    peak_abs_tau: float
    max_abs_theta: float
    max_theta_over_rho1: float
    final_theta: float
    final_x: float
    final_v: float
    diverged: bool
    nussbaum_sign_changes: int


def _group_key(sc: Scenario) -> tuple[float, float, int, str]:
    kind = sc.controller.type if sc.controller.type in ("ppc", "lqr") else "custom"
    return (sc.timestep, sc.control_period, sc.steps, kind)


def simulate_batch(
    scenarios: Sequence[Scenario],
    *,
    nthread: int = 0,
    on_progress: Callable[[float], None] | None = None,
) -> list[RunSummary]:
    """Run every scenario; returns one summary each, in order.

    Scenarios with the same physics step, control period, duration and controller kind run
    together. ``nthread=0`` uses every core; ``nthread=1`` steps them one after another on
    this thread (the sequential reference, bit-identical to any other thread count).
    ``on_progress`` gets the fraction of the runs' work done, about once per simulated second.
    """
    out: list[RunSummary | None] = [None] * len(scenarios)
    groups: dict[tuple[float, float, int, str], list[int]] = {}
    for i, sc in enumerate(scenarios):
        groups.setdefault(_group_key(sc), []).append(i)
    done = 0
    for key, idx in groups.items():
        if key[3] == "custom":
            raise ValueError(
                "a sweep runs ppc or lqr: a module:Class controller runs one by "
                "one through `segway-mj run`"
            )

        def report(f: float, done: int = done, size: int = len(idx)) -> None:
            if on_progress is not None:
                on_progress((done + f * size) / len(scenarios))

        group = [scenarios[i] for i in idx]
        for i, summary in zip(idx, _run_group(group, nthread, report), strict=True):
            out[i] = summary
        done += len(idx)
    return [s for s in out if s is not None]


def _controller(scenarios: Sequence[Scenario], plants: Sequence[Plant]) -> PPC | LQR:
    kind = scenarios[0].controller.type
    if kind == "ppc":
        return PPC.batch([sc.controller.ppc for sc in scenarios])
    gains = []
    for sc, plant in zip(scenarios, plants, strict=True):
        A, B = plant.linearize(control_period=sc.control_period)
        gains.append(LQR.design(A, B, sc.controller.lqr).K)
    return LQR(np.array(gains))


def _run_group(
    scenarios: Sequence[Scenario], nthread: int, report: Callable[[float], None]
) -> list[RunSummary]:
    n = len(scenarios)
    first = scenarios[0]
    dt, hold, steps = first.timestep, first.hold, first.steps
    plants = [Plant(sc.plant, timestep=dt) for sc in scenarios]
    controller = _controller(scenarios, plants)
    controller.reset(control_period=first.control_period)
    batch = Batch(plants[0].model, nsim=n, nthread=nthread)
    batch.set_models([p.model for p in plants])
    batch.reset()
    qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
    xfrc = batch.bind("xfrc_applied")
    r = np.array([sc.plant.r for sc in scenarios])
    ini = [sc.initial for sc in scenarios]
    th0 = np.array([s.theta for s in ini])
    x0, v0 = np.array([s.x for s in ini]), np.array([s.v for s in ini])
    qpos[:] = np.column_stack([x0, th0, x0 / r - th0])
    qvel[:] = np.column_stack(
        [v0, [s.theta_dot for s in ini], v0 / r - np.array([s.theta_dot for s in ini])]
    )
    batch.forward()
    tau_max = np.array([sc.plant.tau_max for sc in scenarios])
    band = np.array([sc.expect.settle_band for sc in scenarios])
    g = [sc.controller.ppc for sc in scenarios]
    rho_args = (
        np.array([x.rho1_0 for x in g]),
        np.array([x.rho1_inf for x in g]),
        np.array([x.l1 for x in g]),
    )
    chassis = plants[0].chassis_id
    # Each run's wrench changes, merged into one list of (step, run, wrench).
    changes: dict[int, list[tuple[int, tuple[float, float, float]]]] = {}
    for i, sc in enumerate(scenarios):
        for k, w in _wrench_schedule(sc):
            changes.setdefault(k, []).append((i, w))

    alive = np.ones(n, bool)
    failure_time = np.full(n, np.nan)
    reason = [""] * n
    first_exit = np.full(n, np.inf)
    max_ratio = np.zeros(n)
    max_abs = np.zeros(n)
    last_outside = np.full(n, -1, np.int64)
    peak_tau = np.zeros(n)
    positive = np.zeros(n, bool)  # the sign of the last non-zero N(ζ)
    seen = np.zeros(n, bool)
    flips = np.zeros(n, np.int64)
    final = np.zeros((n, 3))
    rho0, rho_inf, l1 = rho_args
    rho_span = rho0 - rho_inf
    is_ppc = first.controller.type == "ppc"
    every = hold * max(1, round(1.0 / (dt * hold)))  # progress once per simulated second

    def stop(mask: np.ndarray, t: float, why: str) -> None:
        for i in np.nonzero(mask)[0]:
            reason[i] = why
            failure_time[i] = t
            final[i] = qpos[i, 0], qvel[i, 0], qpos[i, 1]
        alive[mask] = False
        # A stopped run is parked upright at rest: its numbers are kept, its state is not
        # allowed to blow up the batch.
        qpos[mask] = 0.0
        qvel[mask] = 0.0
        xfrc[mask] = 0.0

    def check_state(k: int) -> None:
        """Envelope, settle band and fall test on the state at physics step k (every run)."""
        t = k * dt
        a = np.abs(qpos[:, 1])
        ratio = a / (rho_span * np.exp(-l1 * t) + rho_inf)
        np.maximum(max_ratio, ratio, out=max_ratio)
        np.maximum(max_abs, a, out=max_abs)
        if not (ratio < 1.0).all():
            newly = alive & ~(ratio < 1.0) & (first_exit == np.inf)
            first_exit[newly] = t
        last_outside[~(a < band)] = k
        if not (a < FALL_ANGLE).all():
            fell = alive & ~(a < FALL_ANGLE)
            if fell.any():
                stop(fell, t, "fell")

    for k in range(0, steps, hold):
        check_state(k)
        for i, w in changes.get(k, ()):
            if alive[i]:
                xfrc[i, chassis, [4, 0, 2]] = w
        th, thd = qpos[:, 1], qvel[:, 1]
        u = np.asarray(controller(k * dt, th, thd, th + qpos[:, 2], thd + qvel[:, 2]), float)
        if not (np.abs(u) < TORQUE_DIVERGED).all():
            bad = alive & ~(np.abs(u) < TORQUE_DIVERGED)
            if bad.any():
                stop(bad, k * dt, "torque_diverged")
        if not alive.all():  # a stopped run stays parked: no torque
            u = np.where(alive, u, 0.0)
        applied = np.clip(u, -tau_max, tau_max)
        np.maximum(peak_tau, np.abs(applied), out=peak_tau)
        if is_ppc:
            nus = controller.internal_values()[9]  # type: ignore[union-attr]
            nz = alive & (nus != 0)
            now = nus > 0
            flips += nz & seen & (now != positive)
            positive = np.where(nz, now, positive)
            seen |= nz
        ctrl[:, 0] = applied
        if hold == 1:
            batch.step()
        else:
            for j in range(hold):
                if j:
                    check_state(k + j)
                    for i, w in changes.get(k + j, ()):
                        if alive[i]:
                            xfrc[i, chassis, [4, 0, 2]] = w
                batch.step()
        if not alive.any():
            break
        if k % every == 0:
            report(k / steps)
    check_state(steps)
    final[alive] = np.column_stack([qpos[:, 0], qvel[:, 0], qpos[:, 1]])[alive]
    first_exit[np.isinf(first_exit)] = np.nan
    out = []
    for i in range(n):
        completed = bool(alive[i])
        last = int(last_outside[i])
        if not completed or last == steps:
            settle = math.inf  # as `evaluate.summarize`: never settled inside the run
        else:
            settle = (last + 1) * dt if last >= 0 else 0.0
        kept = bool(np.isnan(first_exit[i]))
        out.append(
            RunSummary(
                status="completed" if completed else "diverged",
                reason=reason[i] or ("" if kept else "left the rho1 envelope"),
                failure_time=float(failure_time[i]),
                envelope_kept=kept,
                first_violation=float(first_exit[i]),
                settle_time=float(settle),
                peak_abs_tau=float(peak_tau[i]),
                max_abs_theta=float(max_abs[i]),
                max_theta_over_rho1=float(max_ratio[i]),
                final_theta=float(final[i, 2]),
                final_x=float(final[i, 0]),
                final_v=float(final[i, 1]),
                diverged=not completed,
                nussbaum_sign_changes=int(flips[i]) if is_ppc else 0,
            )
        )
    return out
