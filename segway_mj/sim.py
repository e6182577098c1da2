"""The simulation loop: the controller called at every physics step, disturbances, logging."""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import mujoco
import numpy as np

from segway_mj.controllers import LQR, PPC, Controller, load_controller_class
from segway_mj.controllers.ppc import rho
from segway_mj.plant import Plant
from segway_mj.scenario import Scenario

# The body lies on the floor at ±90°: a run that gets there has fallen.
FALL_ANGLE = math.pi / 2
# A thousand times the largest torque any balancing run here needs: past it the law has
# diverged, and the next steps would blow the state up (MuJoCo then resets it).
TORQUE_DIVERGED = 1e6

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
STOP_KINDS = ("fell", "torque_diverged", "simulation_unstable", "interrupted", "error")
ROW = 7  # floats recorded per control step: qpos (3), qvel (3), commanded torque


@dataclass(frozen=True)
class Event:
    """Something a run reports: ``kind`` is a stable name, ``detail`` a sentence."""

    t: float
    kind: str
    detail: str


class Sink(Protocol):
    """Where a run's rows go while it runs (MCAP file, Rerun stream, ...).

    ``open`` gets the run's metadata before the first step; ``write`` gets blocks of rows
    (columns of equal length, ``STATE_FIELDS``) at least once per simulated second;
    ``close`` is called exactly once, in every exit path, with the final status and events.
    """

    def open(self, scenario: Scenario, metadata: dict[str, str]) -> None: ...

    def write(self, block: dict[str, np.ndarray]) -> None: ...

    def close(self, status: str, events: Sequence[Event]) -> None: ...


@dataclass
class RunResult:
    """A finished (or stopped) run: the log per control step and θ per physics step."""

    scenario: Scenario
    controller_name: str
    log: dict[str, np.ndarray]
    step_time: np.ndarray
    step_theta: np.ndarray
    step_rho1: np.ndarray
    status: str = "completed"
    events: list[Event] = field(default_factory=list)
    final: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    """(x m, v m/s, θ rad) after the last physics step, or where the run stopped."""

    @property
    def diverged(self) -> bool:
        return self.status == "diverged"

    @property
    def stop_event(self) -> Event | None:
        """What ended the run early (not a mere report such as leaving an envelope)."""
        return next((e for e in self.events if e.kind in STOP_KINDS), None)


class _Diverged(Exception):
    def __init__(self, t: float, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.event = Event(t, kind, detail)


def make_controller(scenario: Scenario, plant: Plant) -> tuple[Controller, str]:
    """Build the scenario's controller; LQR is designed on this plant's linearization."""
    spec = scenario.controller
    if spec.type == "ppc":
        return PPC(spec.ppc), "ppc"
    if spec.type == "lqr":
        A, B = plant.linearize(control_period=scenario.control_period)
        try:
            return LQR.design(A, B, spec.lqr), "lqr"
        except (np.linalg.LinAlgError, ValueError) as exc:
            # Valid weights on a valid plant can still be a problem the solver cannot solve.
            from segway_mj.scenario import ScenarioError

            raise ScenarioError(
                scenario.source,
                "controller.lqr",
                f"no LQR design for these weights and this plant (Riccati solver: {exc})",
            ) from None
    cls = load_controller_class(spec.type)
    try:
        return cls(**dict(spec.custom)), spec.type
    except TypeError as exc:
        from segway_mj.controllers import ControllerLoadError

        raise ControllerLoadError(f"controller {spec.type!r}: [controller.custom]: {exc}") from None


def _wrench_schedule(scenario: Scenario) -> list[tuple[int, tuple[float, float, float]]]:
    """(physics step, (pitch torque, fx, fz)) at every step where the total wrench changes."""
    dt = scenario.timestep
    edges = sorted(
        {
            0,
            *(round(d.start / dt) for d in scenario.disturbances),
            *(round(d.end / dt) for d in scenario.disturbances),
        }
    )
    schedule: list[tuple[int, tuple[float, float, float]]] = []
    for k in edges:
        t = k * dt + 0.5 * dt
        active = [d for d in scenario.disturbances if d.start <= t < d.end]
        w = (sum(d.torque for d in active), sum(d.fx for d in active), sum(d.fz for d in active))
        if not schedule or schedule[-1][1] != w:
            schedule.append((k, w))
    return schedule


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
) -> RunResult:
    """Run ``scenario`` once and return its log.

    ``hook="callback"`` installs the controller as MuJoCo's control callback
    (``mjcb_control``, called inside ``mj_step`` at every physics step); ``"loop"`` calls the
    same step function from Python before each ``mj_step`` (same state, same result). The
    torque is held for ``scenario.hold`` physics steps (zero-order hold). The run stops
    early when the Segway falls (|θ| ≥ 90°) or the torque diverges; Ctrl-C stops it too,
    after every sink has been closed with status ``interrupted``. ``internals=False`` logs
    the controller's internal signals as NaN and saves the time of recording them. ``plant``
    reuses a plant built for this scenario (e.g. the one an LQR was designed on). Sinks get
    a block of rows every ``block`` simulated seconds (at least once per control period).
    """
    if hook not in HOOKS:
        raise ValueError(f"hook must be one of {HOOKS}, got {hook!r}")
    if plant is None:
        plant = Plant(scenario.plant, timestep=scenario.timestep)
    ini = scenario.initial
    plant.reset(theta=ini.theta, theta_dot=ini.theta_dot, x=ini.x, v=ini.v)
    if controller is None:
        controller, name = make_controller(scenario, plant)
    else:
        name = type(controller).__name__
    try:
        controller.reset(control_period=scenario.control_period)
    except Exception as exc:
        raise ControllerError(f"reset() raised {type(exc).__name__}: {exc}") from exc
    m, d = plant.model, plant.data
    dt, hold, n_steps = scenario.timestep, scenario.hold, scenario.steps
    # Without internals (what `check` needs: θ, τ and the states) the loop records less.
    internal_names: tuple[str, ...] = (
        tuple(getattr(controller, "internal_names", ())) if internals else ()
    )
    internal_values: Callable[[], tuple[Any, ...]] | None = (
        getattr(controller, "internal_values", None) if internal_names else None
    )

    schedule = _wrench_schedule(scenario)
    chassis = plant.chassis_id
    motor = plant.motor_id

    # Flat float buffers (cheap to append, free to view as numpy): θ per physics step; per
    # control step qpos (3), qvel (3), commanded torque, and the law's internals.
    step_theta = array("d")
    rows = array("d")
    internal_rows = array("d")
    width = len(internal_names)
    qpos_list, qvel_list, ctrl, xfrc = d.qpos.tolist, d.qvel.tolist, d.ctrl, d.xfrc_applied
    add_theta, add_row, add_torque, add_internals = (
        step_theta.append,
        rows.extend,
        rows.append,
        internal_rows.extend,
    )
    changes = list(schedule)
    k = 0
    countdown = 0
    next_change = changes[0][0]
    error: BaseException | None = None
    final = [math.nan, math.nan, math.nan]  # x, v, θ where the run ended

    def step(_m: Any = None, _d: Any = None) -> None:
        """The body of one physics step, before MuJoCo integrates it."""
        nonlocal k, countdown, next_change
        q = qpos_list()
        th = q[1]
        add_theta(th)
        if not -FALL_ANGLE < th < FALL_ANGLE:
            final[:] = q[0], qvel_list()[0], th
            raise _Diverged(
                k * dt,
                "fell",
                f"|theta| reached {math.degrees(abs(th)):.1f} deg: the Segway fell"
                if th == th
                else "theta is NaN",
            )
        if k == next_change:
            wrench = changes.pop(0)[1]
            xfrc[chassis, 4], xfrc[chassis, 0], xfrc[chassis, 2] = wrench
            next_change = changes[0][0] if changes else -1
        if countdown == 0:
            countdown = hold
            t = k * dt
            v = qvel_list()
            try:
                u = controller(t, th, v[1], th + q[2], v[1] + v[2])
            except Exception as exc:
                raise ControllerError(
                    f"at t = {t:.3f} s the controller raised {type(exc).__name__}: {exc}"
                ) from exc
            if type(u) is not float:
                u = _as_torque(u, t)
            if not -TORQUE_DIVERGED < u < TORQUE_DIVERGED:
                final[:] = q[0], v[0], th
                raise _Diverged(
                    t, "torque_diverged", f"commanded torque {u:.3g} N·m: the law diverged"
                )
            ctrl[motor] = u
            add_row(q)
            add_row(v)
            add_torque(u)
            if internal_values is not None:
                add_internals(internal_values())
        countdown -= 1
        k += 1

    def callback(m_: Any, d_: Any) -> None:
        # Exceptions cannot cross MuJoCo's C loop: park them, zero the torque, re-raise after.
        nonlocal error
        if error is not None:
            ctrl[motor] = 0.0
            return
        try:
            step()
        except BaseException as exc:  # KeyboardInterrupt included
            error = exc
            ctrl[motor] = 0.0

    meta = dict(metadata or {})
    opened: list[Sink] = []
    status, events = "completed", []
    blocks: list[dict[str, np.ndarray]] = []
    sent_rows = 0
    chunk = hold * max(1, round(block / (dt * hold)))  # physics steps per block

    def flush(upto: int) -> None:
        nonlocal sent_rows
        if upto <= sent_rows:
            return
        if len(internal_rows) != upto * width:
            raise ControllerError(
                f"internal_values() returned {len(internal_rows) / upto:g} values per call for "
                f"{width} internal_names"
            )
        block = _columns(
            scenario,
            plant,
            schedule,
            np.arange(sent_rows, upto) * hold,
            np.frombuffer(rows, float)[sent_rows * ROW : upto * ROW].reshape(-1, ROW).copy(),
            np.frombuffer(internal_rows, float)[sent_rows * width : upto * width].reshape(-1, width)
            if width
            else None,
            internal_names,
        )
        sent_rows = upto
        blocks.append(block)
        for s in opened:
            s.write(block)

    try:
        for s in sinks:
            s.open(scenario, meta)
            opened.append(s)
        done = 0
        if hook == "callback":
            mujoco.set_mjcb_control(callback)
        try:
            while done < n_steps:
                n = min(chunk, n_steps - done)
                if hook == "callback":
                    mujoco.mj_step(m, d, nstep=n)
                    if error is not None:
                        raise error
                else:
                    mj_step = mujoco.mj_step
                    for _ in range(n):
                        step()
                        mj_step(m, d)
                done += n
                _check_warnings(d, done * dt)
                flush(len(rows) // ROW)
        finally:
            if hook == "callback":
                mujoco.set_mjcb_control(None)
        # The state after the last step, so the check sees every physics step's result.
        step_theta.append(float(d.qpos[1]))
        final[:] = float(d.qpos[0]), float(d.qvel[0]), float(d.qpos[1])
    except _Diverged as exc:
        status, events = "diverged", [exc.event]  # the diverged step itself is not logged
    except KeyboardInterrupt:
        status = "interrupted"
        events = [Event(len(step_theta) * dt, "interrupted", "stopped by the user (Ctrl-C)")]
        raise
    except BaseException as exc:
        status = "error"
        events = [Event(len(step_theta) * dt, "error", f"{type(exc).__name__}: {exc}")]
        raise
    finally:
        n_rows = len(rows) // ROW
        del rows[n_rows * ROW :]
        del internal_rows[n_rows * width :]
        try:
            flush(n_rows)
        finally:
            events = [*events, *_controller_events(controller)]
            events.sort(key=lambda e: e.t)
            for s in opened:
                s.close(status, events)

    log = {
        k: np.concatenate([b[k] for b in blocks]) if blocks else np.zeros(0) for k in STATE_FIELDS
    }
    step_time = np.arange(len(step_theta)) * dt
    g = scenario.controller.ppc
    return RunResult(
        scenario=scenario,
        controller_name=name,
        log=log,
        step_time=step_time,
        step_theta=np.array(step_theta),
        step_rho1=rho(g.rho1_0, g.rho1_inf, g.l1, step_time),
        status=status,
        events=events,
        final=(final[0], final[1], final[2]),
    )


class ControllerError(RuntimeError):
    """A controller that raised or returned something that is not a torque."""

    log: object = None  # where the run's log was kept, when the caller knows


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


def _check_warnings(d: mujoco.MjData, t: float) -> None:
    for w in (
        mujoco.mjtWarning.mjWARN_BADQACC,
        mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADCTRL,
    ):
        if d.warning[w].number:
            raise _Diverged(
                t,
                "simulation_unstable",
                f"MuJoCo reported {w.name} (the state blew up and was reset)",
            )


def _columns(
    scenario: Scenario,
    plant: Plant,
    schedule: list[tuple[int, tuple[float, float, float]]],
    k: np.ndarray,
    rows: np.ndarray,
    internals: np.ndarray | None,
    names: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """Log columns of the control steps taken at physics steps ``k`` (rows: qpos, qvel, u)."""
    n = len(k)
    t = k * scenario.timestep  # the very products the loop passed to the controller
    q, v, tau_cmd = rows[:, 0:3], rows[:, 3:6], rows[:, 6]
    tau_max = scenario.plant.tau_max
    starts = np.array([c[0] for c in schedule])
    w = np.array([c[1] for c in schedule])[np.searchsorted(starts, k, side="right") - 1]
    theta = np.ascontiguousarray(q[:, 1])
    l = scenario.plant.l
    g = scenario.controller.ppc
    cols: dict[str, np.ndarray] = {
        "t": t,
        "theta": theta,
        "theta_dot": np.ascontiguousarray(v[:, 1]),
        "wheel_angle": q[:, 1] + q[:, 2],
        "wheel_rate": v[:, 1] + v[:, 2],
        "x": np.ascontiguousarray(q[:, 0]),
        "v": np.ascontiguousarray(v[:, 0]),
        "tau": np.clip(tau_cmd, -tau_max, tau_max),
        "tau_cmd": np.ascontiguousarray(tau_cmd),
        "b": plant.b_of_theta(theta),
        # The envelope every controller is held to; the PPC reports its own (the same) ρ1.
        "rho1": rho(g.rho1_0, g.rho1_inf, g.l1, t),
        # Pitch torque about the axle of the wrench at the body's COM (l sinθ, l cosθ).
        "disturbance": w[:, 0] + l * np.cos(theta) * w[:, 1] - l * np.sin(theta) * w[:, 2],
    }
    for name in STATE_FIELDS:  # what the plant says comes first; the law fills in the rest
        if name in cols:
            continue
        if internals is not None and name in names:
            cols[name] = internals[:, names.index(name)].copy()  # not a view of the buffer
        else:
            cols[name] = np.full(n, np.nan)
    return {f: cols[f] for f in STATE_FIELDS}
