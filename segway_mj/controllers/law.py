"""What every compiled law's controller class shares: gains checked against declared ranges,
the law's parameters and memory per run, and the same source run by CPython or compiled."""

from __future__ import annotations

from typing import Any

import numpy as np

from segway_mj.controllers.base import CompiledLaw
from segway_mj.controllers.tables import check_gains  # noqa: F401 (the laws' modules import it here)


class LawController:
    """A controller whose law is one compiled function (see
    :class:`~segway_mj.controllers.base.CompiledLaw`).

    Subclasses set ``step`` (the ``@njit`` law), ``internal_names``, and implement
    :meth:`params` (the parameter vector for a control period) and :meth:`memory0` (the
    memory at the start of a run). ``__call__`` runs the law's Python source
    (``step.py_func``), :meth:`compiled` hands the compiled law to the simulation: the
    same arithmetic either way.
    """

    step: Any = None
    internal_names: tuple[str, ...] = ()
    tracks_reference = False  # True: the law has an outer loop that follows a [reference]

    def params(self, control_period: float) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def memory0(self) -> np.ndarray:
        return np.zeros(0)

    def reset(self, *, control_period: float) -> None:
        if not control_period > 0:
            raise ValueError(f"control_period must be > 0, got {control_period!r}")
        self.control_period = float(control_period)
        self._p = self.params(self.control_period)
        self._mem = self.memory0()
        self._out = np.full(len(self.internal_names), np.nan)
        self._s = np.zeros(4)
        self._called = False

    def __call__(
        self,
        t: Any,
        theta: Any,
        theta_dot: Any,
        wheel_angle: Any,
        wheel_rate: Any,
        *,
        reference: tuple[float, float] = (0.0, 0.0),
    ) -> float:
        if not hasattr(self, "_p"):
            raise RuntimeError(f"{type(self).__name__} called before reset()")
        s = self._s
        if self.tracks_reference:  # the wheel's errors from it, as the compiled step's
            wheel_angle, wheel_rate = wheel_angle - reference[0], wheel_rate - reference[1]
        s[0], s[1], s[2], s[3] = theta, theta_dot, wheel_angle, wheel_rate
        self._called = True
        return float(type(self).step.py_func(float(t), s, self._mem, self._p, self._out))

    def compiled(self) -> CompiledLaw:
        if not hasattr(self, "_p"):
            raise RuntimeError(f"{type(self).__name__}.compiled() before reset()")
        return CompiledLaw(
            step=type(self).step,
            params=self._p.copy(),
            memory=self.memory0(),
            internal_names=tuple(self.internal_names),
            tracks_reference=self.tracks_reference,
        )

    def internal_values(self) -> tuple[float, ...]:
        if not getattr(self, "_called", False):
            raise RuntimeError(f"{type(self).__name__}.internal_values() before the first call")
        return tuple(self._out.tolist())
