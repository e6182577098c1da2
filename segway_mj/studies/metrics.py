"""The figures a league scores a run by, from its log: envelope margin, settling, errors,
effort, energy and how far the Segway went (SI units, angles in rad)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from segway_mj.result import RunResult

# A run is *balanced* when it ends upright and at rest inside the envelope: the bounds.
UPRIGHT = math.radians(1.0)  # rad, the paper scenarios' settle band
AT_REST = 0.05  # m/s, the paper scenarios' final-speed bound
X_BAND = 0.05  # m: x has settled once it stays this close to where it ends
V_BAND = 0.05  # m/s: v has settled once it stays below this


@dataclass(frozen=True)
class Metrics:
    """One run's league figures.

    balanced: completed, never outside ρ1, final |θ| < 1° and final |v| < 0.05 m/s.
    envelope_margin: 1 − max |θ|/ρ1 (negative: the envelope was left).
    settle_time s: |θ| inside 1° from then on; overshoot rad: the largest tilt past
    upright on the side opposite to the initial tilt (NaN when the run starts upright).
    iae rad·s, ise rad²·s: ∫|θ| dt and ∫θ² dt. peak_tau N·m, rms_tau N·m: the applied torque.
    mech_energy J: ∫|τ·ω| dt with ω the motor's speed (wheel relative to body);
    (each held torque times the mean ω over its period);
    peak_motor_power W: max |τ·ω|. max_distance m: max |x − x(0)|; final_distance m:
    |x − x(0)| at the end; final_speed m/s: |v| at the end; x_settle_time, v_settle_time s:
    from when x stays within 5 cm of where it ends, |v| below 0.05 m/s. peak_wheel_rate
    rad/s: max |θw'|. tracking_iae, tracking_rms, tracking_final: ∫|e| dt, the RMS of e
    and |e| at the last control step, e the error from the scenario's ``[reference]``
    (x − x_r in m, or v − v_r in m/s for a speed reference; NaN without a reference).

    Every figure but ``x_settle_time`` (which needs the final x first) is also accumulated
    by the compiled loop (:data:`segway_mj.native.workspace.NATIVE_METRICS`, in
    ``RunStats.metrics``): ``[expect]`` and sweeps use those.
    """

    balanced: bool
    envelope_margin: float
    settle_time: float
    overshoot: float
    iae: float
    ise: float
    peak_tau: float
    rms_tau: float
    mech_energy: float
    peak_motor_power: float
    max_distance: float
    final_distance: float
    final_speed: float
    x_settle_time: float
    v_settle_time: float
    peak_wheel_rate: float
    tracking_iae: float = math.nan
    tracking_rms: float = math.nan
    tracking_final: float = math.nan

    def as_dict(self) -> dict[str, float | bool]:
        return asdict(self)


def _settle(t: np.ndarray, outside: np.ndarray, dt: float) -> float:
    """The time from which ``outside`` stays False (inf if it is True at the end)."""
    if len(t) == 0 or outside[-1]:
        return math.inf
    idx = np.flatnonzero(outside)
    return 0.0 if len(idx) == 0 else float(t[idx[-1]] + dt)


def metrics(run: RunResult) -> Metrics:
    """The figures of a run whose log was kept (``simulate(..., keep_log=True)``)."""
    log = run.log
    if log is None or len(log["t"]) == 0:
        raise ValueError("the run kept no log: simulate it with keep_log=True")
    sc = run.scenario
    h = sc.control_period
    t, theta = log["t"], log["theta"]
    tau = log["tau"]
    omega = log["wheel_rate"] - log["theta_dot"]  # the motor's shaft: wheel relative to body
    # Each torque is held over its control period, while ω moves: the work of a period is
    # τ times the mean of ω at its two ends (the last row has no end: its own ω).
    mid = omega.copy()
    mid[:-1] = 0.5 * (omega[:-1] + omega[1:])
    power = np.abs(tau * mid)
    x, v = log["x"], log["v"]
    st = run.stats
    x0 = sc.initial.x
    theta0 = sc.initial.theta
    if theta0 == 0.0:
        overshoot = math.nan
    else:
        overshoot = max(0.0, float(np.max(-math.copysign(1.0, theta0) * theta)))
    completed = run.status == "completed"
    final_theta = st.final_theta if math.isfinite(st.final_theta) else math.inf
    final_v = st.final_v if math.isfinite(st.final_v) else math.inf
    return Metrics(
        balanced=bool(
            completed
            and st.first_envelope_exit is None
            and abs(final_theta) < UPRIGHT
            and abs(final_v) < AT_REST
        ),
        envelope_margin=1.0 - st.max_theta_over_rho1,
        settle_time=st.settle_time,
        overshoot=overshoot,
        iae=float(np.sum(np.abs(theta)) * h),
        ise=float(np.sum(theta * theta) * h),
        peak_tau=st.peak_abs_tau,
        rms_tau=float(np.sqrt(np.mean(tau * tau))),
        mech_energy=float(np.sum(power) * h),
        peak_motor_power=float(np.max(power)),
        max_distance=float(np.max(np.abs(x - x0))),
        final_distance=abs(st.final_x - x0) if math.isfinite(st.final_x) else math.inf,
        final_speed=abs(final_v),
        x_settle_time=_settle(t, np.abs(x - x[-1]) >= X_BAND, h) if completed else math.inf,
        v_settle_time=_settle(t, np.abs(v) >= V_BAND, h) if completed else math.inf,
        peak_wheel_rate=float(np.max(np.abs(log["wheel_rate"]))),
        **tracking(run),
    )


def tracking(run: RunResult) -> dict[str, float]:
    """The tracking figures of :class:`Metrics` from the log (NaN without a reference)."""
    ref = run.scenario.reference
    if ref is None or "x_ref" not in run.log:
        return dict.fromkeys(("tracking_iae", "tracking_rms", "tracking_final"), math.nan)
    log = run.log
    e = log["v"] - log["v_ref"] if ref.kind == "speed" else log["x"] - log["x_ref"]
    return {
        "tracking_iae": float(np.sum(np.abs(e)) * run.scenario.control_period),
        "tracking_rms": float(np.sqrt(np.mean(e * e))),
        "tracking_final": float(abs(e[-1])),
    }
