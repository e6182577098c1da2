"""Scenarios as data: ``scenarios/*.toml`` parsed into frozen, validated dataclasses.

One module per table, each with its record, its reader and its rules: :mod:`.plant`
(``[plant]``, ``[initial]``), :mod:`.controller`, :mod:`.disturbance`, :mod:`.expect`,
:mod:`.reference`, :mod:`.sensing` (``[sensors]``, ``[estimator]``), :mod:`.motor`,
:mod:`.world` and :mod:`.heading` (the 3D model's ``[world]``, its Segway's shapes in
:mod:`.geometry`); :mod:`.header` the top-level keys, :mod:`.reader` what every reader
shares (:class:`ScenarioError`), :mod:`.parse` the whole file, :mod:`.record` the
:class:`Scenario`, :mod:`.overrides` ``--set`` and overlays, :mod:`.registry` the shipped
scenarios. Nothing here imports MuJoCo or the simulation.
"""

from __future__ import annotations

from segway_mj.scenario.controller import _PPC_KEYS as _PPC_KEYS
from segway_mj.scenario.controller import (
    BUILTIN_CONTROLLERS,
    ControllerSpec,
)
from segway_mj.scenario.controller import _gains_table as _gains_table
from segway_mj.scenario.controller import _read_gains as _read_gains
from segway_mj.scenario.disturbance import (
    DISTURBANCE_KINDS,
    Disturbance,
)
from segway_mj.scenario.expect import _EXPECT as _EXPECT
from segway_mj.scenario.expect import (
    MAX_ENSEMBLE,
    METRIC_EXPECTS,
    Expect,
)
from segway_mj.scenario.header import (
    MAX_DURATION,
    MIN_TIMESTEP,
)
from segway_mj.scenario.motor import _MOTOR as _MOTOR
from segway_mj.scenario.motor import (
    MAX_MOTORS,
    MotorParams,
)
from segway_mj.scenario.overrides import _toml_value as _toml_value
from segway_mj.scenario.overrides import (
    apply_set,
    load_over,
    load_raw,
    overlay_assignments,
)
from segway_mj.scenario.plant import (
    PLANT_MODELS,
    Initial,
)
from segway_mj.scenario.reader import (
    MAX_WRENCH,
    NAME_PATTERN,
    ScenarioError,
    check_name,
)
from segway_mj.scenario.record import (
    Scenario,
    from_resolved,
)
from segway_mj.scenario.record import _plain as _plain
from segway_mj.scenario.registry import (
    SCENARIO_DIR,
    known_scenarios,
    load,
    load_all,
    read_toml,
    resolve_path,
)
from segway_mj.scenario.sensing import (
    ESTIMATOR_TYPES,
    MAX_LATENCY,
    EstimatorSpec,
    SensorChannel,
    Sensors,
)
from segway_mj.scenario.world import (
    World,
)

__all__ = [
    "BUILTIN_CONTROLLERS",
    "DISTURBANCE_KINDS",
    "ESTIMATOR_TYPES",
    "MAX_DURATION",
    "MAX_ENSEMBLE",
    "MAX_LATENCY",
    "MAX_MOTORS",
    "MAX_WRENCH",
    "METRIC_EXPECTS",
    "MIN_TIMESTEP",
    "NAME_PATTERN",
    "PLANT_MODELS",
    "SCENARIO_DIR",
    "ControllerSpec",
    "Disturbance",
    "EstimatorSpec",
    "Expect",
    "Initial",
    "MotorParams",
    "Scenario",
    "ScenarioError",
    "SensorChannel",
    "Sensors",
    "World",
    "apply_set",
    "check_name",
    "from_resolved",
    "known_scenarios",
    "load",
    "load_all",
    "load_over",
    "load_raw",
    "overlay_assignments",
    "read_toml",
    "resolve_path",
]
