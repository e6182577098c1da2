"""A closed-loop 3D run in a Python loop, for validating the model against the planar one."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from segway_mj.controllers.base import CompiledLaw
from segway_mj.dynamics import PlantParams
from segway_mj.pipeline.limits import FALL_ANGLE, TORQUE_DIVERGED
from segway_mj.scenario.world import Heading, WorldOptions
from segway_mj.world.plant3d import Segway3D
from segway_mj.world.state import (
    ROLL,
    STATE_NAMES,
    THETA,
    YAW,
    YAW_RATE,
    heading_params,
    heading_torque,
    split_torque,
)

LOG_FIELDS = (
    "t",
    *STATE_NAMES,
    "x",
    "y",
    "tau",
    "tau_d",
    "tau_left",
    "tau_right",
    "normal_left",
    "normal_right",
    "slip_left",
    "slip_right",
    "contact_left",
    "contact_right",
    "rider_mass",
    "total_mass",
    "lean",
)
"""One row per control period. Units: s, the state's (see STATE_NAMES), m, m, N·m ×4, N ×2,
m/s ×2, 1/0 ×2, kg ×2, rad."""


@dataclass(frozen=True)
class Initial3D:
    """Initial tilt θ rad, its rate rad/s, position x m, speed v m/s, heading yaw rad."""

    theta: float = 0.0
    theta_dot: float = 0.0
    x: float = 0.0
    v: float = 0.0
    yaw: float = 0.0


@dataclass
class Run3D:
    """A finished 3D run: one row per control period (:data:`LOG_FIELDS`), and how it ended
    (``completed``; ``fell``: |pitch| or |roll| reached 90°, as the planar kernel's fall;
    ``diverged``: the law's torque was not finite or reached the planar kernel's bound)."""

    log: dict[str, np.ndarray]
    status: str = "completed"
    law_memory: np.ndarray = field(default_factory=lambda: np.zeros(0))


def whole_periods(duration: float, timestep: float, control_period: float) -> tuple[int, int]:
    """(control periods, physics steps per period) under the scenario rules
    (:func:`segway_mj.scenario.load`): whole multiples, else ``ValueError``."""
    hold = round(control_period / timestep)
    if hold < 1 or abs(hold * timestep - control_period) > 1e-9 * control_period:
        raise ValueError(
            f"control_period {control_period!r} s must be a whole multiple of timestep "
            f"{timestep!r} s"
        )
    periods = round(duration / control_period)
    if periods < 1 or abs(periods * control_period - duration) > 1e-9 * duration:
        raise ValueError(
            f"duration {duration!r} s must be a whole number of control periods "
            f"({control_period!r} s)"
        )
    return periods, hold


def run_3d(
    world: WorldOptions | None,
    law: CompiledLaw | None,
    duration: float,
    *,
    params: PlantParams | None = None,
    timestep: float = 0.001,
    control_period: float = 0.001,
    initial: Initial3D | None = None,
    heading: Heading | None = None,
    segway: Segway3D | None = None,
) -> Run3D:
    """Run the 3D Segway for ``duration`` s under ``law`` (None: no torque) and ``heading``
    (None: no differential torque), with the world's scripted events.

    As the planar simulation does: the law is evaluated on the state at the first physics
    step of each control period and its torque held (zero-order hold) for the period; the
    law's ``params`` must be built for this ``control_period`` (e.g.
    ``PPC(...)`` after ``reset(control_period=...)``, then ``.compiled()``). The law's
    common torque is split over the wheels with the heading controller's differential.
    A rider change and the payload's drop take effect at the first control period that
    starts at or after their time; lean targets and pushes are set every physics step.
    ``segway`` reuses a model built for these ``params``, ``world`` and ``timestep``.
    """
    periods, hold = whole_periods(duration, timestep, control_period)
    w = world or WorldOptions()
    seg = segway or Segway3D(params, w, timestep=timestep)
    ini = initial or Initial3D()
    seg.reset(theta=ini.theta, theta_dot=ini.theta_dot, x=ini.x, v=ini.v, yaw=ini.yaw)
    hp = heading_params(heading.kp, heading.kd, ini.yaw, heading.turns) if heading else None
    mem = law.memory.copy() if law else np.zeros(0)
    par = law.params if law else np.zeros(0)
    out = np.zeros(len(law.internal_names) if law else 0)
    s4 = np.zeros(4)
    wheels = np.zeros(2)
    log = np.full((periods, len(LOG_FIELDS)), np.nan)
    changes = list(w.rider_changes)
    dropped = w.payload is None or w.payload.drop_time <= 0
    status, rows = "completed", periods
    for k in range(periods):
        t = k * control_period
        dropped = _scripted_edits(seg, w, changes, dropped, t + 0.5 * timestep)
        st = seg.state()
        if not (abs(st[THETA]) < FALL_ANGLE and abs(st[ROLL]) < FALL_ANGLE):
            status, rows = "fell", k
            break
        s4[:] = st[:4]
        tau = float(law.step(t, s4, mem, par, out)) if law else 0.0
        if not abs(tau) < TORQUE_DIVERGED:
            status, rows = "diverged", k
            break
        tau_d = float(heading_torque(t, st[YAW], st[YAW_RATE], hp)) if hp is not None else 0.0
        split_torque(tau, tau_d, wheels)
        seg.set_torques(wheels[0], wheels[1])
        _fill_row(log[k], seg, t, st, (tau, tau_d, wheels[0], wheels[1]))
        _hold(seg, w, log[k], t, hold, timestep)
    cols = log[:rows].T
    return Run3D({name: cols[n].copy() for n, name in enumerate(LOG_FIELDS)}, status, mem)


def _scripted_edits(
    seg: Segway3D, w: WorldOptions, changes: list[Any], dropped: bool, until: float
) -> bool:
    """Make the rider changes and the payload's drop due by ``until``; whether the payload
    is dropped (or there is none to drop) now."""
    while changes and changes[0].t <= until:
        seg.set_rider_mass(changes.pop(0).mass)
    if not dropped and w.payload is not None and w.payload.drop_time <= until:
        seg.release_payload()
        dropped = True
    return dropped


def _fill_row(
    row: np.ndarray, seg: Segway3D, t: float, st: np.ndarray, torques: tuple[float, ...]
) -> None:
    """A log row's time, state, position, torques (common, differential, left, right) and
    rider; its contact columns are filled during the period's first step."""
    d = seg.data
    row[0] = t
    row[1 : 1 + len(STATE_NAMES)] = st
    i = 1 + len(STATE_NAMES)
    row[i : i + 6] = (d.qpos[seg.index[0]], d.qpos[seg.index[0] + 1], *torques)
    row[i + 12 : i + 15] = (seg.rider_mass(), seg.total_mass(), seg.rider_lean())


def _hold(
    seg: Segway3D, w: WorldOptions, row: np.ndarray, t: float, hold: int, timestep: float
) -> None:
    """The control period's physics steps, the torque held, the lean and pushes set at each;
    the contact of the row's state read after the first."""
    m, d = seg.model, seg.data
    i = 1 + len(STATE_NAMES)
    for j in range(hold):
        tj = t + j * timestep
        if w.lean is not None:
            seg.set_lean(w.lean.angle(tj))
        if w.pushes:
            seg.set_pushes(w.pushes, tj)
        mujoco.mj_step(m, d)
        if j == 0:  # the contact of the state this row holds
            left, right = seg.wheel_contacts()
            row[i + 6 : i + 12] = (
                left.normal,
                right.normal,
                left.slip,
                right.slip,
                float(left.in_contact),
                float(right.in_contact),
            )
