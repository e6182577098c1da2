"""Stable-Baselines3 on SegwayMJ-v0 (optional: skipped when SB3 is not installed)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from segway_mj.envs.segway import SegwayEnv

sb3 = pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("name", ["paper-fig2", "contact-fig2"])
def test_sb3s_checker_passes_with_no_warning(name):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 reports what it dislikes as warnings
        check_env(SegwayEnv(name, duration_s=0.5), warn=True)


def test_a_tiny_ppo_run_learns_and_acts_on_the_3d_model():
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)  # a smoke run: one core is plenty
    env = SegwayEnv("contact-fig2", duration_s=0.5)
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu")
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    _, reward, *_ = env.step(action)
    assert 0.0 <= reward <= 1.0
