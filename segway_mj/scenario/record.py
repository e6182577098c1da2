"""The :class:`Scenario` record, its resolved form (plain data: what a log stores and a
sweep's run id hashes) and the way back from it (:func:`from_resolved`)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

from segway_mj.controllers.tables import Reference
from segway_mj.dynamics import PlantParams
from segway_mj.scenario.controller import ControllerSpec, controller_of
from segway_mj.scenario.disturbance import Disturbance
from segway_mj.scenario.expect import METRIC_EXPECTS, Expect
from segway_mj.scenario.motor import MotorParams
from segway_mj.scenario.plant import Initial, plant_of
from segway_mj.scenario.reader import _SCALARS, ScenarioError
from segway_mj.scenario.reference import _reference_of
from segway_mj.scenario.sensing import EstimatorSpec, Sensors, _sensing_of
from segway_mj.scenario.world import World, _world_of


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    tags: tuple[str, ...]
    duration: float
    timestep: float
    control_period: float
    initial: Initial
    plant: PlantParams
    controller: ControllerSpec
    disturbances: tuple[Disturbance, ...]
    expect: Expect
    source: str = "<memory>"
    text: str = ""
    sensors: Sensors = field(default_factory=Sensors)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    motor: MotorParams = field(default_factory=MotorParams)
    world: World = field(default_factory=World)
    reference: Reference | None = None

    @property
    def steps(self) -> int:
        return round(self.duration / self.timestep)

    @property
    def hold(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.timestep)

    def resolved(self) -> dict[str, Any]:
        """Every parameter after defaults and overrides, as plain data (SI units, rad)."""
        d = _plain(self)
        d.pop("text")
        d["controller"]["custom"] = dict(self.controller.custom)
        d["controller"]["gains"] = dict(self.controller.gains)
        d["controller"]["design_plant"]["tau_max"] = None
        d["plant"]["tau_max"] = None if math.isinf(self.plant.tau_max) else self.plant.tau_max
        d["estimator"]["custom"] = dict(self.estimator.custom)
        # Left out while off: a run without them keeps the record (and the sweep run id)
        # it had before they existed.
        if self.sensors == Sensors():
            d.pop("sensors")
        if self.estimator == EstimatorSpec():
            d.pop("estimator")
        if not self.motor.enabled:
            del d["motor"]  # the ideal torque, as before motors: the same logs and run hashes
        if self.world == World():
            del d["world"]  # the planar model, as before the 3D world
        if self.reference is None:
            del d["reference"]
        for key in METRIC_EXPECTS:  # unset, as before these bounds existed: the same run ids
            if d["expect"][key] is None:
                del d["expect"][key]
        if self.expect.ensemble == 1 and self.expect.min_pass_share == 1.0:
            del d["expect"]["ensemble"], d["expect"]["min_pass_share"]  # the same way
        return d


def _plain(value: Any) -> Any:
    """``dataclasses.asdict`` for these frozen records (same result, without deep copies:
    a sweep hashes every run's parameters)."""
    if type(value) in _SCALARS:  # most of a record: returned as they are, as asdict does
        return value
    names = _FIELD_NAMES.get(type(value))
    if names is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = _FIELD_NAMES[type(value)] = tuple(f.name for f in fields(value))
    if names is not None:
        return {k: _plain(getattr(value, k)) for k in names}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


# A record class's field names (``fields`` walks the class's dict on every call).
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def from_resolved(resolved: dict[str, Any], *, source: str = "<log>", text: str = "") -> Scenario:
    """Rebuild a :class:`Scenario` from :meth:`Scenario.resolved` (as stored in a log)."""
    try:
        d = dict(resolved)
        plant, c = d["plant"], d["controller"]
        return Scenario(
            name=d["name"],
            description=d["description"],
            tags=tuple(d["tags"]),
            duration=d["duration"],
            timestep=d["timestep"],
            control_period=d["control_period"],
            initial=Initial(**d["initial"]),
            plant=plant_of(plant),
            controller=controller_of(c),
            disturbances=tuple(Disturbance(**x) for x in d["disturbances"]),
            expect=Expect(**d["expect"]),
            source=source,
            text=text,
            **_sensing_of(d),
            motor=MotorParams(**d.get("motor", {})),
            world=_world_of(d),
            reference=_reference_of(d),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(
            source, "parameters", f"not a segway-mj scenario record ({exc})"
        ) from None
