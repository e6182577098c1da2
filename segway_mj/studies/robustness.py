"""How far each controller holds: the share of an initial (θ, θ') grid it recovers from, and
the largest tilt, pulse and rider it survives, found by bisection."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from segway_mj import scenario as scenario_mod
from segway_mj.batch import RunSummary, simulate_batch
from segway_mj.scenario import ScenarioError
from segway_mj.studies import images
from segway_mj.studies.league import Entrant

RECOVERED_THETA = math.radians(1.0)  # rad: upright again at the end
RECOVERED_V = 0.1  # m/s: and nearly at rest


def recovered(s: RunSummary) -> bool:
    """Completed, settled inside 1° and ending upright at under 0.1 m/s."""
    return (
        s.status == "completed"
        and math.isfinite(s.settle_time)
        and abs(s.final_theta) < RECOVERED_THETA
        and abs(s.final_v) < RECOVERED_V
    )


def _load(e: Entrant, base: str, sets: Sequence[str]) -> scenario_mod.Scenario | None:
    """The scenario, or None where the law cannot start from it (the PPC's envelope must
    hold at t = 0: a start outside it is outside the law's domain, so not recovered)."""
    try:
        return scenario_mod.load(base, [*e.overrides, *sets], controller=e.controller)
    except ScenarioError as exc:
        if exc.key.startswith("controller.ppc.rho"):
            return None
        raise


def _run(scs: Sequence[scenario_mod.Scenario | None], workers: int) -> list[bool]:
    todo = [sc for sc in scs if sc is not None]
    summaries = iter(simulate_batch(todo, nthread=workers))
    return [False if sc is None else recovered(next(summaries)) for sc in scs]


@dataclass(frozen=True)
class Attraction:
    controller: str
    thetas_deg: np.ndarray
    rates_deg_s: np.ndarray
    recovered: np.ndarray  # (len(rates), len(thetas)) bool

    @property
    def share(self) -> float:
        return float(self.recovered.mean())


def region_of_attraction(
    e: Entrant,
    *,
    base: str = "paper-fig6a",
    thetas_deg: Sequence[float] = tuple(range(-80, 81, 10)),
    rates_deg_s: Sequence[float] = tuple(range(-200, 201, 50)),
    duration: float = 10.0,
    workers: int = 0,
) -> Attraction:
    """Which starts (θ(0), θ'(0)) of ``base`` the controller recovers from in ``duration``."""
    scs = [
        _load(
            e,
            base,
            [
                f"duration_s={duration!r}",
                f"initial.theta_deg={float(th)!r}",
                f"initial.theta_dot_deg_s={float(rate)!r}",
            ],
        )
        for rate in rates_deg_s
        for th in thetas_deg
    ]
    ok = np.array(_run(scs, workers)).reshape(len(rates_deg_s), len(thetas_deg))
    return Attraction(e.label, np.asarray(thetas_deg), np.asarray(rates_deg_s), ok)


@dataclass(frozen=True)
class Margin:
    """The largest value of ``key`` (between ``low`` and ``high``) the controller survives."""

    name: str
    base: str
    key: str
    low: float
    high: float
    unit: str


MARGINS = (
    Margin("largest initial tilt", "paper-fig6a", "initial.theta_deg", 0.0, 89.0, "deg"),
    Margin("largest pulse", "paper-fig7a", "disturbance.0.torque_nm", 0.0, 5000.0, "N·m"),
    Margin("heaviest rider", "paper-fig6a", "plant.m", 80.0, 1000.0, "kg"),
)


def bisect(survives: Callable[[float], bool], low: float, high: float, steps: int = 10) -> float:
    """The largest value in [low, high] that ``survives`` (assumed monotone: survives up to
    a threshold, not beyond), to (high − low)/2^steps; NaN if ``low`` does not survive."""
    if not survives(low):
        return math.nan
    if survives(high):
        return high
    for _ in range(steps):
        mid = 0.5 * (low + high)
        if survives(mid):
            low = mid
        else:
            high = mid
    return low


def margin(e: Entrant, m: Margin, *, steps: int = 10, workers: int = 0) -> float:
    def survives(value: float) -> bool:
        return _run([_load(e, m.base, [f"{m.key}={value!r}"])], workers)[0]

    return bisect(survives, m.low, m.high, steps)


def margins_table(entrants: Sequence[Entrant], *, steps: int = 10, workers: int = 0) -> str:
    """Markdown: each controller's margins (bisection, ``steps`` halvings)."""
    head = "| controller | " + " | ".join(f"{m.name} ({m.unit})" for m in MARGINS) + " |"
    lines = [head, "|---|" + "---:|" * len(MARGINS)]
    for e in entrants:
        values = [margin(e, m, steps=steps, workers=workers) for m in MARGINS]
        cells = [
            "–" if math.isnan(v) else (f"≥ {v:g}" if v == m.high else f"{v:.3g}")
            for v, m in zip(values, MARGINS, strict=True)
        ]
        lines.append(f"| {e.label} | " + " | ".join(cells) + " |")
    where = "; ".join(f"{m.name}: `{m.base}` with `{m.key}`" for m in MARGINS)
    return (
        "\n".join(lines)
        + f"\n\nBisection over each key ({where}); survives = recovered: completed, settled "
        "inside 1°, upright and under 0.1 m/s at the end.\n"
    )


def plot_attraction(maps: Sequence[Attraction], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(maps)
    cols = min(3, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False, constrained_layout=True
    )
    for ax, a in zip(axes.flat, maps, strict=False):
        ax.pcolormesh(
            a.thetas_deg, a.rates_deg_s, a.recovered.astype(float),
            cmap="RdYlGn", vmin=0, vmax=1, shading="nearest",
        )  # fmt: skip
        ax.set_title(f"{a.controller}: {100 * a.share:.0f} % recovered", fontsize=10)
        ax.set_xlabel("θ(0), deg")
        ax.set_ylabel("θ'(0), deg/s")
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle("Region of attraction: starts each controller recovers from (green)")
    images.save(fig, path)


def attraction_table(maps: Sequence[Any]) -> str:
    lines = ["| controller | recovered starts |", "|---|---:|"]
    lines += [f"| {a.controller} | {100 * a.share:.0f} % |" for a in maps]
    return "\n".join(lines) + "\n"
