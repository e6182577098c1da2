"""The Gymnasium envs' arguments and actions, checked as Gymnasium's own environments check
theirs: a bad value is a ``TypeError`` (the wrong kind of value) or a ``ValueError`` (the
right kind, outside the rule) naming the argument and the rule, at construction, never at a
later reset or step.

A range of :class:`~segway_mj.envs.segway.SegwayEnv` is checked against the scenario's own
rules at every corner of the box it spans (each key at its low or high end, the others with
it): the scenario is loaded again with those values as ``--set`` keys (a scenario given as
a :class:`Scenario` object: its initial state read by the ``[initial]`` reader and checked
against the envelope, its plant by :class:`~segway_mj.dynamics.PlantParams`' ranges), so
every state and plant a reset draws is one the scenario accepts.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import numbers
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from segway_mj.errors import ParameterError
from segway_mj.scenario import Scenario, ScenarioError
from segway_mj.scenario.controller import _check_envelope
from segway_mj.scenario.plant import read_initial
from segway_mj.scenario.reader import _Reader


def is_real(value: Any) -> bool:
    """A real number (Python's or numpy's), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def flag(value: Any, what: str) -> bool:
    """``value`` as a bool; anything but a bool (``"no"``, 0, None) is a TypeError."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{what} must be a bool (True or False), got {value!r}")
    return bool(value)


def mapping(value: Any, what: str) -> Mapping[str, Any]:
    """``value`` if it is a mapping (a dict), else a TypeError; None is an empty one."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise TypeError(f"{what} must be a dict, got {type(value).__name__} {value!r}")
    return value


def action(value: Any, shape: tuple[int, ...], what: str = "action") -> np.ndarray:
    """``value`` as a float64 array of the action space's ``shape``, every entry finite (a
    value outside [-1, 1] is clipped later, as documented); else a TypeError (not an array
    of numbers) or a ValueError (another shape, a NaN or an infinity)."""
    rule = f"an array of real numbers of shape {shape} (the action space's)"
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # a ragged sequence
        raise TypeError(f"{what} must be {rule}, got {value!r}") from None
    if a.dtype.kind not in "iuf":
        raise TypeError(f"{what} must be {rule}, got {value!r}")
    if a.shape != shape:
        raise ValueError(f"{what} must be {rule}, got shape {a.shape}")
    a = a.astype(np.float64)
    if not np.isfinite(a).all():
        raise ValueError(f"{what} must be finite, got {value!r}")
    return a


def ranges(given: Any, known: Mapping[str, Any], what: str) -> dict[str, tuple[float, float]]:
    """``given`` as ranges: each a (low, high) pair of finite numbers, low ≤ high, under a
    known key."""
    out: dict[str, tuple[float, float]] = {}
    for key, pair in mapping(given, what).items():
        if key not in known:
            raise ValueError(f"{what}: unknown key {key!r} (known: {', '.join(known)})")
        ok = isinstance(pair, (tuple, list)) and len(pair) == 2
        if not ok or not all(is_real(v) and math.isfinite(v) for v in pair):
            raise ValueError(f"{what}.{key}: must be a (low, high) pair of numbers, got {pair!r}")
        if pair[0] > pair[1]:
            raise ValueError(f"{what}.{key}: low {pair[0]!r} > high {pair[1]!r}")
        out[key] = (float(pair[0]), float(pair[1]))
    return out


def corners(box: Mapping[str, tuple[float, float]]) -> Iterator[dict[str, float]]:
    """Every corner of ``box``: each key at its low or its high end (sorted keys)."""
    keys = sorted(box)
    for ends in itertools.product(*(sorted(set(box[k])) for k in keys)):
        yield dict(zip(keys, ends, strict=True))


Loader = Callable[[Mapping[str, Any]], Scenario]
"""Loads the env's scenario again with extra dotted ``--set`` keys (name or file given)."""


def ends(
    base: Scenario,
    loader: Loader | None,
    initial_ranges: Mapping[str, tuple[float, float]],
    plant_ranges: Mapping[str, tuple[float, float]],
    *,
    default_initial: bool = False,
) -> None:
    """Every corner of the initial and of the plant ranges is a scenario ``base`` accepts
    (the module), else a ValueError naming the range, the corner and the scenario's rule
    (``default_initial``: the initial ranges are the env's defaults, not given)."""
    for what, table, box in (
        ("initial_ranges", "initial", initial_ranges),
        ("plant_ranges", "plant", plant_ranges),
    ):
        for corner in corners(box):
            try:
                if loader is not None:
                    loader({f"{table}.{k}": v for k, v in corner.items()})
                elif table == "initial":
                    _initial_rules(base, corner)
                else:
                    dataclasses.replace(base.plant, **corner)
            except (ScenarioError, ParameterError) as exc:
                at = ", ".join(f"{k}={v!r}" for k, v in corner.items())
                note = ""
                if default_initial and table == "initial":
                    note = " (the default ranges: give initial_ranges= inside the rule)"
                raise ValueError(
                    f"{what}: the scenario refuses the end ({at}) of the ranges{note}: {exc}"
                ) from None


def _initial_rules(base: Scenario, corner: Mapping[str, float]) -> None:
    """The ``[initial]`` reader's rules and the envelope's at t = 0, for ``base``'s own
    initial state with ``corner`` (``[initial]`` keys and units) in it."""
    ini = base.initial
    raw = {
        "theta_deg": math.degrees(ini.theta),
        "theta_dot_deg_s": math.degrees(ini.theta_dot),
        "x_m": ini.x,
        "v_m_s": ini.v,
        **corner,
    }
    rd = _Reader("scenario", "")
    initial = read_initial(rd, raw)
    _check_envelope(rd, base.controller.type, base.controller.ppc, initial)
