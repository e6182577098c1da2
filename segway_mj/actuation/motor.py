r"""The wheel motors' drive: the voltage that gives the commanded torque, within the motor's limits.

MuJoCo's ``dcmotor`` actuator (MuJoCo 4) is the motor: terminal voltage in, back-EMF,
winding resistance, the current limit (its ``saturation``) and the winding's L/R lag (its
``inductance``) inside ``mj_step``; dry and viscous friction are the wheel joint's
``frictionloss`` and ``damping``. What it lacks is written here: the drive that turns the
law's wheel torque into a voltage, and the gearbox's efficiency.

The ``motors`` identical motors of the axle turn together in the planar model, so they are
one equivalent motor (:func:`equivalent`; on the 3D model each wheel's half of them is one,
driven on its own from its own speed): constant $K$, resistance $R = R_1/n$, current
limit $I = n I_1$, inductance $L = L_1/n$ (the same time constant). Through a gearbox of
ratio $N$ and efficiency $\eta$ the wheel gets $\tau = \eta N K i$ and the motor turns at
$N\omega$, $\omega$ the wheel's speed relative to the body. The drive (:func:`drive`), at
every physics step, asks for the current $i^* = \mathrm{clip}(\tau_{cmd}/(\eta N K), \pm I)$
and applies

$$v = \mathrm{clip}(R\, i^* + K N \omega,\ \pm V_{supply}),$$

which gives $i = (v - K N \omega)/R$ (after the lag $L/R$, if any): the commanded torque
exactly while neither limit is reached, the most the motor can give at that speed past it.

Efficiency: MuJoCo's transmission (``gear``) scales torque and speed alike, so it cannot
lose power. The actuator's ``gear`` is $\eta N$ (the torque the wheel gets) and the drive
adds to its voltage input the back-EMF this leaves out, $(1-\eta) K N \omega$: MuJoCo's
current is then the motor's, and its ``actuator_force`` times ``gear`` the wheel torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from segway_mj.scenario.motor import MotorParams

SIGNAL_UNITS = {
    "motor_tau_cmd": "N·m",
    "motor_tau": "N·m",
    "motor_current": "A",
    "motor_voltage": "V",
    "motor_power": "W",
    "motor_voltage_limited": "1",
    "motor_current_limited": "1",
}
"""What the drive logs at each control step: the wheel torque commanded and the one the
motors give (MuJoCo's ``actuator_force`` times ``gear``), the current of all motors and their
terminal voltage, the electrical power drawn from the battery (negative: regenerating), and
1.0 where the voltage (the supply) or the current limit held the torque back."""

SIGNALS = tuple(SIGNAL_UNITS)
TAU_CMD, TAU, CURRENT, VOLTAGE, POWER, VOLTAGE_LIMITED, CURRENT_LIMITED = range(len(SIGNALS))

# The drive's parameters, in this order (:func:`params`).
P_K, P_R, P_I, P_V, P_N, P_ETA, P_DECAY = range(7)
N_PARAMS = 7
# The actuation stage's region (segway_mj/native/kernel.py): the parameters, then its memory,
# the law's torque held between control steps and a buffer for the winding's current.
HELD, CURRENT_NOW = N_PARAMS, N_PARAMS + 1
REGION = N_PARAMS + 2
MOTOR = 1  # the actuation stage's kind for the DC motor (0: the ideal torque)
# On the 3D model each wheel has its own motors and drive (segway_mj.world.stage): the region
# holds one wheel's parameters (both wheels' are the same), the common torque held, then
# each wheel's signals of the step (left, then right; SIGNALS order).
WHEEL_OUT = REGION
REGION3D = WHEEL_OUT + 2 * len(SIGNALS)
WHEEL_SIGNAL_UNITS = {
    f"motor_{what}_{side}": SIGNAL_UNITS[f"motor_{what}"]
    for side in ("left", "right")
    for what in ("tau", "current", "voltage")
}
"""The 3D model's drive logs, beside :data:`SIGNALS` (there: the torque and current of both
wheels' motors together, their mean voltage, the power of both, 1.0 where either wheel's
limit held it back), each wheel's own torque, current and terminal voltage."""
ACT = 8  # mjtState's mjSTATE_ACT: the actuators' activations (the dcmotor's current)


@dataclass(frozen=True)
class Equivalent:
    """The one motor that stands for the ``motors`` of the axle, and its friction at the wheel.

    ``k`` N·m/A, ``resistance`` Ω, ``current_limit`` A, ``inductance`` H, ``gear`` (MuJoCo's:
    efficiency times the ratio), ``ratio``, ``efficiency``; ``frictionloss`` N·m and
    ``damping`` N·m·s/rad on the wheel joint (each motor's, through the ratio).
    """

    k: float
    resistance: float
    current_limit: float
    inductance: float
    gear: float
    ratio: float
    efficiency: float
    supply: float
    frictionloss: float
    damping: float


def equivalent(motor: MotorParams, wheels: int = 1) -> Equivalent:
    """The equivalent motor of ``motor.motors`` identical motors in parallel on one shaft,
    or, with ``wheels`` 2 (the 3D model: each wheel its own shaft), of each wheel's share."""
    n = motor.motors if wheels == 1 else motor.motors / wheels
    return Equivalent(
        k=motor.k,
        resistance=motor.resistance / n,
        current_limit=motor.current_limit * n,
        inductance=motor.inductance / n,
        gear=motor.efficiency * motor.gear,
        ratio=motor.gear,
        efficiency=motor.efficiency,
        supply=motor.supply,
        frictionloss=n * motor.gear * motor.coulomb,
        damping=n * motor.gear**2 * motor.viscous,
    )


def params(motor: MotorParams, timestep: float, wheels: int = 1) -> np.ndarray:
    """The drive's parameter vector for one run (``P_*`` order), of one wheel's motors when
    ``wheels`` is 2 (:func:`equivalent`)."""
    e = equivalent(motor, wheels)
    # MuJoCo integrates the current exactly over a step: i' = i_ss + (i - i_ss) e^(-dt R/L).
    decay = math.exp(-timestep * e.resistance / e.inductance) if e.inductance > 0 else 0.0
    return np.array(
        [e.k, e.resistance, e.current_limit, e.supply, e.ratio, e.efficiency, decay], dtype=float
    )


@njit(cache=True, nogil=True)
def drive(par: Any, tau_cmd: float, omega: float, current: float, out: Any) -> float:
    """The dcmotor's voltage input for one physics step, and what the motors then give.

    ``tau_cmd``: the law's wheel torque, N·m; ``omega``: the wheel's speed relative to the
    body, rad/s; ``current``: the motors' current at the start of the step, A (used with an
    inductance only). Fills ``out`` (:data:`SIGNALS`) with this step's values, computed as
    MuJoCo computes them (``tests/test_motor.py`` holds them to its ``actuator_force``).
    """
    k, r, i_max, v_max = par[P_K], par[P_R], par[P_I], par[P_V]
    ratio, eta, decay = par[P_N], par[P_ETA], par[P_DECAY]
    i_ask = tau_cmd / (eta * ratio * k)
    current_limited = abs(i_ask) > i_max
    i_ask = min(max(i_ask, -i_max), i_max)
    emf = k * ratio * omega
    v_ask = r * i_ask + emf
    voltage_limited = abs(v_ask) > v_max
    v = min(max(v_ask, -v_max), v_max)
    i_steady = (v - emf) / r
    i = i_steady + (current - i_steady) * decay
    # MuJoCo's saturation clamps the torque (where the supply, not the drive, pushes the
    # current past the limit: a wheel driven backward against the voltage).
    force = min(max(k * i, -k * i_max), k * i_max)
    if abs(k * i) > k * i_max:
        current_limited = True
    out[TAU_CMD] = tau_cmd
    out[TAU] = eta * ratio * force
    out[CURRENT] = i
    out[VOLTAGE] = v
    out[POWER] = v * i
    out[VOLTAGE_LIMITED] = 1.0 if voltage_limited else 0.0
    out[CURRENT_LIMITED] = 1.0 if current_limited else 0.0
    return v - (1.0 - eta) * emf
