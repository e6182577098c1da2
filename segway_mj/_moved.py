"""The old names of modules that moved, kept working for one more release.

The studies were top-level modules (``segway_mj.sweep``...) before they moved into
:mod:`segway_mj.studies`, and the MCAP log's reader was ``segway_mj.mcap_log`` before the logs
became :mod:`segway_mj.logs`. ``import segway_mj.sweep``, ``from segway_mj.sweep import X`` and
``from segway_mj import sweep`` still work: each gives the very module at its new name, with a
:class:`DeprecationWarning` that names it. A finder on ``sys.meta_path`` (:func:`install`,
called by ``segway_mj/__init__.py``) answers the imports and :func:`load` the package's
``__getattr__``; neither imports a study until its old name is asked for.
"""

from __future__ import annotations

import importlib
import os
import sys
import warnings
from importlib.machinery import ModuleSpec
from types import FrameType, ModuleType
from typing import Any

# Old name → new name; every name under an old one (``segway_mj.sweep.spec``) moved with it.
MOVED = {
    "segway_mj.sweep": "segway_mj.studies.sweep",
    "segway_mj.league": "segway_mj.studies.league",
    "segway_mj.metrics": "segway_mj.studies.metrics",
    "segway_mj.figures": "segway_mj.studies.figures",
    "segway_mj.tune": "segway_mj.studies.tune",
    "segway_mj.robustness": "segway_mj.studies.robustness",
    "segway_mj.analysis": "segway_mj.studies.analysis",
    "segway_mj.results": "segway_mj.studies.results",
    # The MCAP log's reading (its documented use: ``from segway_mj.mcap_log import read_log``)
    "segway_mj.mcap_log": "segway_mj.logs.mcap.read",
}


def new_name(old: str) -> str | None:
    """The name a moved module (or a module under one) has now; None if ``old`` did not move."""
    if not old.startswith("segway_mj."):  # every import asks: most are answered here
        return None
    head, dot, rest = old.partition(".")
    second, _, rest = rest.partition(".")
    new = MOVED.get(f"{head}{dot}{second}")
    if new is None:
        return None
    return f"{new}.{rest}" if rest else new


def message(old: str, new: str) -> str:
    """What the deprecation warning of ``old`` says."""
    return (
        f"{old} moved to {new}: import {new} instead; the old name {old} is deprecated "
        "and will be removed in the next release"
    )


def _warn(old: str, new: str) -> None:
    """Warn of ``old``, pointing at the line that imported it (not at the import system)."""
    here = os.path.realpath(__file__)
    # What an old name's import passes through on its way from the code that asked for it:
    # this module, the package's ``__getattr__`` and ``importlib.import_module``.
    plumbing = {here, os.path.join(os.path.dirname(here), "__init__.py")}
    plumbing.add(os.path.realpath(importlib.__file__ or ""))
    level = 1
    frame: FrameType | None = sys._getframe(1)
    while frame is not None:
        file = frame.f_code.co_filename
        if not ("importlib" in file and "_bootstrap" in file):  # frames warn() skips itself
            level += 1
            if os.path.realpath(file) not in plumbing:
                break
        frame = frame.f_back
    warnings.warn(message(old, new), DeprecationWarning, stacklevel=level)


class _Loader:
    """Gives the module at its new name for the old one (the import system files it under
    both names: they are the same object)."""

    def __init__(self, new: str) -> None:
        self.new = new
        self._spec: ModuleSpec | None = None

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        _warn(spec.name, self.new)
        module = importlib.import_module(self.new)
        self._spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The module runs once, under its new name; the import system set its ``__spec__``
        # to the old name's in between: it is given back its own.
        module.__spec__ = self._spec


class _Finder:
    """The ``sys.meta_path`` finder of the old names (first in the path: a name under an old
    one is not looked for in the new module's folder under the old name)."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> ModuleSpec | None:
        new = new_name(fullname)
        if new is None:
            return None
        return ModuleSpec(fullname, _Loader(new))  # type: ignore[arg-type]


def install() -> None:
    """Answer the old names' imports from now on (once, however often it is called)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())


def load(old: str) -> ModuleType | None:
    """The module ``old`` names now (imported, with the warning), or None if it did not move:
    what ``segway_mj.__getattr__`` gives for ``from segway_mj import sweep``."""
    if old not in MOVED:
        return None
    return importlib.import_module(old)
