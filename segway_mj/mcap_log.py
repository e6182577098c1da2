"""The MCAP log of a run: topic ``/segway/state``, protobuf with its schema embedded."""

from __future__ import annotations

import errno
import json
import math
import mmap
import multiprocessing as mp
import os
import signal
import socket
import struct
import threading
import warnings
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from mcap.writer import CompressionType, Writer

from segway_mj.errors import LogError
from segway_mj.native import workspace
from segway_mj.outputs import atomic_output, check_output, not_a_file
from segway_mj.plant import Part
from segway_mj.scenario import Scenario
from segway_mj.signals import STOP_SIGNALS, held
from segway_mj.sim import STATE_FIELDS, STATE_UNITS, Event
from segway_mj.versions import versions

if TYPE_CHECKING:
    from segway_mj.logs.draw import Drawing

STATE_TOPIC = "/segway/state"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"
TF_RATE = 50.0  # Hz, at most: /tf thins the control steps to this (a 3D panel needs no more)
STATE_TYPE = "segway_mj.State"
SIGNALS_TOPIC = "/segway/signals"  # the pipeline's logged signals (sensing, estimate, motor)
SIGNALS_TYPE = "segway_mj.Signals"
NS = 1_000_000_000
RING_BYTES = 2 << 20  # memory shared with the writer process: a dozen planar blocks


@cache
def state_descriptor_set() -> bytes:
    """The serialized ``FileDescriptorSet`` of ``segway_mj.State``: one double per field."""
    return descriptor_set(STATE_TYPE, STATE_FIELDS)


@cache
def descriptor_set(type_name: str, fields: tuple[str, ...]) -> bytes:
    """The serialized ``FileDescriptorSet`` of a message ``type_name`` (``segway_mj.X``) of
    one double per field: ``segway_mj.State``, or a run's ``segway_mj.Signals``."""
    from google.protobuf import descriptor_pb2

    name = type_name.rpartition(".")[2]
    fdp = descriptor_pb2.FileDescriptorProto(
        name=f"segway_mj/{name.lower()}.proto", package="segway_mj", syntax="proto3"
    )
    msg = fdp.message_type.add(name=name)
    for number, name in enumerate(fields, 1):
        msg.field.add(
            name=name,
            number=number,
            type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
            label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL,
        )
    return descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()


@cache
def _foxglove_schemas() -> tuple[tuple[str, str, bytes], ...]:
    """(topic, schema name, serialized ``FileDescriptorSet``) of ``/tf`` and ``/scene``:
    built once per process, before a writer process is forked, so that it starts at once."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from mcap_protobuf.schema import build_file_descriptor_set

    return tuple(
        (topic, cls.DESCRIPTOR.full_name, build_file_descriptor_set(cls).SerializeToString())
        for topic, cls in ((TF_TOPIC, FrameTransform), (SCENE_TOPIC, SceneUpdate))
    )


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        if not value:
            out.append(byte)
            return bytes(out)
        out.append(byte | 0x80)


@cache
def _row_dtype(fields: tuple[str, ...] = STATE_FIELDS) -> np.dtype:
    # Protobuf wire format of a message of doubles: per field, its tag (field number << 3 | 1,
    # wire type I64) as a varint, then 8 little-endian bytes. Every field is written, NaN and
    # 0.0 included, so a row is a fixed-size record and a whole block encodes in one numpy
    # copy; tests/test_mcap.py checks it against protobuf's own parser.
    parts: list[tuple[str, Any, Any]] = []
    for number, name in enumerate(fields, 1):
        tag = _varint(number << 3 | 1)
        parts.append((f"tag_{name}", np.uint8, (len(tag),)))
        parts.append((name, "<f8", ()))
    return np.dtype([(n, t, s) if s else (n, t) for n, t, s in parts])


@cache
def _tags(fields: tuple[str, ...] = STATE_FIELDS) -> dict[str, np.ndarray]:
    return {
        name: np.frombuffer(_varint(number << 3 | 1), np.uint8)
        for number, name in enumerate(fields, 1)
    }


def encode_rows(
    block: dict[str, np.ndarray], fields: tuple[str, ...] = STATE_FIELDS
) -> list[bytes]:
    """Serialize each row of a block as a ``segway_mj.State`` protobuf message (of the
    message of ``fields``: see :func:`descriptor_set`)."""
    n = len(block["t"])
    rows = np.empty(n, dtype=_row_dtype(fields))
    for name, tag in _tags(fields).items():
        rows[f"tag_{name}"] = tag
        rows[name] = block[name]
    raw = rows.tobytes()
    size = rows.dtype.itemsize
    return [raw[i : i + size] for i in range(0, n * size, size)]


def _json(value: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, float) and math.isinf(o):
            return None
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        if isinstance(o, tuple):
            return list(o)
        return str(o)

    return json.dumps(value, default=default, sort_keys=True, allow_nan=False)


def scene_update(parts: Sequence[Part]) -> bytes:
    """One ``foxglove.SceneUpdate``: the body's and the wheel's shapes, locked to their frames."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    update = SceneUpdate()
    for body in ("chassis", "wheel"):
        entity = update.entities.add(id=body, frame_id=body, frame_locked=True)
        for part in (p for p in parts if p.body == body):
            _add_shape(entity, part)
    return update.SerializeToString()


def _set_pose(pose: Any, pos: Sequence[float], wxyz: Sequence[float]) -> None:
    pose.position.x, pose.position.y, pose.position.z = pos
    w, x, y, z = wxyz
    q = pose.orientation
    q.x, q.y, q.z, q.w = x, y, z, w


def _set_color(color: Any, rgba: Sequence[float]) -> None:
    color.r, color.g, color.b, color.a = rgba


def _add_shape(entity: Any, part: Part) -> None:
    """``part`` (MuJoCo's sizes: half extents, radius and half length) as Foxglove
    primitives (full sizes); a capsule is a cylinder with a sphere at each end."""
    if part.kind == "box":
        shape = entity.cubes.add()
        _set_pose(shape.pose, part.pos, part.quat)
        shape.size.x, shape.size.y, shape.size.z = (2 * s for s in part.size)
    elif part.kind == "sphere":
        shape = entity.spheres.add()
        _set_pose(shape.pose, part.pos, part.quat)
        shape.size.x = shape.size.y = shape.size.z = 2 * part.size[0]
    else:  # Foxglove's cylinder: diameter in x and y, height in z
        shape = entity.cylinders.add()
        _set_pose(shape.pose, part.pos, part.quat)
        shape.size.x = shape.size.y = 2 * part.size[0]
        shape.size.z = 2 * part.size[1]
        shape.bottom_scale = shape.top_scale = 1.0
    _set_color(shape.color, part.rgba)
    if part.kind == "capsule":
        w, x, y, z = part.quat
        axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        for end in (-1.0, 1.0):
            cap = entity.spheres.add()
            centre = np.asarray(part.pos) + end * part.size[1] * axis
            _set_pose(cap.pose, centre.tolist(), part.quat)
            cap.size.x = cap.size.y = cap.size.z = 2 * part.size[0]
            _set_color(cap.color, part.rgba)


_FLOOR = Part("floor", "world", "box", (0.0, 0.0, -0.005), (1.0, 0.0, 0.0, 0.0),
              (50.0, 50.0, 0.005), (0.35, 0.4, 0.45, 1.0))  # fmt: skip
_NO_TURN = (1.0, 0.0, 0.0, 0.0)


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
            _add_shape(entity, part)
    _add_shape(update.entities.add(id="floor", frame_id="world"), _FLOOR)
    ground = drawing.terrain
    for name, centre, half, quat, rgba in ground.boxes:
        box = Part(name, "world", "box", centre, quat, half, rgba)  # type: ignore[arg-type]
        _add_shape(update.entities.add(id=f"terrain/{name}", frame_id="world"), box)
    if len(ground.triangles):
        mesh = update.entities.add(id="terrain/bumps", frame_id="world").triangles.add()
        _set_pose(mesh.pose, (0.0, 0.0, 0.0), _NO_TURN)
        mesh.MergeFromString(_points_field(ground.vertices) + _indices_field(ground.triangles))
        _set_color(mesh.color, (0.45, 0.4, 0.3, 1.0))
    if held and drawing.payload is not None:
        _add_shape(update.entities.add(id="payload", frame_id="world"), drawing.payload)
    return update.SerializeToString()


@cache
def _point_dtype() -> np.dtype:
    # A ``repeated foxglove.Point3 points = 2`` element on the wire: the field's tag and
    # length (27), then x, y, z as tag + 8 little-endian bytes each (see _row_dtype).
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
    return _varint(5 << 3 | 2) + _varint(len(packed)) + packed


class _PlanarFrames:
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


class _WorldFrames:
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
                    _set_pose(arrow.pose, start, turn)
                    length = size / PUSH_SCALE
                    arrow.shaft_length, arrow.head_length = 0.8 * length, 0.2 * length
                    arrow.shaft_diameter, arrow.head_diameter = 0.02, 0.05
                    _set_color(arrow.color, (0.9, 0.16, 0.16, 1.0))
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
        box = Part("payload", "payload", "box", centre, _NO_TURN, self.payload.size,
                   self.payload.rgba)  # fmt: skip
        _add_shape(entity, box)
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


class _Stream:
    """The log's open file as Foxglove's writer writes it, keeping the first ``OSError``: the
    writer itself reports only that a write failed, not why (a full disk, say)."""

    def __init__(self, f: IO[bytes]) -> None:
        self.file = f
        self.error: OSError | None = None

    def write(self, data: bytes | bytearray) -> int:
        try:
            return self.file.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def seek(self, offset: int, whence: int = 0) -> int:
        return self.file.seek(offset, whence)

    def flush(self) -> None:
        try:
            self.file.flush()
        except OSError as exc:
            self.error = self.error or exc
            raise


class _LogFile:
    """The MCAP file itself: schemas, channels and header metadata up front, blocks, a finish.

    Written by Foxglove's SDK (its MCAP writer is Rust: about 1.5 µs a message here, against
    9 µs for the ``mcap`` package's pure-Python one), in place, a chunk per block, so that
    whatever kills the writers leaves every flushed chunk under the log's own name for
    ``recover``.
    """

    def __init__(
        self,
        stream: IO[bytes],
        path: Path,
        header: dict[str, dict[str, str]],
        scene: bytes,
        frames: _PlanarFrames | _WorldFrames,
        signals: dict[str, str],
    ) -> None:
        import foxglove
        from foxglove.mcap import MCAPCompression, MCAPWriteOptions

        _quiet_foxglove()
        self._stream, self.path = _Stream(stream), path
        self._frames = frames
        # A context of its own: this file's channels reach no other sink, nor another log's.
        # Kept: the SDK closes a context's channels when the context is collected.
        self._context = context = foxglove.Context()
        options = MCAPWriteOptions(
            # LZ4: about a fifth more bytes than zstd for a fraction of its time (measured in
            # tools/bench.py: zstd alone would cost the writer as much as the simulation).
            compression=MCAPCompression.Lz4,
            profile="",
            compression_threads=0,  # the simulation has the other core
        )
        self._writer: Any = foxglove.open_mcap(
            self._stream, context=context, writer_options=options
        )

        def channel(topic: str, name: str, schema: bytes, **metadata: str) -> Any:
            return foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=name, encoding="protobuf", data=schema),
                message_encoding="protobuf",
                context=context,
                metadata=metadata,
            )

        self._tf, self._scene = (
            channel(topic, name, schema) for topic, name, schema in _foxglove_schemas()
        )
        self._scene.log(scene, log_time=0)
        self._state = channel(
            STATE_TOPIC,
            STATE_TYPE,
            state_descriptor_set(),
            units=json.dumps(STATE_UNITS, ensure_ascii=False),
        )
        self._signals = tuple(signals)
        self._signals_channel: Any = None
        if signals:
            self._signals_channel = channel(
                SIGNALS_TOPIC,
                SIGNALS_TYPE,
                descriptor_set(SIGNALS_TYPE, self._signals),
                units=json.dumps(signals, ensure_ascii=False),
            )
        for name, record in header.items():
            self._writer.write_metadata(name, record)
        self._flush()

    def _flush(self) -> None:
        try:
            self._writer.flush()
        except RuntimeError:  # the writer's own error says only that a write failed
            if self._stream.error is not None:
                raise self._stream.error from None
            raise

    def write(self, block: dict[str, np.ndarray]) -> None:
        state, tf = _log_call(self._state), _log_call(self._tf)
        times = np.round(block["t"] * NS).astype(np.int64).tolist()
        for t, data in zip(times, encode_rows(block), strict=True):
            state(data, t)
        if self._signals:
            signal = _log_call(self._signals_channel)
            for t, data in zip(times, encode_rows(block, self._signals), strict=True):
                signal(data, t)
        for t, frames in self._frames.transforms(block):
            for data in frames:
                tf(data, t)
        for t, data in self._frames.scenes(block):
            self._scene.log(data, log_time=t)
        self._flush()  # a chunk per block: a killed writer loses one block at most

    def sync(self) -> None:
        """Put what is written on disk (the writer process does it while it waits for the
        next block, so that the finish has little left to sync)."""
        os.fsync(self._stream.file.fileno())

    def finish(self, run: dict[str, str]) -> None:
        """Write the run record and the summary, then put the file under its name."""
        try:
            self._writer.write_metadata("run", run)
            try:
                self._writer.close()
            except RuntimeError:
                if self._stream.error is not None:
                    raise self._stream.error from None
                raise
            f = self._stream.file
            f.flush()
            os.fsync(f.fileno())
            f.close()
        except BaseException:
            self.abandon()
            raise

    def abandon(self) -> None:
        """A log that cannot be finished (a full disk) is removed: no half-written file stays."""
        try:
            self._writer.close()  # else it would try again when collected
        except Exception:
            pass
        try:
            self._stream.file.close()
        except OSError:
            pass
        try:
            if not_a_file(self.path) is None:
                self.path.unlink(missing_ok=True)
        except OSError:
            pass


def _log_call(channel: Any) -> Any:
    """``channel``'s log call, ``(message bytes, log time ns)``: its ``base`` channel's own
    where the SDK has one (the typed ``Channel.base``), for the wrapper's ``log`` checks each
    message's type and encoding first: half of the writer's 2 µs a message, ours bytes all."""
    log = getattr(getattr(channel, "base", None), "log", None)
    if log is not None:
        return log

    def wrapped(data: bytes, log_time: int) -> None:
        channel.log(data, log_time=log_time)

    return wrapped


def _quiet_foxglove() -> None:
    """Foxglove's SDK also reports a failed write through ``logging`` (Python's last-resort
    handler would print it): the log's error line says it once, with the reason."""
    import logging

    sdk = logging.getLogger("foxglove")
    if not sdk.handlers:
        sdk.addHandler(logging.NullHandler())
    sdk.propagate = False


def _serve(conn: Any, parent_end: Any, ring: mmap.mmap) -> None:
    """A writer process: one log after another, each as :meth:`McapSink.open` hands it over;
    it ends when the simulation process closes its end (exits, or retires it when idle)."""
    parent_end.close()  # else this process keeps the socket open, never sees the parent go
    # Ctrl-C, `timeout`, `kill -TERM -PGID` and a closed terminal reach the whole process
    # group; the parent decides when a log ends, and a parent that is gone closes the socket.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    while True:
        try:
            message = conn.recv()
            fd = _recv_fd(conn)
        except (EOFError, OSError):
            return
        if not _serve_log(conn, ring, os.fdopen(fd, "wb"), *message[1:]):
            return


def _serve_log(
    conn: Any, ring: mmap.mmap, stream: IO[bytes], path: Path, file_args: tuple[Any, ...]
) -> bool:
    """Write one log: ``conn`` brings ``("fields", names)``, then blocks, ``("ring", offset,
    rows, end)`` for one in ``ring`` (see :meth:`McapSink.write`; ``end`` goes back once it
    is written, freeing its place) or ``("write", block)`` for one sent whole; then
    ``("close", run)``, answered with the finish's error (empty if none). False if the
    simulation process is gone (the log is then finished as ``aborted``)."""
    error = ""
    try:
        stream.truncate(0)  # here, not in the simulation process: freeing the old file's blocks
        log: _LogFile | None = _LogFile(stream, path, *file_args)
    except Exception as exc:
        log, error = None, _reason(exc)
        stream.close()
        path.unlink(missing_ok=True)
    names: tuple[str, ...] = ()
    while True:
        try:
            message = conn.recv()
        except (EOFError, ConnectionResetError):  # the simulation process is gone: keep what
            # it sent (reset, not EOF, when it died with replies of ours unread)
            message = ("close", {"status": "aborted", "events": "[]"}, False)
        if message[0] == "fields":
            names = message[1]
        elif message[0] in ("ring", "write"):
            if log is not None and not error:
                try:
                    log.write(_ring_block(ring, names, *message[1:3]) if message[0] == "ring"
                              else message[1])  # fmt: skip
                    if not conn.poll():  # caught up with the simulation: time to spare
                        log.sync()
                except Exception as exc:
                    error = _reason(exc)
                    log.abandon()  # a log with a hole in it is not finished under its name
            if message[0] == "ring":
                try:
                    conn.send(message[3])  # its place in the ring is free again
                except OSError:  # the simulation process is gone
                    pass
        elif message[0] == "close":
            if log is not None and not error:
                try:
                    log.finish(message[1])
                except Exception as exc:
                    error = _reason(exc)
            try:
                conn.send(error)
            except OSError:
                return False
            return len(message) < 3


def _ring_block(
    ring: mmap.mmap, names: tuple[str, ...], offset: int, rows: int
) -> dict[str, np.ndarray]:
    """The block at ``offset`` in ``ring``: a (columns, rows) array of doubles, as columns."""
    data = np.frombuffer(ring, np.float64, len(names) * rows, offset).reshape(len(names), rows)
    return dict(zip(names, data, strict=True))


def _send_fd(conn: Any, fd: int) -> None:
    sock = socket.socket(fileno=conn.fileno())  # the connection's own socket, borrowed
    try:
        socket.send_fds(sock, [b"f"], [fd])
    finally:
        sock.detach()


def _recv_fd(conn: Any) -> int:
    sock = socket.socket(fileno=conn.fileno())
    try:
        _, fds, _, _ = socket.recv_fds(sock, 1, 1)
    finally:
        sock.detach()
    if not fds:
        raise EOFError
    return fds[0]


def _reason(exc: BaseException) -> str:
    return (exc.strerror if isinstance(exc, OSError) else None) or str(exc)


IDLE_WRITER_S = 10.0  # a writer process kept this long after a log, for the next one


class _Writer:
    """A writer process of this process and its end of their socket (messages, each log
    file's descriptor, replies), with the memory they share for blocks.

    Kept between logs (see :func:`_take_writer`): forking a large process costs milliseconds,
    and while the child lives every page the parent writes is copied first; a logged run
    paid both every time. It is retired after :data:`IDLE_WRITER_S` without a log.
    """

    def __init__(self) -> None:
        import foxglove.mcap  # noqa: F401  # loaded before the fork: the writer starts at once

        _foxglove_schemas()
        conn, child = mp.Pipe()
        # Shared with the writer process and touched once here, so that handing a block over
        # is one copy into memory already mapped: no pickling, no copy through the socket.
        populate = getattr(mmap, "MAP_POPULATE", 0)
        self.ring = mmap.mmap(-1, RING_BYTES, flags=mmap.MAP_SHARED | populate)
        # Signals stay blocked across the fork, so none reaches the child before it ignores
        # them (a handler inherited from the parent would end the writer).
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        try:
            with warnings.catch_warnings():
                # Python warns that fork() in a threaded process may deadlock the child on a
                # lock another thread held. The writer child takes none: it copies numpy
                # arrays, compresses and writes a file.
                warnings.filterwarnings(
                    "ignore", "This process .* is multi-threaded", DeprecationWarning
                )
                # A bare fork, not multiprocessing.Process: at exit multiprocessing would
                # terminate the writer, which must outlive a dying parent to finish the file.
                pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    _serve(child, conn, self.ring)
                    code = 0
                finally:
                    os._exit(code)
        finally:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        child.close()
        self.pid, self.conn = pid, conn
        self.gone = threading.Event()
        # Its exit status is collected as soon as it exits: no zombie, and nobody waits.
        threading.Thread(target=self._reap, name="mcap-writer-reaper", daemon=True).start()

    def _reap(self) -> None:
        try:
            os.waitpid(self.pid, 0)
        except ChildProcessError:  # collected already (a wait for any child elsewhere)
            pass
        self.gone.set()

    def retire(self) -> None:
        """Close this end: the writer process sees it and exits."""
        self.conn.close()


_pool_lock = threading.Lock()
_idle: list[tuple[_Writer, threading.Timer]] = []  # this process's writers between logs


def _take_writer() -> _Writer:
    """An idle writer process of this process, or a new one."""
    with _pool_lock:
        while _idle:
            writer, timer = _idle.pop()
            timer.cancel()
            if not writer.gone.is_set():
                return writer
            writer.retire()
    return _Writer()


def _keep_writer(writer: _Writer) -> None:
    timer = threading.Timer(IDLE_WRITER_S, _retire_idle, (writer,))
    timer.daemon = True
    with _pool_lock:
        _idle.append((writer, timer))
    timer.start()


def _retire_idle(writer: _Writer) -> None:
    with _pool_lock:
        kept = [w for w, _ in _idle]
        if writer not in kept:
            return  # taken for a log meanwhile
        del _idle[kept.index(writer)]
    writer.retire()


def _forget_writers() -> None:
    """In a forked child (a writer process included): the parent's idle writers are not its
    own, and a copy of their socket would keep them from seeing the parent go."""
    global _pool_lock
    _pool_lock = threading.Lock()
    for writer, _ in _idle:
        writer.conn.close()
    _idle.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_writers)


class McapSink:
    """Logs every control step of a run to ``path``; the file is finished in ``close``.

    With ``background=True`` (the default where ``fork`` exists) a writer process encodes
    and writes the log on another core while the simulation runs, so logging costs the
    simulation little more than copying one block per simulated second. It finishes the
    file even if the simulating process is killed (status ``aborted``). The writer process
    is kept for the next log for a few seconds (:data:`IDLE_WRITER_S`), and ends with this
    process. With ``background=False`` the same writer runs in this process.
    """

    def __init__(self, path: str | Path, *, background: bool = True) -> None:
        self.path = Path(path)
        self.background = background and hasattr(os, "fork")
        self._log: _LogFile | None = None
        self._writer: _Writer | None = None
        self._names: tuple[str, ...] = ()  # the columns of a block the writer expects
        self._head = self._freed = 0  # bytes put into the ring so far, and freed by the writer
        self._timestep = 0.0

    def open(self, scenario: Scenario, metadata: dict[str, str]) -> None:
        header = {
            "scenario": {"name": scenario.name, "source": scenario.source, "text": scenario.text},
            "parameters": {"resolved": _json(scenario.resolved()), **metadata},
            "versions": versions(),
        }
        from segway_mj.plant import parts_of

        self._timestep = scenario.timestep
        # Frame transforms at up to TF_RATE: plenty for a 3D panel, cheap to write.
        tf_every = max(1, round(1.0 / (TF_RATE * scenario.control_period)))
        # Geometry for Foxglove's 3D panel, as compiled for this scenario's plant.
        frames: _PlanarFrames | _WorldFrames
        if scenario.world.is3d:
            from segway_mj.logs.draw import drawing

            shapes = drawing(scenario)
            payload = scenario.world.options.payload
            scene = scene_update3d(shapes, held=payload is not None and payload.drop_time > 0)
            frames = _WorldFrames(shapes, scenario, tf_every, scenario.control_period)
        else:
            scene = scene_update(parts_of(scenario.plant))
            frames = _PlanarFrames(scenario.plant.r, tf_every, scenario.control_period)
        signals = workspace.pipeline_for(scenario).signals
        file_args = (header, scene, frames, signals)
        # Checked and opened here, so a path that cannot be written fails before the run.
        check_output(self.path, "mcap")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # Not truncated here when a writer process takes it: it truncates it itself.
            flags = os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC
            fd = os.open(self.path, flags | (0 if self.background else os.O_TRUNC), 0o666)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        if not self.background:
            stream = os.fdopen(fd, "wb")
            try:
                self._log = _LogFile(stream, self.path, *file_args)
            except BaseException:
                stream.close()
                self.path.unlink(missing_ok=True)
                raise
            return
        try:
            with held():  # cut between the message and the descriptor, the writer would wait
                self._writer = self._hand_over(fd, file_args)
        finally:
            os.close(fd)  # the writer process holds its own copy
        self._names, self._head, self._freed = (), 0, 0

    def _hand_over(self, fd: int, file_args: tuple[Any, ...]) -> _Writer:
        """A writer process that has the log file (a kept one, or a new one if it is gone)."""
        for attempt in range(2):
            writer = _take_writer()
            try:
                writer.conn.send(("open", self.path, file_args))
                _send_fd(writer.conn, fd)
                return writer
            except OSError:
                writer.retire()
                if attempt:
                    raise
        raise AssertionError("unreachable")

    def write(self, block: dict[str, np.ndarray]) -> None:
        with held():  # a Ctrl-C inside would cut the message (or the chunk) in half
            if self._log is not None:
                self._log.write(block)
            elif self._writer is not None:
                self._send(self._writer, block)

    def _send(self, writer: _Writer, block: dict[str, np.ndarray]) -> None:
        """Hand ``block`` to the writer process: copied as one (columns, rows) array of doubles
        into the ring, with a note of where; pickling the columns through a pipe took ten
        times as long. A block that is not columns of doubles, or too big, goes pickled."""
        cols = list(block.values())
        n = len(cols[0]) if cols else 0
        offset = -1
        if n and all(c.dtype == np.float64 and c.shape == (n,) for c in cols):
            offset = self._place(writer, len(cols) * n * 8)
        if offset < 0:
            writer.conn.send(("write", block))
            return
        names = tuple(block)
        if names != self._names:
            writer.conn.send(("fields", names))
            self._names = names
        out = np.frombuffer(writer.ring, np.float64, len(cols) * n, offset)
        np.stack(cols, out=out.reshape(len(cols), n))
        writer.conn.send(("ring", offset, n, self._head))

    def _place(self, writer: _Writer, nbytes: int) -> int:
        """The ring's offset for a block of ``nbytes`` (-1 if it does not fit), once the writer
        has freed it: it waits only when the writer is a ring's length behind."""
        size = RING_BYTES
        if nbytes > size // 2:
            return -1
        start = self._head
        if start % size + nbytes > size:  # no room before the end: the ring's start
            start += size - start % size
        while start + nbytes - self._freed > size:
            try:
                freed = writer.conn.recv()  # the end of the oldest block the writer wrote
            except EOFError:
                gone = "the log's writer process is gone"
                raise OSError(errno.EPIPE, gone, str(self.path)) from None
            if isinstance(freed, int):
                self._freed = freed
        self._head = start + nbytes
        return start % size

    def close(self, status: str, events: Sequence[Event]) -> None:
        dt = self._timestep
        run = {
            "status": status,
            # Event times on the physics-step grid, not with the float noise of k * dt.
            "events": _json(
                [{"t": _on_grid(e.t, dt), "kind": e.kind, "detail": e.detail} for e in events]
            ),
        }
        error = ""
        with held():  # the log is being finished: a stop signal waits until it is
            if self._log is not None:
                log, self._log = self._log, None
                log.finish(run)
            elif self._writer is not None:
                writer, self._writer = self._writer, None
                kept = False
                try:
                    writer.conn.send(("close", run))
                    error = writer.conn.recv()  # sent once the file is finished and synced
                    while isinstance(error, int):  # a block written: its place is free
                        error = writer.conn.recv()
                    kept = True
                finally:
                    if kept:
                        _keep_writer(writer)
                    else:
                        writer.retire()
        if error:
            raise OSError(None, error, str(self.path))


def _on_grid(t: float, dt: float) -> float:
    """``t`` rounded to the nearest multiple of the physics step ``dt`` (kept as is if 0)."""
    if not dt or not math.isfinite(t):
        return t
    digits = max(0, -math.floor(math.log10(dt))) + 3
    return round(round(t / dt) * dt, digits)


def decode_rows(
    payloads: Sequence[bytes], fields: tuple[str, ...] = STATE_FIELDS, type_name: str = STATE_TYPE
) -> dict[str, np.ndarray]:
    """Columns of ``segway_mj.State`` messages (or of ``type_name`` of ``fields``): by numpy
    where they have this writer's fixed layout (always, for files this package wrote), by
    protobuf's parser otherwise."""
    dtype = _row_dtype(fields)
    size = dtype.itemsize
    if payloads and all(len(p) == size for p in payloads):
        rows = np.frombuffer(b"".join(payloads), dtype=dtype)
        if all(np.all(rows[f"tag_{name}"] == tag) for name, tag in _tags(fields).items()):
            return {name: rows[name].astype(float) for name in fields}
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(descriptor_set(type_name, fields)).file:
        pool.Add(fd)
    State = message_factory.GetMessageClass(pool.FindMessageTypeByName(type_name))
    values = [State.FromString(p) for p in payloads]
    return {name: np.array([getattr(m, name) for m in values], dtype=float) for name in fields}


def read_log(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, dict[str, str]]]:
    """Read ``/segway/state`` back as columns, plus the file's metadata records.

    The file must be finished (have a summary); run :func:`recover` on one that is not.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with _open_input(path) as f:
        try:
            reader = make_reader(f)
            payloads = [m.data for _, _, m in reader.iter_messages(topics=[STATE_TOPIC])]
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except (McapError, EOFError, ValueError, struct.error) as exc:
            raise LogError(
                f"{path}: not a finished MCAP file ({exc}); try segway-mj recover"
            ) from None
    return decode_rows(payloads), meta


def read_signals(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Read ``/segway/signals`` back as columns, plus their units ({} if the run had none)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with _open_input(path) as f:
        try:
            reader = make_reader(f)
            payloads = [m.data for _, _, m in reader.iter_messages(topics=[SIGNALS_TOPIC])]
            summary = reader.get_summary()
            channels = summary.channels.values() if summary is not None else ()
            channel = next((c for c in channels if c.topic == SIGNALS_TOPIC), None)
        except (McapError, EOFError, ValueError, struct.error) as exc:
            raise LogError(
                f"{path}: not a finished MCAP file ({exc}); try segway-mj recover"
            ) from None
    if channel is None:
        return {}, {}
    units = json.loads(channel.metadata["units"])
    return decode_rows(payloads, tuple(units), SIGNALS_TYPE), units


def _open_input(path: str | Path) -> IO[bytes]:
    """``path`` opened for reading if it is a regular file, else a :class:`LogError`.

    Opened without blocking first: a FIFO with no writer would otherwise wait forever.
    """
    import stat

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a directory" if stat.S_ISDIR(mode) else "a device, FIFO or socket"
        raise LogError(f"{path}: not a regular file ({kind}): a log is an MCAP file")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def recover(src: str | Path, dst: str | Path) -> dict[str, int]:
    """Copy every complete record of a possibly truncated MCAP file into a finished one.

    A writer that was killed leaves its header, metadata and every chunk it flushed; the
    chunk in progress and the summary are missing. This keeps schemas, channels, messages,
    metadata and attachments up to the first unreadable record, adds a ``recovered``
    metadata record, and returns the number of messages kept per topic.
    """
    from mcap.exceptions import McapError
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise LogError(f"{dst}: the output must be another file than the input")
    kept: dict[str, int] = {}
    meta: list[Metadata] = []
    complete = True
    started = False
    f = _open_input(src)
    # Only a finished file ever appears under the output name; a failure leaves nothing.
    with f, atomic_output(dst) as tmp, tmp.open("wb") as out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"segway-mj {versions()['segway-mj']} recover")
        schemas: dict[int, int] = {0: 0}
        channels: dict[int, tuple[int, str]] = {}
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                started = started or isinstance(record, Header)
                if isinstance(record, Schema):
                    schemas[record.id] = writer.register_schema(
                        record.name, record.encoding, record.data
                    )
                elif isinstance(record, Channel):
                    channels[record.id] = (
                        writer.register_channel(
                            record.topic,
                            record.message_encoding,
                            schemas[record.schema_id],
                            record.metadata,
                        ),
                        record.topic,
                    )
                elif isinstance(record, Message) and record.channel_id in channels:
                    cid, topic = channels[record.channel_id]
                    writer.add_message(
                        cid, record.log_time, record.data, record.publish_time, record.sequence
                    )
                    kept[topic] = kept.get(topic, 0) + 1
                elif isinstance(record, Metadata):
                    meta.append(record)
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time,
                        record.log_time,
                        record.name,
                        record.media_type,
                        record.data,
                    )
        except (McapError, EOFError, ValueError, struct.error):
            complete = False  # the truncated tail: everything before it is kept
        if not started:
            raise LogError(f"{src}: not an MCAP file (no MCAP header)")
        for m in meta:
            writer.add_metadata(m.name, m.metadata)
        writer.add_metadata(
            "recovered",
            {
                "source": str(src),
                "complete": str(complete).lower(),
                "messages": _json(kept),
            },
        )
        writer.finish()
    return kept
