"""Balancing controllers: pure numerics, no MuJoCo (the simulation supplies the plant).

The names below load their modules on first use: the laws' compiled code and solvers are
imported by what runs them, not by reading a scenario.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what the names are, for the type checker (imported on first use at run time)
    from segway_mj.controllers.base import (
        CompiledLaw,
        Controller,
        ControllerLoadError,
        load_controller_class,
    )
    from segway_mj.controllers.lqr import LQR, dlqr, lqr_step
    from segway_mj.controllers.ppc import PPC, ppc_step, rho
    from segway_mj.controllers.tables import LQRWeights, PPCGains

_WHERE = {
    "CompiledLaw": "base",
    "Controller": "base",
    "ControllerLoadError": "base",
    "load_controller_class": "base",
    "LQR": "lqr",
    "dlqr": "lqr",
    "lqr_step": "lqr",
    "LQRWeights": "tables",
    "PPC": "ppc",
    "ppc_step": "ppc",
    "rho": "ppc",
    "PPCGains": "tables",
}
__all__ = [
    "LQR",
    "PPC",
    "CompiledLaw",
    "Controller",
    "ControllerLoadError",
    "LQRWeights",
    "PPCGains",
    "dlqr",
    "load_controller_class",
    "lqr_step",
    "ppc_step",
    "rho",
]
assert sorted(__all__) == sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        module = importlib.import_module(f"segway_mj.controllers.{_WHERE[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'segway_mj.controllers' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
