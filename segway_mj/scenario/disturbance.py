"""``[[disturbance]]``: external wrenches on the planar body over time windows."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from segway_mj.scenario.reader import _Reader

DISTURBANCE_KINDS = ("pitch_torque", "force")
# toml key -> (field, scale to SI)
_DISTURBANCE = {
    "start_s": ("start", 1.0),
    "end_s": ("end", 1.0),
    "torque_nm": ("torque", 1.0),
    "fx_n": ("fx", 1.0),
    "fz_n": ("fz", 1.0),
}


@dataclass(frozen=True)
class Disturbance:
    """An external wrench on the body, at its centre of mass, over [start, end) s.

    kind ``pitch_torque``: ``torque`` N·m about the pitch axis (positive tilts toward +x);
    kind ``force``: ``fx``, ``fz`` N in the world frame.
    """

    kind: str
    start: float
    end: float
    torque: float = 0.0
    fx: float = 0.0
    fz: float = 0.0


def read_disturbances(rd: _Reader, raw: Any, duration: float) -> tuple[Disturbance, ...]:
    """The ``[[disturbance]]`` array (``raw``: ``[]`` when absent): each starts within the
    run and before it ends."""
    dist_raw = raw
    if not isinstance(dist_raw, list):
        raise rd.fail("disturbance", "must be an array of tables ([[disturbance]])")
    disturbances = []
    for i, dr in enumerate(dist_raw):
        prefix = f"disturbance.{i}."
        dr = rd.table(dr, f"disturbance.{i}")
        rd.known(dr, prefix, ("kind", *_DISTURBANCE))
        kind = rd.string(dr, "kind", prefix, "")
        if kind not in DISTURBANCE_KINDS:
            raise rd.fail(
                f"{prefix}kind", f"must be one of {', '.join(DISTURBANCE_KINDS)}, got {kind!r}"
            )
        vals = {f: rd.num(dr, k, prefix, 0.0) * s for k, (f, s) in _DISTURBANCE.items()}
        if "start_s" not in dr or "end_s" not in dr:
            raise rd.fail(f"{prefix}start_s", "start_s and end_s are required")
        if not vals["start"] < duration:
            raise rd.fail(
                f"{prefix}start_s", f"must be < duration_s = {duration!r}, got {vals['start']!r}"
            )
        if not 0 <= vals["start"] < vals["end"]:
            raise rd.fail(
                f"{prefix}end_s",
                f"must satisfy 0 <= start_s < end_s, got {vals['start']!r} and {vals['end']!r}",
            )
        wrong = [k for k in (("torque_nm",) if kind == "force" else ("fx_n", "fz_n")) if k in dr]
        if wrong:
            raise rd.fail(f"{prefix}{wrong[0]}", f"does not apply to kind {kind!r}")
        disturbances.append(Disturbance(kind=kind, **vals))
    return tuple(disturbances)
