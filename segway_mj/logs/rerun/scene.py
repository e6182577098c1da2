"""The Segway and its world in a recording: the static scene (the ground, the 3D model's
terrain and pushes, the parts under their bodies' entities) and the pose over time."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from segway_mj.logs.rerun.layout import TIMELINE
from segway_mj.plant import Part
from segway_mj.scenario import Scenario


def log_scene(rec: Any, scenario: Scenario, parts: Sequence[Part]) -> None:
    """The static scene: z up, the ground (and the 3D model's terrain), and each of
    ``parts`` under its body's entity (``world/track/segway`` is the chassis)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log(
        "world/ground",
        rr.Boxes3D(
            centers=[[0.0, 0.0, -0.005]],
            half_sizes=[[50.0, 1.0, 0.005]],
            colors=[[90, 100, 110]],
            fill_mode="solid",
        ),
        static=True,
    )
    if scenario.world.is3d:
        log_terrain(rec, scenario)
    for part in parts:
        # Planar: chassis and wheel; 3D: chassis, rider, wheel_left, wheel_right.
        path = "world/track/segway" if part.body == "chassis" else f"world/track/segway/{part.body}"
        color = [int(255 * c) for c in part.rgba]
        shape: Any
        if part.kind in ("capsule", "sphere"):
            shape = _round_part(part, color)
        elif part.kind == "box":
            shape = rr.Boxes3D(
                centers=[part.pos],
                half_sizes=[part.size],
                quaternions=[_xyzw(part.quat)],
                colors=[color],
                fill_mode="solid",
            )
        else:
            shape = rr.Cylinders3D(
                centers=[part.pos],
                radii=[part.size[0]],
                lengths=[2 * part.size[1]],
                quaternions=[_xyzw(part.quat)],
                colors=[color],
                fill_mode="solid",
            )
        rec.log(f"{path}/{part.name}", shape, static=True)


def log_terrain(rec: Any, scenario: Scenario) -> None:
    """The 3D model's ground (patches, steps, the slope, the bumps' height field) and each
    push's arrow over its window."""
    from segway_mj.logs.draw import terrain

    ground = terrain(scenario)
    for name, centre, half, quat, rgba in ground.boxes:
        rec.log(
            f"world/terrain/{name}",
            rr.Boxes3D(
                centers=[centre],
                half_sizes=[half],
                quaternions=[_xyzw(quat)],
                colors=[[int(255 * c) for c in rgba]],
                fill_mode="solid",
            ),
            static=True,
        )
    # Each push as an arrow over its window, at its point on the upright Segway (in the
    # axle's frame, which follows the Segway but does not tilt: the force's direction is
    # the world's), 1 m per 500 N.
    for i, push in enumerate(scenario.world.options.pushes):
        entity = f"world/track/push_{i}"
        tip = np.asarray(push.force, dtype=float) / 500.0
        origin = np.array([0.0, push.lateral, scenario.plant.r + push.height]) - tip
        rec.set_time(TIMELINE, duration=push.t_start)
        rec.log(entity, rr.Arrows3D(origins=[origin], vectors=[tip], colors=[[230, 40, 40]]))
        rec.set_time(TIMELINE, duration=push.t_end)
        rec.log(entity, rr.Clear(recursive=False))
    rec.reset_time()
    if len(ground.triangles):
        rec.log(
            "world/terrain/bumps",
            rr.Mesh3D(
                vertex_positions=ground.vertices,
                triangle_indices=ground.triangles,
                albedo_factor=[115, 100, 75],
            ),
            static=True,
        )


def send_pose(
    rec: Any, times: Any, theta: np.ndarray, phi: np.ndarray, xs: np.ndarray, r: float
) -> None:
    """The planar model's pose: along x, pitched (the axle ``r`` above the ground), the
    wheel turned."""
    n = len(theta)
    zeros = np.zeros(n)
    rec.send_columns(
        "world/track",
        indexes=times,
        columns=rr.Transform3D.columns(translation=np.column_stack([xs, zeros, zeros])),
    )
    rec.send_columns(
        "world/track/segway",
        indexes=times,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([zeros, zeros, np.full(n, r)]),
            quaternion=np.column_stack([zeros, np.sin(theta / 2), zeros, np.cos(theta / 2)]),
        ),
    )
    rec.send_columns(
        "world/track/segway/wheel",
        indexes=times,
        columns=rr.Transform3D.columns(
            quaternion=np.column_stack([zeros, np.sin(phi / 2), zeros, np.cos(phi / 2)]),
        ),
    )


def send_pose3d(rec: Any, times: Any, b: dict[str, np.ndarray]) -> None:
    """The 3D model's pose: the axle where it is, the chassis turned by yaw, pitch and
    roll (z-y-x), the wheels by their mean angle, the rider by the lean."""
    n = len(b["t"])
    zeros = np.zeros(n)
    rec.send_columns(
        "world/track",
        indexes=times,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([b["pos_x"], b["pos_y"], zeros])
        ),
    )
    from segway_mj.logs.draw import RIDER_HINGE, chassis_quaternion

    xyzw = chassis_quaternion(b["yaw"], b["theta"], b["roll"])
    rec.send_columns(
        "world/track/segway",
        indexes=times,
        columns=rr.Transform3D.columns(
            translation=np.column_stack([zeros, zeros, b["pos_z"]]), quaternion=xyzw
        ),
    )
    phi, lean = b["wheel_angle"] - b["theta"], b["lean"]
    # A turn about the y axis (the axle) or about the rider's hinge at (0, 0, h) above it.
    for entity, angle, h in (
        ("wheel_left", phi, 0.0), ("wheel_right", phi, 0.0), ("rider", lean, RIDER_HINGE)
    ):  # fmt: skip
        shift = np.column_stack([-h * np.sin(angle), zeros, h - h * np.cos(angle)])
        rec.send_columns(
            f"world/track/segway/{entity}",
            indexes=times,
            columns=rr.Transform3D.columns(
                translation=shift,
                quaternion=np.column_stack([zeros, np.sin(angle / 2), zeros, np.cos(angle / 2)]),
            ),
        )


def _xyzw(wxyz: Sequence[float]) -> list[float]:
    """MuJoCo quaternions are w-first, Rerun's w-last: the one place they meet."""
    w, x, y, z = wxyz
    return [x, y, z, w]


def _round_part(part: Any, color: list[int]) -> Any:
    """A capsule (MuJoCo: radius, half length along the geom's z) or a sphere."""
    if part.kind == "sphere":
        return rr.Ellipsoids3D(
            centers=[part.pos], half_sizes=[[part.size[0]] * 3], colors=[color], fill_mode="solid"
        )
    w, x, y, z = part.quat
    axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    start = np.asarray(part.pos) - part.size[1] * axis  # Rerun's capsule starts at its end
    return rr.Capsules3D(
        lengths=[2 * part.size[1]],
        radii=[part.size[0]],
        translations=[start],
        quaternions=[_xyzw(part.quat)],
        colors=[color],
    )
