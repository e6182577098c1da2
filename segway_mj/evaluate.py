"""What a run achieved (settle time, peaks, envelope margin) and whether it met ``[expect]``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from segway_mj.sim import STOP_KINDS, RunResult


@dataclass(frozen=True)
class Summary:
    """Figures of one run; angles in rad, times in s, torque in N·m, x in m, v in m/s.

    ``settle_time`` is the end of the last physics step with |θ| ≥ the settle band
    (``inf`` if the run ended outside the band); ``max_theta_over_rho1`` the largest
    |θ|/ρ1 over every physics step (≥ 1 means the envelope was left).
    """

    status: str
    duration: float
    settle_time: float
    peak_abs_tau: float
    max_abs_theta: float
    max_theta_over_rho1: float
    first_envelope_exit: float | None
    final_theta: float
    final_x: float
    final_v: float
    final_zeta: float
    nussbaum_sign_changes: int


@dataclass(frozen=True)
class Verdict:
    passed: bool
    failures: tuple[str, ...]


def summarize(run: RunResult) -> Summary:
    sc = run.scenario
    th, t = run.step_theta, run.step_time
    ratio = np.abs(th) / run.step_rho1
    outside = np.nonzero(~(ratio < 1.0))[0]
    band = np.nonzero(~(np.abs(th) < sc.expect.settle_band))[0]
    dt = sc.timestep
    if run.status != "completed" or (len(band) and band[-1] == len(th) - 1):
        settle = math.inf
    else:
        settle = float((band[-1] + 1) * dt) if len(band) else 0.0
    log = run.log
    tau = log["tau"]
    nussbaum = log["nussbaum"]
    signs = np.sign(nussbaum[np.isfinite(nussbaum) & (nussbaum != 0)])
    return Summary(
        status=run.status,
        duration=float(t[-1]) if len(t) else 0.0,
        settle_time=settle,
        peak_abs_tau=float(np.max(np.abs(tau))) if len(tau) else 0.0,
        max_abs_theta=float(np.max(np.abs(th))) if len(th) else 0.0,
        max_theta_over_rho1=float(np.max(ratio)) if len(ratio) else 0.0,
        first_envelope_exit=float(t[outside[0]]) if len(outside) else None,
        final_theta=run.final[2],
        final_x=run.final[0],
        final_v=run.final[1],
        final_zeta=float(log["zeta"][-1]) if len(tau) else math.nan,
        nussbaum_sign_changes=int(np.count_nonzero(np.diff(signs))) if len(signs) else 0,
    )


def judge(run: RunResult, summary: Summary | None = None) -> Verdict:
    """Evaluate the scenario's ``[expect]`` against every physics step of the run."""
    s = summary or summarize(run)
    ex = run.scenario.expect
    failures: list[str] = []
    for e in run.events:
        if e.kind in STOP_KINDS:
            failures.append(f"{e.kind} at t = {e.t:.3f} s: {e.detail}")
    if ex.inside_rho1 and s.first_envelope_exit is not None:
        failures.append(
            f"left the rho1 envelope at t = {s.first_envelope_exit:.3f} s "
            f"(max |theta|/rho1 = {s.max_theta_over_rho1:.3g})"
        )
    if s.status != "completed":
        return Verdict(passed=False, failures=tuple(failures))  # the bounds below need a whole run
    deg = math.degrees
    if ex.max_abs_theta is not None and not s.max_abs_theta <= ex.max_abs_theta:
        failures.append(
            f"max |theta| {deg(s.max_abs_theta):.2f} deg > {deg(ex.max_abs_theta):.2f} deg"
        )
    if ex.max_final_abs_theta is not None and not abs(s.final_theta) <= ex.max_final_abs_theta:
        failures.append(
            f"final |theta| {deg(abs(s.final_theta)):.3f} deg > "
            f"{deg(ex.max_final_abs_theta):.3f} deg"
        )
    if ex.max_peak_abs_tau is not None and not s.peak_abs_tau <= ex.max_peak_abs_tau:
        failures.append(f"peak |tau| {s.peak_abs_tau:.1f} N·m > {ex.max_peak_abs_tau:.1f} N·m")
    if ex.max_settle_time is not None and not s.settle_time <= ex.max_settle_time:
        settle = "never" if math.isinf(s.settle_time) else f"{s.settle_time:.3f} s"
        failures.append(
            f"settle time {settle} > {ex.max_settle_time:.3f} s "
            f"(band {deg(ex.settle_band):.2f} deg)"
        )
    if ex.max_final_abs_v is not None and not abs(s.final_v) <= ex.max_final_abs_v:
        failures.append(f"final |v| {abs(s.final_v):.3f} m/s > {ex.max_final_abs_v:.3f} m/s")
    return Verdict(passed=not failures, failures=tuple(failures))
