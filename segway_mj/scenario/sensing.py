"""``[sensors]`` and ``[estimator]``: each sensor's errors and sampling, and what turns the
measurements into the law's state (:mod:`segway_mj.sensing`)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from segway_mj.scenario.reader import _DEG, _integer, _Reader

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
# The [estimator] keys each type reads (ideal and a module:Class estimator: none of them).
_USES = {
    "complementary": ("time_constant_s", "wheel_rate_cutoff_hz", "accel_cutoff_hz"),
    "kalman": (
        "accel_tilt_std_deg",
        "gyro_noise_deg_s_rthz",
        "bias_walk_deg_s_rts",
        "wheel_accel_rad_s2_rthz",
        "accel_cutoff_hz",
    ),
}
MAX_LATENCY = 10_000  # samples: ten seconds at 1 kHz, far past any balancing law's margin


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
    uses = _USES.get(etype, ())  # each value checked first: a bad one is named as such
    for k in _ESTIMATOR:
        if k in est and k not in uses:
            raise rd.fail(
                f"estimator.{k}",
                f"does not apply to estimator.type = {etype!r} (it reads "
                f"{', '.join(uses) or 'none of the [estimator] keys'})",
            )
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
