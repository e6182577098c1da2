"""The sensing and estimator stages a scenario configures, laid out for the workspace."""

from __future__ import annotations

import math

import numpy as np

from segway_mj.pipeline.stage import Stage
from segway_mj.scenario import Scenario, SensorChannel
from segway_mj.sensing import estimators as es
from segway_mj.sensing import sensors as ss


def _period(c: SensorChannel, timestep: float) -> int:
    """Physics steps between two samples of ``c``."""
    return max(1, round(1.0 / (c.rate * timestep))) if c.rate else 1


def _channel(
    source: int,
    c: SensorChannel,
    timestep: float,
    *,
    floor: bool,
    output: int,
    weight: float = 1.0,
) -> np.ndarray:
    """One channel's slots (see :mod:`segway_mj.sensing.sensors`) and its ring: it reads
    ``sensordata[source]`` and delivers to signal ``output`` (``weight``: its share of a
    mean there)."""
    period = _period(c, timestep)
    interval = period * timestep  # s between two samples
    slots = np.zeros(ss.CHANNEL + c.latency + 1)
    slots[ss.SOURCE], slots[ss.PERIOD], slots[ss.LATENCY] = source, period, c.latency
    # White noise of density n sampled every `interval`: σ = n·√(1/interval) (what a sensor
    # with a bandwidth of half its sample rate delivers); the bias walks n_b·√interval.
    slots[ss.SIGMA] = c.noise_density / math.sqrt(interval)
    slots[ss.BIAS], slots[ss.WALK] = c.bias, c.bias_random_walk * math.sqrt(interval)
    slots[ss.SCALE], slots[ss.LSB] = 1.0 + c.scale_error, c.resolution
    slots[ss.FLOOR], slots[ss.DROPOUT] = float(floor), c.dropout
    slots[ss.OUTPUT], slots[ss.WEIGHT] = output, weight
    return slots


def sensing(scenario: Scenario) -> Stage:
    """The sensing stage of ``scenario``: off unless its ``[sensors]`` table (or an
    estimator other than ``ideal``) turns it on. On the 3D model each wheel's encoder is a
    channel (the same ``[sensors.encoder]`` keys, its own draws) and ``encoder`` their mean."""
    sn = scenario.sensors
    if not sn.enabled:
        return Stage()
    dt = scenario.timestep
    src = ss.SOURCES3D if scenario.world.is3d else ss.SOURCES
    chans = [
        _channel(src[ss.GYRO], sn.gyro, dt, floor=False, output=ss.GYRO),
        _channel(src[ss.ACCEL_X], sn.accelerometer, dt, floor=False, output=ss.ACCEL_X),
        _channel(src[ss.ACCEL_Z], sn.accelerometer, dt, floor=False, output=ss.ACCEL_Z),
    ]
    if scenario.world.is3d:
        chans += [
            _channel(src[ss.ENCODER + i], sn.encoder, dt, floor=True, output=ss.ENCODER, weight=0.5)
            for i in range(2)
        ]
    else:
        chans.append(_channel(src[ss.ENCODER], sn.encoder, dt, floor=True, output=ss.ENCODER))
    head = np.zeros(2 + len(chans))
    head[0], head[1] = sn.seed, len(chans)
    at = len(head)
    for i, c in enumerate(chans):
        head[2 + i] = at
        at += len(c)
    return Stage(kind=1, data=np.concatenate([head, *chans]), signals=ss.NAMES, units=ss.UNITS)


def estimator(scenario: Scenario) -> Stage:
    """The estimator stage of ``scenario``: ``ideal`` (kind 0, the true state, no signals),
    a built-in filter, or a Python one (:data:`~segway_mj.sensing.estimators.EXTERNAL`)."""
    spec = scenario.estimator
    if spec.type == "ideal":
        return Stage()
    p = np.zeros(es.SIZE)
    dt = scenario.control_period
    p[es.DT] = dt
    p[es.RADIUS], p[es.GRAVITY] = scenario.plant.r, scenario.plant.g
    p[es.ACC_LOWPASS] = 1.0 - math.exp(-2.0 * math.pi * spec.accel_cutoff * dt)
    p[es.HOLD] = scenario.hold
    p[es.IMU_PERIOD] = _period(scenario.sensors.accelerometer, scenario.timestep)
    p[es.ENCODER_PERIOD] = _period(scenario.sensors.encoder, scenario.timestep)
    if spec.type == "complementary":
        kind = es.COMPLEMENTARY
        p[es.P1] = spec.time_constant / (spec.time_constant + dt)
        p[es.P2] = 1.0 - math.exp(-2.0 * math.pi * spec.wheel_rate_cutoff * dt)
    elif spec.type == "kalman":
        kind = es.KALMAN
        # Discrete process noise over one control period, from continuous densities.
        p[es.P1] = spec.gyro_noise**2 * dt
        p[es.P2] = spec.bias_walk**2 * dt
        p[es.P3] = spec.accel_tilt_std**2
        p[es.P4] = spec.wheel_accel**2
        step = scenario.sensors.encoder.resolution
        p[es.P5] = step**2 / 12.0 + 1e-12  # a count's uniform rounding error (+ a floor)
    else:
        kind = es.EXTERNAL
    return Stage(kind=kind, data=p, signals=es.NAMES, units=es.UNITS)
