"""``[expect]``: what a run must satisfy to pass, and how many seeded copies judge it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from segway_mj.controllers.tables import Reference
from segway_mj.scenario.reader import _DEG, _integer, _Reader

MAX_ENSEMBLE = 1000
# toml key -> (field, scale to SI/rad)
_EXPECT = {
    "max_abs_theta_deg": ("max_abs_theta", _DEG),
    "max_final_abs_theta_deg": ("max_final_abs_theta", _DEG),
    "max_peak_abs_tau_nm": ("max_peak_abs_tau", 1.0),
    "max_settle_time_s": ("max_settle_time", 1.0),
    "max_final_abs_v_m_s": ("max_final_abs_v", 1.0),
    "settle_band_deg": ("settle_band", _DEG),
    "max_iae_rad_s": ("max_iae", 1.0),
    "max_rms_tau_nm": ("max_rms_tau", 1.0),
    "max_distance_m": ("max_distance", 1.0),
    "max_final_distance_m": ("max_final_distance", 1.0),
    "max_mech_energy_j": ("max_mech_energy", 1.0),
    "max_tracking_rms": ("max_tracking_rms", 1.0),
    "max_tracking_final": ("max_tracking_final", 1.0),
}
METRIC_EXPECTS = (
    "max_iae",
    "max_rms_tau",
    "max_distance",
    "max_final_distance",
    "max_mech_energy",
    "max_tracking_rms",
    "max_tracking_final",
)
"""The ``[expect]`` bounds on the league's metrics (judged on the loop's own figures)."""


@dataclass(frozen=True)
class Expect:
    """What a run must satisfy; every bound is checked on every physics step's state.

    inside_rho1 : |θ| < ρ1(t) at every physics step.
    max_abs_theta : bound on max |θ|, rad.       max_final_abs_theta : on |θ| at the end, rad.
    max_peak_abs_tau : on peak |τ|, N·m.         max_settle_time : on the settle time, s.
    max_final_abs_v : on |v| at the end, m/s.    settle_band : |θ| band of the settle time, rad.

    On the league's metrics (:mod:`segway_mj.studies.metrics`, accumulated by the loop):
    max_iae : on ∫|θ| dt, rad·s.                 max_rms_tau : on the RMS torque, N·m.
    max_distance : on max |x − x(0)|, m.         max_final_distance : on |x − x(0)| at the end, m.
    max_mech_energy : on ∫|τ·ω| dt, J.
    max_tracking_rms, max_tracking_final : on the RMS and the last |error| of the
    ``[reference]`` (x − x_r in m, or v − v_r in m/s for a speed reference).

    For a scenario whose verdict rests on a knife edge (:mod:`segway_mj.ensemble`):
    ensemble : how many seeded copies ``check`` runs (1: the scenario alone).
    min_pass_share : the share of them that must pass (1: every one).
    """

    inside_rho1: bool = True
    max_abs_theta: float | None = None
    max_final_abs_theta: float | None = None
    max_peak_abs_tau: float | None = None
    max_settle_time: float | None = None
    max_final_abs_v: float | None = None
    settle_band: float = math.radians(1.0)
    max_iae: float | None = None
    max_rms_tau: float | None = None
    max_distance: float | None = None
    max_final_distance: float | None = None
    max_mech_energy: float | None = None
    max_tracking_rms: float | None = None
    max_tracking_final: float | None = None
    ensemble: int = 1
    min_pass_share: float = 1.0


def read_expect(rd: _Reader, raw: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``[expect]`` table and its bounds by field (SI units), read before the
    ``[reference]`` its tracking bounds need (:func:`expect_of` completes them)."""
    ex = rd.table(raw, "expect")
    rd.known(ex, "expect.", ("inside_rho1", "ensemble", "min_pass_share", *_EXPECT))
    inside = ex.get("inside_rho1", True)
    if not isinstance(inside, bool):
        raise rd.fail("expect.inside_rho1", "must be true or false")
    evals: dict[str, Any] = {"inside_rho1": inside}
    for k, (f, s) in _EXPECT.items():
        v = rd.number(ex, k, "expect.", None, positive=True)
        if v is not None:
            evals[f] = v * s
    return ex, evals


def expect_of(
    rd: _Reader, ex: dict[str, Any], evals: dict[str, Any], reference: Reference | None
) -> Expect:
    """The :class:`Expect` of what :func:`read_expect` read, on the scenario's ``reference``,
    with its ensemble."""
    if reference is None:
        for k in ("max_tracking_rms", "max_tracking_final"):
            if k in ex:
                raise rd.fail(f"expect.{k}", "needs a [reference] table to track")
    evals = dict(evals)
    evals["ensemble"] = (
        _integer(rd, ex, "ensemble", "expect.", MAX_ENSEMBLE) if "ensemble" in ex else 1
    )
    if evals["ensemble"] < 1:
        raise rd.fail("expect.ensemble", f"must be >= 1, got {evals['ensemble']!r}")
    share = rd.number(ex, "min_pass_share", "expect.", 1.0, positive=True)
    if share is not None and not share <= 1.0:
        raise rd.fail("expect.min_pass_share", f"must be in (0, 1], got {share!r}")
    if share is not None and share < 1.0 and evals["ensemble"] < 2:
        raise rd.fail(
            "expect.min_pass_share", "needs an ensemble of 2 copies or more (expect.ensemble)"
        )
    evals["min_pass_share"] = share
    return Expect(**evals)
