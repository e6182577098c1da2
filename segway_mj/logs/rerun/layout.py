"""The recording's layout and styling: the plot panels of a run, the default blueprint,
each series' lines and the events' levels."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import rerun as rr
import rerun.blueprint as rrb

from segway_mj.result import STOP_KINDS
from segway_mj.scenario import Scenario
from segway_mj.sim import Event

TIMELINE = "sim_time"
EVENT_LEVEL = {"z1_envelope_left": "WARN", "z2_envelope_left": "WARN", "interrupted": "WARN"}


def event_level(e: Event) -> str:
    """A run-ending event is an ERROR, a failed verdict or a left envelope a WARN, a report
    (a passed verdict, the estimate's error) INFO."""
    if e.kind in EVENT_LEVEL:
        return EVENT_LEVEL[e.kind]
    if e.kind in STOP_KINDS:
        return "ERROR"
    if e.kind == "verdict":
        return "INFO" if e.detail == "PASS" else "WARN"
    return "INFO"


# (entity, panel title with unit, [(series name, log column, scale)], colours)
_RED, _BLUE, _GREY = [220, 60, 60], [40, 120, 230], [150, 150, 150]
PANELS: list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]] = [
    (
        "plots/theta",
        "Tilt θ [deg] and ±ρ1 (off the axis while ρ1 is wide: see z1)",
        [
            ("theta", "theta", 180 / math.pi),
            ("+rho1", "rho1", 180 / math.pi),
            ("-rho1", "rho1", -180 / math.pi),
        ],
        [_BLUE, _RED, _RED],
    ),
    (
        "plots/torque",
        "Motor torque τ [N·m]",
        [("tau applied", "tau", 1.0), ("tau commanded", "tau_cmd", 1.0)],
        [[230, 140, 20], _GREY],
    ),
    ("plots/speed", "Speed v [m/s]", [("v", "v", 1.0)], [[40, 170, 90]]),
    ("plots/position", "Position x [m]", [("x", "x", 1.0)], [[150, 90, 200]]),
    ("plots/b", "Control coefficient b(θ) [1/(kg·m²)]", [("b", "b", 1.0)], [[200, 120, 40]]),
    (
        "plots/nussbaum",
        "Nussbaum ζ and N(ζ) [-]",
        [("zeta", "zeta", 1.0), ("N(zeta)", "nussbaum", 1.0)],
        [[90, 90, 220], [220, 90, 160]],
    ),
    (
        "plots/z",
        "Normalised errors z1, z2 [-] (envelope at ±1)",
        [("z1", "z1", 1.0), ("z2", "z2", 1.0)],
        [_BLUE, [40, 170, 170]],
    ),
    ("plots/disturbance", "Disturbance pitch torque [N·m]", [("d", "disturbance", 1.0)], [_GREY]),
]

# Panels of the pipeline's signals, shown when the run has them (sensing on, motors on):
# the true state beside what the sensors measured and what the estimator made of it.
_DEG = 180 / math.pi
Panel = tuple[str, str, list[tuple[str, str, float]], list[list[int]]]
SIGNAL_PANELS: list[Panel] = [
    (
        "plots/estimate/tilt",
        "Tilt: true vs estimated [deg]",
        [("true", "theta", _DEG), ("estimate", "est_theta", _DEG)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/estimate/rate",
        "Tilt rate: true, gyro, estimated [deg/s]",
        [("true", "theta_dot", _DEG), ("gyro", "gyro", _DEG), ("estimate", "est_theta_dot", _DEG)],
        [_BLUE, _GREY, [230, 140, 20]],
    ),
    (
        "plots/estimate/wheel_rate",
        "Wheel rate: true vs estimated [rad/s]",
        [("true", "wheel_rate", 1.0), ("estimate", "est_wheel_rate", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/motor/torque",
        "Motor torque: commanded vs given [N·m]",
        [("commanded", "motor_tau_cmd", 1.0), ("given", "motor_tau", 1.0)],
        [_GREY, [230, 140, 20]],
    ),
    (
        "plots/motor/electric",
        "Motor current [A] and voltage [V]",
        [("current", "motor_current", 1.0), ("voltage", "motor_voltage", 1.0)],
        [[220, 90, 160], [40, 170, 90]],
    ),
]


def signal_panels(signals: Sequence[str]) -> list[Panel]:
    """The panels of the pipeline's signals that a run with ``signals`` logs."""
    have = {"theta", "theta_dot", "wheel_rate", *signals}
    return [p for p in SIGNAL_PANELS if all(col in have for _, col, _ in p[2])]


WORLD_PANELS: list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]] = [
    (
        "plots/normal",
        "Wheel normal force [N] (0: off the ground)",
        [("left", "normal_left", 1.0), ("right", "normal_right", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/slip",
        "Wheel slip: surface minus ground speed [m/s]",
        [("left", "slip_left", 1.0), ("right", "slip_right", 1.0)],
        [_BLUE, [230, 140, 20]],
    ),
    (
        "plots/heading",
        "Yaw and roll [deg]",
        [("yaw", "yaw", 180 / math.pi), ("roll", "roll", 180 / math.pi)],
        [[150, 90, 200], _RED],
    ),
]
"""The 3D model's panels, added to :data:`PANELS` when the run has them."""


def panels(
    scenario: Scenario,
) -> list[tuple[str, str, list[tuple[str, str, float]], list[list[int]]]]:
    """The plot panels of ``scenario``'s run: the state's, the 3D world's on the 3D model,
    then those of the sensors, the estimate and the motors when the run has them."""
    world = WORLD_PANELS if scenario.world.is3d else []
    return [*PANELS, *world, *signal_panels(_signals(scenario))]


def blueprint(scenario: Scenario) -> rrb.Blueprint:
    """The default layout: the Segway in 3D and the events beside one panel per quantity
    (with panels for the sensors, the estimate and the motors when the run has them)."""
    span = max(3.0 * abs(math.degrees(scenario.initial.theta)), 10.0)
    views = []
    for entity, title, _series, _colors in panels(scenario):
        axis = rrb.ScalarAxis(range=(-span, span)) if entity == "plots/theta" else None
        views.append(rrb.TimeSeriesView(name=title, origin=f"/{entity}", axis_y=axis))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="Segway (side view, following along x; m)",
                    # The view's frame moves with the axle along x (not with the tilt), so
                    # the camera follows the Segway while the ground and path pass by.
                    origin="/world/track",
                    contents="/world/**",
                    line_grid=rrb.LineGrid3D(visible=True, spacing=0.5),
                    eye_controls=rrb.EyeControls3D(
                        position=[2.0, -6.5, 2.2],
                        look_target=[0.0, 0.0, 0.9],
                        eye_up=[0.0, 0.0, 1.0],
                    ),
                ),
                rrb.TextLogView(name="Events", origin="/events"),
                row_shares=[4, 1],
            ),
            rrb.Grid(*views, grid_columns=2),
            column_shares=[2, 3],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


def _signals(scenario: Scenario) -> tuple[str, ...]:
    from segway_mj.native.workspace import pipeline_for

    return tuple(pipeline_for(scenario).signals)


def log_styles(rec: Any, scenario: Scenario, metadata: dict[str, str], shown: list[Panel]) -> None:
    """The recording's static styling: the lines of each panel of ``shown``, the events'
    markers on the tilt, the envelope's bounds, and the run's description."""
    for entity, _title, series, colors in shown:
        # MinMax: a zoomed-out plot keeps the peaks (the default average hides them).
        lines = rr.SeriesLines(
            names=[s[0] for s in series], colors=colors, aggregation_policy="minmax"
        )
        rec.log(entity, lines, static=True)
    rec.log(
        "plots/theta/events",
        rr.SeriesPoints(
            names="event", colors=[[255, 0, 255]], markers="diamond", marker_sizes=10.0
        ),
        static=True,
    )
    rec.log("plots/z/bounds", rr.SeriesLines(names=["+1", "-1"], colors=[_RED, _RED]), static=True)
    rec.log(
        "run",
        rr.TextDocument(
            f"# {scenario.name}\n\n{scenario.description}\n\ncontroller: "
            f"{metadata.get('controller', scenario.controller.type)}\n",
            media_type="text/markdown",
        ),
        static=True,
    )
