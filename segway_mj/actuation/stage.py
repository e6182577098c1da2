"""The actuation stage a scenario configures, laid out for the workspace."""

from __future__ import annotations

import mujoco
import numpy as np

from segway_mj.actuation import motor
from segway_mj.pipeline.stage import Stage
from segway_mj.scenario import Scenario

# The DC-motor actuators of each model: the planar model's one, the 3D model's per wheel.
PLANAR_MOTORS = ("wheel_motor",)
WHEEL_MOTORS = ("wheel_left_motor", "wheel_right_motor")


def actuation(scenario: Scenario) -> Stage:
    """The DC motors of ``scenario.motor`` when enabled, else the ideal torque (kind 0). On
    the 3D model each wheel's motors are driven on their own (:mod:`segway_mj.world.stage`)."""
    if not scenario.motor.enabled:
        return Stage()
    is3d = scenario.world.is3d
    region = np.zeros(motor.REGION3D if is3d else motor.REGION)
    region[: motor.N_PARAMS] = motor.params(scenario.motor, scenario.timestep, 2 if is3d else 1)
    units = {**motor.SIGNAL_UNITS, **(motor.WHEEL_SIGNAL_UNITS if is3d else {})}
    return Stage(kind=motor.MOTOR, data=region, signals=tuple(units), units=tuple(units.values()))


def check_model(data: mujoco.MjData | None) -> None:
    """Refuse to drive a model whose wheel actuators are not DC motors: the drive writes a
    voltage, which an ideal torque actuator would apply as N·m."""
    m = None if data is None else data.model
    dcmotor = int(mujoco.mjtGain.mjGAIN_DCMOTOR)

    def is_motor(name: str) -> bool:
        assert m is not None
        i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        return i >= 0 and int(m.actuator_gaintype[i]) == dcmotor

    if m is not None and m.nu == 1 and is_motor(PLANAR_MOTORS[0]):
        return
    if m is not None and all(is_motor(name) for name in WHEEL_MOTORS):
        return
    raise ValueError(
        "the motor is on: the run's model must be compiled with it "
        "(plant.compiled_model(params, timestep, motor) or Segway3D(..., motor=motor)), "
        "and workspace.build given its MjData"
    )
