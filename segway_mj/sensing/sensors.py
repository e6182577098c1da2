r"""The sensing stage, compiled: MuJoCo's ideal sensor readings -> what real sensors deliver.

Each channel (gyro pitch rate, accelerometer x and z, wheel encoder) is sampled every
``period`` physics steps and held in between; a sample is

.. math:: y = (1 + s)\,x + b_0 + b_k + \sigma\,n_k, \qquad b_{k+1} = b_k + \sigma_b\,w_k

(``x`` MuJoCo's reading, ``s`` the scale error, ``b_0`` the bias, ``b_k`` the bias random
walk, ``n_k``, ``w_k`` standard normal draws), quantised to its grid (rounded for the IMU's
ADC, floored to whole counts for the encoder), delayed by ``latency`` whole samples, and lost
with probability ``dropout`` (the last delivered value is then held). On the 3D model each
wheel's encoder is a channel of its own, and the ``encoder`` signal their mean. The draws come from
numba's generator, which is per thread: the stage seeds it at the first step of every run,
so a run gives the same samples whatever thread runs it.

Region layout (float64; built by :mod:`segway_mj.sensing.stages`): ``[seed, n_channels,
offset of channel 0, ...]``, then per channel ``CHANNEL`` slots and a ring of ``latency + 1``
samples. The stage's signals are the delivered measurements, held: one per channel (the 3D
model's two encoder channels deliver to one, their mean).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

# Channel slots: parameters ...
SOURCE = 0  # index into sensordata
PERIOD = 1  # physics steps between samples
LATENCY = 2  # whole samples of delay
SIGMA = 3  # white noise standard deviation per sample
BIAS = 4  # constant bias
WALK = 5  # standard deviation of the bias random walk's step per sample
SCALE = 6  # 1 + scale error
LSB = 7  # quantisation step (0: none)
FLOOR = 8  # 1: floor to the grid (whole encoder counts), 0: round (an ADC)
DROPOUT = 9  # probability that a sample is lost
OUTPUT = 10  # the stage's signal the channel delivers to
WEIGHT = 11  # 1: it is that signal; else its share of a mean (the 3D model's two encoders)
# ... and memory
WALKED = 12  # the bias random walk's current value
HEAD = 13  # the ring's next slot
TAKEN = 14  # samples taken so far
DELIVERED = 15  # the last sample delivered
CHANNEL = 16  # slots before the ring

GYRO, ACCEL_X, ACCEL_Z, ENCODER = 0, 1, 2, 3
NAMES = ("gyro", "accel_x", "accel_z", "encoder")
# Where each channel's reading is in ``sensordata`` (models/segway.xml: imu_gyro (3),
# imu_accel (3), wheel_encoder (1)): the pitch rate is the gyro's y, the accelerometer's
# x and z; tests/test_sensing.py checks them against the compiled model.
SOURCES = (1, 3, 5, 6)
UNITS = ("rad/s", "m/s²", "m/s²", "rad")
# On the 3D model (models/segway3d.xml: imu_gyro, imu_accel, wheel_left_encoder,
# wheel_right_encoder, then the wheels' touch sensors) the IMU reads the chassis' own motion
# and each wheel has its encoder (its hinge: the angle relative to the chassis); the
# ``encoder`` signal is the mean of both as delivered, the law's wheel state as on the
# real machine. tests/test_sensing3d.py checks these against the compiled model.
SOURCES3D = (1, 3, 5, 6, 7)


@njit(cache=True, nogil=True)
def _sample_channel(c: Any, x: float) -> tuple[bool, float]:
    """One sample of channel ``c`` (its slots and ring) of the ideal reading ``x``: whether
    it is delivered, and the delivered (delayed) value."""
    if c[WALK] > 0.0:
        c[WALKED] += c[WALK] * np.random.standard_normal()
    y = c[SCALE] * x + c[BIAS] + c[WALKED]
    if c[SIGMA] > 0.0:
        y += c[SIGMA] * np.random.standard_normal()
    lsb = c[LSB]
    if lsb > 0.0:
        y = lsb * (math.floor(y / lsb) if c[FLOOR] != 0.0 else round(y / lsb))
    n = int(c[LATENCY]) + 1
    ring = c[CHANNEL : CHANNEL + n]
    if c[TAKEN] == 0.0:
        ring[:] = y  # before `latency` samples exist, the first one stands in for them
    head = int(c[HEAD])
    ring[head] = y
    head = (head + 1) % n
    c[HEAD] = head
    c[TAKEN] += 1.0
    if c[DROPOUT] > 0.0 and np.random.random() < c[DROPOUT] and c[TAKEN] > 1.0:
        return False, 0.0
    return True, ring[head]  # the oldest sample in the ring: `latency` samples ago


@njit(cache=True, nogil=True)
def sample(p: Any, sd: Any, out: Any, k: int) -> None:
    """Sample every channel due at physics step ``k`` from ``sd`` (``d.sensordata``) into
    ``out`` (the delivered measurements, held between samples)."""
    if k == 0:
        np.random.seed(int(p[0]))
    n = int(p[1])
    mixed = False
    for i in range(n):
        at = int(p[2 + i])
        c = p[at : at + CHANNEL + int(p[at + LATENCY]) + 1]
        if k % int(c[PERIOD]) != 0:
            continue
        delivered, y = _sample_channel(c, sd[int(c[SOURCE])])
        if delivered:
            c[DELIVERED] = y
            if c[WEIGHT] == 1.0:
                out[int(c[OUTPUT])] = y
        if c[WEIGHT] != 1.0:
            mixed = True
    if mixed:  # a mean of channels (all sampled at this step): of what each last delivered
        for i in range(n):
            c = p[int(p[2 + i]) :]
            if c[WEIGHT] != 1.0:
                out[int(c[OUTPUT])] = 0.0
        for i in range(n):
            c = p[int(p[2 + i]) :]
            if c[WEIGHT] != 1.0:
                out[int(c[OUTPUT])] += c[WEIGHT] * c[DELIVERED]
