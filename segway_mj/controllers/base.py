"""The controller interface every balancing law implements, and the loader for user classes."""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from segway_mj.errors import ControllerError


def __getattr__(name: str) -> Any:
    """``LAW_SIGNATURE``, made on first use (numba is imported by what compiles a law, not
    by reading a controller's name)."""
    if name == "LAW_SIGNATURE":
        from numba import types

        array = types.float64[:]
        signature = types.float64(types.float64, array, array, array, array)
        globals()["LAW_SIGNATURE"] = signature
        return signature
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


"""The type of every compiled law: ``step(t, s, mem, p, out) -> tau`` (see CompiledLaw)."""


@runtime_checkable
class Controller(Protocol):
    """A balancing law: measurements in, wheel-motor torque out.

    The simulation calls ``reset`` once before a run and then ``__call__`` once per
    control period (the torque is held in between). Arguments are floats; the result is
    the torque as a float (a one-element array or numpy number is accepted).

    Parameters of ``__call__``
    --------------------------
    t : time since the start of the run, s.
    theta : body tilt from vertical, rad, positive leaning toward +x.
    theta_dot : its rate, rad/s.
    wheel_angle : absolute wheel angle θw, rad (x = r·θw).
    wheel_rate : θw', rad/s.

    Returns the commanded torque between body and wheel, N·m (+ on the wheel).

    A ``__call__`` that also declares a keyword ``reference`` (or ``**kwargs``) is given
    the scenario's ``[reference]`` at each call, as ``reference=(wheel_angle_ref,
    wheel_rate_ref)`` in rad and rad/s (x_r/r, v_r/r: the set point of ``wheel_angle`` and
    ``wheel_rate``; (0, 0) without a reference). One that does not is called as before.

    A ``reset`` that also declares a keyword ``plant`` (or ``**kwargs``) is given the
    scenario's design plant (``controller.design_plant`` over its physics step and control
    period: a :class:`segway_mj.plant.DesignPlant`, with ``params``, ``timestep``,
    ``control_period`` and ``linearization()``), for a law that designs itself on it as the
    built-in model-based laws do. One that does not is called as before.

    Optional members, used for logging when present:

    - ``internal_names: tuple[str, ...]`` and ``internal_values() -> tuple``: the law's
      internal signals after the last call, in that order (for the PPC: rho1, rho2, z1,
      z2, eps1, eps2, alpha, mu, zeta, nussbaum, eta). Log fields of the same name are
      filled from them; the others are logged as NaN.
    - ``events() -> list[tuple[float, str, str]]``: (time, kind, detail) of what the law
      reports, e.g. leaving its performance envelope.
    - ``compiled() -> CompiledLaw``: the same law as a numba function; where present, the
      simulation runs it natively, inside MuJoCo's loop, instead of calling ``__call__``.
    """

    def reset(self, *, control_period: float) -> None: ...

    def __call__(
        self, t: Any, theta: Any, theta_dot: Any, wheel_angle: Any, wheel_rate: Any
    ) -> Any: ...


@dataclass(frozen=True)
class CompiledLaw:
    r"""A law in the form the compiled loop runs without Python.

    ``step(t, s, mem, p, out) -> tau`` must be a numba ``@njit`` function of plain float
    arithmetic (``math`` functions, no Python objects):

    - ``t``: time since the start of the run, s (float);
    - ``s``: float64[4], (θ, θ', θw, θw') as in :class:`Controller` (with
      ``tracks_reference``, θw and θw' minus the scenario's reference θw_r, θw'_r: the law
      then regulates the wheel's errors from it, and tracks it);
    - ``mem``: float64[len(memory)], the law's memory: read it, then overwrite it with the
      memory after this control period (integrated states, first-event times, ...);
    - ``p``: float64[len(params)], the law's parameters (never written);
    - ``out``: float64[len(internal_names)], the internal signals of this evaluation;
    - returns the commanded torque, N·m.

    ``memory`` is the initial memory (copied per run); ``events(final_memory)`` lists
    (t, kind, detail) the law recorded; ``sign_changes_of`` names an internal signal whose
    sign changes are counted (the PPC's Nussbaum gain), or is empty; ``tracks_reference``
    says the law follows a ``[reference]`` (its outer loop's set point), as above.
    """

    step: Any
    params: np.ndarray
    memory: np.ndarray = field(default_factory=lambda: np.zeros(0))
    internal_names: tuple[str, ...] = ()
    events: Callable[[np.ndarray], list[tuple[float, str, str]]] | None = None
    sign_changes_of: str = ""
    tracks_reference: bool = False


def accepts_keyword(function: Any, name: str) -> bool:
    """Whether ``function`` takes the keyword ``name`` (declared, or through ``**kwargs``)."""
    try:
        params = inspect.signature(function).parameters.values()
    except (TypeError, ValueError):  # a builtin without a signature: called as before
        return False
    return any(
        p.kind is p.VAR_KEYWORD
        or (p.name == name and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD))
        for p in params
    )


def accepts_reference(controller: Any) -> bool:
    """Whether ``controller``'s ``__call__`` takes the ``reference`` keyword."""
    return accepts_keyword(controller, "reference")


class ControllerLoadError(ValueError, ControllerError):
    """A ``module:Class`` controller that cannot be loaded or built: its import failed, the
    module has no such class, or its constructor raised. A :class:`ControllerError` too, so
    that whatever makes a row of a controller's failure (a league, a sweep) makes one of
    this."""


def load_controller_class(ref: str) -> type:
    """Import ``package.module:Class`` or ``path/to/file.py:Class`` (that runs the module's
    code); a name without ``:`` is refused with the built-in laws listed (the catalog's).

    The current directory is searched first, so a file ``my_pd.py`` next to the user
    loads as ``my_pd:PD``.
    """
    module_name, sep, class_name = ref.partition(":")
    if not sep or not module_name or not class_name:
        from segway_mj.controllers.catalog import LAWS

        raise ControllerLoadError(
            f"controller {ref!r}: expected a built-in law ({', '.join(LAWS)}) or 'module:Class'"
        )
    try:
        if module_name.endswith(".py"):
            path = Path(module_name).resolve()
            spec = importlib.util.spec_from_file_location(path.stem, path)
            if spec is None or spec.loader is None or not path.exists():
                raise ControllerLoadError(f"controller {ref!r}: no file {path}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module  # dataclasses and pickling look the module up
            spec.loader.exec_module(module)
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))
            module = importlib.import_module(module_name)
    except ControllerLoadError:
        raise
    except Exception as exc:  # any import failure is the user's input, not our crash
        raise ControllerLoadError(
            f"controller {ref!r}: cannot import {module_name!r}: {type(exc).__name__}: {exc}"
        ) from None
    cls = getattr(module, class_name, None)
    if not inspect.isclass(cls):
        raise ControllerLoadError(
            f"controller {ref!r}: {module_name!r} has no class {class_name!r}"
        )
    # Every class is callable (type.__call__ builds instances): look for the instance method.
    missing = [
        name
        for name in ("reset", "__call__")
        if not any(name in vars(base) for base in cls.__mro__ if base is not object)
    ]
    if missing:
        raise ControllerLoadError(
            f"controller {ref!r}: class lacks {', '.join(missing)} (see segway_mj.Controller)"
        )
    return cls
