"""The Gymnasium envs refuse bad input as Gymnasium's own do: at construction (every
argument, the ranges against the scenario's own rules) and in ``step`` (the action against
the action space's shape, finite), with a TypeError or ValueError naming the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import segway_mj.envs
from segway_mj import api
from segway_mj.envs.segway import SegwayEnv
from segway_mj.envs.vector import SegwayVectorEnv

assert segway_mj.envs.ENV_ID

QUICK = {"duration_s": 0.2}


def single(**kwargs):
    return SegwayEnv("paper-fig2", **QUICK, **kwargs)


def vector(**kwargs):
    return SegwayVectorEnv(3, "paper-fig2", **QUICK, **kwargs)


BOTH = pytest.mark.parametrize("make", [single, vector], ids=["single", "vector"])

BAD_ARGUMENTS = [
    # (keyword arguments, error type, what the message says)
    ({"randomize": "no"}, TypeError, r"randomize must be a bool .*'no'"),
    ({"randomize": 1}, TypeError, "randomize must be a bool"),
    ({"randomize": None}, TypeError, "randomize must be a bool"),
    ({"plant_ranges": {"m": (-10, 10)}}, ValueError, r"plant_ranges: .*plant\.m: must be > 0"),
    (
        {"plant_ranges": {"g": (5, 1e9)}},
        ValueError,
        r"plant_ranges: .*\(g=1000000000\.0\).*plant\.g",
    ),
    ({"plant_ranges": {"mass": (1, 2)}}, ValueError, "plant_ranges: unknown key 'mass'"),
    ({"plant_ranges": [("m", (1, 2))]}, TypeError, "plant_ranges must be a dict"),
    (
        {"initial_ranges": {"theta_deg": (89, 100)}},
        ValueError,
        r"initial_ranges: .*theta_deg=100\.0.*must be inside \(-90, 90\) degrees",
    ),
    (
        {"initial_ranges": {"theta_deg": (-100, 0)}},
        ValueError,
        r"initial_ranges: .*theta_deg=-100\.0",
    ),
    ({"initial_ranges": {"theta_deg": (math.nan, 1)}}, ValueError, "pair of numbers"),
    ({"initial_ranges": {"theta_deg": (True, 2)}}, ValueError, "pair of numbers"),
    ({"initial_ranges": {"theta_deg": (2, 1)}}, ValueError, r"theta_deg: low 2 > high 1"),
    ({"initial_ranges": {"theta_deg": 5}}, ValueError, "pair of numbers"),
    ({"initial_ranges": "wide"}, TypeError, "initial_ranges must be a dict"),
    ({"torque_scale": "big"}, TypeError, "torque_scale must be a number"),
    ({"torque_scale": True}, TypeError, "torque_scale must be a number"),
    ({"torque_scale": -5.0}, ValueError, "torque_scale must be a finite number > 0"),
    ({"torque_scale": math.inf}, ValueError, "torque_scale must be a finite number > 0"),
    ({"reward_weights": {"theta": True}}, ValueError, "reward_weights: theta must be a finite"),
    ({"reward_weights": [1.0]}, TypeError, "reward_weights must be a dict"),
]


@BOTH
@pytest.mark.parametrize(("kwargs", "error", "message"), BAD_ARGUMENTS)
def test_bad_arguments_are_refused_at_construction(make, kwargs, error, message):
    with pytest.raises(error, match=message):
        make(**kwargs)


def test_a_scenario_object_has_its_ranges_checked_by_the_same_rules():
    sc = api.load("paper-fig2", duration_s=0.2)
    with pytest.raises(ValueError, match=r"plant_ranges: .*m must be a number > 0"):
        SegwayEnv(sc, plant_ranges={"m": (-10, 10)})
    with pytest.raises(ValueError, match=r"initial_ranges: .*must be inside \(-90, 90\)"):
        SegwayVectorEnv(2, sc, initial_ranges={"theta_deg": (89, 100)})
    tight = api.load("tight-envelope")  # rho1(0) = 14.3 deg
    with pytest.raises(ValueError, match=r"initial_ranges: .*rho1_0: must exceed"):
        SegwayEnv(tight, initial_ranges={"theta_deg": (-20, 0)})
    SegwayEnv(tight, initial_ranges={"theta_deg": (-10, 10)})  # inside: accepted


@pytest.mark.parametrize("cls", [SegwayEnv, lambda *a, **k: SegwayVectorEnv(2, *a, **k)])
def test_a_range_past_the_scenarios_envelope_is_refused(cls):
    with pytest.raises(ValueError, match=r"initial_ranges: .*theta_deg=20\.0.*rho1_0: must"):
        cls("tight-envelope", initial_ranges={"theta_deg": (0, 20)})  # rho1(0) = 14.3 deg
    cls("tight-envelope", initial_ranges={"theta_deg": (0, 14)})


def test_the_default_ranges_are_checked_too_and_say_so():
    with pytest.raises(ValueError, match=r"the default ranges: give initial_ranges="):
        SegwayEnv("tight-envelope")
    SegwayEnv("tight-envelope", initial_ranges={"theta_deg": (-10.0, 10.0)})


@pytest.mark.parametrize("make", [single, vector], ids=["single", "vector"])
def test_every_reset_inside_the_accepted_ranges_is_a_start_the_scenario_allows(make):
    env = make(initial_ranges={"theta_deg": (-89.0, 89.0)}, plant_ranges={"m": (1.0, 200.0)})
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        assert np.all(np.abs(obs[..., 0]) < math.pi / 2)


def test_the_ranges_are_drawn_as_given_after_the_checks():
    env = single(initial_ranges={"theta_deg": (-5, 5)}, plant_ranges={"m": (60, 100)})
    assert env.initial_ranges == {"theta_deg": (-5.0, 5.0)}
    assert env.plant_ranges == {"m": (60.0, 100.0)}
    env.reset(seed=0)
    assert 60.0 <= env.scenario.plant.m <= 100.0


BAD_ACTIONS = [
    # (the action for one env, error type, what the message says)
    (np.array([0.1, 0.2, 0.3], np.float32), ValueError, r"shape \(1,\).*got shape \(3,\)"),
    (np.zeros(0, np.float32), ValueError, r"got shape \(0,\)"),
    (np.float32(0.1), ValueError, r"got shape \(\)"),
    (np.zeros((1, 1), np.float32), ValueError, r"got shape \(1, 1\)"),
    (None, TypeError, "must be an array of real numbers"),
    ("0.5", TypeError, "must be an array of real numbers"),
    ([[0.1], [0.1, 0.2]], TypeError, "must be an array of real numbers"),
    (np.array([np.nan], np.float32), ValueError, "must be finite"),
    (np.array([np.inf], np.float32), ValueError, "must be finite"),
]


@pytest.mark.parametrize(("action", "error", "message"), BAD_ACTIONS)
def test_the_single_env_refuses_a_bad_action(action, error, message):
    env = single()
    env.reset(seed=0)
    with pytest.raises(error, match=message) as caught:
        env.step(action)
    assert str(caught.value).startswith("action ")
    _, _, _, _, info = env.step(np.array([0.0], np.float32))  # nothing was stepped before
    assert info["t"] == pytest.approx(env.scenario.control_period)


VECTOR_BAD_ACTIONS = [
    (np.zeros(6, np.float32), ValueError, r"shape \(3, 1\).*got shape \(6,\)"),
    (np.zeros((3, 2), np.float32), ValueError, r"got shape \(3, 2\)"),
    (np.zeros(3, np.float32), ValueError, r"got shape \(3,\)"),
    (np.zeros((2, 1), np.float32), ValueError, r"got shape \(2, 1\)"),
    (np.zeros((0, 1), np.float32), ValueError, r"got shape \(0, 1\)"),
    (None, TypeError, "actions must be an array of real numbers"),
    (np.array([[0.0], [np.nan], [0.0]]), ValueError, "actions must be finite"),
    (np.array([[0.0], [-np.inf], [0.0]]), ValueError, "actions must be finite"),
]


@pytest.mark.parametrize(("actions", "error", "message"), VECTOR_BAD_ACTIONS)
def test_the_vector_env_refuses_a_bad_action(actions, error, message):
    env = vector()
    env.reset(seed=0)
    with pytest.raises(error, match=message):
        env.step(actions)
    _, _, _, _, infos = env.step(np.zeros((3, 1), np.float32))  # nothing was stepped before
    assert infos["t"] == pytest.approx(np.full(3, env.envs[0].base.control_period))


def test_an_action_outside_the_box_is_still_clipped_and_plain_lists_are_taken():
    env = single(randomize=False)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0], np.float32))
    assert info["tau_cmd"] == env.torque_scale
    _, _, _, _, info = env.step([-3])
    assert info["tau_cmd"] == -env.torque_scale
    vec = vector(randomize=False)
    vec.reset(seed=0)
    _, _, _, _, infos = vec.step(np.array([[2.0], [-2.0], [0.5]]))
    assert list(infos["tau_cmd"]) == [vec.scale, -vec.scale, 0.5 * vec.scale]


@BOTH
def test_a_reset_option_randomize_must_be_a_bool(make):
    env = make()
    with pytest.raises(TypeError, match=r'options\["randomize"\] must be a bool'):
        env.reset(seed=0, options={"randomize": "no"})
    with pytest.raises(TypeError, match="options must be a dict"):
        env.reset(seed=0, options=["randomize"])
    env.reset(seed=0, options={"randomize": False})


def test_the_vector_env_refuses_a_bad_number_of_envs():
    with pytest.raises(TypeError, match="num_envs must be an integer"):
        SegwayVectorEnv(True, "paper-fig2")
    with pytest.raises(TypeError, match="num_envs must be an integer"):
        SegwayVectorEnv(2.0, "paper-fig2")
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1"):
        SegwayVectorEnv(0, "paper-fig2")


def test_gymnasiums_checker_still_passes():
    check_env(single(), skip_render_check=True)
    check_env(
        single(randomize=False, initial_ranges={"theta_deg": (-1, 1)}), skip_render_check=True
    )
