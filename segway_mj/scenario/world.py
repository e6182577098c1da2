"""The 3D model's world (``plant.model`` and the ``[world]`` tables): the ground, the
scripted rider and payload, pushes and the heading controller, as plain frozen records (SI
units, rad) validated on build, and their readers."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

from segway_mj.dynamics import PlantParams
from segway_mj.errors import ParameterError
from segway_mj.scenario.geometry import (
    MJ_MINVAL,
    PLATFORM_TOP,
    body_split,
    box_distance,
    segway_shapes,
)
from segway_mj.scenario.heading import Heading, _parse_heading
from segway_mj.scenario.reader import (
    _DEG,
    ScenarioError,
    _finite,
    _non_negative,
    _positive,
    _Reader,
    _window,
    _world_table,
    _world_tables,
)

MAX_SLOPE = math.radians(45.0)  # steeper, no tyre holds a Segway: a typo, not a study


@dataclass(frozen=True)
class Patch:
    """A sheet of other friction (ice, wet paint) lying on the floor.

    It covers ``x_min <= x <= x_max`` and ``y_min <= y <= y_max`` (m; the y range defaults
    to the whole width, a narrow one puts a single wheel on it) and is ``thickness`` m thick:
    a wheel on the sheet touches only the sheet, whose Coulomb coefficient is ``friction``.
    """

    x_min: float
    x_max: float
    friction: float
    y_min: float = -50.0
    y_max: float = 50.0
    thickness: float = 0.001

    def __post_init__(self) -> None:
        for key in ("x_min", "x_max", "y_min", "y_max"):
            _finite(f"patch.{key}", getattr(self, key))
        if not self.x_max > self.x_min:
            raise ParameterError("patch.x_max", f"must be > x_min = {self.x_min!r}")
        if not self.y_max > self.y_min:
            raise ParameterError("patch.y_max", f"must be > y_min = {self.y_min!r}")
        _positive("patch.friction", self.friction)
        _positive("patch.thickness", self.thickness)
        if self.thickness > 0.05:
            raise ParameterError("patch.thickness", "must be <= 0.05 m (a sheet, not a step)")


@dataclass(frozen=True)
class Slope:
    """The ground rises at ``angle`` rad from ``x_start`` on: z = max(0, tan(angle)·(x − x_start)).

    A negative angle gives ground that falls toward ``x_start`` from behind (a Segway placed
    at x < x_start drives down onto the flat).
    """

    angle: float
    x_start: float = 0.0

    def __post_init__(self) -> None:
        _finite("slope.angle", self.angle)
        _finite("slope.x_start", self.x_start)
        if not 0 < abs(self.angle) <= MAX_SLOPE:
            raise ParameterError(
                "slope.angle",
                f"must be nonzero and within ±{MAX_SLOPE:.4g} rad, got {self.angle!r}",
            )

    def height(self, x: float) -> float:
        return max(0.0, math.tan(self.angle) * (x - self.x_start))


@dataclass(frozen=True)
class Step:
    """A raised level (a curb, a kerb onto a pavement): top at ``height`` m over
    ``x <= ... <= x + length`` (a short length is a bar across the way)."""

    x: float
    height: float
    length: float = 100.0

    def __post_init__(self) -> None:
        _finite("step.x", self.x)
        _positive("step.height", self.height)
        _positive("step.length", self.length)
        if self.height > 1.0:
            raise ParameterError("step.height", f"must be <= 1 m, got {self.height!r}")


@dataclass(frozen=True)
class Bumps:
    """Rough ground: a MuJoCo height field over ``x_min..x_max`` and ``|y| <= half_width``,
    bumps up to ``amplitude`` m high, about ``wavelength`` m apart, drawn from ``seed``."""

    x_min: float
    x_max: float
    amplitude: float
    wavelength: float = 0.5
    seed: int = 0
    half_width: float = 2.0
    resolution: float = 0.02  # m per height-field cell

    def __post_init__(self) -> None:
        _finite("bumps.x_min", self.x_min)
        _finite("bumps.x_max", self.x_max)
        if not self.x_max > self.x_min:
            raise ParameterError("bumps.x_max", f"must be > x_min = {self.x_min!r}")
        _positive("bumps.amplitude", self.amplitude)
        _positive("bumps.half_width", self.half_width)
        _positive("bumps.resolution", self.resolution)
        _positive("bumps.wavelength", self.wavelength)
        if self.wavelength < 4 * self.resolution:
            raise ParameterError(
                "bumps.wavelength", f"must be >= 4 cells ({4 * self.resolution:g} m)"
            )
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParameterError("bumps.seed", f"must be an integer >= 0, got {self.seed!r}")
        cells = (self.x_max - self.x_min) * 2 * self.half_width / self.resolution**2
        if cells > 4e6:
            raise ParameterError("bumps", f"needs {cells:.3g} cells: at most 4e6 (coarser)")


@dataclass(frozen=True)
class Losses:
    r"""Where a rolling Segway loses energy.

    rolling_resistance : $c_{rr}$, dimensionless: the ground resists each wheel's rolling
        with a torque $c_{rr} r N$, N the wheel's static load (models/README.md says why not
        MuJoCo's rolling friction).
    spin_friction : torsional friction of the contact patch, m (torque up to this × N):
        what a wheel turning on the spot scrubs.
    bearing_friction : dry friction torque in each wheel's bearing, N·m.
    bearing_damping : viscous torque per wheel-to-chassis rate, N·m·s/rad.
    """

    rolling_resistance: float = 0.0
    spin_friction: float = 0.0
    bearing_friction: float = 0.0
    bearing_damping: float = 0.0

    def __post_init__(self) -> None:
        for key in ("rolling_resistance", "spin_friction", "bearing_friction", "bearing_damping"):
            _non_negative(f"losses.{key}", getattr(self, key))
        if self.rolling_resistance > 0.5:
            raise ParameterError("losses.rolling_resistance", "must be <= 0.5 (dimensionless)")


@dataclass(frozen=True)
class RiderChange:
    """At ``t`` s the rider's mass becomes ``mass`` kg (0: stepped off), centre of mass
    unchanged; the rider keeps the chassis' motion (steps off or on without a push)."""

    t: float
    mass: float

    def __post_init__(self) -> None:
        _non_negative("rider_change.t", self.t)
        _non_negative("rider_change.mass", self.mass)


@dataclass(frozen=True)
class Lean:
    """The rider's lean relative to the chassis, rad (positive toward +x): a piecewise-linear
    profile from the rider's initial lean (0 at t = 0) through ``points`` = ((t, angle),
    ...), held after the last (a first point at t = 0 is where it starts)."""

    points: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if not self.points:
            raise ParameterError("lean.points", "must hold at least one (t, angle)")
        last = -math.inf
        for i, (t, angle) in enumerate(self.points):
            _non_negative(f"lean.points[{i}].t", t)
            _finite(f"lean.points[{i}].angle", angle)
            if not t > last:
                raise ParameterError(f"lean.points[{i}].t", "must increase")
            if abs(angle) > 0.5:
                raise ParameterError(f"lean.points[{i}].angle", "must be within ±0.5 rad")
            last = t

    @property
    def profile(self) -> tuple[tuple[float, float], ...]:
        """The points from t = 0 on: (0, 0) first unless the first point is at t = 0."""
        return self.points if self.points[0][0] == 0 else ((0.0, 0.0), *self.points)

    def angle(self, t: float) -> float:
        pts = self.profile
        if t <= pts[0][0]:
            return pts[0][1]
        for (t0, a0), (t1, a1) in itertools.pairwise(pts):
            if t <= t1:
                return a0 + (a1 - a0) * (t - t0) / (t1 - t0)
        return pts[-1][1]


@dataclass(frozen=True)
class Payload:
    """A box of ``mass`` kg (half extent ``half_size`` m) held ``drop_height`` m above the
    platform at ``x`` m ahead of the axle, released at ``drop_time`` s to fall onto it.

    The default place is behind the rider's heels (the platform spans ±0.25 m, the rider
    stands at 0, the handlebar column at +0.12 m).
    """

    mass: float
    half_size: float = 0.08
    x: float = -0.16
    drop_height: float = 0.2
    drop_time: float = 0.0

    def __post_init__(self) -> None:
        _positive("payload.mass", self.mass)
        _positive("payload.half_size", self.half_size)
        inertia = self.mass * (2 * self.half_size) ** 2 / 6.0
        if not min(self.mass, self.half_size, inertia) > MJ_MINVAL:
            key = "payload.mass" if self.mass <= MJ_MINVAL else "payload.half_size"
            raise ParameterError(
                key,
                f"must give a box MuJoCo can move: mass {self.mass:.3g} kg, half size "
                f"{self.half_size:.3g} m, inertia {inertia:.3g} kg·m², each must exceed "
                f"{MJ_MINVAL:g}",
            )
        _finite("payload.x", self.x)
        _non_negative("payload.drop_height", self.drop_height)
        _non_negative("payload.drop_time", self.drop_time)


OVERLAP_TOLERANCE = 1e-6  # m: a box resting on the platform touches it, it does not overlap


def check_payload(world: WorldOptions, params: PlantParams | None = None) -> None:
    """Raise ``ParameterError("payload", ...)`` if the payload of ``world`` intersects the
    Segway of a plant of ``params`` (chassis, rider, wheels) where it is held, with the
    Segway upright at rest and the rider leaning as scripted for the drop time.

    Shape against shape by their signed distance (:mod:`segway_mj.scenario.geometry`): a
    box dropped into the rider's legs starts inside them, and the contact solver throws
    both apart. The scenario parser calls it before any run, the model builder on every
    build; a plant the 3D model cannot split into chassis and rider is left to the run
    that builds it.
    """
    pl = world.payload
    if pl is None:
        return
    p = params or PlantParams()
    try:
        body_split(p)
    except ParameterError:
        return
    lean = world.lean.angle(pl.drop_time) if world.lean is not None else 0.0
    centre = (pl.x, 0.0, p.r + PLATFORM_TOP + pl.drop_height + pl.half_size)
    half = (pl.half_size, pl.half_size, pl.half_size)
    worst, name = 0.0, ""
    for shape in segway_shapes(p, lean):
        distance = box_distance(centre, half, shape)
        if distance < worst:
            worst, name = distance, shape.name
    if worst < -OVERLAP_TOLERANCE:
        raise ParameterError(
            "payload",
            f"must be clear of the rider, the chassis and the wheels where it is held: its "
            f"box (x = {pl.x:g} m, half size {pl.half_size:g} m, {pl.drop_height:g} m above "
            f"the platform) overlaps {name} by {-worst * 1000:.0f} mm",
        )


@dataclass(frozen=True)
class Push:
    """A force ``force`` = (fx, fy, fz) N, world frame, on the chassis at ``height`` m above
    the axle and ``lateral`` m to its left, over ``t_start <= t < t_end`` s."""

    t_start: float
    t_end: float
    force: tuple[float, float, float]
    height: float = 1.0
    lateral: float = 0.0

    def __post_init__(self) -> None:
        _window("push", self.t_start, self.t_end)
        if len(self.force) != 3:
            raise ParameterError("push.force", "must be (fx, fy, fz)")
        for i, f in enumerate(self.force):
            _finite(f"push.force[{i}]", f)
        _finite("push.height", self.height)
        _finite("push.lateral", self.lateral)


@dataclass(frozen=True)
class WorldOptions:
    """Everything about the ground and the scripted world of one 3D run.

    ``friction`` is the floor's Coulomb coefficient (tyre on dry asphalt is about 0.8–1;
    ``paper-fig2``'s first second asks for about 2: see models/README.md).
    """

    friction: float = 1.0
    patches: tuple[Patch, ...] = ()
    slope: Slope | None = None
    steps: tuple[Step, ...] = ()
    bumps: Bumps | None = None
    losses: Losses = field(default_factory=Losses)
    rider_changes: tuple[RiderChange, ...] = ()
    lean: Lean | None = None
    payload: Payload | None = None
    pushes: tuple[Push, ...] = ()

    def __post_init__(self) -> None:
        _positive("friction", self.friction)
        last = -math.inf
        for change in self.rider_changes:
            if not change.t > last:
                raise ParameterError("rider_change.t", "must increase from one change to the next")
            last = change.t

    def ground_height(self, x: float, y: float = 0.0) -> float:
        """Height of the ground at (x, y): slope, steps and sheets (bumps excluded), m."""
        z = self.slope.height(x) if self.slope else 0.0
        for s in self.steps:
            if s.x <= x <= s.x + s.length:
                z = max(z, s.height)
        for p in self.patches:
            if p.x_min <= x <= p.x_max and p.y_min <= y <= p.y_max:
                z = max(z, p.thickness)
        return z


@dataclass(frozen=True)
class World:
    """Which model the plant is (``plant.model``) and, on the 3D one, its world (``[world]``).

    ``planar`` is the paper's Eq. 1 (models/segway.xml: no ground, no yaw); ``3d`` the
    two-wheeled Segway on the ground through MuJoCo contact (models/segway3d.xml), in the
    world ``options`` describes, its heading held by ``heading`` (None: no differential
    torque, the heading drifts).
    """

    model: str = "planar"
    options: WorldOptions = field(default_factory=WorldOptions)
    heading: Heading | None = field(default_factory=Heading)

    @property
    def is3d(self) -> bool:
        return self.model == "3d"


# ---------------------------------------------------------------- the [world] tables

# [world] tables: toml key -> (field of the record above, scale to SI/rad)
_PATCH = {
    "x_min_m": ("x_min", 1.0),
    "x_max_m": ("x_max", 1.0),
    "friction": ("friction", 1.0),
    "y_min_m": ("y_min", 1.0),
    "y_max_m": ("y_max", 1.0),
    "thickness_m": ("thickness", 1.0),
}
_SLOPE = {"angle_deg": ("angle", _DEG), "x_start_m": ("x_start", 1.0)}
_STEP = {"x_m": ("x", 1.0), "height_m": ("height", 1.0), "length_m": ("length", 1.0)}
_BUMPS = {
    "x_min_m": ("x_min", 1.0),
    "x_max_m": ("x_max", 1.0),
    "amplitude_m": ("amplitude", 1.0),
    "wavelength_m": ("wavelength", 1.0),
    "half_width_m": ("half_width", 1.0),
    "resolution_m": ("resolution", 1.0),
}
_LOSSES = {
    "rolling_resistance": ("rolling_resistance", 1.0),
    "spin_friction_m": ("spin_friction", 1.0),
    "bearing_friction_nm": ("bearing_friction", 1.0),
    "bearing_damping_nm_s_rad": ("bearing_damping", 1.0),
}
_RIDER_CHANGE = {"t_s": ("t", 1.0), "mass_kg": ("mass", 1.0)}
_PAYLOAD = {
    "mass_kg": ("mass", 1.0),
    "half_size_m": ("half_size", 1.0),
    "x_m": ("x", 1.0),
    "drop_height_m": ("drop_height", 1.0),
    "drop_time_s": ("drop_time", 1.0),
}
_PUSH = {
    "start_s": ("t_start", 1.0),
    "end_s": ("t_end", 1.0),
    "fx_n": ("fx", 1.0),
    "fy_n": ("fy", 1.0),
    "fz_n": ("fz", 1.0),
    "height_m": ("height", 1.0),
    "lateral_m": ("lateral", 1.0),
}
_WORLD_KEYS = (
    "friction",
    "patch",
    "slope",
    "step",
    "bumps",
    "losses",
    "rider_change",
    "lean",
    "payload",
    "push",
    "heading",
)


def _parse_lean(rd: _Reader, raw: Any, duration: float) -> Lean | None:
    """``[world.lean]``: ``points_s_deg = [[t, angle], ...]``, the rider's lean profile, from
    the rider's initial lean (0 at t = 0: a first point at t = 0 is 0), its first point
    inside the run."""
    if raw is None:
        return None
    t = rd.table(raw, "world.lean")
    rd.known(t, "world.lean.", ("points_s_deg",))
    pts = t.get("points_s_deg")
    ok = isinstance(pts, list) and all(
        isinstance(p, list)
        and len(p) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
        for p in pts
    )
    if not ok:
        raise rd.fail("world.lean.points_s_deg", "must be a list of [t_s, angle_deg] pairs")
    try:
        lean = Lean(tuple((float(a), float(b) * _DEG) for a, b in pts))  # type: ignore[union-attr]
    except ParameterError as exc:
        raise rd.fail("world.lean.points_s_deg", f"{exc.key}: {exc.rule}") from None
    first = pts[0][0]  # type: ignore[index]
    if not first < duration:  # as a push's start_s: the profile may go on past the end
        raise rd.fail(
            "world.lean.points_s_deg",
            f"must start inside the run (first t < duration_s = {duration:g}), got t = {first:g} s",
        )
    for t_s, angle in pts:  # type: ignore[union-attr]
        if t_s == 0 and angle != 0:
            raise rd.fail(
                "world.lean.points_s_deg",
                f"must start at the rider's initial lean (0 deg at t = 0; a later first point "
                f"ramps from it), got {angle:g} deg at t = 0",
            )
    return lean


def _parse_world(
    rd: _Reader, raw: dict[str, Any], model: str, duration: float, plant: PlantParams
) -> World:
    """``plant.model`` and the ``[world]`` table (the 3D model's only)."""
    if model != "3d":
        if "world" in raw:
            raise rd.fail(
                "world", 'applies to plant.model = "3d" only (the planar model has no ground)'
            )
        return World(model=model)
    w = rd.table(raw.get("world"), "world")
    rd.known(w, "world.", _WORLD_KEYS)
    payload = _world_table(rd, w.get("payload"), "world.payload", Payload, _PAYLOAD, ("mass_kg",))
    if payload is not None and not payload.drop_time < duration:
        raise rd.fail("world.payload.drop_time_s", f"must be < duration_s = {duration!r}")
    try:
        options = WorldOptions(
            friction=rd.num(w, "friction", "world.", WorldOptions.friction),
            patches=_world_tables(
                rd, w.get("patch"), "world.patch", Patch, _PATCH,
                ("x_min_m", "x_max_m", "friction"), duration, None,
            ),
            slope=_world_table(rd, w.get("slope"), "world.slope", Slope, _SLOPE, ("angle_deg",)),
            steps=_world_tables(
                rd, w.get("step"), "world.step", Step, _STEP, ("x_m", "height_m"), duration, None
            ),
            bumps=_world_table(
                rd, w.get("bumps"), "world.bumps", Bumps, _BUMPS,
                ("x_min_m", "x_max_m", "amplitude_m"),
            ),
            losses=_world_table(rd, w.get("losses"), "world.losses", Losses, _LOSSES, ())
            or Losses(),
            rider_changes=_world_tables(
                rd, w.get("rider_change"), "world.rider_change", RiderChange, _RIDER_CHANGE,
                ("t_s", "mass_kg"), duration, "t_s",
            ),
            lean=_parse_lean(rd, w.get("lean"), duration),
            payload=payload,
            pushes=_world_tables(
                rd, w.get("push"), "world.push", Push, _PUSH, ("start_s", "end_s"), duration,
                "start_s",
            ),
        )  # fmt: skip
    except ParameterError as exc:  # the rules across tables (friction, change order)
        key = "world.rider_change" if exc.key.startswith("rider_change") else f"world.{exc.key}"
        raise rd.fail(key, exc.rule) from None
    try:
        check_payload(options, plant)  # against the Segway of this plant
    except ParameterError as exc:
        # Named by the first of the keys that place the box that the file gives (the
        # table's line if it gives none).
        table = w.get("payload") or {}
        given = [k for k in ("x_m", "half_size_m", "drop_height_m") if k in table]
        key = f"world.payload.{(given or ['x_m'])[0]}"
        line = rd._line_of(key) or rd._line_of("world.payload.mass_kg")
        raise ScenarioError(rd.source, key, exc.rule, line) from None
    return World(
        model=model, options=options, heading=_parse_heading(rd, w.get("heading"), duration)
    )


def _world_of(d: dict[str, Any]) -> World:
    """The :class:`World` of a resolved record (one without ``world``: the planar model)."""
    if "world" not in d:
        return World()
    w = d["world"]
    o = dict(w["options"])
    lean = o.get("lean")
    payload, slope, bumps = o.get("payload"), o.get("slope"), o.get("bumps")
    options = WorldOptions(
        friction=o["friction"],
        patches=tuple(Patch(**p) for p in o.get("patches", ())),
        slope=Slope(**slope) if slope else None,
        steps=tuple(Step(**p) for p in o.get("steps", ())),
        bumps=Bumps(**bumps) if bumps else None,
        losses=Losses(**o.get("losses", {})),
        rider_changes=tuple(RiderChange(**p) for p in o.get("rider_changes", ())),
        lean=Lean(tuple(tuple(p) for p in lean["points"])) if lean else None,
        payload=Payload(**payload) if payload else None,
        pushes=tuple(Push(**{**p, "force": tuple(p["force"])}) for p in o.get("pushes", ())),
    )
    h = w.get("heading")
    heading = (
        Heading(kp=h["kp"], kd=h["kd"], turns=tuple(tuple(t) for t in h["turns"])) if h else None
    )
    return World(model=w["model"], options=options, heading=heading)
