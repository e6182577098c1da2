"""The world a 3D Segway runs in, as plain frozen records (SI units, rad), validated on build."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from segway_mj.errors import ParameterError

if TYPE_CHECKING:
    from segway_mj.dynamics import PlantParams

MAX_SLOPE = math.radians(45.0)  # steeper, no tyre holds a Segway: a typo, not a study


def _finite(key: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, f"must be a finite number, got {value!r}")


def _positive(key: str, value: float) -> None:
    _finite(key, value)
    if not value > 0:
        raise ParameterError(key, f"must be > 0, got {value!r}")


def _non_negative(key: str, value: float) -> None:
    _finite(key, value)
    if value < 0:
        raise ParameterError(key, f"must be >= 0, got {value!r}")


def _window(key: str, t_start: float, t_end: float) -> None:
    _non_negative(f"{key}.t_start", t_start)
    _finite(f"{key}.t_end", t_end)
    if not t_end > t_start:
        raise ParameterError(f"{key}.t_end", f"must be > t_start = {t_start!r}, got {t_end!r}")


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
    profile through ``points`` = ((t, angle), ...), held before the first and after the last."""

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

    def angle(self, t: float) -> float:
        pts = self.points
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
        _finite("payload.x", self.x)
        _non_negative("payload.drop_height", self.drop_height)
        _non_negative("payload.drop_time", self.drop_time)


SEGWAY_BODIES = ("chassis", "rider", "wheel_left", "wheel_right")
OVERLAP_TOLERANCE = 1e-6  # m: a box resting on the platform touches it, it does not overlap


def refuse_overlapping_payload(m: Any, world: WorldOptions) -> None:
    """Raise ``ParameterError("payload", ...)`` if the payload of the compiled model ``m``
    intersects the Segway (chassis, rider, wheels) where it is held, with the Segway
    upright at rest and the rider leaning as scripted for the drop time.

    Geom against geom by MuJoCo's own signed distance (``mj_geomDistance``): a box dropped
    into the rider's legs starts inside them, and the contact solver throws both apart.
    """
    import mujoco

    pl = world.payload
    if pl is None:
        return
    d = mujoco.MjData(m)
    if world.lean is not None:
        hinge = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "rider_lean")
        d.qpos[m.jnt_qposadr[hinge]] = world.lean.angle(pl.drop_time)
    mujoco.mj_kinematics(m, d)
    box = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "payload")
    bodies = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in SEGWAY_BODIES}
    worst, name = 0.0, ""
    for g in range(m.ngeom):
        if int(m.geom_bodyid[g]) not in bodies or not (m.geom_contype[g] or m.geom_conaffinity[g]):
            continue  # a drawn-only geom (the spoke) touches nothing
        distance = mujoco.mj_geomDistance(m, d, box, g, 0.01, None)
        if distance < worst:
            worst, name = distance, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
    if worst < -OVERLAP_TOLERANCE:
        raise ParameterError(
            "payload",
            f"must be clear of the rider, the chassis and the wheels where it is held: its "
            f"box (x = {pl.x:g} m, half size {pl.half_size:g} m, {pl.drop_height:g} m above "
            f"the platform) overlaps {name} by {-worst * 1000:.0f} mm",
        )


def check_payload(world: WorldOptions, params: PlantParams | None = None) -> None:
    """:func:`refuse_overlapping_payload` for ``world`` on a plant of ``params``, before
    any run (the scenario parser calls it). Other rules of the plant are left to the run
    that builds it."""
    if world.payload is None:
        return
    from segway_mj.world.model import load_model3d

    try:
        load_model3d(params, world)  # refuses an overlapping payload itself
    except ParameterError as exc:
        if exc.key == "payload":
            raise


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
class Heading:
    """PD heading control: the differential torque τd = kp·(ψref − ψ) + kd·(ψref' − ψ'),
    N·m, with ψref' the scripted yaw-rate command ``turns`` = ((t_start, t_end, rate rad/s),
    ...) and ψref its integral from the initial yaw.

    The default gains put the nominal Segway's yaw loop at about 15 rad/s, near critical
    damping, and hold the heading against the tyres' scrub: a cylinder wheel touches at
    both edges, so turning costs about μ·N·(half width) per wheel before it starts (an
    integral term is not needed to stay within 0.01 rad of the heading).
    """

    kp: float = 1000.0
    kd: float = 150.0
    turns: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        _non_negative("heading.kp", self.kp)
        _non_negative("heading.kd", self.kd)
        for i, (t0, t1, rate) in enumerate(self.turns):
            _window(f"heading.turns[{i}]", t0, t1)
            _finite(f"heading.turns[{i}].rate", rate)
