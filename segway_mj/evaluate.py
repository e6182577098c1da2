"""What a run achieved (settle time, peaks, envelope margin) and whether it met ``[expect]``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from segway_mj.result import STOP_KINDS, RunResult
from segway_mj.scenario import Expect

# [expect] bound on a league metric -> (the metric, how a failure names it, unit, digits).
METRIC_BOUNDS = {
    "max_iae": ("iae", "IAE of theta", "rad·s", 3),
    "max_rms_tau": ("rms_tau", "RMS |tau|", "N·m", 1),
    "max_distance": ("max_distance", "max distance", "m", 3),
    "max_final_distance": ("final_distance", "final distance", "m", 3),
    "max_mech_energy": ("mech_energy", "mechanical energy", "J", 1),
    "max_tracking_rms": ("tracking_rms", "tracking RMS", "", 4),
    "max_tracking_final": ("tracking_final", "final tracking error", "", 4),
}


@dataclass(frozen=True)
class Summary:
    """Figures of one run; angles in rad, times in s, torque in N·m, x in m, v in m/s.

    ``settle_time`` is the end of the last physics step with |θ| ≥ the settle band
    (``inf`` if the run ended outside the band); ``max_theta_over_rho1`` the largest
    |θ|/ρ1 over every physics step (≥ 1 means the envelope was left); ``metrics`` the
    league's figures the loop accumulated (:data:`segway_mj.native.workspace.NATIVE_METRICS`)
    and ``final_distance`` (|x − x(0)| at the end).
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
    metrics: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    passed: bool
    failures: tuple[str, ...]


def summarize(run: RunResult) -> Summary:
    """The run's figures, from the statistics the loop kept on every physics step."""
    st = run.stats
    return Summary(
        status=run.status,
        duration=st.duration,
        settle_time=st.settle_time,
        peak_abs_tau=st.peak_abs_tau,
        max_abs_theta=st.max_abs_theta,
        max_theta_over_rho1=st.max_theta_over_rho1,
        first_envelope_exit=st.first_envelope_exit,
        final_theta=st.final_theta,
        final_x=st.final_x,
        final_v=st.final_v,
        final_zeta=run.final_zeta,
        nussbaum_sign_changes=st.sign_changes,
        metrics={**st.metrics, "final_distance": abs(st.final_x - run.scenario.initial.x)},
    )


def metric_failures(metrics: Mapping[str, float], expect: Expect, unit: str = "") -> list[str]:
    """The ``[expect]`` bounds on league metrics that ``metrics`` misses (a figure absent or
    NaN misses its bound: it was not measured). ``unit``: the tracking error's (m, m/s)."""
    failures = []
    for bound, (key, label, own_unit, digits) in METRIC_BOUNDS.items():
        limit = getattr(expect, bound)
        if limit is None:
            continue
        value = float(metrics.get(key, math.nan))
        u = f" {own_unit or unit}" if own_unit or unit else ""
        if not value <= limit:
            shown = "not measured" if math.isnan(value) else f"{value:.{digits}f}{u}"
            failures.append(f"{label} {shown} > {limit:.{digits}f}{u}")
    return failures


def tracking_unit(run_reference_kind: str | None) -> str:
    """The tracking error's unit: m for a position reference, m/s for a speed one."""
    return "m/s" if run_reference_kind == "speed" else "m"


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
        settle = "never ≤" if math.isinf(s.settle_time) else f"{s.settle_time:.3f} s >"
        failures.append(
            f"settle time {settle} {ex.max_settle_time:.3f} s (band {deg(ex.settle_band):.2f} deg)"
        )
    if ex.max_final_abs_v is not None and not abs(s.final_v) <= ex.max_final_abs_v:
        failures.append(f"final |v| {abs(s.final_v):.3f} m/s > {ex.max_final_abs_v:.3f} m/s")
    ref = run.scenario.reference
    failures += metric_failures(s.metrics, ex, tracking_unit(ref.kind if ref else None))
    return Verdict(passed=not failures, failures=tuple(failures))
