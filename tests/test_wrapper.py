"""LatentGoalWrapper on real Gymnasium/MuJoCo envs."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from tests.helpers import TINY_SAC, pendulum


def test_dict_observation_and_prior_samples():
    env = pendulum(prior="uniform", latent_dim=3)
    assert set(env.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    latents = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"])
        latents.append(obs["desired_goal"])
    latents = np.array(latents)
    assert (np.abs(latents) <= 1).all() and np.unique(latents, axis=0).shape[0] == 20
    obs_a, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs_a["desired_goal"], latents[3])  # seeded by reset(seed=...)


def test_categorical_latents_are_one_hot_and_fixed_within_an_episode():
    env = pendulum(prior="categorical", latent_dim=5)
    obs, _ = env.reset(seed=0)
    z = obs["desired_goal"]
    assert z.shape == (5,) and z.sum() == 1 and set(np.unique(z)) == {0.0, 1.0}
    for _ in range(5):
        obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(obs["desired_goal"], z)


def test_reset_with_a_chosen_latent():
    env = pendulum()
    obs, _ = env.reset(seed=0, options={"latent": [0.5, -0.2, 0.1]})
    np.testing.assert_allclose(obs["desired_goal"], [0.5, -0.2, 0.1])
    with pytest.raises(ValueError, match="latent"):
        env.reset(options={"latent": [0.5]})


def test_goal_indices():
    env = pendulum(latent_dim=2, goal_indices=[0, -1])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][[0, 2]])
    assert env.observation_space["achieved_goal"].shape == (2,)


def test_ant_torso_position_from_info():
    env = LatentGoalWrapper(gym.make("Ant-v4"), goal_info_keys=["x_position", "y_position"])
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["achieved_goal"], env.unwrapped.data.qpos[:2], atol=1e-6)
    obs, _, _, _, info = env.step(env.action_space.sample())
    np.testing.assert_allclose(obs["achieved_goal"], [info["x_position"], info["y_position"]], atol=1e-6)
    assert "env_reward" in info


def test_compute_reward_is_vectorised_and_matches_the_step_reward():
    env = pendulum(step_reward="step")
    model = VGCRLSAC("MultiInputPolicy", env, **TINY_SAC)
    obs, _ = env.reset(seed=0)
    obs, reward, *_ = env.step(env.action_space.sample())
    assert reward == pytest.approx(float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})), abs=1e-6)
    g = np.random.randn(7, 3).astype(np.float32)
    z = np.random.uniform(-1, 1, (7, 3)).astype(np.float32)
    rewards = env.compute_reward(g, z, [{}] * 7)
    expected = model.posterior.log_prob(th.as_tensor(z), th.as_tensor(g)) + 3 * np.log(2)
    assert rewards.shape == (7,)
    np.testing.assert_allclose(rewards, expected.detach().numpy(), atol=1e-5)


def test_episode_reward_timing_reports_the_exact_return_at_the_end():
    envs = {timing: pendulum(step_reward=timing) for timing in ("step", "episode", "off")}
    model = VGCRLSAC("MultiInputPolicy", envs["step"], **TINY_SAC)
    for env in envs.values():
        env.attach_posterior(model.posterior)
        env.reset(seed=4)
    actions = [envs["step"].action_space.sample() for _ in range(20)]
    rewards = {timing: [] for timing in envs}
    infos = {}
    for action in actions:
        for timing, env in envs.items():
            _, reward, terminated, truncated, infos[timing] = env.step(action)
            rewards[timing].append(reward)
    assert truncated and not terminated, "pendulum() episodes end by the time limit after 20 steps"
    assert rewards["off"] == [0.0] * 20
    assert rewards["episode"][:-1] == [0.0] * 19
    assert rewards["episode"][-1] == pytest.approx(sum(rewards["step"]), abs=1e-4)
    # one batched q pass against one pass per step: float32 matmuls of different shapes round differently
    np.testing.assert_allclose(infos["episode"]["intrinsic_rewards"], rewards["step"], rtol=1e-5, atol=1e-5)
    assert "intrinsic_rewards" not in infos["step"]
    assert len(envs["episode"]._episode_goals) == 0, "the next episode starts empty"


def test_bad_step_reward():
    with pytest.raises(ValueError, match="step_reward: unknown value 'always'; allowed: episode, step, off"):
        pendulum(step_reward="always")


def test_without_a_posterior():
    env = pendulum()
    env.reset(seed=0)
    _, reward, *_ = env.step(env.action_space.sample())
    assert reward == 0.0
    with pytest.raises(RuntimeError, match="no posterior"):
        env.compute_reward(np.zeros(3), np.zeros(3), {})


def test_ant_torso_velocity_and_position_together():
    """goal_indices and goal_info_keys together: g is the observation's entries, then the info's, in the
    wrapper, in its goal space, in the target states' features (LGR) and through training."""
    from sb3_vgcrl.target_states import load_target_states

    env = LatentGoalWrapper(gym.make("Ant-v4", terminate_when_unhealthy=False), goal_indices=[13, 14],
                            goal_info_keys=["x_position", "y_position"])
    space = env.observation_space["achieved_goal"]
    assert space.shape == (4,) and np.isinf(space.low).all() and np.isinf(space.high).all()
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["achieved_goal"], np.r_[obs["observation"][[13, 14]], env.unwrapped.data.qpos[:2]],
                               atol=1e-6)
    for _ in range(3):
        obs, _, _, _, info = env.step(env.action_space.sample())
        np.testing.assert_allclose(obs["achieved_goal"][:2], obs["observation"][[13, 14]], rtol=1e-6)
        np.testing.assert_allclose(obs["achieved_goal"][2:], [info["x_position"], info["y_position"]], atol=1e-6)
    targets = load_target_states("Ant-v4")
    both = targets.goal_features([13, 14], ["x_position", "y_position"])
    np.testing.assert_array_equal(both, np.concatenate([targets.goal_features([13, 14]),
                                                        targets.goal_features(None, ["x_position", "y_position"])], axis=1))
    model = VGCRLSAC("MultiInputPolicy", env, **{**TINY_SAC, "learning_starts": 50}, seed=0)
    model.learn(80)
    assert model.posterior.goal_dim == 4 and model.replay_buffer.next_observations["achieved_goal"].shape[-1] == 4
