"""``[reference]``: what the cart tracks (position or speed), a sum of
``[[reference.segment]]`` profiles (:mod:`segway_mj.controllers.tables`)."""

from __future__ import annotations

from typing import Any

from segway_mj.controllers.tables import KINDS as REFERENCE_KINDS
from segway_mj.controllers.tables import MAX_SEGMENTS, PROFILES, Reference, Segment
from segway_mj.scenario.reader import ScenarioError, _Reader

# [[reference.segment]]: the keys of each profile, all required.
_PROFILE_KEYS = {
    "step": ("value", "at_s"),
    "ramp": ("rate", "from_s", "to_s"),
    "min_jerk": ("value", "from_s", "duration_s"),
}


def _parse_reference(rd: _Reader, raw: Any, duration: float) -> Reference | None:
    """``[reference]``: ``kind`` and its ``[[reference.segment]]`` profiles (summed)."""
    if raw is None:
        return None
    t = rd.table(raw, "reference")
    rd.known(t, "reference.", ("kind", "segment"))
    kind = rd.string(t, "kind", "reference.", "")
    if kind not in REFERENCE_KINDS:
        raise rd.fail(
            "reference.kind", f"must be one of {', '.join(REFERENCE_KINDS)}, got {kind!r}"
        )
    entries = t.get("segment")
    if not isinstance(entries, list) or not entries:
        raise rd.fail(
            "reference.segment", "must be a non-empty array of tables ([[reference.segment]])"
        )
    if len(entries) > MAX_SEGMENTS:
        raise rd.fail("reference.segment", f"at most {MAX_SEGMENTS} segments, got {len(entries)}")
    return Reference(kind, tuple(_segment(rd, e, i, duration) for i, e in enumerate(entries)))


def _segment(rd: _Reader, raw: Any, i: int, duration: float) -> Segment:
    prefix = f"reference.segment.{i}."
    e = rd.table(raw, f"reference.segment.{i}")
    profile = rd.string(e, "profile", prefix, "")
    if profile not in PROFILES:
        raise rd.fail(f"{prefix}profile", f"must be one of {', '.join(PROFILES)}, got {profile!r}")
    keys = _PROFILE_KEYS[profile]
    rd.known(e, prefix, ("profile", *keys))
    for k in keys:
        if k not in e:  # not in the file: the line of its segment
            line = rd._line_of(f"reference.segment.{i}")
            raise ScenarioError(
                rd.source, f"{prefix}{k}", f"is required for profile {profile!r}", line
            )
    v = {k: rd.num(e, k, prefix, 0.0) for k in keys}
    start_key = "at_s" if profile == "step" else "from_s"
    start = v[start_key]
    if not 0.0 <= start < duration:
        raise rd.fail(
            f"{prefix}{start_key}", f"must be in [0, duration_s = {duration!r}), got {start!r}"
        )
    if profile == "step":
        return Segment(profile, value=v["value"], start=start, end=start)
    if profile == "ramp":
        if not v["to_s"] > start:
            raise rd.fail(f"{prefix}to_s", f"must be > from_s = {start!r}, got {v['to_s']!r}")
        return Segment(profile, rate=v["rate"], start=start, end=v["to_s"])
    if not v["duration_s"] > 0.0:
        raise rd.fail(f"{prefix}duration_s", f"must be > 0, got {v['duration_s']!r}")
    return Segment(profile, value=v["value"], start=start, end=start + v["duration_s"])


def _reference_of(d: dict[str, Any]) -> Reference | None:
    raw = d.get("reference")
    if raw is None:
        return None
    return Reference(raw["kind"], tuple(Segment(**s) for s in raw["segments"]))
