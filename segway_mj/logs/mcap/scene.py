"""The log's ``/scene``: the model's shapes as ``foxglove.SceneUpdate`` messages, each
locked to its body's frame, and the 3D world's ground."""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from segway_mj.logs.mcap.schema import varint
from segway_mj.plant import Part

if TYPE_CHECKING:
    from segway_mj.logs.draw import Drawing


def scene_update(parts: Sequence[Part]) -> bytes:
    """One ``foxglove.SceneUpdate``: the body's and the wheel's shapes, locked to their frames."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    update = SceneUpdate()
    for body in ("chassis", "wheel"):
        entity = update.entities.add(id=body, frame_id=body, frame_locked=True)
        for part in (p for p in parts if p.body == body):
            add_shape(entity, part)
    return update.SerializeToString()


def set_pose(pose: Any, pos: Sequence[float], wxyz: Sequence[float]) -> None:
    pose.position.x, pose.position.y, pose.position.z = pos
    w, x, y, z = wxyz
    q = pose.orientation
    q.x, q.y, q.z, q.w = x, y, z, w


def set_color(color: Any, rgba: Sequence[float]) -> None:
    color.r, color.g, color.b, color.a = rgba


def add_shape(entity: Any, part: Part) -> None:
    """``part`` (MuJoCo's sizes: half extents, radius and half length) as Foxglove
    primitives (full sizes); a capsule is a cylinder with a sphere at each end."""
    if part.kind == "box":
        shape = entity.cubes.add()
        set_pose(shape.pose, part.pos, part.quat)
        shape.size.x, shape.size.y, shape.size.z = (2 * s for s in part.size)
    elif part.kind == "sphere":
        shape = entity.spheres.add()
        set_pose(shape.pose, part.pos, part.quat)
        shape.size.x = shape.size.y = shape.size.z = 2 * part.size[0]
    else:  # Foxglove's cylinder: diameter in x and y, height in z
        shape = entity.cylinders.add()
        set_pose(shape.pose, part.pos, part.quat)
        shape.size.x = shape.size.y = 2 * part.size[0]
        shape.size.z = 2 * part.size[1]
        shape.bottom_scale = shape.top_scale = 1.0
    set_color(shape.color, part.rgba)
    if part.kind == "capsule":
        w, x, y, z = part.quat
        axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        for end in (-1.0, 1.0):
            cap = entity.spheres.add()
            centre = np.asarray(part.pos) + end * part.size[1] * axis
            set_pose(cap.pose, centre.tolist(), part.quat)
            cap.size.x = cap.size.y = cap.size.z = 2 * part.size[0]
            set_color(cap.color, part.rgba)


_FLOOR = Part("floor", "world", "box", (0.0, 0.0, -0.005), (1.0, 0.0, 0.0, 0.0),
              (50.0, 50.0, 0.005), (0.35, 0.4, 0.45, 1.0))  # fmt: skip
NO_TURN = (1.0, 0.0, 0.0, 0.0)


def scene_update3d(drawing: Drawing, *, held: bool) -> bytes:
    """The 3D model's ``foxglove.SceneUpdate``: each body's shapes locked to its frame
    (``chassis``, ``rider``, ``wheel_left``, ``wheel_right``), then the world's: the floor,
    the terrain (patches, steps, the slope's first metres, the bumps as a triangle list)
    and, if ``held``, the payload where it waits for its drop."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from segway_mj.logs.draw import BODIES

    update = SceneUpdate()
    for body in BODIES:
        entity = update.entities.add(id=body, frame_id=body, frame_locked=True)
        for part in (p for p in drawing.parts if p.body == body):
            add_shape(entity, part)
    add_shape(update.entities.add(id="floor", frame_id="world"), _FLOOR)
    ground = drawing.terrain
    for name, centre, half, quat, rgba in ground.boxes:
        box = Part(name, "world", "box", centre, quat, half, rgba)  # type: ignore[arg-type]
        add_shape(update.entities.add(id=f"terrain/{name}", frame_id="world"), box)
    if len(ground.triangles):
        mesh = update.entities.add(id="terrain/bumps", frame_id="world").triangles.add()
        set_pose(mesh.pose, (0.0, 0.0, 0.0), NO_TURN)
        mesh.MergeFromString(_points_field(ground.vertices) + _indices_field(ground.triangles))
        set_color(mesh.color, (0.45, 0.4, 0.3, 1.0))
    if held and drawing.payload is not None:
        add_shape(update.entities.add(id="payload", frame_id="world"), drawing.payload)
    return update.SerializeToString()


@cache
def _point_dtype() -> np.dtype:
    # A ``repeated foxglove.Point3 points = 2`` element on the wire: the field's tag and
    # length (27), then x, y, z as tag + 8 little-endian bytes each (as a state row: see
    # schema._row_dtype).
    return np.dtype([("tag", "u1"), ("len", "u1"), ("tx", "u1"), ("x", "<f8"),
                     ("ty", "u1"), ("y", "<f8"), ("tz", "u1"), ("z", "<f8")])  # fmt: skip


def _points_field(vertices: np.ndarray) -> bytes:
    """``vertices`` (n, 3) as a TriangleListPrimitive's ``points`` in protobuf's wire format:
    one numpy copy where ``points.add()`` per vertex took 90 ms for the bumps of
    ``bumpy-ground`` (tests/test_mcap3d.py checks it against protobuf's own)."""
    rows = np.empty(len(vertices), dtype=_point_dtype())
    rows["tag"], rows["len"] = 2 << 3 | 2, 27
    rows["tx"], rows["ty"], rows["tz"] = 1 << 3 | 1, 2 << 3 | 1, 3 << 3 | 1
    rows["x"], rows["y"], rows["z"] = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    return rows.tobytes()


def _indices_field(triangles: np.ndarray) -> bytes:
    """``triangles`` as a TriangleListPrimitive's ``indices`` (field 5, packed fixed32): as
    :func:`_points_field`, where ``indices.extend`` took 50 ms for ``bumpy-ground``."""
    packed = np.ascontiguousarray(triangles, dtype="<u4").tobytes()
    return varint(5 << 3 | 2) + varint(len(packed)) + packed
