"""What one run leaves behind: its events, the statistics of every physics step, its log."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from segway_mj.scenario import Scenario

# Events that end a run early (the others are reports, e.g. leaving an envelope).
STOP_KINDS = (
    "fell",
    "torque_diverged",
    "torque_not_finite",
    "simulation_unstable",
    "interrupted",
    "error",
)


@dataclass(frozen=True)
class Event:
    """Something a run reports: ``kind`` is a stable name, ``detail`` a sentence."""

    t: float
    kind: str
    detail: str


@dataclass(frozen=True)
class RunStats:
    """Measured by the compiled loop on the state of every physics step (and the final one).

    Angles in rad, times in s, torque in N·m, x in m, v in m/s. ``first_envelope_exit`` is
    the first time |θ| ≥ ρ1(t) (None: never); ``settle_time`` the end of the last physics
    step with |θ| ≥ the settle band (``inf`` if the run ended outside it or was stopped);
    ``peak_abs_tau`` the largest applied |τ| of the logged control steps;
    ``sign_changes`` those of the law's sign-changing gain (the PPC's N(ζ)), else 0.
    """

    steps: int
    duration: float
    max_theta_over_rho1: float
    max_abs_theta: float
    first_envelope_exit: float | None
    settle_time: float
    peak_abs_tau: float
    sign_changes: int
    final_x: float
    final_v: float
    final_theta: float
    metrics: dict[str, float] = field(default_factory=dict)
    """The league's metrics the loop accumulated (segway_mj.native.workspace.NATIVE_METRICS)."""


@dataclass
class RunResult:
    """A finished (or stopped) run: the statistics, the events and (if kept) the log."""

    scenario: Scenario
    controller_name: str
    log: dict[str, np.ndarray]
    stats: RunStats
    status: str = "completed"
    events: list[Event] = field(default_factory=list)
    last_row: dict[str, float] = field(default_factory=dict)
    """The fields of the last logged control step (kept even when the log is not)."""
    rows: int = 0
    """Control steps logged (handed to the sinks), kept or not in ``log``."""

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    @property
    def final(self) -> tuple[float, float, float]:
        """(x m, v m/s, θ rad) after the last physics step, or where the run stopped."""
        s = self.stats
        return (s.final_x, s.final_v, s.final_theta)

    @property
    def stop_event(self) -> Event | None:
        """What ended the run early (not a mere report such as leaving an envelope)."""
        return next((e for e in self.events if e.kind in STOP_KINDS), None)

    @property
    def final_zeta(self) -> float:
        return float(self.last_row.get("zeta", math.nan))
