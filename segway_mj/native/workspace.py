"""The workspace of one compiled run: laid out from a scenario and a law, read back after."""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np

from segway_mj.controllers.base import CompiledLaw
from segway_mj.native import kernel as kn
from segway_mj.pipeline.stage import Pipeline, Stage
from segway_mj.result import RunStats
from segway_mj.scenario import Scenario

STOP_NAMES = {
    kn.STOP_FELL: "fell",
    kn.STOP_UNSTABLE: "simulation_unstable",
    kn.STOP_RESET: "simulation_unstable",
    kn.STOP_ACCELERATION: "simulation_unstable",
    kn.STOP_NONFINITE_TORQUE: "torque_not_finite",
    kn.STOP_TORQUE_DIVERGED: "torque_diverged",
}


def wrench_schedule(scenario: Scenario) -> list[tuple[int, tuple[float, float, float]]]:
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


def pipeline_for(scenario: Scenario, plant: Any = None) -> Pipeline:
    """The stages ``scenario`` configures (all off by default). ``plant``: the run's
    :class:`~segway_mj.world.plant3d.Segway3D` on the 3D model (None: the stages' signals
    are right, the plant stage's region is empty)."""
    from segway_mj.actuation import stage as actuation
    from segway_mj.sensing import stages

    plant_stage = Stage()
    if scenario.world.is3d:
        from segway_mj.world.stage import world_stage

        plant_stage = world_stage(scenario, plant)
    return Pipeline(
        sensing=stages.sensing(scenario),
        estimator=stages.estimator(scenario),
        actuation=actuation.actuation(scenario),  # off: the commanded torque is what ctrl gets
        plant=plant_stage,
        reference=reference_stage(scenario),
    )


def reference_stage(scenario: Scenario) -> Stage:
    """The scenario's ``[reference]`` (off without one): evaluated at each control step."""
    from segway_mj.controllers import reference as rf

    if scenario.reference is None:
        return Stage()
    data = rf.region(scenario.reference, scenario.plant.r)
    return Stage(kind=int(data[rf.KIND]), data=data, signals=rf.SIGNALS, units=rf.UNITS)


def external(n_internals: int) -> CompiledLaw:
    """The layout a Python controller needs: no law, room for its internal signals (its
    torque goes in the ``EXTERNAL_U`` slot)."""
    return CompiledLaw(step=None, params=np.zeros(0), internal_names=("",) * n_internals)


def build(
    scenario: Scenario,
    law: CompiledLaw,
    *,
    nbody: int,
    nv: int,
    chassis: int,
    row_capacity: int = 0,
    pipeline: Pipeline | None = None,
    data: mujoco.MjData | None = None,
) -> np.ndarray:
    """A fresh workspace for one run of ``scenario`` under ``law``.

    ``row_capacity``: control steps logged between two reads (0 logs none: statistics only).
    ``pipeline``: the stages (default: :func:`pipeline_for` the scenario). ``data``: the run's
    ``MjData``, required when sensing is on: the sensing stage reads ``data.sensordata``
    through its address, which stays valid as long as ``data`` lives (the caller keeps it).
    """
    pipeline = pipeline_for(scenario) if pipeline is None else pipeline
    schedule = wrench_schedule(scenario)
    sizes = {
        "schedule": 4 * len(schedule),
        "xfrc": 6 * nbody,
        "qacc": nv,
        "state": 7,
        "s4": 4,
        "mem": len(law.memory),
        "par": len(law.params),
        "out": len(law.internal_names),
        **{f"stage{base}": len(stage.data) for base, stage in pipeline.stages},
        "sig": len(pipeline.signals),
        "rows": row_capacity * (kn.ROW_FIXED + len(law.internal_names) + len(pipeline.signals)),
    }
    offsets, at = {}, kn.HEADER
    for name, size in sizes.items():
        offsets[name] = at
        at += size
    ws = np.zeros(at)
    ws[kn.LENGTH] = at
    _scenario_slots(ws, scenario, schedule, offsets["schedule"])
    ws[kn.CHASSIS], ws[kn.NBODY], ws[kn.XFRC] = chassis, nbody, offsets["xfrc"]
    ws[kn.QACC], ws[kn.NV] = offsets["qacc"], nv
    ws[kn.STATE], ws[kn.S4] = offsets["state"], offsets["s4"]
    _law_slots(ws, law, offsets)
    ws[kn.ROWS], ws[kn.ROW_CAP] = offsets["rows"], row_capacity
    _stage_slots(ws, pipeline, offsets)
    if pipeline.sensing.kind != 0:
        if data is None:
            raise ValueError("sensing is on: workspace.build needs the run's MjData")
        ws[kn.SENSORDATA], ws[kn.N_SENSORDATA] = data.sensordata.ctypes.data, data.sensordata.size
    if pipeline.actuation.kind != 0:
        from segway_mj.actuation.stage import check_model

        check_model(data)
    return ws


def _scenario_slots(
    ws: np.ndarray,
    scenario: Scenario,
    schedule: list[tuple[int, tuple[float, float, float]]],
    at: int,
) -> None:
    """The scenario's numbers in the header: periods, torque limit, the envelope, the settle
    band, the disturbance schedule (written at ``at``), the statistics' starting values."""
    g = scenario.controller.ppc  # the envelope every controller is held to
    ws[kn.DT], ws[kn.HOLD] = scenario.timestep, scenario.hold
    ws[kn.TAU_MAX] = scenario.plant.tau_max
    ws[kn.RHO1_0], ws[kn.RHO1_INF], ws[kn.L1] = g.rho1_0, g.rho1_inf, g.l1
    ws[kn.BAND] = scenario.expect.settle_band
    ws[kn.FIRST_EXIT_K] = ws[kn.LAST_OUT_K] = -1.0
    ws[kn.FINAL_X] = ws[kn.FINAL_V] = ws[kn.FINAL_THETA] = math.nan
    ws[kn.N_CHANGES], ws[kn.SCHEDULE] = len(schedule), at
    for j, (k, (torque, fx, fz)) in enumerate(schedule):
        ws[at + 4 * j : at + 4 * j + 4] = (k, torque, fx, fz)
    ws[kn.SENSED_K] = ws[kn.ESTIMATED_K] = -1.0
    ws[kn.M_H] = scenario.control_period
    ws[kn.M_X0], ws[kn.M_THETA0] = scenario.initial.x, scenario.initial.theta
    ws[kn.M_LAST_K] = ws[kn.M_V_LAST_OUT_K] = -1.0


def _law_slots(ws: np.ndarray, law: CompiledLaw, offsets: dict[str, int]) -> None:
    """The law's regions: its memory, its parameters, its internal signals (NaN until it
    writes them), and which of them has its sign changes counted."""
    n_mem, n_par, n_out = len(law.memory), len(law.params), len(law.internal_names)
    ws[kn.MEM], ws[kn.N_MEM] = offsets["mem"], n_mem
    ws[offsets["mem"] : offsets["mem"] + n_mem] = law.memory
    ws[kn.PAR], ws[kn.N_PAR] = offsets["par"], n_par
    ws[offsets["par"] : offsets["par"] + n_par] = law.params
    ws[kn.OUT], ws[kn.N_OUT] = offsets["out"], n_out
    ws[offsets["out"] : offsets["out"] + n_out] = math.nan
    ws[kn.FLIP_INDEX] = (
        law.internal_names.index(law.sign_changes_of)
        if law.sign_changes_of in law.internal_names
        else -1
    )
    ws[kn.TRACKS] = 1.0 if law.tracks_reference else 0.0


def _stage_slots(ws: np.ndarray, pipeline: Pipeline, offsets: dict[str, int]) -> None:
    """Each stage's five slots and its region's initial contents; the logged signals' region
    (NaN until written), each stage's signals one after the other in it."""
    n_sig = len(pipeline.signals)
    ws[kn.SIG], ws[kn.N_SIG] = offsets["sig"], n_sig
    ws[offsets["sig"] : offsets["sig"] + n_sig] = math.nan
    at = offsets["sig"]
    for base, stage in pipeline.stages:
        region = offsets[f"stage{base}"]
        ws[base + kn.KIND] = stage.kind
        ws[base + kn.REGION], ws[base + kn.N_REGION] = region, len(stage.data)
        ws[region : region + len(stage.data)] = stage.data
        ws[base + kn.SIGNALS], ws[base + kn.N_SIGNALS] = at, len(stage.signals)
        at += len(stage.signals)


def view(ws: np.ndarray, offset_slot: int, size_slot: int) -> np.ndarray:
    """The region of the workspace a header pair (offset, size) describes (a view)."""
    at = int(ws[offset_slot])
    return ws[at : at + int(ws[size_slot])]


def take_rows(ws: np.ndarray) -> np.ndarray:
    """The rows logged since the last call, shape (n, 8 + internals + signals) (a copy);
    then empties the buffer."""
    n, width = int(ws[kn.N_ROWS]), kn.ROW_FIXED + int(ws[kn.N_OUT]) + int(ws[kn.N_SIG])
    at = int(ws[kn.ROWS])
    rows = ws[at : at + n * width].reshape(n, width).copy()
    ws[kn.N_ROWS] = 0
    return rows


def stats(ws: np.ndarray, *, ended_early: bool = False) -> RunStats:
    """The statistics the loop kept (``ended_early``: the run was stopped from outside, so
    it has no settle time either)."""
    dt = float(ws[kn.DT])
    stopped = ws[kn.STOP] != 0 or ended_early
    steps = int(ws[kn.STOP_K]) if ws[kn.STOP] != 0 else int(ws[kn.K])
    first, last = int(ws[kn.FIRST_EXIT_K]), int(ws[kn.LAST_OUT_K])
    if stopped or last == steps:
        settle = math.inf  # never settled inside the run
    else:
        settle = (last + 1) * dt if last >= 0 else 0.0
    return RunStats(
        metrics=metrics(ws, completed=not stopped),
        steps=steps,
        duration=steps * dt,
        max_theta_over_rho1=float(ws[kn.MAX_RATIO]),
        max_abs_theta=float(ws[kn.MAX_ABS]),
        first_envelope_exit=first * dt if first >= 0 else None,
        settle_time=settle,
        peak_abs_tau=float(ws[kn.PEAK_TAU]),
        sign_changes=int(ws[kn.FLIPS]),
        final_x=float(ws[kn.FINAL_X]),
        final_v=float(ws[kn.FINAL_V]),
        final_theta=float(ws[kn.FINAL_THETA]),
    )


NATIVE_METRICS = (
    "iae",
    "ise",
    "rms_tau",
    "mech_energy",
    "peak_motor_power",
    "max_distance",
    "overshoot",
    "v_settle_time",
    "peak_wheel_rate",
    "tracking_iae",
    "tracking_rms",
    "tracking_final",
)
"""The league's metrics the compiled loop accumulates (studies.metrics defines each one)."""


def metrics(ws: np.ndarray, *, completed: bool = True) -> dict[str, float]:
    """The :data:`NATIVE_METRICS` of the control steps folded in so far (NaN: none yet, or
    no reference for the tracking ones; ``completed`` False: the run has no settle time)."""
    n = int(ws[kn.M_ROWS])
    if n == 0:
        return dict.fromkeys(NATIVE_METRICS, math.nan)
    h = float(ws[kn.M_H])
    last_power = abs(ws[kn.M_PREV_TAU] * ws[kn.M_PREV_OMEGA])  # the last row's own ω
    last, out_k = int(ws[kn.M_LAST_K]), int(ws[kn.M_V_LAST_OUT_K])
    if not completed or out_k == last:
        v_settle = math.inf
    else:
        v_settle = float(out_k * ws[kn.DT] + h) if out_k >= 0 else 0.0
    tracked = ws[kn.REFERENCE + kn.KIND] != 0.0
    nan = math.nan
    return {
        "iae": float(ws[kn.M_ABS_THETA] * h),
        "ise": float(ws[kn.M_SQ_THETA] * h),
        "rms_tau": math.sqrt(ws[kn.M_SQ_TAU] / n),
        "mech_energy": float((ws[kn.M_ENERGY] + last_power) * h),
        "peak_motor_power": float(max(ws[kn.M_PEAK_POWER], last_power)),
        "max_distance": float(ws[kn.M_MAX_DISTANCE]),
        "overshoot": float(ws[kn.M_OVERSHOOT]) if ws[kn.M_THETA0] != 0.0 else nan,
        "v_settle_time": v_settle,
        "peak_wheel_rate": float(ws[kn.M_PEAK_WHEEL_RATE]),
        "tracking_iae": float(ws[kn.M_ABS_TRACK] * h) if tracked else nan,
        "tracking_rms": math.sqrt(ws[kn.M_SQ_TRACK] / n) if tracked else nan,
        "tracking_final": float(ws[kn.M_LAST_TRACK]) if tracked else nan,
    }
