"""Balancing controllers: pure numerics, no MuJoCo (the simulation supplies the plant).

The names below load their modules on first use: the laws' compiled code and solvers are
imported by what runs them, not by reading a scenario.
"""

from __future__ import annotations

import importlib
from typing import Any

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
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        module = importlib.import_module(f"segway_mj.controllers.{_WHERE[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'segway_mj.controllers' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
