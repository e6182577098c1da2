"""Balancing controllers: pure numerics, no MuJoCo (the simulation supplies the plant)."""

from segway_mj.controllers.base import (
    CompiledLaw,
    Controller,
    ControllerLoadError,
    load_controller_class,
)
from segway_mj.controllers.lqr import LQR, LQRWeights, dlqr, lqr_step
from segway_mj.controllers.ppc import PPC, PPCGains, ppc_step, rho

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
