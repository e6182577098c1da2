r"""``SegwayMJ-v0``: any scenario as a Gymnasium environment, one step per control period.

- **Observation** (``Box((4,), float64)``, bounded by the kernel's ``MAX_STATE``):
  (θ rad, θ' rad/s, θw rad, θw' rad/s), what a ``module:Class`` controller is called with:
  the estimate when the scenario has sensing and an estimator, else the true state (on the
  3D model, ``plant.model = "3d"``, the planar-equivalent state its plant stage hands the
  law: θ the pitch, θw the mean wheel angle).
- **Action** (``Box((1,), float32)`` in [-1, 1]): the wheel torque over the torque scale
  (``plant.tau_max`` when the plant has a limit, else ``torque_scale``, 400 N·m by default);
  values outside are clipped. On the 3D model it is the common torque of both wheels; the
  scenario's heading controller adds its differential, as in ``segway-mj run``.
- **Reward**: :mod:`segway_mj.envs.core` (+1 per step up, minus envelope, tilt, torque and
  drift penalties; x and v along the heading on the 3D model).
- **Termination**: the Segway falls (|θ| ≥ 90°, or the 3D model's |roll| ≥ 90°), the
  simulation diverges, or |θ| ≥ ρ1(t), the scenario's envelope. **Truncation**: at the
  scenario's ``duration_s``. A 3D scenario's scripted model edits (a rider stepping off or
  on, a payload's drop) are made at their times inside an episode; a reset undoes them.
- **Resets**: ``reset(seed=...)`` draws the initial state uniformly from
  ``initial_ranges`` (and the plant from ``plant_ranges``, if given); with
  ``randomize=False`` (or ``options={"randomize": False}``) the episode starts from the
  scenario's own initial state and plant, and the env then reproduces ``segway-mj run`` of
  the scenario driven by the same torques bit for bit (``info["tau_cmd"]`` has each one).
- **Checks** (:mod:`segway_mj.envs.checks`): every argument at construction, the ranges
  against the scenario's own rules at each corner (so every reset is a valid start), and
  the action in ``step`` (the action space's shape, finite), with a ``TypeError`` or
  ``ValueError`` naming the argument.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from segway_mj.envs import checks, core
from segway_mj.native import kernel as kn
from segway_mj.scenario import Initial, Scenario

INITIAL_RANGES: dict[str, tuple[float, float]] = {
    "theta_deg": (-25.0, 25.0),
    "theta_dot_deg_s": (-20.0, 20.0),
    "v_m_s": (-0.2, 0.2),
}
"""Default ranges of a randomised initial state (uniform; keys as in ``[initial]``:
``theta_deg``, ``theta_dot_deg_s``, ``x_m``, ``v_m_s``; a key left out keeps the
scenario's value)."""

_INITIAL_KEYS = {
    "theta_deg": ("theta", math.radians),
    "theta_dot_deg_s": ("theta_dot", math.radians),
    "x_m": ("x", float),
    "v_m_s": ("v", float),
}


def draw(
    base: Scenario,
    rng: np.random.Generator,
    initial_ranges: Mapping[str, tuple[float, float]],
    plant_ranges: Mapping[str, tuple[float, float]],
) -> Scenario:
    """``base`` with its initial state (and plant) drawn from the ranges, in a fixed order
    (sorted keys: initial, then plant), so a seed always gives the same episode."""
    ini = {f.name: getattr(base.initial, f.name) for f in dataclasses.fields(Initial)}
    for key in sorted(initial_ranges):
        low, high = initial_ranges[key]
        name, convert = _INITIAL_KEYS[key]
        ini[name] = convert(float(rng.uniform(low, high)))
    sc = dataclasses.replace(base, initial=Initial(**ini))
    if plant_ranges:
        drawn = {k: float(rng.uniform(*plant_ranges[k])) for k in sorted(plant_ranges)}
        sc = dataclasses.replace(sc, plant=dataclasses.replace(base.plant, **drawn))
    return sc


def load_scenario(scenario: Scenario | str, overrides: Mapping[str, Any]) -> Scenario:
    """A scenario object as given, or a name/path loaded with dotted ``--set`` overrides."""
    if isinstance(scenario, Scenario):
        if overrides:
            raise ValueError("overrides apply to a scenario name or file, not a Scenario")
        return scenario
    from segway_mj.api import load

    return load(scenario, dict(overrides))


def _loader(scenario: str, overrides: Mapping[str, Any]) -> checks.Loader:
    """Loads ``scenario`` again with ``overrides`` and more dotted ``--set`` keys."""
    return lambda more: load_scenario(scenario, {**overrides, **more})


class SegwayEnv(gym.Env[np.ndarray, np.ndarray]):
    """The scenario ``scenario`` (a name, a TOML file or a :class:`Scenario`), with
    ``overrides`` as dotted ``--set`` keys (``**{"plant.m": 40}``). See the module."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's class field

    def __init__(
        self,
        scenario: Scenario | str = "paper-fig2",
        *,
        torque_scale: float | None = None,
        randomize: bool = True,
        initial_ranges: Mapping[str, tuple[float, float]] | None = None,
        plant_ranges: Mapping[str, tuple[float, float]] | None = None,
        reward_weights: dict[str, float] | None = None,
        render_mode: str | None = None,
        **overrides: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: this environment does not render ({render_mode!r})")
        self.randomize = checks.flag(randomize, "randomize")
        self.base = load_scenario(scenario, overrides)
        self.torque_scale = core.torque_scale_of(self.base, torque_scale)
        given = INITIAL_RANGES if initial_ranges is None else initial_ranges
        self.initial_ranges = checks.ranges(given, _INITIAL_KEYS, "initial_ranges")
        fields = {f.name: f for f in dataclasses.fields(self.base.plant)}
        self.plant_ranges = checks.ranges(plant_ranges, fields, "plant_ranges")
        # Every reset draws a start and a plant the scenario accepts (checks.ends).
        loader = None if isinstance(scenario, Scenario) else _loader(scenario, overrides)
        checks.ends(
            self.base,
            loader,
            self.initial_ranges,
            self.plant_ranges,
            default_initial=initial_ranges is None,
        )
        self.weights = core.weights(reward_weights)
        # The kernel stops a run whose state passes MAX_STATE: every observation is inside.
        big = kn.MAX_STATE
        self.observation_space = gym.spaces.Box(-big, big, shape=(4,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._plant = core.build_plant(self.base)
        self._episode: core.Episode | None = None
        self._row: np.ndarray | None = None  # where a vector env keeps the workspace

    @property
    def scenario(self) -> Scenario:
        """The scenario of the current episode (its drawn initial state and plant)."""
        return self._episode.scenario if self._episode is not None else self.base

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = checks.mapping(options, "options")
        randomize = checks.flag(opts.get("randomize", self.randomize), 'options["randomize"]')
        sc = self.base
        if randomize:
            sc = draw(self.base, self.np_random, self.initial_ranges, self.plant_ranges)
        plant = self._plant if sc.plant == self.base.plant else core.build_plant(sc)
        self._episode = core.Episode(sc, plant, self._row)
        return np.array(self._episode.observe()), {"t": 0.0}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep = self._episode
        if ep is None:
            raise RuntimeError("call reset() before step()")
        given = checks.action(action, (1,))
        a = min(max(float(given[0]), -1.0), 1.0)
        tau = self.torque_scale * a
        end = ep.advance(tau)
        st = ep.st
        if end in (core.FELL, core.DIVERGED):
            reward = 0.0  # no state to score (or a fallen one): the episode just ends
            obs = np.zeros(4)
            core.true_observation(st, obs)
        else:
            th, x, v = st[2], st[1], st[4]
            rho1 = core.rho1_at(ep.ws)
            reward = float(core.step_reward(th, v, x, a, rho1, self.weights))
            obs = np.array(ep.observe())
        terminated = end in (core.FELL, core.DIVERGED, core.LEFT_RHO1)
        truncated = end == core.TIME_UP
        info = {"t": ep.k * ep.scenario.timestep, "tau_cmd": tau, "end": end}
        return obs, reward, terminated, truncated, info
