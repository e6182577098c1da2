"""What a run is set up with: its controller, the model it steps, its Python estimator."""

from __future__ import annotations

from typing import Any

import numpy as np

from segway_mj.controllers import Controller, ControllerLoadError, catalog, load_controller_class
from segway_mj.controllers.base import accepts_keyword
from segway_mj.controllers.catalog import LAWS
from segway_mj.errors import ControllerError
from segway_mj.native import workspace
from segway_mj.plant import DesignPlant, Plant
from segway_mj.scenario import Scenario


def make_controller(scenario: Scenario, plant: Plant | None = None) -> tuple[Controller, str]:
    """Build the scenario's controller. A model-based law is designed on the scenario's
    design plant (``controller.design_plant``, the nominal one by default), never on the
    simulated one; ``plant`` is unused and kept for callers that pass it."""
    spec = scenario.controller
    if spec.type in LAWS:
        design = design_plant(scenario)
        try:
            return catalog.build(spec.type, spec.law_gains(), design, spec.ppc), spec.type
        except (np.linalg.LinAlgError, ValueError) as exc:
            # Valid gains on a valid plant can still be a problem the design cannot solve.
            from segway_mj.scenario import ScenarioError

            raise ScenarioError(
                scenario.source,
                f"controller.{spec.type}",
                f"no {LAWS[spec.type].title} design for these gains and this design plant ({exc})",
            ) from None
    cls = load_controller_class(spec.type)
    try:
        return cls(**dict(spec.custom)), spec.type
    except TypeError as exc:
        raise ControllerLoadError(f"controller {spec.type!r}: [controller.custom]: {exc}") from None
    except Exception as exc:  # the user's constructor failing is the user's input, not our crash
        raise ControllerLoadError(
            f"controller {spec.type!r}: its constructor raised {type(exc).__name__}: {exc}"
        ) from None


def design_plant(scenario: Scenario) -> DesignPlant:
    """The plant the scenario's law is designed on: ``controller.design_plant`` (the nominal
    plant by default) over the scenario's physics step and control period."""
    spec = scenario.controller
    return DesignPlant(spec.design_plant, scenario.timestep, scenario.control_period)


def reset_controller(controller: Any, scenario: Scenario) -> None:
    """``controller.reset`` for a run of ``scenario``: with ``control_period``, and with
    ``plant`` (the :func:`design_plant`) when its ``reset`` takes that keyword."""
    if accepts_keyword(controller.reset, "plant"):
        controller.reset(control_period=scenario.control_period, plant=design_plant(scenario))
    else:
        controller.reset(control_period=scenario.control_period)


def run_plant(scenario: Scenario, plant: Any = None) -> Any:
    """The model a run of ``scenario`` steps: ``plant`` when it was built for it, else a new
    one (the 3D model; or the planar one with MuJoCo's sensors on when sensing is, the wheel
    driven through the scenario's motors, voltage in, when they are on)."""
    if scenario.world.is3d:
        return _plant3d(scenario, plant)
    motor = scenario.motor if scenario.motor.enabled else None
    if plant is None or plant.sensors != scenario.sensors.enabled or plant.motor != motor:
        plant = Plant(
            scenario.plant,
            timestep=scenario.timestep,
            sensors=scenario.sensors.enabled,
            motor=scenario.motor,
        )
    return plant


def _plant3d(scenario: Scenario, plant: Any) -> Any:
    """The 3D model of ``scenario``: ``plant`` if it was built for it, else a new one."""
    from segway_mj.world.plant3d import Segway3D

    w = scenario.world.options
    motor = scenario.motor if scenario.motor.enabled else None
    if (
        isinstance(plant, Segway3D)
        and plant.params == scenario.plant
        and plant.world == w
        and plant.timestep == scenario.timestep
        and plant.motor == motor
    ):
        return plant
    return Segway3D(scenario.plant, w, timestep=scenario.timestep, motor=motor)


def user_estimator(scenario: Scenario, pipeline: workspace.Pipeline) -> Any:
    """The scenario's Python estimator, reset for the run, or None (a compiled one)."""
    from segway_mj.sensing import estimators as es

    if pipeline.estimator.kind != es.EXTERNAL:
        return None
    from segway_mj.sensing.user import make_estimator

    estimator = make_estimator(scenario.estimator)
    try:
        estimator.reset(control_period=scenario.control_period)
    except Exception as exc:
        raise ControllerError(f"estimator reset() raised {type(exc).__name__}: {exc}") from exc
    return estimator


def runs_compiled(cls: type) -> bool:
    """Whether ``compiled()`` stands for this controller class: one that overrides
    ``__call__`` below the class that defined ``compiled`` (a subclass of PPC that
    changes the law) runs its own ``__call__`` from Python."""
    mro = cls.__mro__
    law = next((c for c in mro if "compiled" in vars(c)), None)
    call = next((c for c in mro if "__call__" in vars(c)), None)
    return law is not None and call in law.__mro__
