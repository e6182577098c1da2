r"""One episode of a scenario, one control period at a time, on the compiled step body.

An episode holds the run's plant (the planar :class:`~segway_mj.plant.Plant` or the 3D
:class:`~segway_mj.world.plant3d.Segway3D`, built by :func:`segway_mj.sim.run_plant`) and a
workspace laid out for a Python controller (:func:`segway_mj.native.workspace.external`),
and steps it exactly as ``segway-mj run`` steps a ``module:Class`` controller
(``sim.python_driver``, the ``loop`` hook): the observation is what that controller
would be called with (:func:`segway_mj.sim.estimate_now` where it gets an estimate or the
3D model's planar-equivalent state), the torque goes in the ``EXTERNAL_U`` slot,
:func:`~segway_mj.native.kernel.advance_held` runs one control period of physics steps, and
the scripted edits of a 3D model (a rider stepping off or on, a payload's drop) are made
between two periods by the run's own schedule (:class:`segway_mj.sim.ModelEdits`). The same
torques therefore give the same run, bit for bit.

The reward of one control step (every weight declared in :data:`REWARD_WEIGHTS`):

.. math::

    r = 1 - \min\big(1,\ (\theta/\rho_1(t))^2 + w_\theta\,\theta^2 + w_\tau\,a^2
        + w_v\,v^2 + w_x\,x^2\big)

with θ (rad), v (m/s), x (m) the true state after the step, ρ1 the scenario's envelope
and a ∈ [-1, 1] the action (the torque over the torque scale): +1 for staying up, less
a penalty for using up the envelope, for tilt, torque and drift. The penalty is capped
at 1, so r ∈ [0, 1]: a step up is never worth less than the fall that ends the episode.
"""

from __future__ import annotations

import ctypes
import math
import numbers
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import _helperlib, njit

from segway_mj import sim
from segway_mj.native import kernel as kn
from segway_mj.native import workspace
from segway_mj.pipeline.mjapi import as_ptr, timers_off
from segway_mj.scenario import Scenario

REWARD_WEIGHTS = {"theta": 4.0, "torque": 0.1, "v": 0.1, "x": 0.01}
"""w_θ (1/rad²), w_τ (1), w_v (s²/m²), w_x (1/m²) of the reward (module docstring)."""

# Why an episode ended (``info["end"]``); "" while it runs. The compiled code returns the
# index into ENDS.
RUNNING, FELL, LEFT_RHO1, DIVERGED, TIME_UP = "", "fell", "left_rho1", "diverged", "time_up"
ENDS = (RUNNING, FELL, LEFT_RHO1, DIVERGED, TIME_UP)


@njit(cache=True, nogil=True)
def step_reward(
    theta: float, v: float, x: float, a: float, rho1: float, w: Any
) -> float:  # pragma: no cover - compiled
    """The reward of one control step (module docstring); ``w``: the weights in the order
    of :data:`REWARD_WEIGHTS`. Compiled, so the single and the vector env agree exactly."""
    q = theta / rho1
    penalty = q * q + w[0] * theta * theta + w[1] * a * a + w[2] * v * v + w[3] * x * x
    return 1.0 - min(penalty, 1.0)


@njit(cache=True, nogil=True)
def rho1_at(ws: Any) -> float:  # pragma: no cover - compiled
    """ρ1 at the workspace's current step, as the kernel's statistics compute it."""
    t = int(ws[kn.K]) * ws[kn.DT]
    return (ws[kn.RHO1_0] - ws[kn.RHO1_INF]) * math.exp(-ws[kn.L1] * t) + ws[kn.RHO1_INF]


@njit(cache=True, nogil=True)
def end_of_period(
    m_address: int, d_address: int, ws: Any, steps: int, st: Any
) -> int:  # pragma: no cover - compiled
    """The true state after a control period into ``st`` (time, x, θ, φ, ẋ, θ', φ', as the
    kernel reads it: on the 3D model the plant stage's planar-equivalent state) and why the
    episode ends there, an index into :data:`ENDS`: the kernel stopped the run, the state
    left the finite range the kernel allows (or MuJoCo reset it), a fall (|θ| or the 3D
    model's |roll| reached 90°: the kernel would stop at the next step), the envelope
    (|θ| ≥ ρ1), the scenario's last step (``steps``)."""
    roll = kn.read_state(as_ptr(m_address), as_ptr(d_address), ws, st)
    if ws[kn.STOP] != 0.0:
        return 1 if int(ws[kn.STOP]) == kn.STOP_FELL else 3
    for j in range(1, 7):
        if not abs(st[j]) < kn.MAX_STATE:
            return 3
    k = int(ws[kn.K])
    if k > 0 and st[0] < 0.5 * k * ws[kn.DT]:  # MuJoCo reset the data: its state blew up
        return 3
    theta = st[2]
    if not (abs(theta) < kn.FALL_ANGLE and abs(roll) < kn.FALL_ANGLE):
        return 1
    if not abs(theta) < rho1_at(ws):
        return 2
    return 4 if k >= steps else 0


@njit(cache=True, nogil=True)
def read_true(m_address: int, d_address: int, ws: Any, st: Any) -> float:  # pragma: no cover
    """The true state into ``st`` (as :func:`end_of_period`); returns the roll (rad)."""
    return kn.read_state(as_ptr(m_address), as_ptr(d_address), ws, st)


@njit(cache=True, nogil=True)
def true_observation(st: Any, obs: Any) -> None:  # pragma: no cover - compiled
    """(θ, θ', θw, θw') of the state ``st`` into ``obs`` (zeros when not finite)."""
    th, thd = st[2], st[5]
    obs[0], obs[1], obs[2], obs[3] = th, thd, th + st[3], thd + st[6]
    for j in range(4):
        if not abs(obs[j]) < kn.MAX_STATE:
            obs[:] = 0.0
            return


# Sensor noise comes from numba's generator, one per thread, seeded at a run's first step:
# episodes that take turns in a thread (a SyncVectorEnv, the vector env) each keep their
# own stream by saving and restoring its state when another episode used it last. The
# whole state is copied (numba's get/set_state drop the cached second Gaussian).
class _RandomState(ctypes.Structure):
    """numba's ``rnd_state_t`` (numba/_random.c): Mersenne Twister plus a cached Gaussian."""

    _fields_: ClassVar = [
        ("index", ctypes.c_int),
        ("mt", ctypes.c_uint * 624),
        ("has_gauss", ctypes.c_int),
        ("gauss", ctypes.c_double),
        ("is_initialized", ctypes.c_int),
    ]


_rng = threading.local()


def _take_rng(episode: Episode) -> None:
    owner = getattr(_rng, "owner", None)
    if owner is episode:
        return
    ptr = _helperlib.rnd_get_np_state_ptr()  # type: ignore[attr-defined]
    size = ctypes.sizeof(_RandomState)
    if owner is not None:
        if owner.rng_state is None:
            owner.rng_state = ctypes.create_string_buffer(size)
        ctypes.memmove(owner.rng_state, ptr, size)
    if episode.rng_state is not None:
        ctypes.memmove(ptr, episode.rng_state, size)
    _rng.owner = episode


def weights(given: Mapping[str, float] | None) -> np.ndarray:
    """The reward weights (defaults, overridden by ``given``) as the array ``step_reward``
    takes; an unknown name is a ValueError naming it, and so is a value that is not a
    finite number (a TypeError if ``given`` is not a dict)."""
    w = dict(REWARD_WEIGHTS)
    if given is not None and not isinstance(given, Mapping):
        raise TypeError(f"reward_weights must be a dict, got {type(given).__name__} {given!r}")
    for name, value in (given or {}).items():
        if name not in w:
            raise ValueError(f"reward_weights: unknown weight {name!r} (known: {', '.join(w)})")
        if not (_is_real(value) and math.isfinite(value)):
            raise ValueError(f"reward_weights: {name} must be a finite number, got {value!r}")
        w[name] = float(value)
    return np.array([w[k] for k in REWARD_WEIGHTS], dtype=float)


def _is_real(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def torque_scale_of(scenario: Scenario, torque_scale: float | None) -> float:
    """The torque an action of 1 means, N·m: the motor limit where the plant has one, else
    ``torque_scale`` (default 400 N·m, the paper's peak-torque bound). A ``torque_scale``
    given is checked either way: a finite number > 0."""
    if torque_scale is not None and not _is_real(torque_scale):
        raise TypeError(f"torque_scale must be a number (N·m) or None, got {torque_scale!r}")
    if torque_scale is not None and not (math.isfinite(torque_scale) and torque_scale > 0):
        raise ValueError(f"torque_scale must be a finite number > 0 N·m, got {torque_scale!r}")
    if math.isfinite(scenario.plant.tau_max):
        return float(scenario.plant.tau_max)
    return 400.0 if torque_scale is None else float(torque_scale)


def build_plant(scenario: Scenario) -> Any:
    """The model ``simulate`` builds for ``scenario``: the 3D model, or the planar one with
    its sensors and motors as configured."""
    return sim.run_plant(scenario)


@dataclass
class Episode:
    """One run of ``scenario`` on ``plant`` (reset here to the scenario's initial state);
    ``into``: the array the workspace lives in (a row of a vector env's), else its own."""

    scenario: Scenario
    plant: Any
    into: np.ndarray | None = None

    def __post_init__(self) -> None:
        sc, plant = self.scenario, self.plant
        ini = sc.initial
        # A 3D plant's reset also undoes the last episode's model edits (rider, payload).
        plant.reset(theta=ini.theta, theta_dot=ini.theta_dot, x=ini.x, v=ini.v)
        self.pipeline = workspace.pipeline_for(sc, plant if sc.world.is3d else None)
        self.estimator = sim.user_estimator(sc, self.pipeline)
        self.estimated = sim.observes_estimate(sc, self.pipeline)
        m = plant.model
        ws = workspace.build(
            sc,
            workspace.external(0),
            nbody=m.nbody,
            nv=m.nv,
            chassis=plant.chassis_id,
            row_capacity=0,  # no log: the statistics only (a replay writes the MCAP)
            pipeline=self.pipeline,
            data=plant.data,
        )
        if self.into is not None:
            if len(self.into) != len(ws):
                raise ValueError("the sub-environments' workspaces differ in layout")
            self.into[:] = ws  # the kernel finds everything by offset: the copy is the same
            ws = self.into
        self.ws = ws
        self.ma, self.da = m._address, plant.data._address
        self.hold, self.steps = sc.hold, sc.steps
        self.edits = sim.ModelEdits(sc, plant, ws)
        self.edits.make_due(0)
        self.st = np.zeros(7)
        # Whether the sensing stage draws noise (numba's generator: see _take_rng).
        self.noisy = self.pipeline.sensing.kind != 0
        self.rng_state: Any = None

    def take_rng(self) -> None:
        """Make numba's generator (this thread's) this episode's noise stream."""
        if self.noisy:
            _take_rng(self)

    @property
    def k(self) -> int:
        """Physics steps taken."""
        return int(self.ws[kn.K])

    def state(self) -> list[float]:
        """The true (θ, θ', θw, θw', x, v) (the 3D model's planar-equivalent one)."""
        st = self.st
        read_true(self.ma, self.da, self.ws, st)
        th, thd = st[2], st[5]
        return [th, thd, th + st[3], thd + st[6], st[1], st[4]]

    def observe(self) -> list[float]:
        """What a Python controller is called with at this control step: (θ, θ', θw, θw'),
        the estimate when the scenario has an estimator, the 3D model's planar-equivalent
        state (the driver's very calls)."""
        if not self.estimated:
            return self.state()[:4]
        self.take_rng()
        return sim.estimate_now(
            self.plant, self.ws, self.estimator, self.k, self.k * self.scenario.timestep, 1
        )

    def advance(self, tau: float) -> str:
        """Hold ``tau`` (N·m) for one control period, then make the model edits due; returns
        why the episode ended, if it did (:data:`ENDS`); ``self.st`` holds the state."""
        ws = self.ws
        self.take_rng()
        ws[kn.EXTERNAL_U] = tau
        with timers_off():
            kn.advance_held(self.ma, self.da, ws, self.hold)
        code = int(end_of_period(self.ma, self.da, ws, self.steps, self.st))
        self.edit(code)
        return ENDS[code]

    def edit(self, code: int) -> None:
        """The model edits due now, if the run goes on (``code``: :func:`end_of_period`'s),
        as ``run`` makes them: between slices, never after the last step or a stop."""
        if (code == 0 or code == 2) and self.k < self.steps:
            self.edits.make_due(self.k)
