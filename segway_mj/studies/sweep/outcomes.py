"""What a sweep's runs came to: each run's outcome and its class on the outcome map, and the
table printed after a sweep."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from segway_mj.studies.sweep.results import failure_kinds
from segway_mj.studies.sweep.spec import Sweep


def outcome(r: Mapping[str, Any]) -> str:
    """One of balanced, diverged (the run was stopped), left rho1, did not settle."""
    if r["diverged"]:
        return "diverged"
    if not r["envelope_kept"]:
        return "left rho1"
    return "balanced" if math.isfinite(r["settle_time"]) else "did not settle"


def success(r: Mapping[str, Any]) -> bool:
    return outcome(r) == "balanced"


def passes(r: Mapping[str, Any]) -> bool:
    """The run meets its scenario's ``[expect]`` (rows of an old file without the column:
    unknown, counted as not)."""
    return bool(r.get("passes_expect", False))


# The outcome map's classes, best first: (label, colour).
MAP_CLASSES = (
    ("balanced, meets [expect]", "#1e8449"),
    ("balanced, misses [expect]", "#b8e186"),
    ("left ρ1 / did not settle", "#f39c12"),
    ("diverged or fell", "#c0392b"),
)


def map_class(r: Mapping[str, Any]) -> int:
    """The index in ``MAP_CLASSES`` of a run."""
    kind = outcome(r)
    if kind == "balanced":
        return 0 if passes(r) else 1
    return 3 if kind == "diverged" else 2


def summary_text(sweep: Sweep, rows: Iterable[Mapping[str, Any]]) -> str:
    """The table printed after a sweep: outcome counts, ``[expect]`` counts, the extremes.

    One pass over ``rows`` (a list, or :func:`segway_mj.studies.results.iter_rows` of the
    results file), holding only the counts and the few rows it names."""
    n = good = misses = n_ok = n_div = n_left = 0
    kinds: dict[str, int] = {}
    fast = slow = peak = None
    div: list[Mapping[str, Any]] = []
    for r in rows:
        n += 1
        kind = outcome(r)
        good += passes(r)
        for k in dict.fromkeys(failure_kinds(r)):
            kinds[k] = kinds.get(k, 0) + 1
        if kind == "balanced":
            n_ok += 1
            misses += not passes(r)
            # Strict comparisons: the first of equal runs is named, as min() and max() do.
            if fast is None or r["settle_time"] < fast["settle_time"]:
                fast = r
            if slow is None or r["settle_time"] > slow["settle_time"]:
                slow = r
            if peak is None or r["peak_abs_tau"] > peak["peak_abs_tau"]:
                peak = r
        elif kind == "diverged":
            n_div += 1
            if len(div) < 5:
                div.append(r)
        elif kind == "left rho1":
            n_left += 1
    lines = [
        f"{sweep.name}: {n} runs — {n_ok} balanced inside rho1, {n_div} stopped "
        f"(diverged or fell), {n_left} left the envelope, "
        f"{n - n_ok - n_div - n_left} did not settle"
    ]
    lines.append(
        f"  [expect] of {_base_name(sweep.base)}: {good} of {n} runs meet it, "
        f"{n - good} miss it ({misses} of them balanced)"
    )
    if kinds:
        common = sorted(kinds.items(), key=lambda kv: (-kv[1], kv[0]))
        lines.append("  missed: " + ", ".join(f"{k} in {c}" for k, c in common))

    def where(r: Mapping[str, Any]) -> str:
        return ", ".join(
            f"{k}={r[k]:g}" if isinstance(r[k], float) else f"{k}={r[k]}" for k in sweep.axes
        )

    if fast is not None and slow is not None and peak is not None:
        lines.append(f"  fastest settle {fast['settle_time']:.2f} s at {where(fast)}")
        lines.append(f"  slowest settle {slow['settle_time']:.2f} s at {where(slow)}")
        lines.append(f"  largest peak |tau| {peak['peak_abs_tau']:.0f} N·m at {where(peak)}")
    for r in div:
        lines.append(f"  diverged ({r['reason']} at {r['failure_time']:.2f} s) at {where(r)}")
    if n_div > 5:
        lines.append(f"  ... and {n_div - 5} more diverged")
    return "\n".join(lines)


def _base_name(base: str) -> str:
    return Path(base).stem if base.endswith(".toml") else base
