"""Scenarios as data: ``scenarios/*.toml`` parsed into frozen, validated dataclasses."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from segway_mj.controllers.catalog import LAWS
from segway_mj.controllers.tables import (
    KINDS as REFERENCE_KINDS,
)
from segway_mj.controllers.tables import (
    MAX_SEGMENTS,
    PROFILES,
    LQRWeights,
    PPCGains,
    Reference,
    Segment,
)
from segway_mj.dynamics import PlantParams
from segway_mj.errors import ParameterError
from segway_mj.resources import resource_dir
from segway_mj.world import options as wo

SCENARIO_DIR = resource_dir("scenarios")
BUILTIN_CONTROLLERS = tuple(LAWS)
MAX_DURATION = 1e5  # s: beyond any balancing study, and a bound on what a run may hold
MIN_TIMESTEP = 1e-5  # s: a hundred times finer than the default
# N·m and N: a thousand times the largest push or pitch torque a person or a kerb gives a
# Segway, and four orders below MuJoCo's mjMAXVAL (1e10), past which what the engine does with
# an applied wrench (blow up, reset the state, or drop it) depends on its release.
MAX_WRENCH = 1e6
# The TOML keys of a wrench: each is bounded by MAX_WRENCH in magnitude.
_WRENCH_KEYS = frozenset({"torque_nm", "fx_n", "fy_n", "fz_n"})
# A name becomes a file name (runs/NAME-CONTROLLER.mcap, runs/NAME.parquet): no '/', no '..'.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
DISTURBANCE_KINDS = ("pitch_torque", "force")


def _sensing_of(d: dict[str, Any]) -> dict[str, Any]:
    """``sensors=``, ``estimator=`` of a resolved record (a log from before they existed:
    their defaults)."""
    out: dict[str, Any] = {}
    if "sensors" in d:
        sn = dict(d["sensors"])
        for k in ("gyro", "accelerometer", "encoder"):
            sn[k] = SensorChannel(**sn[k])
        out["sensors"] = Sensors(**sn)
    if "estimator" in d:
        est = dict(d["estimator"])
        est["custom"] = tuple(sorted(est.get("custom", {}).items()))
        out["estimator"] = EstimatorSpec(**est)
    return out


class ScenarioError(ValueError):
    """Bad scenario input; the message names the file, the key and the rule."""

    def __init__(self, source: str, key: str, rule: str, line: int | None = None) -> None:
        where = f"{source}:{line}" if line else source
        super().__init__(f"{where}: {key}: {rule}")
        self.source, self.key, self.rule, self.line = source, key, rule, line


@dataclass(frozen=True)
class Initial:
    """Initial state: tilt θ (rad), its rate (rad/s), position x (m), speed v (m/s)."""

    theta: float = 0.0
    theta_dot: float = 0.0
    x: float = 0.0
    v: float = 0.0


@dataclass(frozen=True)
class Disturbance:
    """An external wrench on the body, at its centre of mass, over [start, end) s.

    kind ``pitch_torque``: ``torque`` N·m about the pitch axis (positive tilts toward +x);
    kind ``force``: ``fx``, ``fz`` N in the world frame.
    """

    kind: str
    start: float
    end: float
    torque: float = 0.0
    fx: float = 0.0
    fz: float = 0.0


@dataclass(frozen=True)
class Expect:
    """What a run must satisfy; every bound is checked on every physics step's state.

    inside_rho1 : |θ| < ρ1(t) at every physics step.
    max_abs_theta : bound on max |θ|, rad.       max_final_abs_theta : on |θ| at the end, rad.
    max_peak_abs_tau : on peak |τ|, N·m.         max_settle_time : on the settle time, s.
    max_final_abs_v : on |v| at the end, m/s.    settle_band : |θ| band of the settle time, rad.

    On the league's metrics (:mod:`segway_mj.studies.metrics`, accumulated by the loop):
    max_iae : on ∫|θ| dt, rad·s.                 max_rms_tau : on the RMS torque, N·m.
    max_distance : on max |x − x(0)|, m.         max_final_distance : on |x − x(0)| at the end, m.
    max_mech_energy : on ∫|τ·ω| dt, J.
    max_tracking_rms, max_tracking_final : on the RMS and the last |error| of the
    ``[reference]`` (x − x_r in m, or v − v_r in m/s for a speed reference).

    For a scenario whose verdict rests on a knife edge (:mod:`segway_mj.ensemble`):
    ensemble : how many seeded copies ``check`` runs (1: the scenario alone).
    min_pass_share : the share of them that must pass (1: every one).
    """

    inside_rho1: bool = True
    max_abs_theta: float | None = None
    max_final_abs_theta: float | None = None
    max_peak_abs_tau: float | None = None
    max_settle_time: float | None = None
    max_final_abs_v: float | None = None
    settle_band: float = math.radians(1.0)
    max_iae: float | None = None
    max_rms_tau: float | None = None
    max_distance: float | None = None
    max_final_distance: float | None = None
    max_mech_energy: float | None = None
    max_tracking_rms: float | None = None
    max_tracking_final: float | None = None
    ensemble: int = 1
    min_pass_share: float = 1.0


MAX_ENSEMBLE = 1000


@dataclass(frozen=True)
class ControllerSpec:
    """Which law runs and its parameters: a built-in law's name or ``module:Class``.

    ``ppc`` also holds the envelope every controller is held to; ``gains`` are the
    ``[controller.NAME]`` table of the built-in law that runs, when it is neither ``ppc``
    nor ``lqr`` (as (key, value) pairs); ``design_plant`` is the plant a model-based law is
    designed on (the nominal one unless the scenario declares another: the simulated plant
    is ``plant``).
    """

    type: str = "ppc"
    ppc: PPCGains = field(default_factory=PPCGains)
    lqr: LQRWeights = field(default_factory=LQRWeights)
    custom: tuple[tuple[str, Any], ...] = ()
    gains: tuple[tuple[str, float], ...] = ()
    design_plant: PlantParams = field(default_factory=PlantParams)

    def law_gains(self) -> Any:
        """The running built-in law's gains dataclass (``ppc``/``lqr`` included)."""
        if self.type == "ppc":
            return self.ppc
        if self.type == "lqr":
            return self.lqr
        return LAWS[self.type].gains(**dict(self.gains))


@dataclass(frozen=True)
class SensorChannel:
    """One sensor's errors, in its own unit (gyro rad/s, accelerometer m/s², encoder rad).

    noise_density : white noise, unit/√Hz (a sample's standard deviation is
        ``noise_density·√rate``).            bias : constant offset.
    bias_random_walk : the bias's random walk, unit/√s.     scale_error : (gain − 1).
    resolution : quantisation step (0: none; the encoder's is 2π/counts_per_rev).
    counts_per_rev : encoder counts per revolution (0: exact).
    rate : samples per second (0: every physics step), held between samples.
    latency : whole samples of delay.        dropout : probability that a sample is lost.
    """

    noise_density: float = 0.0
    bias: float = 0.0
    bias_random_walk: float = 0.0
    scale_error: float = 0.0
    resolution: float = 0.0
    counts_per_rev: int = 0
    rate: float = 0.0
    latency: int = 0
    dropout: float = 0.0


@dataclass(frozen=True)
class Sensors:
    """The sensing stage: on when the scenario has a ``[sensors]`` table or an estimator
    other than ``ideal``; ``seed`` seeds every draw (the same seed: the same run)."""

    enabled: bool = False
    seed: int = 0
    gyro: SensorChannel = field(default_factory=SensorChannel)
    accelerometer: SensorChannel = field(default_factory=SensorChannel)
    encoder: SensorChannel = field(default_factory=SensorChannel)


@dataclass(frozen=True)
class EstimatorSpec:
    """What turns measurements into the law's (θ, θ', θw, θw'): ``ideal`` (the true state),
    ``complementary``, ``kalman`` or ``module:Class`` (see :mod:`segway_mj.sensing`).

    time_constant : the complementary filter's τ, s.
    wheel_rate_cutoff : its low-pass on the encoder's rate, Hz.
    accel_tilt_std : the Kalman filter's accelerometer tilt noise, rad.
    gyro_noise : its gyro noise density, rad/s/√Hz.
    bias_walk : its gyro bias random walk, rad/s/√s.
    wheel_accel : its wheel acceleration noise density, rad/s²/√Hz.
    accel_cutoff : both filters' low-pass on the wheel's acceleration (the axle's, taken
        out of the accelerometer's reading), Hz.
    """

    type: str = "ideal"
    time_constant: float = 0.5
    wheel_rate_cutoff: float = 20.0
    accel_tilt_std: float = math.radians(30.0)
    gyro_noise: float = math.radians(0.005)
    bias_walk: float = math.radians(0.05)
    wheel_accel: float = 10.0
    accel_cutoff: float = 5.0
    custom: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class MotorParams:
    r"""The wheel motors (README, "Motors"), SI units; off by default (the paper's ideal torque).

    Each of ``motors`` identical DC motors drives the axle through a gearbox; in the planar
    model they turn together, so they act as one motor with the same constant, ``1/motors``
    of the resistance and inductance and ``motors`` times the current and friction.

    Attributes
    ----------
    enabled : whether the wheel is driven through the motors (``false``: ideal torque).
    motors : motors in parallel on the axle (a Segway has two).
    k : motor constant of one motor, N·m/A (torque per amp = back-EMF, V·s/rad).
    resistance : terminal resistance of one motor (with its drive), Ω.
    supply : battery voltage, V; the drive's voltage is clipped to ±supply.
    current_limit : the drive's current limit per motor, A.
    gear : gear ratio, motor turns per wheel turn.
    efficiency : the gearbox's efficiency, in (0, 1]: the wheel gets ``efficiency`` of it.
    coulomb : dry friction torque of one motor at its shaft, N·m.
    viscous : viscous friction of one motor at its shaft, N·m·s/rad.
    inductance : winding inductance of one motor, H (0: the current follows at once).
    """

    enabled: bool = False
    motors: int = 2
    k: float = 0.1385
    resistance: float = 0.31
    supply: float = 36.0
    current_limit: float = 100.0
    gear: float = 12.0
    efficiency: float = 0.9
    coulomb: float = 0.21
    viscous: float = 0.0
    inductance: float = 0.0


PLANT_MODELS = ("planar", "3d")


@dataclass(frozen=True)
class World:
    """Which model the plant is (``plant.model``) and, on the 3D one, its world (``[world]``).

    ``planar`` is the paper's Eq. 1 (models/segway.xml: no ground, no yaw); ``3d`` the
    two-wheeled Segway on the ground through MuJoCo contact (models/segway3d.xml), in the
    world ``options`` describes, its heading held by ``heading`` (None: no differential
    torque, the heading drifts).
    """

    model: str = "planar"
    options: wo.WorldOptions = field(default_factory=wo.WorldOptions)
    heading: wo.Heading | None = field(default_factory=wo.Heading)

    @property
    def is3d(self) -> bool:
        return self.model == "3d"


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    tags: tuple[str, ...]
    duration: float
    timestep: float
    control_period: float
    initial: Initial
    plant: PlantParams
    controller: ControllerSpec
    disturbances: tuple[Disturbance, ...]
    expect: Expect
    source: str = "<memory>"
    text: str = ""
    sensors: Sensors = field(default_factory=Sensors)
    estimator: EstimatorSpec = field(default_factory=EstimatorSpec)
    motor: MotorParams = field(default_factory=MotorParams)
    world: World = field(default_factory=World)
    reference: Reference | None = None

    @property
    def steps(self) -> int:
        return round(self.duration / self.timestep)

    @property
    def hold(self) -> int:
        """Physics steps per control period."""
        return round(self.control_period / self.timestep)

    def resolved(self) -> dict[str, Any]:
        """Every parameter after defaults and overrides, as plain data (SI units, rad)."""
        d = _plain(self)
        d.pop("text")
        d["controller"]["custom"] = dict(self.controller.custom)
        d["controller"]["gains"] = dict(self.controller.gains)
        d["controller"]["design_plant"]["tau_max"] = None
        d["plant"]["tau_max"] = None if math.isinf(self.plant.tau_max) else self.plant.tau_max
        d["estimator"]["custom"] = dict(self.estimator.custom)
        # Left out while off: a run without them keeps the record (and the sweep run id)
        # it had before they existed.
        if self.sensors == Sensors():
            d.pop("sensors")
        if self.estimator == EstimatorSpec():
            d.pop("estimator")
        if not self.motor.enabled:
            del d["motor"]  # the ideal torque, as before motors: the same logs and run hashes
        if self.world == World():
            del d["world"]  # the planar model, as before the 3D world
        if self.reference is None:
            del d["reference"]
        for key in METRIC_EXPECTS:  # unset, as before these bounds existed: the same run ids
            if d["expect"][key] is None:
                del d["expect"][key]
        if self.expect.ensemble == 1 and self.expect.min_pass_share == 1.0:
            del d["expect"]["ensemble"], d["expect"]["min_pass_share"]  # the same way
        return d


def _plain(value: Any) -> Any:
    """``dataclasses.asdict`` for these frozen records (same result, without deep copies:
    a sweep hashes every run's parameters)."""
    if type(value) in _SCALARS:  # most of a record: returned as they are, as asdict does
        return value
    names = _FIELD_NAMES.get(type(value))
    if names is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = _FIELD_NAMES[type(value)] = tuple(f.name for f in fields(value))
    if names is not None:
        return {k: _plain(getattr(value, k)) for k in names}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


# A record class's field names (``fields`` walks the class's dict on every call).
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}
_SCALARS = frozenset({float, int, str, bool, type(None)})


# ---------------------------------------------------------------- schema (TOML edge, with units)

_DEG = math.pi / 180.0
# toml key -> (field, scale to SI/rad)
_TOP = {"duration_s": "duration", "timestep_s": "timestep", "control_period_s": "control_period"}
_INITIAL = {
    "theta_deg": ("theta", _DEG),
    "theta_dot_deg_s": ("theta_dot", _DEG),
    "x_m": ("x", 1.0),
    "v_m_s": ("v", 1.0),
}
_DISTURBANCE = {
    "start_s": ("start", 1.0),
    "end_s": ("end", 1.0),
    "torque_nm": ("torque", 1.0),
    "fx_n": ("fx", 1.0),
    "fz_n": ("fz", 1.0),
}
_EXPECT = {
    "max_abs_theta_deg": ("max_abs_theta", _DEG),
    "max_final_abs_theta_deg": ("max_final_abs_theta", _DEG),
    "max_peak_abs_tau_nm": ("max_peak_abs_tau", 1.0),
    "max_settle_time_s": ("max_settle_time", 1.0),
    "max_final_abs_v_m_s": ("max_final_abs_v", 1.0),
    "settle_band_deg": ("settle_band", _DEG),
    "max_iae_rad_s": ("max_iae", 1.0),
    "max_rms_tau_nm": ("max_rms_tau", 1.0),
    "max_distance_m": ("max_distance", 1.0),
    "max_final_distance_m": ("max_final_distance", 1.0),
    "max_mech_energy_j": ("max_mech_energy", 1.0),
    "max_tracking_rms": ("max_tracking_rms", 1.0),
    "max_tracking_final": ("max_tracking_final", 1.0),
}
METRIC_EXPECTS = (
    "max_iae",
    "max_rms_tau",
    "max_distance",
    "max_final_distance",
    "max_mech_energy",
    "max_tracking_rms",
    "max_tracking_final",
)
"""The ``[expect]`` bounds on the league's metrics (judged on the loop's own figures)."""
# [[reference.segment]]: the keys of each profile, all required.
_PROFILE_KEYS = {
    "step": ("value", "at_s"),
    "ramp": ("rate", "from_s", "to_s"),
    "min_jerk": ("value", "from_s", "duration_s"),
}
# [motor]: toml key -> (field, lowest, highest, unit); the range is physical, as the plant's.
_MOTOR = {
    "k_nm_a": ("k", 1e-4, 1e2, "N·m/A"),
    "resistance_ohm": ("resistance", 1e-4, 1e3, "Ω"),
    "supply_v": ("supply", 1e-2, 1e4, "V"),
    "current_limit_a": ("current_limit", 1e-3, 1e5, "A"),
    "gear_ratio": ("gear", 1e-2, 1e4, ""),
    "efficiency": ("efficiency", 1e-2, 1.0, ""),
    "coulomb_nm": ("coulomb", 0.0, 1e4, "N·m"),
    "viscous_nm_s_rad": ("viscous", 0.0, 1e4, "N·m·s/rad"),
    "inductance_h": ("inductance", 0.0, 10.0, "H"),
}
MAX_MOTORS = 16
_PLANT_KEYS = tuple(f.name for f in fields(PlantParams))
_PPC_KEYS = tuple(f.name for f in fields(PPCGains))


class _Reader:
    """Walks the raw TOML dict, converting and validating, with errors that point home."""

    def __init__(self, source: str, text: str) -> None:
        self.source, self.text = source, text

    def fail(self, key: str, rule: str) -> ScenarioError:
        return ScenarioError(self.source, key, rule, self._line_of(key))

    def _line_of(self, key: str) -> int | None:
        """The line of ``key`` (dotted, array entries by index) in the file, if it is there."""
        if not self.text:
            return None
        parts = key.split(".")
        table, last = parts[:-1], parts[-1]
        if last.isdigit():
            table, last = parts, ""
        current: list[str] = []
        counts: dict[str, int] = {}
        for i, line in enumerate(self.text.splitlines(), 1):
            header = re.match(r"\s*(\[\[?)\s*([A-Za-z0-9_.-]+)\s*\]\]?", line)
            if header:
                name = header.group(2)
                if header.group(1) == "[[":
                    index = counts.get(name, 0)
                    counts[name] = index + 1
                    current = [*name.split("."), str(index)]
                else:
                    current = name.split(".")
                if not last and current == table:
                    return i
                continue
            if last and current == table and re.match(rf"\s*{re.escape(last)}\s*=", line):
                return i
        return None

    def table(self, raw: Any, key: str) -> dict[str, Any]:
        if raw is None:
            return {}
        if not isinstance(raw, dict):
            raise self.fail(key, f"must be a table, got {type(raw).__name__}")
        return raw

    def known(self, raw: dict[str, Any], prefix: str, allowed: tuple[str, ...] | Any) -> None:
        for k in raw:
            if k not in allowed:
                listed = ", ".join(sorted(allowed))
                raise self.fail(f"{prefix}{k}", f"unknown key (known: {listed})")

    def number(
        self,
        raw: dict[str, Any],
        key: str,
        prefix: str,
        default: float | None,
        *,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float | None:
        if key not in raw:
            return default
        v = raw[key]
        full = f"{prefix}{key}"
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(full, f"must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.fail(full, f"must be finite, got {v!r}")
        if positive and not v > 0:
            raise self.fail(full, f"must be > 0, got {v!r}")
        if nonneg and v < 0:
            raise self.fail(full, f"must be >= 0, got {v!r}")
        if key in _WRENCH_KEYS and not abs(v) <= MAX_WRENCH:
            raise self.fail(
                full, f"must be within ±{MAX_WRENCH:.0e} (a physical bound on a wrench), got {v!r}"
            )
        return v

    def num(
        self, raw: dict[str, Any], key: str, prefix: str, default: float, **rules: bool
    ) -> float:
        """:meth:`number` with a default, so never ``None``."""
        value = self.number(raw, key, prefix, default, **rules)
        return default if value is None else value

    def string(self, raw: dict[str, Any], key: str, prefix: str, default: str) -> str:
        v = raw.get(key, default)
        if not isinstance(v, str):
            raise self.fail(f"{prefix}{key}", f"must be a string, got {type(v).__name__}")
        return v


def _frozen(value: Any) -> Any:
    """A TOML value as a hashable key that tells apart what parsing tells apart (``1``,
    ``1.0`` and ``true`` are equal in Python, not to the reader)."""
    if isinstance(value, dict):
        return (dict, tuple((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, list):
        return (list, tuple(_frozen(v) for v in value))
    if isinstance(value, float):
        return (float, value.hex())  # -0.0 == 0.0, but not in a run's record
    return (type(value), value)


# Gains tables already read (law, table) -> gains: a sweep's runs repeat the same tables, and
# each law's checks (check_gains, a design's weights) would run again for every run. Only
# tables that passed are kept; a bad one is read, and fails, every time.
_GAINS_READ: dict[tuple[str, Any], Any] = {}
_GAINS_KEPT = 4096


def _gains_table(rd: _Reader, ctrl: dict[str, Any], name: str) -> Any:
    """The ``[controller.NAME]`` table of built-in law ``name`` as its gains dataclass."""
    try:
        key = (name, _frozen(ctrl.get(name)))
        hash(key)
    except TypeError:  # a TOML value is always hashable; anything else is read uncached
        return _read_gains(rd, ctrl, name)
    gains = _GAINS_READ.get(key)
    if gains is None:
        gains = _read_gains(rd, ctrl, name)
        if len(_GAINS_READ) >= _GAINS_KEPT:
            _GAINS_READ.clear()
        _GAINS_READ[key] = gains
    return gains


def _read_gains(rd: _Reader, ctrl: dict[str, Any], name: str) -> Any:
    cls = LAWS[name].gains
    prefix = f"controller.{name}."
    raw = rd.table(ctrl.get(name), f"controller.{name}")
    keys = tuple(f.name for f in fields(cls))
    rd.known(raw, prefix, keys)
    default = cls()
    values = {k: rd.num(raw, k, prefix, getattr(default, k)) for k in keys}
    try:
        return cls(**values)
    except ParameterError as exc:
        raise rd.fail(f"{prefix}{exc.key}", exc.rule) from None
    except ValueError as exc:  # a rule the dataclass states in its own words
        raise rd.fail(f"controller.{name}", str(exc)) from None


def _parse(raw: dict[str, Any], source: str, text: str) -> Scenario:
    rd = _Reader(source, text)
    top_keys = (
        "name",
        "description",
        "tags",
        *_TOP,
        "initial",
        "plant",
        "controller",
        "disturbance",
        "expect",
        "sensors",
        "estimator",
        "motor",
        "world",
        "reference",
    )
    rd.known(raw, "", top_keys)
    stem = Path(source).stem
    name = rd.string(raw, "name", "", stem)
    if not NAME_PATTERN.fullmatch(name):
        raise rd.fail("name", f"must be letters, digits, '-', '_' or '.', got {name!r}")
    if source.endswith(".toml") and name != stem:
        raise rd.fail("name", f"must equal the file name {stem!r}, got {name!r}")
    description = rd.string(raw, "description", "", "")
    tags = raw.get("tags", [])
    if not isinstance(tags, list) or not all(isinstance(t, str) for t in tags):
        raise rd.fail("tags", "must be a list of strings")
    duration = rd.number(raw, "duration_s", "", 20.0, positive=True)
    timestep = rd.number(raw, "timestep_s", "", 0.001, positive=True)
    assert duration is not None and timestep is not None
    if timestep > 0.01:
        raise rd.fail("timestep_s", f"must be <= 0.01 s for this stiff model, got {timestep!r}")
    if timestep < MIN_TIMESTEP:
        raise rd.fail("timestep_s", f"must be >= {MIN_TIMESTEP:g} s, got {timestep!r}")
    if duration > MAX_DURATION:
        raise rd.fail(
            "duration_s", f"must be <= {MAX_DURATION:g} s (about 28 hours), got {duration!r}"
        )
    control_period = rd.number(raw, "control_period_s", "", timestep, positive=True)
    assert control_period is not None
    hold = round(control_period / timestep)
    if hold < 1 or abs(hold * timestep - control_period) > 1e-9 * control_period:
        raise rd.fail(
            "control_period_s",
            f"must be a whole multiple of timestep_s = {timestep!r} s, got {control_period!r} s",
        )
    if duration < control_period:
        raise rd.fail("duration_s", f"must be >= control_period_s, got {duration!r}")
    periods = round(duration / control_period)
    if abs(periods * control_period - duration) > 1e-9 * duration:
        # Rounding it silently would run another duration than the one asked for.
        raise rd.fail(
            "duration_s",
            f"must be a whole number of control periods ({control_period!r} s), got "
            f"{duration!r} s (nearest: {periods * control_period:.10g} s)",
        )

    ini = rd.table(raw.get("initial"), "initial")
    rd.known(ini, "initial.", tuple(_INITIAL))
    initial = Initial(**{f: rd.num(ini, k, "initial.", 0.0) * s for k, (f, s) in _INITIAL.items()})
    if abs(initial.theta) >= math.pi / 2:
        raise rd.fail("initial.theta_deg", "must be inside (-90, 90) degrees")

    pl = dict(rd.table(raw.get("plant"), "plant"))
    model = pl.pop("model", "planar")
    if model not in PLANT_MODELS:
        raise rd.fail("plant.model", f"must be one of {', '.join(PLANT_MODELS)}, got {model!r}")
    rd.known(pl, "plant.", (*_PLANT_KEYS, "model"))
    defaults = PlantParams()
    try:
        plant = PlantParams(
            **{k: rd.num(pl, k, "plant.", getattr(defaults, k), positive=True) for k in _PLANT_KEYS}
        )
    except ParameterError as exc:
        raise rd.fail(f"plant.{exc.key}", exc.rule) from None

    ctrl = rd.table(raw.get("controller"), "controller")
    rd.known(ctrl, "controller.", ("type", "custom", "design_plant", *LAWS))
    ctype = rd.string(ctrl, "type", "controller.", "ppc")
    if ctype not in BUILTIN_CONTROLLERS and not re.fullmatch(r"[^:\s]+:[A-Za-z_]\w*", ctype):
        raise rd.fail(
            "controller.type",
            f"must be a built-in law ({', '.join(BUILTIN_CONTROLLERS)}) or 'module:Class', "
            f"got {ctype!r}",
        )
    # Every law's table is checked, whichever runs: --controller may pick another one.
    tables = {name: _gains_table(rd, ctrl, name) for name in LAWS}
    ppc, lqr = tables["ppc"], tables["lqr"]
    assert isinstance(ppc, PPCGains) and isinstance(lqr, LQRWeights)
    design_raw = rd.table(ctrl.get("design_plant"), "controller.design_plant")
    rd.known(design_raw, "controller.design_plant.", _PLANT_KEYS)
    nominal = PlantParams()
    try:
        design_plant = PlantParams(
            **{
                k: rd.num(design_raw, k, "controller.design_plant.", getattr(nominal, k))
                for k in _PLANT_KEYS
            }
        )
    except ParameterError as exc:
        raise rd.fail(f"controller.design_plant.{exc.key}", exc.rule) from None
    custom = rd.table(ctrl.get("custom"), "controller.custom")
    if custom and ctype in BUILTIN_CONTROLLERS:
        raise rd.fail(
            "controller.custom", f"applies to a module:Class controller, not to {ctype!r}"
        )
    gains = (
        tuple((f.name, getattr(tables[ctype], f.name)) for f in fields(tables[ctype]))
        if ctype in LAWS and ctype not in ("ppc", "lqr")
        else ()
    )
    controller = ControllerSpec(ctype, ppc, lqr, tuple(sorted(custom.items())), gains, design_plant)

    # The envelope must hold at t = 0, or the law is undefined from the first step.
    if not abs(initial.theta) < ppc.rho1_0:
        raise rd.fail(
            "controller.ppc.rho1_0",
            f"must exceed |theta(0)| = {abs(initial.theta):.4g} rad (rho1(0) = {ppc.rho1_0!r})",
        )
    z1 = initial.theta / ppc.rho1_0
    z2_num = initial.theta_dot + ppc.k1 * math.log((1 + z1) / (1 - z1))
    if ctype in ("ppc", "ppc_outer") and not abs(z2_num) < ppc.rho2_0:
        raise rd.fail(
            "controller.ppc.rho2_0",
            f"must exceed |theta_dot(0) + k1*eps1(0)| = "
            f"{abs(z2_num):.4g} rad/s (rho2(0) = {ppc.rho2_0!r})",
        )

    dist_raw = raw.get("disturbance", [])
    if not isinstance(dist_raw, list):
        raise rd.fail("disturbance", "must be an array of tables ([[disturbance]])")
    disturbances = []
    for i, dr in enumerate(dist_raw):
        prefix = f"disturbance.{i}."
        dr = rd.table(dr, f"disturbance.{i}")
        rd.known(dr, prefix, ("kind", *_DISTURBANCE))
        kind = rd.string(dr, "kind", prefix, "")
        if kind not in DISTURBANCE_KINDS:
            raise rd.fail(
                f"{prefix}kind", f"must be one of {', '.join(DISTURBANCE_KINDS)}, got {kind!r}"
            )
        vals = {f: rd.num(dr, k, prefix, 0.0) * s for k, (f, s) in _DISTURBANCE.items()}
        if "start_s" not in dr or "end_s" not in dr:
            raise rd.fail(f"{prefix}start_s", "start_s and end_s are required")
        if not vals["start"] < duration:
            raise rd.fail(
                f"{prefix}start_s", f"must be < duration_s = {duration!r}, got {vals['start']!r}"
            )
        if not 0 <= vals["start"] < vals["end"]:
            raise rd.fail(
                f"{prefix}end_s",
                f"must satisfy 0 <= start_s < end_s, got {vals['start']!r} and {vals['end']!r}",
            )
        wrong = [k for k in (("torque_nm",) if kind == "force" else ("fx_n", "fz_n")) if k in dr]
        if wrong:
            raise rd.fail(f"{prefix}{wrong[0]}", f"does not apply to kind {kind!r}")
        disturbances.append(Disturbance(kind=kind, **vals))

    ex = rd.table(raw.get("expect"), "expect")
    rd.known(ex, "expect.", ("inside_rho1", "ensemble", "min_pass_share", *_EXPECT))
    inside = ex.get("inside_rho1", True)
    if not isinstance(inside, bool):
        raise rd.fail("expect.inside_rho1", "must be true or false")
    evals: dict[str, Any] = {}
    for k, (f, s) in _EXPECT.items():
        v = rd.number(ex, k, "expect.", None, positive=True)
        if v is not None:
            evals[f] = v * s
    reference = _parse_reference(rd, raw.get("reference"), duration)
    if reference is None:
        for k in ("max_tracking_rms", "max_tracking_final"):
            if k in ex:
                raise rd.fail(f"expect.{k}", "needs a [reference] table to track")
    evals["ensemble"] = (
        _integer(rd, ex, "ensemble", "expect.", MAX_ENSEMBLE) if "ensemble" in ex else 1
    )
    if evals["ensemble"] < 1:
        raise rd.fail("expect.ensemble", f"must be >= 1, got {evals['ensemble']!r}")
    share = rd.number(ex, "min_pass_share", "expect.", 1.0, positive=True)
    if share is not None and not share <= 1.0:
        raise rd.fail("expect.min_pass_share", f"must be in (0, 1], got {share!r}")
    if share is not None and share < 1.0 and evals["ensemble"] < 2:
        raise rd.fail(
            "expect.min_pass_share", "needs an ensemble of 2 copies or more (expect.ensemble)"
        )
    evals["min_pass_share"] = share
    expect = Expect(inside_rho1=inside, **evals)
    motor = _parse_motor(rd, raw.get("motor"), plant)
    sensing = _parse_sensing(rd, raw, timestep)
    world = _parse_world(rd, raw, model, duration, plant)
    if world.is3d:
        _only_planar(rd, motor)

    return Scenario(
        name=name,
        description=description,
        tags=tuple(tags),
        duration=duration,
        timestep=timestep,
        control_period=control_period,
        initial=initial,
        plant=plant,
        controller=controller,
        disturbances=tuple(disturbances),
        expect=expect,
        source=source,
        text=text,
        **sensing,
        motor=motor,
        world=world,
        reference=reference,
    )


def _parse_reference(rd: _Reader, raw: Any, duration: float) -> Reference | None:
    """``[reference]``: ``kind`` and its ``[[reference.segment]]`` profiles (summed)."""
    if raw is None:
        return None
    t = rd.table(raw, "reference")
    rd.known(t, "reference.", ("kind", "segment"))
    kind = rd.string(t, "kind", "reference.", "")
    if kind not in REFERENCE_KINDS:
        raise rd.fail(
            "reference.kind", f"must be one of {', '.join(REFERENCE_KINDS)}, got {kind!r}"
        )
    entries = t.get("segment")
    if not isinstance(entries, list) or not entries:
        raise rd.fail(
            "reference.segment", "must be a non-empty array of tables ([[reference.segment]])"
        )
    if len(entries) > MAX_SEGMENTS:
        raise rd.fail("reference.segment", f"at most {MAX_SEGMENTS} segments, got {len(entries)}")
    return Reference(kind, tuple(_segment(rd, e, i, duration) for i, e in enumerate(entries)))


def _segment(rd: _Reader, raw: Any, i: int, duration: float) -> Segment:
    prefix = f"reference.segment.{i}."
    e = rd.table(raw, f"reference.segment.{i}")
    profile = rd.string(e, "profile", prefix, "")
    if profile not in PROFILES:
        raise rd.fail(f"{prefix}profile", f"must be one of {', '.join(PROFILES)}, got {profile!r}")
    keys = _PROFILE_KEYS[profile]
    rd.known(e, prefix, ("profile", *keys))
    for k in keys:
        if k not in e:  # not in the file: the line of its segment
            line = rd._line_of(f"reference.segment.{i}")
            raise ScenarioError(
                rd.source, f"{prefix}{k}", f"is required for profile {profile!r}", line
            )
    v = {k: rd.num(e, k, prefix, 0.0) for k in keys}
    start_key = "at_s" if profile == "step" else "from_s"
    start = v[start_key]
    if not 0.0 <= start < duration:
        raise rd.fail(
            f"{prefix}{start_key}", f"must be in [0, duration_s = {duration!r}), got {start!r}"
        )
    if profile == "step":
        return Segment(profile, value=v["value"], start=start, end=start)
    if profile == "ramp":
        if not v["to_s"] > start:
            raise rd.fail(f"{prefix}to_s", f"must be > from_s = {start!r}, got {v['to_s']!r}")
        return Segment(profile, rate=v["rate"], start=start, end=v["to_s"])
    if not v["duration_s"] > 0.0:
        raise rd.fail(f"{prefix}duration_s", f"must be > 0, got {v['duration_s']!r}")
    return Segment(profile, value=v["value"], start=start, end=start + v["duration_s"])


def _reference_of(d: dict[str, Any]) -> Reference | None:
    raw = d.get("reference")
    if raw is None:
        return None
    return Reference(raw["kind"], tuple(Segment(**s) for s in raw["segments"]))


# ---------------------------------------------------------------- sensing and estimation

# toml key -> (field, scale to SI/rad); per sensor
_GYRO = {
    "noise_density_deg_s_rthz": ("noise_density", _DEG),
    "bias_deg_s": ("bias", _DEG),
    "bias_random_walk_deg_s_rts": ("bias_random_walk", _DEG),
    "scale_error": ("scale_error", 1.0),
    "resolution_deg_s": ("resolution", _DEG),
}
_ACCEL = {
    "noise_density_m_s2_rthz": ("noise_density", 1.0),
    "bias_m_s2": ("bias", 1.0),
    "bias_random_walk_m_s2_rts": ("bias_random_walk", 1.0),
    "scale_error": ("scale_error", 1.0),
    "resolution_m_s2": ("resolution", 1.0),
}
_SAMPLING = ("rate_hz", "latency_samples", "dropout")
_ESTIMATOR = {
    "time_constant_s": ("time_constant", 1.0),
    "wheel_rate_cutoff_hz": ("wheel_rate_cutoff", 1.0),
    "accel_tilt_std_deg": ("accel_tilt_std", _DEG),
    "gyro_noise_deg_s_rthz": ("gyro_noise", _DEG),
    "bias_walk_deg_s_rts": ("bias_walk", _DEG),
    "wheel_accel_rad_s2_rthz": ("wheel_accel", 1.0),
    "accel_cutoff_hz": ("accel_cutoff", 1.0),
}
ESTIMATOR_TYPES = ("ideal", "complementary", "kalman")
MAX_LATENCY = 10_000  # samples: ten seconds at 1 kHz, far past any balancing law's margin


def _integer(rd: _Reader, raw: dict[str, Any], key: str, prefix: str, hi: int) -> int:
    v = raw.get(key, 0)
    if isinstance(v, bool) or not isinstance(v, int):
        raise rd.fail(f"{prefix}{key}", f"must be a whole number, got {type(v).__name__} {v!r}")
    if not 0 <= v <= hi:
        raise rd.fail(f"{prefix}{key}", f"must be between 0 and {hi}, got {v!r}")
    return v


def _channel(
    rd: _Reader, raw: Any, prefix: str, keys: dict[str, tuple[str, float]], timestep: float
) -> SensorChannel:
    """One ``[sensors.NAME]`` table (``keys`` its error model; the encoder's is counts)."""
    t = rd.table(raw, prefix.rstrip("."))
    encoder = not keys
    rd.known(t, prefix, (*keys, *_SAMPLING, *(("counts_per_rev",) if encoder else ())))
    vals: dict[str, Any] = {}
    for k, (f, scale) in keys.items():
        nonneg = f not in ("bias", "scale_error")
        vals[f] = rd.num(t, k, prefix, 0.0, nonneg=nonneg) * scale
    if vals.get("scale_error", 0.0) <= -1.0:
        raise rd.fail(f"{prefix}scale_error", f"must be > -1, got {vals['scale_error']!r}")
    if encoder:
        vals["counts_per_rev"] = _integer(rd, t, "counts_per_rev", prefix, 2**31)
        cpr = vals["counts_per_rev"]
        vals["resolution"] = 2 * math.pi / cpr if cpr else 0.0
    rate = rd.num(t, "rate_hz", prefix, 0.0, nonneg=True)
    if rate:
        period = round(1.0 / (rate * timestep))
        if period < 1 or abs(period * rate * timestep - 1.0) > 1e-9:
            raise rd.fail(
                f"{prefix}rate_hz",
                f"must divide the physics rate {1 / timestep:g} Hz into whole steps "
                f"(or be 0: every step), got {rate!r}",
            )
    dropout = rd.num(t, "dropout", prefix, 0.0, nonneg=True)
    if not dropout < 1.0:
        raise rd.fail(f"{prefix}dropout", f"must be a probability < 1, got {dropout!r}")
    latency = _integer(rd, t, "latency_samples", prefix, MAX_LATENCY)
    return SensorChannel(rate=rate, latency=latency, dropout=dropout, **vals)


def _parse_sensing(rd: _Reader, raw: dict[str, Any], timestep: float) -> dict[str, Any]:
    """The ``[sensors]`` and ``[estimator]`` tables: ``sensors=``, ``estimator=``."""
    est = rd.table(raw.get("estimator"), "estimator")
    rd.known(est, "estimator.", ("type", "custom", *_ESTIMATOR))
    etype = rd.string(est, "type", "estimator.", "ideal")
    if etype not in ESTIMATOR_TYPES and not re.fullmatch(r"[^:\s]+:[A-Za-z_]\w*", etype):
        raise rd.fail(
            "estimator.type",
            f"must be one of {', '.join(ESTIMATOR_TYPES)} or 'module:Class', got {etype!r}",
        )
    custom = rd.table(est.get("custom"), "estimator.custom")
    if custom and etype in ESTIMATOR_TYPES:
        raise rd.fail("estimator.custom", f"applies to a module:Class estimator, not {etype!r}")
    edef = EstimatorSpec()
    evals = {
        f: rd.num(est, k, "estimator.", getattr(edef, f) / scale, positive=True) * scale
        for k, (f, scale) in _ESTIMATOR.items()
    }
    estimator = EstimatorSpec(type=etype, custom=tuple(sorted(custom.items())), **evals)

    sn = rd.table(raw.get("sensors"), "sensors")
    rd.known(sn, "sensors.", ("seed", "gyro", "accelerometer", "encoder"))
    sensors = Sensors(
        enabled="sensors" in raw or etype != "ideal",
        seed=_integer(rd, sn, "seed", "sensors.", 2**32 - 1),
        **{
            name: _channel(rd, sn.get(name), f"sensors.{name}.", keys, timestep)
            for name, keys in (("gyro", _GYRO), ("accelerometer", _ACCEL), ("encoder", {}))
        },
    )
    return {"sensors": sensors, "estimator": estimator}


def _parse_motor(rd: _Reader, raw: Any, plant: PlantParams) -> MotorParams:
    """The ``[motor]`` table: every key checked against its physical range, on or off."""
    mo = rd.table(raw, "motor")
    rd.known(mo, "motor.", ("enabled", "motors", *_MOTOR))
    enabled = mo.get("enabled", False)
    if not isinstance(enabled, bool):
        raise rd.fail("motor.enabled", "must be true or false")
    motors = mo.get("motors", MotorParams.motors)
    if isinstance(motors, bool) or not isinstance(motors, int) or not 1 <= motors <= MAX_MOTORS:
        raise rd.fail("motor.motors", f"must be an integer in [1, {MAX_MOTORS}], got {motors!r}")
    defaults = MotorParams()
    values: dict[str, float] = {}
    for key, (name, low, high, unit) in _MOTOR.items():
        v = rd.num(mo, key, "motor.", getattr(defaults, name))
        if not low <= v <= high:
            where = f"[{low:g}, {high:g}] {unit}".rstrip()
            raise rd.fail(f"motor.{key}", f"must be in {where}, got {v!r}")
        values[name] = v
    if enabled and math.isfinite(plant.tau_max):
        # The motor's own limits bound the torque; a second, ideal clip would hide them.
        raise rd.fail(
            "plant.tau_max",
            "does not apply with motor.enabled = true (the motor's limits bound the torque)",
        )
    return MotorParams(enabled=enabled, motors=motors, **values)


# ---------------------------------------------------------------- the 3D model's world

# [world] tables: toml key -> (field of the segway_mj.world record, scale to SI/rad)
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
_HEADING = {"kp_nm_rad": ("kp", 1.0), "kd_nm_s_rad": ("kd", 1.0)}
_TURN = {"start_s": ("t_start", 1.0), "end_s": ("t_end", 1.0), "rate_deg_s": ("rate", _DEG)}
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


def _world_values(
    rd: _Reader,
    t: dict[str, Any],
    prefix: str,
    keys: dict[str, tuple[str, float]],
    required: tuple[str, ...],
    extra: tuple[str, ...] = (),
) -> dict[str, float]:
    """The numbers of one ``[world.*]`` table, in SI units, by field name."""
    rd.known(t, prefix, (*keys, *extra))
    for k in required:
        if k not in t:
            line = rd._line_of(prefix.rstrip("."))  # the table's line: the key is not there
            raise ScenarioError(
                rd.source, f"{prefix}{k}", f"is required ({', '.join(required)})", line
            )
    return {f: rd.num(t, k, prefix, 0.0) * scale for k, (f, scale) in keys.items() if k in t}


def _world_error(
    rd: _Reader, prefix: str, keys: dict[str, tuple[str, float]], exc: ParameterError
) -> ScenarioError:
    """A :mod:`segway_mj.world` record's ``ParameterError`` (``patch.x_max``) as the
    scenario's ``world.patch.0.x_max_m``."""
    name = exc.key.split(".", 1)[-1].split("[")[0]
    toml = next((k for k, (f, _) in keys.items() if f == name), None)
    if name == "force":
        toml = "fx_n"
    key = f"{prefix}{toml}" if toml else prefix.rstrip(".")
    return rd.fail(key, exc.rule)


def _world_tables(
    rd: _Reader, raw: Any, key: str, cls: Any, keys: dict[str, tuple[str, float]],
    required: tuple[str, ...], duration: float, time_key: str | None,
) -> tuple[Any, ...]:  # fmt: skip
    """An array of tables (``[[world.patch]]`` ...) as a tuple of ``cls`` records."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise rd.fail(key, f"must be an array of tables ([[{key}]])")
    out = []
    for i, entry in enumerate(raw):
        prefix = f"{key}.{i}."
        vals = _world_values(rd, rd.table(entry, f"{key}.{i}"), prefix, keys, required)
        if time_key is not None and not vals.get(keys[time_key][0], 0.0) < duration:
            raise rd.fail(f"{prefix}{time_key}", f"must be < duration_s = {duration!r}")
        if cls is wo.Push:
            force = (vals.pop("fx", 0.0), vals.pop("fy", 0.0), vals.pop("fz", 0.0))
            vals["force"] = force  # type: ignore[assignment]
        try:
            out.append(cls(**vals))
        except ParameterError as exc:
            raise _world_error(rd, prefix, keys, exc) from None
    return tuple(out)


def _world_table(
    rd: _Reader, raw: Any, key: str, cls: Any, keys: dict[str, tuple[str, float]],
    required: tuple[str, ...],
) -> Any:  # fmt: skip
    """A single ``[world.NAME]`` table as a ``cls`` record (None when absent)."""
    if raw is None:
        return None
    prefix = f"{key}."
    t = rd.table(raw, key)
    vals: dict[str, Any] = _world_values(
        rd, t, prefix, keys, required, ("seed",) if cls is wo.Bumps else ()
    )
    if cls is wo.Bumps:
        vals["seed"] = _integer(rd, t, "seed", prefix, 2**32 - 1)
    try:
        return cls(**vals)
    except ParameterError as exc:
        raise _world_error(rd, prefix, keys, exc) from None


def _parse_lean(rd: _Reader, raw: Any) -> wo.Lean | None:
    """``[world.lean]``: ``points_s_deg = [[t, angle], ...]``, the rider's lean profile."""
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
        return wo.Lean(tuple((float(a), float(b) * _DEG) for a, b in pts))  # type: ignore[union-attr]
    except ParameterError as exc:
        raise rd.fail("world.lean.points_s_deg", f"{exc.key}: {exc.rule}") from None


def _parse_heading(rd: _Reader, raw: Any, duration: float) -> wo.Heading | None:
    """``[world.heading]``: the heading controller (on by default) and its turns."""
    t = dict(rd.table(raw, "world.heading"))
    enabled = t.pop("enabled", True)
    if not isinstance(enabled, bool):
        raise rd.fail("world.heading.enabled", "must be true or false")
    turns_raw = t.pop("turn", None)
    default = wo.Heading()
    vals = _world_values(rd, t, "world.heading.", _HEADING, ())
    turns = _world_tables(
        rd, turns_raw, "world.heading.turn", dict, _TURN, ("start_s", "end_s", "rate_deg_s"),
        duration, "start_s",
    )  # fmt: skip
    if not enabled:
        if vals or turns:
            raise rd.fail("world.heading.enabled", "is false: the heading keys do not apply")
        return None
    try:
        return wo.Heading(
            kp=vals.get("kp", default.kp),
            kd=vals.get("kd", default.kd),
            turns=tuple((tr["t_start"], tr["t_end"], tr["rate"]) for tr in turns),
        )
    except ParameterError as exc:
        raise _world_error(rd, "world.heading.", {**_HEADING, **_TURN}, exc) from None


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
    payload = _world_table(
        rd, w.get("payload"), "world.payload", wo.Payload, _PAYLOAD, ("mass_kg",)
    )
    if payload is not None and not payload.drop_time < duration:
        raise rd.fail("world.payload.drop_time_s", f"must be < duration_s = {duration!r}")
    try:
        options = wo.WorldOptions(
            friction=rd.num(w, "friction", "world.", wo.WorldOptions.friction),
            patches=_world_tables(
                rd, w.get("patch"), "world.patch", wo.Patch, _PATCH,
                ("x_min_m", "x_max_m", "friction"), duration, None,
            ),
            slope=_world_table(rd, w.get("slope"), "world.slope", wo.Slope, _SLOPE, ("angle_deg",)),
            steps=_world_tables(
                rd, w.get("step"), "world.step", wo.Step, _STEP, ("x_m", "height_m"), duration, None
            ),
            bumps=_world_table(
                rd, w.get("bumps"), "world.bumps", wo.Bumps, _BUMPS,
                ("x_min_m", "x_max_m", "amplitude_m"),
            ),
            losses=_world_table(rd, w.get("losses"), "world.losses", wo.Losses, _LOSSES, ())
            or wo.Losses(),
            rider_changes=_world_tables(
                rd, w.get("rider_change"), "world.rider_change", wo.RiderChange, _RIDER_CHANGE,
                ("t_s", "mass_kg"), duration, "t_s",
            ),
            lean=_parse_lean(rd, w.get("lean")),
            payload=payload,
            pushes=_world_tables(
                rd, w.get("push"), "world.push", wo.Push, _PUSH, ("start_s", "end_s"), duration,
                "start_s",
            ),
        )  # fmt: skip
    except ParameterError as exc:  # the rules across tables (friction, change order)
        key = "world.rider_change" if exc.key.startswith("rider_change") else f"world.{exc.key}"
        raise rd.fail(key, exc.rule) from None
    try:
        wo.check_payload(options, plant)  # against the Segway of this plant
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


def _only_planar(rd: _Reader, motor: MotorParams) -> None:
    """What the 3D model takes differently: one clear error rather than a silent change."""
    if motor.enabled and motor.motors % 2 != 0:
        # Each wheel has its own motors: half of them each, which an odd count cannot give.
        raise rd.fail(
            "motor.motors",
            f'must be even on plant.model = "3d" (each wheel gets half), got {motor.motors!r}',
        )


def _world_of(d: dict[str, Any]) -> World:
    """The :class:`World` of a resolved record (one without ``world``: the planar model)."""
    if "world" not in d:
        return World()
    w = d["world"]
    o = dict(w["options"])
    lean = o.get("lean")
    payload, slope, bumps = o.get("payload"), o.get("slope"), o.get("bumps")
    options = wo.WorldOptions(
        friction=o["friction"],
        patches=tuple(wo.Patch(**p) for p in o.get("patches", ())),
        slope=wo.Slope(**slope) if slope else None,
        steps=tuple(wo.Step(**p) for p in o.get("steps", ())),
        bumps=wo.Bumps(**bumps) if bumps else None,
        losses=wo.Losses(**o.get("losses", {})),
        rider_changes=tuple(wo.RiderChange(**p) for p in o.get("rider_changes", ())),
        lean=wo.Lean(tuple(tuple(p) for p in lean["points"])) if lean else None,
        payload=wo.Payload(**payload) if payload else None,
        pushes=tuple(wo.Push(**{**p, "force": tuple(p["force"])}) for p in o.get("pushes", ())),
    )
    h = w.get("heading")
    heading = (
        wo.Heading(kp=h["kp"], kd=h["kd"], turns=tuple(tuple(t) for t in h["turns"])) if h else None
    )
    return World(model=w["model"], options=options, heading=heading)


# ---------------------------------------------------------------- overrides and the registry


def check_name(name: Any, source: str) -> str:
    """``name`` if it is a valid scenario or sweep name, else a :class:`ScenarioError`."""
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name):
        raise ScenarioError(
            source, "name", f"must be letters, digits, '-', '_' or '.', got {name!r}"
        )
    return name


def _parse_value(text: str) -> Any:
    value = _VALUES_READ.get(text)
    if value is not None:
        return value
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # a bare word such as lqr or my_pd:PD
    if type(value) in _SCALARS:  # an array or a table is the run's own: a later --set may edit it
        if len(_VALUES_READ) >= _VALUES_KEPT:
            _VALUES_READ.clear()
        _VALUES_READ[text] = value
    return value


# --set values already read (text -> number, string or boolean): a sweep's runs repeat them.
_VALUES_READ: dict[str, Any] = {}
_VALUES_KEPT = 65536


def overlay_assignments(path: str | Path) -> list[str]:
    """The ``KEY=VALUE`` assignments of an overlay file (``--set-file``): a TOML file of
    scenario tables (e.g. ``[controller.pid]`` gains written by ``segway-mj tune``), applied
    like as many ``--set``. Arrays of tables (``[[disturbance]]``) are not overlays."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ScenarioError(source, "file", f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise ScenarioError(source, "file", "is not UTF-8 text") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "file", f"is not valid TOML ({exc})") from None
    out: list[str] = []

    def walk(node: dict[str, Any], prefix: str) -> None:
        for key, value in node.items():
            dotted = f"{prefix}{key}"
            if isinstance(value, dict):
                walk(value, dotted + ".")
            elif isinstance(value, list) and any(isinstance(v, dict) for v in value):
                raise ScenarioError(source, dotted, "an overlay holds tables of values, not arrays")
            else:
                out.append(f"{dotted}={_toml_value(value)}")

    walk(raw, "")
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def apply_set(raw: dict[str, Any], assignment: str) -> None:
    """Apply one ``--set KEY=VALUE`` (dotted key, TOML value) to the raw scenario dict."""
    key, sep, value = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError("--set", assignment, "expected KEY=VALUE, e.g. plant.m=40")
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError("--set", key, "empty part in the dotted key")
    node: Any = raw
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(
                    "--set", key, f"{'.'.join(parts[:i])} has no entry {part} (add it in the file)"
                )
            node = node[int(part)]
        else:
            if part == "disturbance" and part not in node:
                raise ScenarioError(
                    "--set", key, "the scenario has no [[disturbance]] (add one in the file)"
                )
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, (dict, list)):
                raise ScenarioError("--set", key, f"{'.'.join(parts[: i + 1])} is not a table")
            node = nxt
    if isinstance(node, list):
        raise ScenarioError("--set", key, "cannot replace a whole array entry")
    node[parts[-1]] = _parse_value(value.strip())


def known_scenarios(directory: Path = SCENARIO_DIR) -> dict[str, Path]:
    return {p.stem: p for p in sorted(directory.glob("*.toml"))}


def resolve_path(ref: str, directory: Path = SCENARIO_DIR, kind: str = "scenario") -> Path:
    """A name from the registry folder, or a path to a TOML file."""
    if ref.endswith(".toml") or "/" in ref:
        path = Path(ref)
        if not path.is_file():
            raise ScenarioError(ref, "file", f"no such {kind} file")
        return path
    known = known_scenarios(directory)
    if ref not in known:
        raise ScenarioError(ref, "name", f"unknown {kind} (known: {', '.join(known)})")
    return known[ref]


def read_toml(path: Path) -> tuple[str, dict[str, Any]]:
    """The file's text and its parsed table; unreadable or malformed input is a ScenarioError."""
    source = str(path)
    try:
        # utf-8-sig: an editor's byte-order mark is not part of the TOML.
        text = path.read_text(encoding="utf-8-sig")
        return text, tomllib.loads(text)
    except OSError as exc:
        raise ScenarioError(source, "file", f"cannot read: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise ScenarioError(source, "file", "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise ScenarioError(
            source, "toml", f"malformed TOML: {exc}", int(m.group(1)) if m else None
        ) from None


def load(
    ref: str | Path,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
    directory: Path = SCENARIO_DIR,
) -> Scenario:
    """Load, override and validate a scenario; raises :class:`ScenarioError` on bad input."""
    path = Path(ref) if isinstance(ref, Path) else resolve_path(ref, directory)
    text, raw = read_toml(path)
    return load_raw(raw, str(path), text, overrides, controller=controller)


def load_over(
    raw: dict[str, Any],
    source: str,
    text: str,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
) -> Scenario:
    """:func:`load_raw` that leaves ``raw`` as it is (a base read once, made with each run's
    overrides): only the tables the overrides reach are copied, not the whole file."""
    return load_raw(
        _copied_along(raw, overrides, controller is not None),
        source,
        text,
        overrides,
        controller=controller,
    )


def _copied_along(
    raw: dict[str, Any], overrides: list[str] | tuple[str, ...], controller: bool
) -> dict[str, Any]:
    """``raw`` with every table and array on the path of an override (and ``controller``
    when ``--controller`` sets its type) copied: what :func:`apply_set` changes is a copy,
    the rest is shared (parsing reads it, never changes it)."""
    top = dict(raw)
    copied = {id(top)}
    paths = [a.partition("=")[0].strip().split(".")[:-1] for a in overrides]
    if controller:
        paths.append(["controller"])
    for parts in paths:
        node: Any = top
        for part in parts:
            at: str | int = part
            if isinstance(node, dict):
                child = node.get(part)
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                at = int(part)
                child = node[at]
            else:
                break
            if not isinstance(child, (dict, list)):
                break  # apply_set makes a new table or names the error
            if id(child) not in copied:
                child = type(child)(child)
                copied.add(id(child))
                node[at] = child
            node = child
    return top


def load_raw(
    raw: dict[str, Any],
    source: str,
    text: str,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    controller: str | None = None,
) -> Scenario:
    """:func:`load` of a file already read (``raw`` its parsed table, changed in place)."""
    for assignment in overrides:
        apply_set(raw, assignment)
    if controller is not None:
        raw.setdefault("controller", {})
        if not isinstance(raw["controller"], dict):
            raise ScenarioError(source, "controller", "must be a table")
        raw["controller"]["type"] = controller
    try:
        return _parse(raw, source, text)
    except ScenarioError as exc:
        if controller is not None and exc.key == "controller.type":
            raise ScenarioError("--controller", controller, exc.rule) from None
        if any(a.split("=")[0].strip() == exc.key for a in overrides):
            raise ScenarioError("--set", exc.key, exc.rule) from None
        if overrides:  # the file's value may be fine on its own: say what it was combined with
            raise ScenarioError(
                exc.source, exc.key, f"{exc.rule} (with --set {' '.join(overrides)})", exc.line
            ) from None
        raise


def load_all(directory: Path = SCENARIO_DIR) -> list[Scenario]:
    return [load(p, directory=directory) for p in known_scenarios(directory).values()]


def _design_plant(record: dict[str, Any] | None) -> PlantParams:
    if record is None:  # a log written before design plants were declared
        return PlantParams()
    values = dict(record)
    if values.get("tau_max") is None:
        values["tau_max"] = math.inf
    return PlantParams(**values)


def from_resolved(resolved: dict[str, Any], *, source: str = "<log>", text: str = "") -> Scenario:
    """Rebuild a :class:`Scenario` from :meth:`Scenario.resolved` (as stored in a log)."""
    try:
        d = dict(resolved)
        plant = dict(d["plant"])
        if plant.get("tau_max") is None:
            plant["tau_max"] = math.inf
        c = d["controller"]
        return Scenario(
            name=d["name"],
            description=d["description"],
            tags=tuple(d["tags"]),
            duration=d["duration"],
            timestep=d["timestep"],
            control_period=d["control_period"],
            initial=Initial(**d["initial"]),
            plant=PlantParams(**plant),
            controller=ControllerSpec(
                c["type"],
                PPCGains(**c["ppc"]),
                LQRWeights(**c["lqr"]),
                tuple(sorted(c.get("custom", {}).items())),
                tuple(c.get("gains", {}).items()),
                _design_plant(c.get("design_plant")),
            ),
            disturbances=tuple(Disturbance(**x) for x in d["disturbances"]),
            expect=Expect(**d["expect"]),
            source=source,
            text=text,
            **_sensing_of(d),
            motor=MotorParams(**d.get("motor", {})),
            world=_world_of(d),
            reference=_reference_of(d),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ScenarioError(
            source, "parameters", f"not a segway-mj scenario record ({exc})"
        ) from None
