r"""MuJoCo's public C API, callable from numba-compiled code.

The route, chosen so that no compiled code depends on the layout of ``mjModel`` or
``mjData``: the ``libmujoco`` that the ``mujoco`` wheel ships (the library its Python
bindings use, so the very same ``mjcb_control`` global) is loaded into LLVM's symbol table
with ``llvmlite.binding.load_library_permanently``, and the few functions the loop needs
are declared as numba ``ExternalFunction``\ s: they resolve by name when a kernel is
linked, which keeps kernels cacheable on disk (a ctypes function pointer would not).

- ``mj_getState`` / ``mj_setState`` move time, ``qpos``, ``qvel``, ``qacc_warmstart``,
  ``ctrl``, ``xfrc_applied`` and ``userdata`` between ``mjData`` and a float64 buffer, selected by
  the :data:`TIME` ... :data:`USERDATA` bits of ``mjtState``.
- ``mj_step`` advances one physics step (it runs ``mjcb_control`` inside, if one is set);
  ``mj_step1`` / ``mj_step2`` are its two halves, split where ``mjcb_control`` is called.
- ``mj_fwdPosition`` / ``mj_sensorPos`` / ``mj_fwdVelocity`` / ``mj_sensorVel`` recompute the
  position- and velocity-stage sensors of the current state (the sensing stage's loop path).
- ``mjModel*`` / ``mjData*`` are passed as integers (``MjModel._address``) and turned back
  into pointers by :func:`as_ptr`; a workspace's address travels the same way, stored in
  ``userdata[0]`` (addresses are below 2**53 here, so a double holds them exactly).

MuJoCo's profiling timers: the Python bindings set ``mjcb_time`` (a clock read by every
stage of ``mj_step`` to fill ``MjData.timer``), which costs a quarter of a step of these
small models (3.2 -> 2.35 µs a step on ``paper-fig2``, measured with ``perf``: the clock
reads). Nothing here reads ``MjData.timer``, so every run and sweep steps inside
:func:`timers_off`, which sets ``mjcb_time`` to NULL and puts back what it found when the
last block that wanted it off ends (``set_mjcb_time(None)`` would not do it: the bindings
keep their own clock installed).
"""

from __future__ import annotations

import ctypes
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import llvmlite.binding as llvm
import mujoco
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

# mjtState bits, as this MuJoCo release numbers them (4.0 inserted HISTORY before WARMSTART).
_S = mujoco.mjtState
TIME, QPOS, QVEL = int(_S.mjSTATE_TIME), int(_S.mjSTATE_QPOS), int(_S.mjSTATE_QVEL)
QACC_WARMSTART, CTRL = int(_S.mjSTATE_WARMSTART), int(_S.mjSTATE_CTRL)
XFRC_APPLIED, USERDATA = int(_S.mjSTATE_XFRC_APPLIED), int(_S.mjSTATE_USERDATA)


def library_path() -> Path:
    """The ``libmujoco.so.*`` (``.dylib``, ``.dll``) inside the installed ``mujoco`` package."""
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so.*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[-1]
    raise ImportError(f"no MuJoCo shared library in {folder}")


llvm.load_library_permanently(os.fspath(library_path()))
# The very library the bindings loaded (dlopen of a loaded library returns it): its globals.
_mjcb_time = ctypes.c_void_p.in_dll(ctypes.CDLL(os.fspath(library_path())), "mjcb_time")
_timers_lock = threading.Lock()
_timers_off_depth = 0
_timers_saved: int | None = None


def timers_enabled() -> bool:
    """Whether MuJoCo's profiling clock (``mjcb_time``) is installed right now."""
    return _mjcb_time.value is not None


@contextmanager
def timers_off() -> Iterator[None]:
    """MuJoCo's profiling timers off while the block runs (see the module docstring).

    Blocks may nest and run in several threads at once: the clock is taken out when the
    first begins and put back when the last ends.
    """
    global _timers_off_depth, _timers_saved
    with _timers_lock:
        if _timers_off_depth == 0:
            _timers_saved = _mjcb_time.value
            _mjcb_time.value = None
        _timers_off_depth += 1
    try:
        yield
    finally:
        with _timers_lock:
            _timers_off_depth -= 1
            if _timers_off_depth == 0:
                _mjcb_time.value = _timers_saved


_vp = types.voidptr
_buf = types.CPointer(types.float64)
mj_getState: Any = types.ExternalFunction("mj_getState", types.void(_vp, _vp, _buf, types.int32))
mj_setState: Any = types.ExternalFunction("mj_setState", types.void(_vp, _vp, _buf, types.int32))
mj_stateSize: Any = types.ExternalFunction("mj_stateSize", types.int32(_vp, types.int32))
mj_step: Any = types.ExternalFunction("mj_step", types.void(_vp, _vp))
mj_step1: Any = types.ExternalFunction("mj_step1", types.void(_vp, _vp))
mj_step2: Any = types.ExternalFunction("mj_step2", types.void(_vp, _vp))
# The position and velocity stages of mj_forward and their sensors (for the sensing stage).
mj_fwdPosition: Any = types.ExternalFunction("mj_fwdPosition", types.void(_vp, _vp))
mj_sensorPos: Any = types.ExternalFunction("mj_sensorPos", types.void(_vp, _vp))
mj_fwdVelocity: Any = types.ExternalFunction("mj_fwdVelocity", types.void(_vp, _vp))
mj_sensorVel: Any = types.ExternalFunction("mj_sensorVel", types.void(_vp, _vp))


def _as_ptr(typingctx: Any, address: Any) -> Any:
    """``void*`` from an integer address (``MjData._address``, ``ndarray.ctypes.data``)."""
    sig = _vp(types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(_vp))

    return sig, codegen


as_ptr: Any = intrinsic(_as_ptr)


def _userdata0(typingctx: Any, m: Any, d: Any) -> Any:
    """``userdata[0]`` (``mj_getState`` into a slot on the stack: no array allocated, as the
    control callback reads it at every physics step)."""
    sig = types.float64(_vp, _vp)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        double = ir.DoubleType()
        slot = cgutils.alloca_once(builder, double)
        vp = context.get_value_type(_vp)
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp, double.as_pointer(), ir.IntType(32)])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "mj_getState")
        builder.call(fn, [args[0], args[1], slot, ir.Constant(ir.IntType(32), USERDATA)])
        return builder.load(slot)

    return sig, codegen


userdata0: Any = intrinsic(_userdata0)
