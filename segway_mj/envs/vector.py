"""``SegwayMJ-v0`` vectorized: N episodes stepped by the compiled kernel in one call.

Each sub-environment is the single env's :class:`~segway_mj.envs.core.Episode` (its own
``MjModel``/``MjData`` and workspace); :func:`step_all` runs one control period of all of
them in one compiled call, with the GIL released, on the very kernel functions the single
env calls from Python, so each sub-environment is the single env step for step, bit for
bit (``gymnasium.vector.SyncVectorEnv`` of the single env gives the same arrays). The
estimates (:func:`observe_all`) are a second compiled call, after the model edits a 3D
scenario makes between two periods (Python's: ``mj_setConst`` on that copy's model); with
sensor noise each copy is stepped in its own calls, under its own noise stream.
Autoreset is Gymnasium's default, next-step: the step after an episode ends resets it
(reward 0, not terminated) and returns its first observation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from segway_mj.envs import checks, core
from segway_mj.envs.segway import SegwayEnv
from segway_mj.native import kernel as kn
from segway_mj.pipeline.mjapi import timers_off
from segway_mj.scenario import Scenario

ENDS = core.ENDS  # why an episode ended, by the code step_all writes


@njit(cache=True, nogil=True)
def step_all(
    m_addrs: Any,
    d_addrs: Any,
    wss: Any,
    actions: Any,
    active: Any,
    steps: int,
    scale: float,
    w: Any,
    obs: Any,
    reward: Any,
    end: Any,
    tau: Any,
) -> None:  # pragma: no cover - compiled
    """One control period of every ``active`` episode: what ``SegwayEnv.step`` does up to
    its observation, for each row of ``wss`` (the workspaces) in turn; ``steps``: the
    scenario's physics steps (truncation). Writes ``obs`` (N, 4) (the true state: see
    :func:`observe_all` for an estimate), ``reward``, ``end`` (an index into :data:`ENDS`)
    and ``tau`` (the commanded torque)."""
    st = np.empty(7)
    for i in range(len(actions)):
        if not active[i]:
            continue
        ws = wss[i]
        a = min(max(actions[i], -1.0), 1.0)
        u = scale * a
        tau[i] = u
        ws[kn.EXTERNAL_U] = u
        kn.advance_held(m_addrs[i], d_addrs[i], ws, int(ws[kn.HOLD]))
        code = core.end_of_period(m_addrs[i], d_addrs[i], ws, steps, st)
        end[i] = code
        core.true_observation(st, obs[i])
        if code == 1 or code == 3:
            reward[i] = 0.0
        else:
            reward[i] = core.step_reward(st[2], st[4], st[1], a, core.rho1_at(ws), w)


@njit(cache=True, nogil=True)
def observe_all(
    m_addrs: Any, d_addrs: Any, wss: Any, active: Any, end: Any, obs: Any
) -> None:  # pragma: no cover - compiled
    """The estimate (S4, as a Python controller gets it) into ``obs`` for every ``active``
    episode still standing after :func:`step_all` (its model edits made in between)."""
    for i in range(len(active)):
        if not active[i] or end[i] == 1 or end[i] == 3:
            continue
        ws = wss[i]
        kn.prepare(m_addrs[i], d_addrs[i], ws, 1)
        s = int(ws[kn.S4])
        obs[i, 0], obs[i, 1], obs[i, 2], obs[i, 3] = ws[s], ws[s + 1], ws[s + 2], ws[s + 3]


class SegwayVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` copies of :class:`~segway_mj.envs.segway.SegwayEnv` (the same
    arguments), stepped together. ``reset(seed=s)`` seeds copy i with ``s + i``, as
    ``SyncVectorEnv`` does."""

    metadata: dict[str, Any] = {  # noqa: RUF012 - Gymnasium's class field
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        num_envs: int = 8,
        scenario: Scenario | str = "paper-fig2",
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int):
            raise TypeError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        self.num_envs = num_envs
        # The single env validates the arguments and holds the ranges, scale and weights;
        # each copy has its own plant (MjModel, MjData) and random generator.
        self.envs = [SegwayEnv(scenario, **kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        probe = core.Episode(first.base, first._plant)
        if probe.estimator is not None:  # the compiled loop cannot call Python
            raise ValueError("a scenario with a Python estimator runs in the single env only")
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self.scale, self.weights = first.torque_scale, first.weights
        self.steps = first.base.steps
        self.estimated, self.noisy = probe.estimated, probe.noisy
        # A 3D scenario's scripted model edits are made from Python between two periods
        # (those at t = 0 are made at the reset).
        self.edited = bool(probe.edits.pending)
        self._m = np.zeros(num_envs, dtype=np.int64)
        self._d = np.zeros(num_envs, dtype=np.int64)
        # Each episode's workspace lives in its row (the kernel finds everything by offset;
        # the sensing and plant stages MjData's sensordata by its address, unchanged).
        self._wss: np.ndarray | None = np.zeros((num_envs, len(probe.ws)))
        for env, row in zip(self.envs, self._wss, strict=True):
            env._row = row
        self._started = False
        self._obs = np.zeros((num_envs, 4))
        self._reward = np.zeros(num_envs)
        self._end = np.zeros(num_envs, dtype=np.int64)
        self._tau = np.zeros(num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def _restart(self, i: int, seed: int | None, options: Mapping[str, Any] | None) -> None:
        env = self.envs[i]
        obs, _ = env.reset(seed=seed, options=dict(options) if options else None)
        ep = env._episode
        assert ep is not None
        self._m[i], self._d[i] = ep.ma, ep.da
        self._obs[i] = obs

    def _period(self, j: slice, a: np.ndarray, active: np.ndarray) -> None:
        """One control period of the sub-environments ``j``: the compiled step, the model
        edits due (3D), then the estimates."""
        assert self._wss is not None
        m, d, wss, end = self._m[j], self._d[j], self._wss[j], self._end[j]
        with timers_off():
            step_all(
                m, d, wss, a[j], active[j], self.steps, self.scale, self.weights, self._obs[j],
                self._reward[j], end, self._tau[j],
            )  # fmt: skip
        if self.edited:
            for i in np.flatnonzero(active[j]) + (j.start or 0):
                ep = self.envs[i]._episode
                assert ep is not None
                if ep.edits.pending:
                    ep.edit(int(self._end[i]))
        if self.estimated:
            observe_all(m, d, wss, active[j], end, self._obs[j])

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(checks.mapping(options, "options")) or None
        super().reset(seed=seed if isinstance(seed, int) else None)
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} envs")
        for i, s in enumerate(seeds):
            self._restart(i, s, options)
        self._autoreset[:] = False
        self._started = True
        infos = {"t": np.zeros(self.num_envs), "_t": np.ones(self.num_envs, dtype=bool)}
        return self._obs.copy(), infos

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._wss is None or not self._started:
            raise RuntimeError("call reset() before step()")
        # Checked before any autoreset: a refused action changes nothing.
        a = checks.action(actions, (self.num_envs, 1), "actions")[:, 0].copy()
        resetting = self._autoreset.copy()
        for r in np.flatnonzero(resetting):
            self._restart(int(r), None, None)
        active = ~resetting
        if self.noisy:  # one sub-env per call, each with its own noise stream (core)
            for i in range(self.num_envs):
                ep = self.envs[i]._episode
                assert ep is not None
                ep.take_rng()
                self._period(slice(i, i + 1), a, active)
        else:
            self._period(slice(0, self.num_envs), a, active)
        self._reward[resetting] = 0.0
        self._end[resetting] = 0
        end = self._end
        terminated = active & (end >= 1) & (end <= 3)  # fell, left ρ1, diverged (ENDS)
        truncated = active & (end == 4)
        self._autoreset = terminated | truncated
        k = self._wss[:, kn.K]
        infos: dict[str, Any] = {
            "t": np.where(resetting, 0.0, k * self.envs[0].base.timestep),
            "_t": np.ones(self.num_envs, dtype=bool),
        }
        if active.any():
            ends = np.full(self.num_envs, None, dtype=object)
            ends[active] = [ENDS[c] for c in self._end[active]]
            infos.update(
                tau_cmd=np.where(active, self._tau, 0.0),
                _tau_cmd=active.copy(),
                end=ends,
                _end=active.copy(),
            )
        return (
            self._obs.copy(),
            self._reward.copy(),
            terminated,
            truncated,
            infos,
        )

    def close_extras(self, **kwargs: Any) -> None:
        self.envs = []
        self._wss = None


def make(num_envs: int, scenario: Scenario | str = "paper-fig2", **kwargs: Any) -> Any:
    """``gymnasium.make_vec("SegwayMJ-v0", num_envs, vectorization_mode="vector_entry_point",
    ...)`` in one call."""
    return gym.make_vec(
        "SegwayMJ-v0",
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        scenario=scenario,
        **kwargs,
    )


__all__ = ["ENDS", "SegwayVectorEnv", "make", "observe_all", "step_all"]
