"""segway-mj: a MuJoCo testbed for Segway balancing controllers (Kim & Park 2016)."""

from segway_mj import _cache, _moved

_cache.refresh()  # before any compiled function is loaded from numba's cache
_moved.install()  # the studies' old names (segway_mj.sweep...): deprecated, still imported

from typing import TYPE_CHECKING  # noqa: E402

from segway_mj.dynamics import PlantParams  # noqa: E402

if TYPE_CHECKING:  # imported on first use at run time (see __getattr__)
    from segway_mj.controllers import LQR, PPC, CompiledLaw, Controller, LQRWeights, PPCGains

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

# The notebook API (segway_mj.api), loaded on first use: ``segway_mj.load``, ``.run``, ``.Run``.
# ``sweep`` and ``league`` are in ``segway_mj.api`` (their modules: ``segway_mj.studies``).
_API = ("Run", "load", "run")
__all__ += ["api", *_API]


# The controllers, loaded on first use too (their compiled code is not needed to read a
# scenario or to answer --help).
_CONTROLLERS = ("LQR", "PPC", "CompiledLaw", "Controller", "LQRWeights", "PPCGains")


def __getattr__(name: str) -> object:
    if name in _CONTROLLERS:
        from segway_mj import controllers

        return getattr(controllers, name)
    if name == "api" or name in _API:
        import importlib

        api = importlib.import_module("segway_mj.api")
        return api if name == "api" else getattr(api, name)
    moved = _moved.load(f"{__name__}.{name}")  # ``from segway_mj import sweep``, deprecated
    if moved is not None:
        return moved
    raise AttributeError(f"module 'segway_mj' has no attribute {name!r}")
