"""``[plant]`` and ``[initial]``: the planar Segway's parameters (:class:`PlantParams`), which
model it runs on, and the state it starts from."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from segway_mj.dynamics import PlantParams
from segway_mj.errors import ParameterError
from segway_mj.scenario.geometry import body_split
from segway_mj.scenario.reader import _DEG, _Reader

PLANT_MODELS = ("planar", "3d")
_PLANT_KEYS = tuple(f.name for f in fields(PlantParams))
# toml key -> (field, scale to SI/rad)
_INITIAL = {
    "theta_deg": ("theta", _DEG),
    "theta_dot_deg_s": ("theta_dot", _DEG),
    "x_m": ("x", 1.0),
    "v_m_s": ("v", 1.0),
}


@dataclass(frozen=True)
class Initial:
    """Initial state: tilt θ (rad), its rate (rad/s), position x (m), speed v (m/s)."""

    theta: float = 0.0
    theta_dot: float = 0.0
    x: float = 0.0
    v: float = 0.0


def read_initial(rd: _Reader, raw: Any) -> Initial:
    """The ``[initial]`` table: a tilt inside ±90°."""
    ini = rd.table(raw, "initial")
    rd.known(ini, "initial.", tuple(_INITIAL))
    initial = Initial(**{f: rd.num(ini, k, "initial.", 0.0) * s for k, (f, s) in _INITIAL.items()})
    if abs(initial.theta) >= math.pi / 2:
        raise rd.fail("initial.theta_deg", "must be inside (-90, 90) degrees")
    return initial


def read_plant(rd: _Reader, raw: Any) -> tuple[str, PlantParams]:
    """The ``[plant]`` table: ``model`` (one of :data:`PLANT_MODELS`) and the parameters,
    each within its physical range (:data:`segway_mj.dynamics.PLANT_RANGES`); on the 3D
    model, together a body it can be built from (:func:`segway_mj.scenario.geometry.body_split`)."""
    pl = dict(rd.table(raw, "plant"))
    model = pl.pop("model", "planar")
    if model not in PLANT_MODELS:
        raise rd.fail("plant.model", f"must be one of {', '.join(PLANT_MODELS)}, got {model!r}")
    rd.known(pl, "plant.", (*_PLANT_KEYS, "model"))
    defaults = PlantParams()
    try:
        plant = PlantParams(
            **{k: rd.num(pl, k, "plant.", getattr(defaults, k), positive=True) for k in _PLANT_KEYS}
        )
    except ParameterError as exc:
        raise rd.fail(f"plant.{exc.key}", exc.rule) from None
    if model == "3d":
        try:  # the chassis and the rider the 3D model is built from
            body_split(plant)
        except ParameterError as exc:
            raise rd.fail(f"plant.{exc.key}", exc.rule) from None
    return model, plant


def plant_of(record: dict[str, Any]) -> PlantParams:
    """The :class:`PlantParams` of a resolved record's ``plant`` (``tau_max`` None: inf)."""
    plant = dict(record)
    if plant.get("tau_max") is None:
        plant["tau_max"] = math.inf
    return PlantParams(**plant)


def _design_plant(record: dict[str, Any] | None) -> PlantParams:
    if record is None:  # a log written before design plants were declared
        return PlantParams()
    values = dict(record)
    if values.get("tau_max") is None:
        values["tau_max"] = math.inf
    return PlantParams(**values)
