"""The versions a run depends on: printed by ``segway-mj --version``, recorded in every log."""

from __future__ import annotations

import platform
from functools import cache
from importlib import metadata

# The packages whose release can move a result: the engine, the compiler of the laws, the
# numerics, and the log's encoders.
DEPENDENCIES = (
    "mujoco",
    "numba",
    "llvmlite",
    "numpy",
    "scipy",
    "foxglove-sdk",
    "mcap",
    "protobuf",
)


@cache
def _versions() -> tuple[tuple[str, str], ...]:
    out = [("python", platform.python_version())]
    for dist in ("segway-mj", *DEPENDENCIES):
        try:
            out.append((dist, metadata.version(dist)))
        except metadata.PackageNotFoundError:
            out.append((dist, "not installed"))
    return tuple(out)


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a run depends on (without importing them)."""
    return dict(_versions())


def describe() -> str:
    """One line: this project's version, then the engine's and the rest."""
    v = versions()
    rest = ", ".join(f"{k} {v[k]}" for k in ("mujoco", "numba", "numpy", "scipy", "python"))
    return f"segway-mj {v['segway-mj']} ({rest})"
