"""A Python controller in the loop: its torque computed between the compiled steps, by
either hook (a Python loop, or MuJoCo's ``mjcb_control``), with the state or the estimate
it is handed and the checks of what it returns."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from segway_mj.controllers.base import accepts_reference
from segway_mj.controllers.reference import wheel_reference
from segway_mj.errors import ControllerError
from segway_mj.native import kernel as kn
from segway_mj.native import workspace
from segway_mj.pipeline.limits import FALL_ANGLE
from segway_mj.scenario import Scenario

if TYPE_CHECKING:
    from segway_mj.sim.run import Run


def observes_estimate(scenario: Scenario, pipeline: workspace.Pipeline) -> bool:
    """Whether a Python controller is handed S4 (:func:`estimate_now`) rather than MuJoCo's
    planar state: with an estimator, and on the 3D model (its planar-equivalent state is the
    compiled plant stage's, as an estimate's)."""
    return pipeline.estimator.kind != 0 or scenario.world.is3d


def estimate_now(
    plant: Any, ws: np.ndarray, estimator: Any, k: int, t: float, refresh: int
) -> list[float]:
    """The (θ, θ', θw, θw') a Python controller gets at control step ``k`` (time ``t``):
    sensing and the compiled estimator (or the plant stage) run ahead of the step, then
    ``estimator``'s output when the scenario has a Python one (``refresh``: see
    :func:`segway_mj.native.kernel.sense`)."""
    kn.prepare(plant.model._address, plant.data._address, ws, refresh)
    s4 = ws[int(ws[kn.S4]) : int(ws[kn.S4]) + 4]
    if estimator is not None:
        meas = kn.stage_signals(ws, kn.SENSING).tolist()
        try:
            got = [float(x) for x in estimator(t, *meas)]
        except Exception as exc:
            raise ControllerError(
                f"at t = {t:.3f} s the estimator raised {type(exc).__name__}: {exc}"
            ) from exc
        if len(got) != 4 or not all(map(math.isfinite, got)):
            raise ControllerError(
                f"at t = {t:.3f} s the estimator returned {got!r}, not 4 finite numbers"
            )
        s4[:] = got
        ws[kn.ESTIMATED_K] = k
    return s4.tolist()


def python_driver(run: Run) -> Callable[[int], None]:
    """The driver of a run whose controller is called from Python: ``n`` physics steps at a
    time, the controller deciding at each control step, the compiled step doing the rest."""
    decide = _decider(run)
    if run.hook == "loop":
        return _python_loop(run, decide)
    return _python_callback(run, decide)


def _decider(run: Run) -> Callable[[int], None]:
    """The Python controller's decision for the control step at the current state, written
    to the workspace's ``EXTERNAL_U`` slot (and its internals to ``OUT``)."""
    d, ws = run.plant.data, run.ws
    dt = run.scenario.timestep
    qpos, qvel = d.qpos.tolist, d.qvel.tolist
    estimated = observes_estimate(run.scenario, run.pipeline)
    is3d = run.is3d
    estimate = run.estimate
    choose = _chooser(run)

    def decide(refresh: int) -> None:
        k = int(ws[kn.K])
        q, v = qpos(), qvel()
        th = 0.0 if is3d else q[1]  # the 3D model's fall is checked by the compiled step
        if not (all(map(math.isfinite, q + v)) and -FALL_ANGLE < th < FALL_ANGLE):
            ws[kn.EXTERNAL_U] = 0.0  # the compiled step stops the run here and says why
            return
        t = k * dt
        s = estimate(k, t, refresh) if estimated else None
        s = [th, v[1], th + q[2], v[1] + v[2]] if s is None else s
        ws[kn.EXTERNAL_U] = choose(t, *s)

    return decide


def _chooser(run: Run) -> Callable[..., float]:
    """``choose(t, θ, θ', θw, θw')``: the Python controller's torque at time ``t``, checked
    (and its internals written to the workspace's ``OUT``)."""
    ws = run.ws
    out = workspace.view(ws, kn.OUT, kn.N_OUT)
    controller = run.controller
    values = getattr(controller, "internal_values", None) if run.names else None
    width = len(run.names)
    # The scenario's reference, for a controller that asks for it (computed as the
    # compiled step computes it for the log: the same numbers).
    ref_region = kn.stage_region(ws, kn.REFERENCE).copy()
    tracks = accepts_reference(controller)

    def choose(t: float, th: float, th_dot: float, wheel: float, wheel_rate: float) -> float:
        try:
            if tracks:
                ref = wheel_reference(ref_region, t)
                u = controller(t, th, th_dot, wheel, wheel_rate, reference=ref)  # type: ignore[call-arg]
            else:
                u = controller(t, th, th_dot, wheel, wheel_rate)
        except Exception as exc:
            raise raised(exc, t) from exc
        u = u if type(u) is float and math.isfinite(u) else checked(u, t)
        if values is not None:
            got = tuple(values())
            if len(got) != width:
                raise ControllerError(
                    f"internal_values() returned {len(got)} values per call for "
                    f"{width} internal_names"
                )
            out[:] = got
        return u

    return choose


def _python_loop(run: Run, decide: Callable[[int], None]) -> Callable[[int], None]:
    """The loop hook: decide, then the compiled loop holds the torque for a control period."""
    ma, da, ws = run.plant.model._address, run.plant.data._address, run.ws
    hold, advance = run.scenario.hold, kn.advance_held
    if not observes_estimate(run.scenario, run.pipeline):
        return _planar_loop(run)

    def python_loop(n: int) -> None:
        for _ in range(n // hold):
            if ws[kn.STOP] != 0:
                return
            decide(1)
            advance(ma, da, ws, hold)

    return python_loop


def _planar_loop(run: Run) -> Callable[[int], None]:
    """The loop hook when the controller is handed MuJoCo's planar state: one compiled call
    per control step holds the torque, advances and reads the next state back, with scalar
    arguments only (the cheapest crossing into numba). The same steps and numbers as
    ``decide`` and :func:`~segway_mj.native.kernel.advance_held` in turn; a controller
    without a reference or internals is called here directly (a Python call less)."""
    ma, da, ws = run.plant.model._address, run.plant.data._address, run.ws
    address = int(ws.ctypes.data)  # ``run`` holds ``ws``: the address stays valid
    hold, dt, choose = run.scenario.hold, run.scenario.timestep, _chooser(run)
    advance, now, isfinite = kn.advance_held_at, kn.held_state_at, math.isfinite
    plain = not run.names and not accepts_reference(run.controller)
    law = run.controller

    def planar_loop(n: int) -> None:
        stop, k, ok, th, th_dot, wheel, wheel_rate = now(ma, da, address)
        for _ in range(n // hold):
            if stop != 0:
                return
            if not ok:
                u = 0.0  # the compiled step stops the run here and says why
            elif plain:
                t = k * dt
                try:
                    u = law(t, th, th_dot, wheel, wheel_rate)
                except Exception as exc:
                    raise raised(exc, t) from exc
                if type(u) is not float or not isfinite(u):
                    u = checked(u, t)
            else:
                u = choose(k * dt, th, th_dot, wheel, wheel_rate)
            stop, k, ok, th, th_dot, wheel, wheel_rate = advance(ma, da, address, u, hold)

    return planar_loop


def _python_callback(run: Run, decide: Callable[[int], None]) -> Callable[[int], None]:
    """The callback hook: MuJoCo calls the controller inside ``mj_step``."""
    m, d, ws = run.plant.model, run.plant.data, run.ws
    ma, da, step_once = m._address, d._address, kn.step_held

    def callback(_m: Any, _d: Any) -> None:
        # Exceptions cannot cross MuJoCo's C loop: park them, zero the torque, re-raise.
        if run.error is not None or ws[kn.STOP] != 0:
            d.ctrl[:] = 0.0
            return
        try:
            if ws[kn.COUNTDOWN] == 0:
                decide(0)
            step_once(ma, da, ws)
        except BaseException as exc:  # KeyboardInterrupt included
            run.error = exc
            d.ctrl[:] = 0.0

    mujoco.set_mjcb_control(callback)

    def python_callback(n: int) -> None:
        k0 = int(ws[kn.K])
        mujoco.mj_step(m, d, nstep=n)
        if run.error is not None:
            raise run.error
        run.check_reset(k0 + n)

    return python_callback


def raised(exc: Exception, t: float) -> ControllerError:
    """The error of a controller that raised ``exc`` at time ``t``."""
    return ControllerError(f"at t = {t:.3f} s the controller raised {type(exc).__name__}: {exc}")


def checked(u: Any, t: float) -> float:
    """The torque ``u`` returned at time ``t`` as a finite float, or the error saying not."""
    u = u if type(u) is float else as_torque(u, t)
    if not math.isfinite(u):
        raise ControllerError(
            f"at t = {t:.3f} s the controller returned {u!r}, not a finite torque"
        )
    return u


def as_torque(u: Any, t: float) -> float:
    if isinstance(u, (int, float, np.number, np.ndarray)) and not isinstance(u, bool):
        value = np.asarray(u, dtype=float)
        if value.size == 1:
            return float(value.reshape(()))
    raise ControllerError(f"at t = {t:.3f} s the controller returned {u!r}, not a torque in N·m")
