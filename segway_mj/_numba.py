"""numba's start, without the SciPy import it does not need.

The first compile or cache load of a process installs numba's registries, and one of them
(``numba.np.arraymath``) probes for BLAS by importing ``scipy.linalg.cython_blas``. That
import loads the whole of ``scipy.linalg`` (0.4 s, a fifth of a warm one-second run) only to
learn whether the module exists. :func:`load_registries` answers that probe from the file
system instead and installs the registries at once; the real module is imported, by numba's
own code, the first time a compiled function calls BLAS (none of the package's does)."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

_PROBED = "scipy.linalg.cython_blas"


def _blas_present() -> bool:
    """Whether SciPy's Cython BLAS module is installed, found without importing SciPy."""
    try:
        spec = importlib.util.find_spec("scipy")
    except (ImportError, ValueError):
        return False
    if spec is None or not spec.submodule_search_locations:
        return False
    return any(
        any(Path(root, "linalg").glob("cython_blas*")) for root in spec.submodule_search_locations
    )


def load_registries() -> None:
    """Install numba's CPU registries now (once a process), with its BLAS probe answered
    from the file system. Where the probe already ran, or SciPy's BLAS is not installed
    (numba then probes for itself and finds none), this is numba's own first refresh."""
    if "numba.np.arraymath" in sys.modules:
        return
    from numba.core.registry import cpu_target

    stub = _PROBED not in sys.modules and _blas_present()
    if stub:
        sys.modules[_PROBED] = types.ModuleType(_PROBED)
    try:
        cpu_target.target_context.refresh()
    finally:
        if stub:
            sys.modules.pop(_PROBED, None)
