"""The log's moving parts: ``/tf`` (a ``foxglove.FrameTransform`` per body, thinned to
:data:`~segway_mj.logs.mcap.schema.TF_RATE`) and the 3D scene's changes over a run (the
pushes' arrows, the payload's drop)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from segway_mj.logs.mcap.scene import NO_TURN, add_shape, set_color, set_pose
from segway_mj.logs.mcap.schema import NS
from segway_mj.plant import Part

if TYPE_CHECKING:
    from segway_mj.logs.draw import Drawing
    from segway_mj.scenario import Scenario


class PlanarFrames:
    """The planar model's /tf: world→chassis (along x, pitched) and chassis→wheel."""

    def __init__(self, r: float, every: int, period: float) -> None:
        self.r, self.every, self.period = r, every, period

    def transforms(self, block: dict[str, np.ndarray]) -> list[tuple[int, tuple[bytes, ...]]]:
        return [
            (ns, (body, wheel))
            for ns, body, wheel in _frame_transforms(block, self.r, self.every, self.period)
        ]

    def scenes(self, block: dict[str, np.ndarray]) -> list[tuple[int, bytes]]:
        return []


def _frame_transforms(
    block: dict[str, np.ndarray], r: float, every: int, period: float
) -> list[tuple[int, bytes, bytes]]:
    """(log time ns, world→chassis, chassis→wheel) ``foxglove.FrameTransform`` messages."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

    out = []
    body, wheel = (
        FrameTransform(parent_frame_id="world", child_frame_id="chassis"),
        FrameTransform(parent_frame_id="chassis", child_frame_id="wheel"),
    )
    body.translation.z = r
    # The wheel turns about the chassis origin (the axle): a zero translation, sent
    # explicitly, since a reader fills a missing one with nulls (Rerun's fails to verify).
    wheel.translation.SetInParent()
    pick = _ticks(block["t"], every, period)
    times = np.round(block["t"][pick] * NS).astype(np.int64).tolist()
    x = block["x"][pick].tolist()
    theta = block["theta"][pick].tolist()
    phi = (block["wheel_angle"][pick] - block["theta"][pick]).tolist()
    for ns, xi, th, ph in zip(times, x, theta, phi, strict=True):
        seconds, nanos = divmod(ns, NS)
        for msg in (body, wheel):
            msg.timestamp.seconds, msg.timestamp.nanos = seconds, nanos
        body.translation.x = xi
        body.rotation.y, body.rotation.w = math.sin(th / 2), math.cos(th / 2)
        wheel.rotation.y, wheel.rotation.w = math.sin(ph / 2), math.cos(ph / 2)
        out.append((ns, body.SerializeToString(), wheel.SerializeToString()))
    return out


def _ticks(t: np.ndarray, every: int, period: float) -> np.ndarray:
    """Every ``every``-th control step of the whole run, whatever the block boundaries."""
    return np.round(t / period).astype(np.int64) % every == 0


PUSH_SCALE = 500.0  # N per metre of a push's arrow (Rerun's too)


class WorldFrames:
    """The 3D model's /tf and its moving scene: world→chassis (the axle's position and the
    yaw-pitch-roll quaternion), chassis→wheel_left/wheel_right (at the wheel's centre,
    turned by the wheels' mean angle: the log has no other), chassis→rider (at the lean
    hinge, turned by the lean); an arrow per push while it acts, where it acts; the payload,
    from its drop on, where it lands (the log has no pose of it: on the platform if it is
    over it when dropped, else on the ground below)."""

    def __init__(self, drawing: Drawing, scenario: Scenario, every: int, period: float) -> None:
        self.frames, self.every, self.period = drawing.frames, every, period
        opts = scenario.world.options
        self.pushes = [(p.t_start, p.t_end, np.asarray(p.force, float), p.lateral, p.height)
                       for p in opts.pushes]  # fmt: skip
        self._pushing = [False] * len(self.pushes)
        self._pushed = [False] * len(self.pushes)
        self.payload = drawing.payload
        self.drop_time = opts.payload.drop_time if opts.payload is not None else math.inf
        self._dropped = self.payload is None
        self.platform = (*drawing.platform, drawing.frames["rider"][2])
        if self.payload is not None:
            x, y, _ = self.payload.pos
            self.floor = opts.ground_height(x, y) + self.payload.size[2]

    def transforms(self, block: dict[str, np.ndarray]) -> list[tuple[int, tuple[bytes, ...]]]:
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

        pick = _ticks(block["t"], self.every, self.period)
        times = np.round(block["t"][pick] * NS).astype(np.int64).tolist()
        pos = np.column_stack([block[k][pick] for k in ("pos_x", "pos_y", "pos_z")]).tolist()
        quat = chassis_xyzw(block, pick).tolist()
        phi = (block["wheel_angle"][pick] - block["theta"][pick]).tolist()
        lean = block["lean"][pick].tolist()
        msgs = {
            child: FrameTransform(
                parent_frame_id="world" if child == "chassis" else "chassis", child_frame_id=child
            )
            for child in self.frames
        }
        for child, msg in msgs.items():
            if child != "chassis":
                msg.translation.x, msg.translation.y, msg.translation.z = self.frames[child]
        out = []
        for ns, p, q, ph, le in zip(times, pos, quat, phi, lean, strict=True):
            seconds, nanos = divmod(ns, NS)
            for child, msg in msgs.items():
                msg.timestamp.seconds, msg.timestamp.nanos = seconds, nanos
                r = msg.rotation
                if child == "chassis":
                    msg.translation.x, msg.translation.y, msg.translation.z = p
                    r.x, r.y, r.z, r.w = q
                else:  # a wheel about the axle, the rider about the hinge: both about y
                    angle = le if child == "rider" else ph
                    r.y, r.w = math.sin(angle / 2), math.cos(angle / 2)
            out.append((ns, tuple(msg.SerializeToString() for msg in msgs.values())))
        return out

    def scenes(self, block: dict[str, np.ndarray]) -> list[tuple[int, bytes]]:
        out = [*self._push_arrows(block), *self._drop(block)]
        return sorted(out, key=lambda item: item[0])

    def _push_arrows(self, block: dict[str, np.ndarray]) -> list[tuple[int, bytes]]:
        """An arrow per push (1 m per :data:`PUSH_SCALE` N, its tip at the point where the
        force acts) at every /tf time of its window and at its first step; removed at its
        end."""
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        t = block["t"]
        eps = 0.25 * self.period
        ticks = _ticks(t, self.every, self.period)
        out = []
        for i, (t0, t1, force, lateral, height) in enumerate(self.pushes):
            inside = (t >= t0 - eps) & (t < t1 - eps)
            rows = inside & ticks
            if inside.any() and not self._pushing[i]:
                rows[np.argmax(inside)] = self._pushing[i] = True
            at = np.flatnonzero(rows)
            size = float(np.linalg.norm(force))
            if len(at) and size > 0:
                q = chassis_xyzw(block, at)
                axle = np.column_stack([block[k][at] for k in ("pos_x", "pos_y", "pos_z")])
                tip = axle + _rotate(q, np.array([0.0, lateral, height]))
                tail = tip - force / PUSH_SCALE
                turn = _turn_x_to(force / size)
                for k, start in zip(at.tolist(), tail.tolist(), strict=True):
                    ns = round(float(t[k]) * NS)
                    update = SceneUpdate()
                    entity = update.entities.add(id=f"push_{i}", frame_id="world")
                    entity.timestamp.seconds, entity.timestamp.nanos = divmod(ns, NS)
                    arrow = entity.arrows.add()
                    set_pose(arrow.pose, start, turn)
                    length = size / PUSH_SCALE
                    arrow.shaft_length, arrow.head_length = 0.8 * length, 0.2 * length
                    arrow.shaft_diameter, arrow.head_diameter = 0.02, 0.05
                    set_color(arrow.color, (0.9, 0.16, 0.16, 1.0))
                    out.append((ns, update.SerializeToString()))
            if self._pushing[i] and not self._pushed[i] and (t >= t1 - eps).any():
                self._pushed[i] = True
                ns = round(t1 * NS)
                update = SceneUpdate()
                gone = update.deletions.add(id=f"push_{i}")
                gone.timestamp.seconds, gone.timestamp.nanos = divmod(ns, NS)
                out.append((ns, update.SerializeToString()))
        return out

    def _drop(self, block: dict[str, np.ndarray]) -> list[tuple[int, bytes]]:
        """The payload where it lands, from the control step of its drop on."""
        t = block["t"]
        after = t >= self.drop_time - 0.25 * self.period
        if self._dropped or self.payload is None or not after.any():
            return []
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

        self._dropped = True
        k = int(np.argmax(after))
        ns = round(float(t[k]) * NS)
        px, py, _ = self.payload.pos
        yaw = float(block["yaw"][k])
        dx, dy = px - float(block["pos_x"][k]), py - float(block["pos_y"][k])
        x = math.cos(yaw) * dx + math.sin(yaw) * dy  # in the chassis' heading
        y = -math.sin(yaw) * dx + math.cos(yaw) * dy
        half_x, half_y, top = self.platform
        update = SceneUpdate()
        if abs(x) <= half_x and abs(y) <= half_y:
            entity = update.entities.add(id="payload", frame_id="chassis", frame_locked=True)
            centre: tuple[float, float, float] = (x, y, top + self.payload.size[2])
        else:
            entity = update.entities.add(id="payload", frame_id="world")
            centre = (px, py, self.floor)
        entity.timestamp.seconds, entity.timestamp.nanos = divmod(ns, NS)
        box = Part("payload", "payload", "box", centre, NO_TURN, self.payload.size,
                   self.payload.rgba)  # fmt: skip
        add_shape(entity, box)
        return [(ns, update.SerializeToString())]


def chassis_xyzw(block: dict[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
    """The chassis' orientation at ``rows`` of a 3D block, xyzw (n, 4)."""
    from segway_mj.logs.draw import chassis_quaternion

    return chassis_quaternion(block["yaw"][rows], block["theta"][rows], block["roll"][rows])


def _rotate(xyzw: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``v`` (3,) turned by each quaternion of ``xyzw`` (n, 4): (n, 3)."""
    q, w = xyzw[:, :3], xyzw[:, 3:]
    u = np.cross(q, np.broadcast_to(v, q.shape))
    return v + 2 * w * u + 2 * np.cross(q, u)


def _turn_x_to(u: np.ndarray) -> tuple[float, float, float, float]:
    """The shortest turn (wxyz) taking +x to the unit vector ``u``: a Foxglove arrow points
    along its pose's +x."""
    w, x, y, z = 1.0 + u[0], 0.0, -u[2], u[1]
    if w < 1e-9:  # u = -x: half a turn about z
        return (0.0, 0.0, 0.0, 1.0)
    n = math.sqrt(w * w + y * y + z * z)
    return (w / n, x, y / n, z / n)
