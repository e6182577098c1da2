"""A two-wheeled Segway on the ground through MuJoCo contact: model, world, state, runner.

The world's records (:mod:`segway_mj.scenario.world`) are the scenario's, re-exported here.
Everything else (MuJoCo, numba) is imported on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

from segway_mj.scenario.world import (
    Bumps,
    Heading,
    Lean,
    Losses,
    Patch,
    Payload,
    Push,
    RiderChange,
    Slope,
    Step,
    WorldOptions,
)

_LAZY = {
    "MODEL3D_PATH": "model",
    "BodySplit": "model",
    "body_split": "model",
    "load_model3d": "model",
    "Segway3D": "plant3d",
    "WheelContact": "plant3d",
    "LOG_FIELDS": "run",
    "Initial3D": "run",
    "Run3D": "run",
    "run_3d": "run",
    "STATE_NAMES": "state",
    "heading_params": "state",
    "heading_torque": "state",
    "planar_state": "state",
    "split_torque": "state",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(f"segway_mj.world.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'segway_mj.world' has no attribute {name!r}")


__all__ = [
    "LOG_FIELDS",
    "MODEL3D_PATH",
    "STATE_NAMES",
    "BodySplit",
    "Bumps",
    "Heading",
    "Initial3D",
    "Lean",
    "Losses",
    "Patch",
    "Payload",
    "Push",
    "RiderChange",
    "Run3D",
    "Segway3D",
    "Slope",
    "Step",
    "WheelContact",
    "WorldOptions",
    "body_split",
    "heading_params",
    "heading_torque",
    "load_model3d",
    "planar_state",
    "run_3d",
    "split_torque",
]
