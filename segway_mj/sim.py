"""The simulation loop: the controller called at every physics step, disturbances, logging."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import mujoco
import numpy as np

from segway_mj.controllers import CompiledLaw, Controller, catalog, load_controller_class
from segway_mj.controllers.base import accepts_reference
from segway_mj.controllers.catalog import LAWS
from segway_mj.controllers.ppc import rho
from segway_mj.controllers.reference import wheel_reference
from segway_mj.errors import ControllerError
from segway_mj.evaluate import judge, summarize
from segway_mj.native import kernel as kn
from segway_mj.native import workspace
from segway_mj.native.kernel import FALL_ANGLE, TORQUE_DIVERGED
from segway_mj.native.mjapi import timers_off
from segway_mj.plant import DesignPlant, Plant
from segway_mj.result import STOP_KINDS, Event, RunResult
from segway_mj.scenario import Scenario
from segway_mj.signals import held

__all__ = [
    "FALL_ANGLE",
    "STATE_FIELDS",
    "STATE_UNITS",
    "STOP_KINDS",
    "TORQUE_DIVERGED",
    "ControllerError",
    "Event",
    "RunResult",
    "Sink",
    "make_controller",
    "simulate",
]

STATE_UNITS = {
    "t": "s",
    "theta": "rad",
    "theta_dot": "rad/s",
    "wheel_angle": "rad",
    "wheel_rate": "rad/s",
    "x": "m",
    "v": "m/s",
    "tau": "N·m",
    "tau_cmd": "N·m",
    "b": "1/(kg·m²)",
    "rho1": "rad",
    "rho2": "rad/s",
    "z1": "1",
    "z2": "1",
    "eps1": "1",
    "eps2": "1",
    "alpha": "rad/s",
    "mu": "rad/s",
    "zeta": "1",
    "nussbaum": "1",
    "eta": "N·m",
    "disturbance": "N·m",
}
"""Fields of one log row (one control step) and their units. ``theta`` is the tilt, positive
toward +x; ``wheel_angle`` the absolute θw; ``tau`` the applied torque (after a motor limit),
``tau_cmd`` the commanded one; ``b`` the plant's true control coefficient; ``rho1`` the
scenario's envelope; ``disturbance`` the pitch torque about the axle of the scripted wrench;
the rest are the PPC's internals (NaN for a controller that does not report them)."""

STATE_FIELDS = tuple(STATE_UNITS)

HOOKS = ("callback", "loop")
# The longest run: 10^5 s is 10^8 physics steps at 1 kHz (about six minutes here).
MAX_DURATION = 1e5


class Sink(Protocol):
    """Where a run's rows go while it runs (MCAP file, Rerun stream, ...).

    ``open`` gets the run's metadata before the first step; ``write`` gets blocks of rows
    (columns of equal length: ``STATE_FIELDS``, then the pipeline's signals, see
    :func:`segway_mj.native.workspace.pipeline_for`) at least once per simulated second;
    ``close`` is called exactly once, in every exit path, with the final status and events
    (the run's verdict among them, kind ``verdict``).
    """

    def open(self, scenario: Scenario, metadata: dict[str, str]) -> None: ...

    def write(self, block: dict[str, np.ndarray]) -> None: ...

    def close(self, status: str, events: Sequence[Event]) -> None: ...


def make_controller(scenario: Scenario, plant: Plant | None = None) -> tuple[Controller, str]:
    """Build the scenario's controller. A model-based law is designed on the scenario's
    design plant (``controller.design_plant``, the nominal one by default), never on the
    simulated one; ``plant`` is unused and kept for callers that pass it."""
    spec = scenario.controller
    if spec.type in LAWS:
        design = DesignPlant(spec.design_plant, scenario.timestep, scenario.control_period)
        try:
            return catalog.build(spec.type, spec.law_gains(), design, spec.ppc), spec.type
        except (np.linalg.LinAlgError, ValueError) as exc:
            # Valid gains on a valid plant can still be a problem the design cannot solve.
            from segway_mj.scenario import ScenarioError

            raise ScenarioError(
                scenario.source,
                f"controller.{spec.type}",
                f"no {LAWS[spec.type].title} design for these gains and this design plant ({exc})",
            ) from None
    cls = load_controller_class(spec.type)
    try:
        return cls(**dict(spec.custom)), spec.type
    except TypeError as exc:
        from segway_mj.controllers import ControllerLoadError

        raise ControllerLoadError(f"controller {spec.type!r}: [controller.custom]: {exc}") from None


def simulate(
    scenario: Scenario,
    *,
    controller: Controller | None = None,
    sinks: Sequence[Sink] = (),
    hook: str = "loop",
    metadata: dict[str, str] | None = None,
    internals: bool = True,
    plant: Plant | None = None,
    block: float = 1.0,
    keep_log: bool = True,
) -> RunResult:
    """Run ``scenario`` once and return its statistics, events and log.

    A controller with a ``compiled()`` law (the built-in ones) runs natively: with
    ``hook="loop"`` a compiled loop calls the law and ``mj_step`` in turn; with
    ``"callback"`` MuJoCo itself calls the law inside ``mj_step`` (``mjcb_control``). Any
    other controller is called from Python at every control period, by the same two
    hooks. Every path runs the same compiled step body (:mod:`segway_mj.native.kernel`):
    identical runs. The torque is held for ``scenario.hold`` physics steps. The run stops
    at the step where the Segway falls (|θ| ≥ 90°), the state stops being finite or MuJoCo
    resets it, or the torque is non-finite or diverges; Ctrl-C stops it too, after every
    sink has been closed with status ``interrupted``. ``internals=False`` logs the law's
    internal signals as NaN. ``plant`` reuses a plant built for this scenario. Sinks get a
    block of rows every ``block`` simulated seconds (at least once per control period).
    ``keep_log=False`` keeps no rows in the result (memory stays bounded however long the
    run): the statistics, events and last row are kept all the same.
    """
    if hook not in HOOKS:
        raise ValueError(f"hook must be one of {HOOKS}, got {hook!r}")
    plant = run_plant(scenario, plant)
    ini = scenario.initial
    plant.reset(theta=ini.theta, theta_dot=ini.theta_dot, x=ini.x, v=ini.v)
    if controller is None:
        controller, name = make_controller(scenario, plant)
    else:
        name = type(controller).__name__
    try:
        controller.reset(control_period=scenario.control_period)
        compiled = (
            controller.compiled()  # type: ignore[attr-defined]
            if runs_compiled(type(controller))
            else None
        )
    except Exception as exc:
        raise ControllerError(f"reset() raised {type(exc).__name__}: {exc}") from exc
    if compiled is not None and not isinstance(compiled, CompiledLaw):
        raise ControllerError(f"compiled() returned {compiled!r}, not a CompiledLaw")
    # Rows nobody reads (no sink, no log kept) are not logged: the run goes in long slices
    # (a fraction of a second each, so Ctrl-C still stops it at once) and keeps its last row.
    quiet = not sinks and not keep_log
    run = _Run(
        scenario, plant, controller, compiled, hook, internals, 100.0 if quiet else block, quiet
    )
    opened: list[Sink] = []
    blocks: list[dict[str, np.ndarray]] = []

    def deliver(columns: dict[str, np.ndarray]) -> None:
        if keep_log:
            blocks.append(columns)
        for s in opened:
            s.write(columns)

    status, events = "completed", list[Event]()
    try:
        for s in sinks:
            s.open(scenario, dict(metadata or {}))
            opened.append(s)
        with timers_off():  # MuJoCo's profiling clock: a quarter of a step (native.mjapi)
            run.execute(deliver)
        status, events = run.outcome()
    except KeyboardInterrupt:
        status = "interrupted"
        events = [run.event_now("interrupted", "stopped by the user (Ctrl-C or a signal)")]
        raise
    except BaseException as exc:
        status = "error"
        events = [run.event_now("error", f"{type(exc).__name__}: {exc}")]
        raise
    finally:
        # Whatever raised, the rows taken so far reach the sinks and every sink is closed;
        # a stop signal that comes meanwhile waits until they are (then it is raised).
        with held():
            result = _finish(run, name, deliver, blocks, status, events, opened)
    if run.controller_failure is not None:
        raise ControllerError(run.controller_failure)
    return result


def run_plant(scenario: Scenario, plant: Any = None) -> Any:
    """The model a run of ``scenario`` steps: ``plant`` when it was built for it, else a new
    one (the 3D model; or the planar one with MuJoCo's sensors on when sensing is, the wheel
    driven through the scenario's motors, voltage in, when they are on)."""
    if scenario.world.is3d:
        return _plant3d(scenario, plant)
    motor = scenario.motor if scenario.motor.enabled else None
    if plant is None or plant.sensors != scenario.sensors.enabled or plant.motor != motor:
        plant = Plant(
            scenario.plant,
            timestep=scenario.timestep,
            sensors=scenario.sensors.enabled,
            motor=scenario.motor,
        )
    return plant


class ModelEdits:
    """A run's scripted edits of its own model (the 3D world's rider stepping off or on, the
    payload's drop: :func:`segway_mj.world.stage.model_edits`), each made from Python between
    two slices of the compiled loop, at its physics step. Every driver of a run (``run``'s
    loops, the Gymnasium env) makes them through this one schedule, so they land alike."""

    def __init__(self, scenario: Scenario, plant: Any, ws: np.ndarray) -> None:
        self.pending: list[tuple[int, Callable[[], None]]] = []
        if scenario.world.is3d:
            from segway_mj.world.stage import model_edits

            self.pending = model_edits(scenario, plant, ws)

    def make_due(self, k: int) -> None:
        """Make every edit due at or before physics step ``k`` (in their order)."""
        pending = self.pending
        while pending and pending[0][0] <= k:
            pending.pop(0)[1]()

    def cut(self, k: int, n: int) -> int:
        """``n`` physics steps from step ``k``, cut short at the next edit."""
        return min(n, self.pending[0][0] - k) if self.pending else n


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


def _plant3d(scenario: Scenario, plant: Any) -> Any:
    """The 3D model of ``scenario``: ``plant`` if it was built for it, else a new one."""
    from segway_mj.world.plant3d import Segway3D

    w = scenario.world.options
    motor = scenario.motor if scenario.motor.enabled else None
    if (
        isinstance(plant, Segway3D)
        and plant.params == scenario.plant
        and plant.world == w
        and plant.timestep == scenario.timestep
        and plant.motor == motor
    ):
        return plant
    return Segway3D(scenario.plant, w, timestep=scenario.timestep, motor=motor)


class _Run:
    """One run's plant, law and workspace, and the driver the controller and hook call for."""

    def __init__(
        self,
        scenario: Scenario,
        plant: Plant,
        controller: Controller,
        compiled: CompiledLaw | None,
        hook: str,
        internals: bool,
        block: float,
        quiet: bool = False,
    ) -> None:
        self.scenario, self.plant, self.controller = scenario, plant, controller
        self.is3d = scenario.world.is3d
        self.pipeline = workspace.pipeline_for(scenario, plant if self.is3d else None)
        self.signals = tuple(self.pipeline.signals)
        self.estimator = _user_estimator(scenario, self.pipeline)
        if self.estimator is not None:
            compiled = None  # a Python estimator: the controller is called from Python too
        self.compiled, self.hook = compiled, hook
        names = (
            compiled.internal_names
            if compiled is not None
            else tuple(getattr(controller, "internal_names", ()))
        )
        self.names: tuple[str, ...] = tuple(names)
        self.internals = internals
        self.law = compiled if compiled is not None else workspace.external(len(self.names))
        dt, hold = scenario.timestep, scenario.hold
        self.chunk = hold * max(1, round(block / (dt * hold)))  # physics steps per block
        m = plant.model
        self.ws = workspace.build(
            scenario,
            self.law,
            nbody=m.nbody,
            nv=m.nv,
            chassis=plant.chassis_id,
            row_capacity=1 if quiet else self.chunk // hold + 1,
            pipeline=self.pipeline,
            data=plant.data,
        )
        self.edits = ModelEdits(scenario, plant, self.ws)
        self.controller_failure: str | None = None
        self.last_row: dict[str, float] = {}
        self.quiet = quiet  # nobody reads the rows but the last
        self.rows = 0
        self._error: BaseException | None = None

    # ------------------------------------------------------------ drivers

    def execute(self, deliver: Callable[[dict[str, np.ndarray]], None]) -> None:
        m, d, ws = self.plant.model, self.plant.data, self.ws
        n_steps = self.scenario.steps
        step = self._driver()
        edits = self.edits
        try:
            done = 0
            while done < n_steps and ws[kn.STOP] == 0:
                # Scripted edits of the model (the 3D world's) are made between slices.
                edits.make_due(done)
                step(edits.cut(done, min(self.chunk, n_steps - done)))
                done = int(ws[kn.K])
                self.drain(deliver)
            if ws[kn.STOP] == 0:
                kn.finish(m._address, d._address, ws)
        finally:
            if self.hook == "callback":
                mujoco.set_mjcb_control(None)
                d.userdata[0] = 0.0

    def _driver(self) -> Callable[[int], None]:
        m, d, ws = self.plant.model, self.plant.data, self.ws
        ma, da = m._address, d._address
        if self.compiled is not None and self.hook == "loop":
            law = self.compiled.step

            def native(n: int) -> None:
                kn.advance(ma, da, ws, law, n)

            return native
        if self.compiled is not None:
            if m.nuserdata < 1:
                raise ValueError("the model needs <size nuserdata='1'/> for the callback hook")
            cb = kn.callback_for(self.compiled.step)
            d.userdata[0] = float(ws.ctypes.data)
            mujoco.set_mjcb_control(cb.ctypes)

            def in_mujoco(n: int) -> None:
                k0 = int(ws[kn.K])
                mujoco.mj_step(m, d, nstep=n)
                self._check_reset(k0 + n)

            return in_mujoco
        return self._python_driver()

    def _python_driver(self) -> Callable[[int], None]:
        m, d, ws = self.plant.model, self.plant.data, self.ws
        ma, da = m._address, d._address
        hold, dt = self.scenario.hold, self.scenario.timestep
        out = workspace.view(ws, kn.OUT, kn.N_OUT)
        qpos, qvel = d.qpos.tolist, d.qvel.tolist
        controller = self.controller
        values = getattr(controller, "internal_values", None) if self.names else None
        width = len(self.names)
        advance, step_once = kn.advance_held, kn.step_held
        estimated = observes_estimate(self.scenario, self.pipeline)
        is3d = self.is3d
        estimate = self._estimate
        # The scenario's reference, for a controller that asks for it (computed as the
        # compiled step computes it for the log: the same numbers).
        ref_region = kn.stage_region(ws, kn.REFERENCE).copy()
        tracks = accepts_reference(controller)

        def decide(refresh: int) -> None:
            """The Python controller's torque for the control step at the current state."""
            k = int(ws[kn.K])
            q, v = qpos(), qvel()
            th = 0.0 if is3d else q[1]  # the 3D model's fall is checked by the compiled step
            if not (all(map(math.isfinite, q + v)) and -FALL_ANGLE < th < FALL_ANGLE):
                ws[kn.EXTERNAL_U] = 0.0  # the compiled step stops the run here and says why
                return
            t = k * dt
            s = estimate(k, t, refresh) if estimated else None
            s = [th, v[1], th + q[2], v[1] + v[2]] if s is None else s
            try:
                if tracks:
                    ref = wheel_reference(ref_region, t)
                    u = controller(t, *s, reference=ref)  # type: ignore[call-arg]
                else:
                    u = controller(t, *s)
            except Exception as exc:
                raise ControllerError(
                    f"at t = {t:.3f} s the controller raised {type(exc).__name__}: {exc}"
                ) from exc
            u = u if type(u) is float else _as_torque(u, t)
            if not math.isfinite(u):
                raise ControllerError(
                    f"at t = {t:.3f} s the controller returned {u!r}, not a finite torque"
                )
            ws[kn.EXTERNAL_U] = u
            if values is not None:
                got = tuple(values())
                if len(got) != width:
                    raise ControllerError(
                        f"internal_values() returned {len(got)} values per call for "
                        f"{width} internal_names"
                    )
                out[:] = got

        if self.hook == "loop":

            def python_loop(n: int) -> None:
                for _ in range(n // hold):
                    if ws[kn.STOP] != 0:
                        return
                    decide(1)
                    advance(ma, da, ws, hold)

            return python_loop

        def callback(_m: Any, _d: Any) -> None:
            # Exceptions cannot cross MuJoCo's C loop: park them, zero the torque, re-raise.
            if self._error is not None or ws[kn.STOP] != 0:
                d.ctrl[:] = 0.0
                return
            try:
                if ws[kn.COUNTDOWN] == 0:
                    decide(0)
                step_once(ma, da, ws)
            except BaseException as exc:  # KeyboardInterrupt included
                self._error = exc
                d.ctrl[:] = 0.0

        mujoco.set_mjcb_control(callback)

        def python_callback(n: int) -> None:
            k0 = int(ws[kn.K])
            mujoco.mj_step(m, d, nstep=n)
            if self._error is not None:
                raise self._error
            self._check_reset(k0 + n)

        return python_callback

    def _estimate(self, k: int, t: float, refresh: int) -> list[float]:
        """The estimator's (θ, θ', θw, θw') for a Python controller at control step ``k``
        (``refresh``: see :func:`segway_mj.native.kernel.sense`)."""
        return estimate_now(self.plant, self.ws, self.estimator, k, t, refresh)

    def _check_reset(self, expected: int) -> None:
        """In the callback hook a reset wipes ``userdata`` (and with it the workspace's
        address), so the law stops being called: the steps it missed tell when."""
        ws = self.ws
        if ws[kn.STOP] == 0 and int(ws[kn.K]) < expected:
            ws[kn.STOP], ws[kn.STOP_K] = kn.STOP_RESET, ws[kn.K]
            ws[kn.STOP_VALUE] = self.plant.data.time

    # ------------------------------------------------------------ results

    def drain(self, deliver: Callable[[dict[str, np.ndarray]], None]) -> None:
        rows = workspace.take_rows(self.ws)
        if not len(rows):
            return
        names = self.names if self.internals else ()
        block = _columns(self.scenario, self.plant, rows, names, self.signals)
        self.last_row = {k: float(v[-1]) for k, v in block.items()}
        if not self.quiet:
            self.rows += len(rows)
        deliver(block)

    def event_now(self, kind: str, detail: str) -> Event:
        return Event(int(self.ws[kn.K]) * self.scenario.timestep, kind, detail)

    def outcome(self) -> tuple[str, list[Event]]:
        """Status and stop event of a run that ended by itself."""
        ws, dt = self.ws, self.scenario.timestep
        why = int(ws[kn.STOP])
        if why == 0:
            return "completed", []
        k, value = int(ws[kn.STOP_K]), float(ws[kn.STOP_VALUE])
        t = k * dt
        if why == kn.STOP_FELL:
            angle = (
                "|theta| or |roll|" if self.is3d else "|theta|"
            )  # the 3D model tips sideways too
            detail = f"{angle} reached {math.degrees(abs(value)):.1f} deg: the Segway fell"
        elif why == kn.STOP_TORQUE_DIVERGED:
            detail = f"commanded torque {value:.3g} N·m: the law diverged"
        elif why == kn.STOP_NONFINITE_TORQUE:
            detail = f"the controller returned {value!r}, not a finite torque"
            self.controller_failure = f"at t = {t:.3f} s {detail}"
            return "error", [Event(t, "torque_not_finite", detail)]
        elif why == kn.STOP_UNSTABLE:
            detail = f"a state component reached {value:.3g}: the simulation blew up"
        elif why == kn.STOP_ACCELERATION:
            detail = (
                f"an acceleration reached {value:.3g} (bound {kn.MAX_ACCELERATION:.0e}): "
                "the simulation blew up"
            )
        else:
            detail = f"MuJoCo reset the state ({_warnings(self.plant.data)}): it blew up"
        return "diverged", [Event(t, workspace.STOP_NAMES[why], detail)]

    def result(
        self,
        name: str,
        blocks: list[dict[str, np.ndarray]],
        status: str,
        events: list[Event],
    ) -> RunResult:
        sc, ws, dt = self.scenario, self.ws, self.scenario.timestep
        stats = workspace.stats(ws, ended_early=status != "completed")
        first = int(ws[kn.FIRST_EXIT_K])
        reported = [*events, *self._law_events(), *self._estimate_events(stats.duration)]
        if first >= 0:
            g = sc.controller.ppc
            reported.append(
                Event(
                    first * dt,
                    "rho1_envelope_left",
                    f"|theta| reached rho1(t) = "
                    f"{math.degrees(float(rho(g.rho1_0, g.rho1_inf, g.l1, first * dt))):.3g} deg",
                )
            )
        reported.sort(key=lambda e: e.t)
        log = {
            k: np.concatenate([b[k] for b in blocks]) if blocks else np.zeros(0)
            for k in (*STATE_FIELDS, *self.signals)
        }
        return RunResult(
            scenario=sc,
            controller_name=name,
            log=log,
            stats=stats,
            status=status,
            events=reported,
            last_row=self.last_row,
            rows=self.rows,
        )

    def _estimate_events(self, t: float) -> list[Event]:
        """The estimate's tilt error over the run (RMS and peak), when there is an estimate."""
        if self.pipeline.estimator.kind == 0:
            return []
        from segway_mj.sensing import estimators as es

        p = kn.stage_region(self.ws, kn.ESTIMATOR)
        n = int(p[es.ERR_N])
        if n == 0:
            return []
        rms, peak = math.sqrt(p[es.ERR_SQ] / n), p[es.ERR_PEAK]
        return [
            Event(
                t,
                "estimate_error",
                f"tilt estimate - true tilt: RMS {math.degrees(rms):.3f} deg, peak "
                f"{math.degrees(peak):.3f} deg over {n} control steps",
            )
        ]

    def _law_events(self) -> list[Event]:
        if self.compiled is not None:
            report = self.compiled.events
            if report is None:
                return []
            mem = workspace.view(self.ws, kn.MEM, kn.N_MEM).copy()
            return [Event(float(t), k, d) for t, k, d in report(mem)]
        return _controller_events(self.controller)


def _user_estimator(scenario: Scenario, pipeline: workspace.Pipeline) -> Any:
    """The scenario's Python estimator, reset for the run, or None (a compiled one)."""
    from segway_mj.sensing import estimators as es

    if pipeline.estimator.kind != es.EXTERNAL:
        return None
    from segway_mj.sensing.user import make_estimator

    estimator = make_estimator(scenario.estimator)
    try:
        estimator.reset(control_period=scenario.control_period)
    except Exception as exc:
        raise ControllerError(f"estimator reset() raised {type(exc).__name__}: {exc}") from exc
    return estimator


def runs_compiled(cls: type) -> bool:
    """Whether ``compiled()`` stands for this controller class: one that overrides
    ``__call__`` below the class that defined ``compiled`` (a subclass of PPC that
    changes the law) runs its own ``__call__`` from Python."""
    mro = cls.__mro__
    law = next((c for c in mro if "compiled" in vars(c)), None)
    call = next((c for c in mro if "__call__" in vars(c)), None)
    return law is not None and call in law.__mro__


def _finish(
    run: _Run,
    name: str,
    deliver: Callable[[dict[str, np.ndarray]], None],
    blocks: list[dict[str, np.ndarray]],
    status: str,
    events: list[Event],
    opened: list[Sink],
) -> RunResult:
    """The end of every run, however it ended: the last rows to the sinks, the result and
    its verdict, every sink closed with them."""
    try:
        run.drain(deliver)
    except Exception:  # already failing: the sinks must still be closed
        if status == "completed":
            raise
    finally:
        result = run.result(name, blocks, status, events)
        verdict = judge(result, summarize(result))
        record = [
            *result.events,
            Event(
                result.stats.duration,
                "verdict",
                "PASS" if verdict.passed else "FAIL: " + "; ".join(verdict.failures),
            ),
        ]
        for s in opened:
            s.close(status, record)
    return result


def _warnings(d: mujoco.MjData) -> str:
    named = [
        w.name
        for w in (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQVEL,
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADCTRL,
        )
        if d.warning[w].number
    ]
    return ", ".join(named) or "a non-finite acceleration"


def _controller_events(controller: Any) -> list[Event]:
    report = getattr(controller, "events", None)
    if report is None:
        return []
    try:
        return [Event(float(t), str(kind), str(detail)) for t, kind, detail in report()]
    except Exception as exc:
        return [Event(0.0, "controller_events_unreadable", f"{type(exc).__name__}: {exc}")]


def _as_torque(u: Any, t: float) -> float:
    if isinstance(u, (int, float, np.number, np.ndarray)) and not isinstance(u, bool):
        value = np.asarray(u, dtype=float)
        if value.size == 1:
            return float(value.reshape(()))
    raise ControllerError(f"at t = {t:.3f} s the controller returned {u!r}, not a torque in N·m")


def _columns(
    scenario: Scenario,
    plant: Plant,
    rows: np.ndarray,
    names: tuple[str, ...],
    signals: tuple[str, ...] = (),
) -> dict[str, np.ndarray]:
    """Log columns of logged rows (step k, qpos (3), qvel (3), commanded torque, internals,
    the pipeline's signals): ``STATE_FIELDS``, then ``signals``."""
    n = len(rows)
    # One transposed copy: each column a contiguous row of it, where a copy per column
    # (strided) cost as much again as the rest of the block.
    c = np.ascontiguousarray(rows.T)
    k = c[0]
    t = k * scenario.timestep  # the very products the loop passed to the controller
    tau_cmd = c[7]
    tau_max = scenario.plant.tau_max
    schedule = workspace.wrench_schedule(scenario)
    starts = np.array([s[0] for s in schedule])
    w = np.array([s[1] for s in schedule])[np.searchsorted(starts, k, side="right") - 1]
    theta = c[2]
    l = scenario.plant.l
    g = scenario.controller.ppc
    at = c.shape[0] - len(signals)  # the signals come last, after the law's internals
    cols: dict[str, np.ndarray] = {
        "t": t,
        "theta": theta,
        "theta_dot": c[5],
        "wheel_angle": c[2] + c[3],
        "wheel_rate": c[5] + c[6],
        "x": c[1],
        "v": c[4],
        # What the wheel gets: the motors' torque when they drive it, else the clipped command.
        "tau": (
            c[at + signals.index("motor_tau")]
            if "motor_tau" in signals
            else np.clip(tau_cmd, -tau_max, tau_max)
        ),
        "tau_cmd": tau_cmd,
        "b": plant.b_of_theta(theta),
        # The envelope every controller is held to; the PPC reports its own (the same) ρ1.
        "rho1": rho(g.rho1_0, g.rho1_inf, g.l1, t),
        # Pitch torque about the axle of the wrench at the body's COM (l sinθ, l cosθ).
        "disturbance": w[:, 0] + l * np.cos(theta) * w[:, 1] - l * np.sin(theta) * w[:, 2],
    }
    for name in STATE_FIELDS:  # what the plant says comes first; the law fills in the rest
        if name in cols:
            continue
        if name in names:
            cols[name] = c[8 + names.index(name)]
        else:
            cols[name] = np.full(n, np.nan)
    for i, name in enumerate(signals):
        cols[name] = c[at + i]
    return {f: cols[f] for f in (*STATE_FIELDS, *signals)}
