"""Windy PointMass: API conformance, physics, seeding, rendering, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_vgcrl  # noqa: F401  (registers the ids)
from sb3_vgcrl import LatentGoalWrapper
from sb3_vgcrl.envs import WindyPointMassEnv


@pytest.mark.parametrize("env_id, n_dims", [("WindyPointMass2D-v0", 2), ("WindyPointMass10D-v0", 10)])
def test_registered_ids_pass_the_env_checker(env_id, n_dims):
    env = gym.make(env_id)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (2 * n_dims,) and env.action_space.shape == (n_dims,)
    assert env.spec.max_episode_steps == 100
    expected_wind = [0, 40] if n_dims == 2 else [11 * i for i in range(10)]
    np.testing.assert_array_equal(env.unwrapped.wind, expected_wind)


def test_custom_dims_and_wind():
    env = gym.make("WindyPointMass2D-v0", n_dims=3, wind=[0, 1, 2])
    check_env(env.unwrapped)
    assert env.unwrapped.n_dims == 3


def test_walls_keep_positions_inside():
    env = WindyPointMassEnv(n_dims=4, wind=[0, 10, 50, 200])
    env.reset(seed=0)
    for t in range(300):
        obs, *_ = env.step(np.ones(4) if t < 150 else -np.ones(4))
        assert (np.abs(obs[:4]) <= 1.5).all()
    assert obs[0] == -1.5, "a calm mass pushed into the wall rests on it"


def test_calm_dimension_is_controllable_and_windy_one_is_not():
    env = WindyPointMassEnv(n_dims=2, wind=[0, 99])
    obs, _ = env.reset(seed=0)
    start = obs[:2].copy()
    obs, _, _, _, info = env.step(np.zeros(2))
    assert obs[0] == pytest.approx(start[0]), "no wind, no action: dimension 0 does not move"
    assert obs[1] != pytest.approx(start[1])
    assert abs(info["wind"][1]) <= 99 and info["wind"][0] == 0
    # A proportional controller holds dimension 0 near 0.5, not dimension 1.
    errors = []
    for _ in range(400):
        action = np.clip(4 * (0.5 - obs[:2]) - obs[2:], -1, 1)
        obs, *_ = env.step(action)
        errors.append(np.abs(obs[:2] - 0.5))
    errors = np.array(errors[100:])
    assert errors[:, 0].mean() < 0.05
    assert errors[:, 1].mean() > 5 * errors[:, 0].mean()


def test_seeding_is_reproducible():
    def rollout(seed):
        env = gym.make("WindyPointMass10D-v0")
        obs, _ = env.reset(seed=seed)
        trajectory = [obs]
        for _ in range(20):
            trajectory.append(env.step(np.full(10, 0.3, dtype=np.float32))[0])
        return np.array(trajectory)

    np.testing.assert_array_equal(rollout(1), rollout(1))
    assert not np.array_equal(rollout(1), rollout(2))


@pytest.mark.parametrize("n_dims", [2, 10])
def test_render_rgb_array(n_dims):
    env = WindyPointMassEnv(n_dims=n_dims, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert (frame != 255).any()


def test_with_the_latent_goal_wrapper():
    env = LatentGoalWrapper(gym.make("WindyPointMass2D-v0"), latent_dim=2, goal_indices=[0, 1])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][:2])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(n_dims=3, wind=[0, 1]), r"wind: needs one range per dimension \(3\), got 2"),
        (dict(n_dims=2, wind=[0, -5]), r"wind: ranges must be finite and >= 0, got \[0.0, -5.0\]"),
        (dict(n_dims=0), r"n_dims: must be an integer >= 1, got 0"),
    ],
)
def test_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        WindyPointMassEnv(**kwargs)
