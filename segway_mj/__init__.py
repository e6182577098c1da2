"""segway-mj: a MuJoCo testbed for Segway balancing controllers (Kim & Park 2016)."""

from segway_mj.controllers import LQR, PPC, CompiledLaw, Controller, LQRWeights, PPCGains
from segway_mj.dynamics import PlantParams

__version__ = "0.1.0"
__all__ = [
    "LQR",
    "PPC",
    "CompiledLaw",
    "Controller",
    "LQRWeights",
    "PPCGains",
    "PlantParams",
    "__version__",
]
