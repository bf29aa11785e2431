"""SB3's own HER tests (stable-baselines3 ``tests/test_her.py``, SAC's cases), ported to VGCRL-SAC and
PosteriorHerReplayBuffer on SB3's BitFlippingEnv in a LatentGoalWrapper: the subclasses keep SB3's behaviour."""

import warnings
from copy import deepcopy

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import BitFlippingEnv
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.her.goal_selection_strategy import GoalSelectionStrategy

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper, PosteriorHerReplayBuffer

N_BITS = 4


class FloatBits(gym.ObservationWrapper):
    """BitFlippingEnv's MultiBinary dict as float Boxes: the wrapper reads 1-D Box goal features."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = spaces.Dict({key: spaces.Box(0.0, 1.0, space.shape, np.float32)
                                              for key, space in env.observation_space.spaces.items()})

    def observation(self, observation):
        return {key: np.asarray(value, dtype=np.float32) for key, value in observation.items()}


def bit_flipping(n_envs: int, **wrapper_kwargs):
    return make_vec_env(lambda: LatentGoalWrapper(FloatBits(BitFlippingEnv(n_bits=N_BITS, continuous=True)),
                                                  **wrapper_kwargs), n_envs)


def truncation_warnings(record) -> list:
    return [w for w in record if issubclass(w.category, UserWarning) and "will be truncated" in str(w.message)]


@pytest.mark.parametrize("goal_selection_strategy", ["final", "episode", "future", GoalSelectionStrategy.FINAL,
                                                     GoalSelectionStrategy.EPISODE, GoalSelectionStrategy.FUTURE])
def test_goal_selection_strategy(goal_selection_strategy):
    n_envs = 2
    model = VGCRLSAC("MultiInputPolicy", bit_flipping(n_envs),
                     replay_buffer_kwargs=dict(goal_selection_strategy=goal_selection_strategy, n_sampled_goal=2),
                     train_freq=4, gradient_steps=n_envs, policy_kwargs=dict(net_arch=[64]), learning_starts=100,
                     buffer_size=int(1e5), action_noise=NormalActionNoise(np.zeros(N_BITS), 0.1 * np.ones(N_BITS)))
    assert model.action_noise is not None
    model.learn(total_timesteps=150)
    assert model._n_updates > 0


@pytest.mark.parametrize("use_sde", [False, True])
def test_save_load(tmp_path, use_sde):
    n_envs = 2
    env = bit_flipping(n_envs)
    model = VGCRLSAC("MultiInputPolicy", env, replay_buffer_kwargs=dict(n_sampled_goal=2, goal_selection_strategy="future"),
                     tau=0.05, batch_size=128, learning_rate=0.001, policy_kwargs=dict(net_arch=[64]), buffer_size=int(1e5),
                     gamma=0.98, gradient_steps=n_envs, train_freq=4, learning_starts=100, use_sde=use_sde)
    model.learn(total_timesteps=150)
    env.reset()
    observations = env.step(np.array([env.action_space.sample() for _ in range(n_envs)]))[0]
    params = deepcopy(model.policy.state_dict())
    model.policy.load_state_dict({name: th.rand_like(param) for name, param in params.items()})
    new_params = model.policy.state_dict()
    for key in params:
        assert not th.allclose(params[key], new_params[key]), "Parameters did not change as expected."
    params = new_params
    selected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "test_save.zip")
    del model

    custom_objects = dict(learning_rate=2e-5, dummy=1.0)
    model_ = VGCRLSAC.load(str(tmp_path / "test_save.zip"), env=env, custom_objects=custom_objects, verbose=2)
    assert model_.verbose == 2
    assert model_.learning_rate == custom_objects["learning_rate"]
    assert not hasattr(model_, "dummy")

    model = VGCRLSAC.load(str(tmp_path / "test_save.zip"), env=env)
    new_params = model.policy.state_dict()
    for key in params:
        assert th.allclose(params[key], new_params[key]), "Model parameters not the same after save and load."
    new_selected_actions, _ = model.predict(observations, deterministic=True)
    assert np.allclose(selected_actions, new_selected_actions, 1e-4)
    model.learn(total_timesteps=150)

    model = VGCRLSAC.load(str(tmp_path / "test_save.zip"), env=env, verbose=3, learning_rate=2.0)
    assert model.learning_rate == 2.0
    assert model.verbose == 3


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("truncate_last_trajectory", [False, True])
def test_save_load_replay_buffer(n_envs, tmp_path, truncate_last_trajectory):
    path = tmp_path / "replay_buffer.pkl"
    model = VGCRLSAC("MultiInputPolicy", bit_flipping(n_envs),
                     replay_buffer_kwargs=dict(n_sampled_goal=2, goal_selection_strategy="future"),
                     gradient_steps=n_envs, train_freq=4, buffer_size=int(2e4), policy_kwargs=dict(net_arch=[64]), seed=0)
    model.learn(200)
    old_replay_buffer = deepcopy(model.replay_buffer)
    model.save_replay_buffer(path)
    del model.replay_buffer
    with pytest.raises(AttributeError):
        model.replay_buffer  # noqa: B018
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        model.load_replay_buffer(path, truncate_last_traj=truncate_last_trajectory)
    if truncate_last_trajectory and (old_replay_buffer.dones[old_replay_buffer.pos - 1] == 0).any():
        assert len(truncation_warnings(record)) == 1
    else:
        assert truncation_warnings(record) == []
    replay_buffer = model.replay_buffer
    pos = replay_buffer.pos
    for key in ["observation", "desired_goal", "achieved_goal"]:
        assert np.allclose(old_replay_buffer.observations[key][:pos], replay_buffer.observations[key][:pos])
        assert np.allclose(old_replay_buffer.next_observations[key][:pos], replay_buffer.next_observations[key][:pos])
    assert np.allclose(old_replay_buffer.actions[:pos], replay_buffer.actions[:pos])
    assert np.allclose(old_replay_buffer.rewards[:pos], replay_buffer.rewards[:pos])
    assert np.allclose(old_replay_buffer.dones[: pos - 1], replay_buffer.dones[: pos - 1])
    assert replay_buffer.posterior is model.posterior, "q is attached again"
    model.learn(200, reset_num_timesteps=truncate_last_trajectory)


def test_full_replay_buffer():
    """With a full buffer, P-HER must not sample the current (unfinished) episode."""
    n_envs = 2
    model = VGCRLSAC("MultiInputPolicy", bit_flipping(n_envs),
                     replay_buffer_kwargs=dict(n_sampled_goal=2, goal_selection_strategy="future"), gradient_steps=1,
                     train_freq=4, policy_kwargs=dict(net_arch=[64]), learning_starts=N_BITS * n_envs,
                     buffer_size=20 * n_envs, seed=757)
    model.learn(total_timesteps=100)
    assert model.replay_buffer.full and model._n_updates > 0


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.parametrize("n_steps", [4, 5])
@pytest.mark.parametrize("handle_timeout_termination", [False, True])
def test_truncate_last_trajectory(n_envs, n_steps, handle_timeout_termination):
    venv = bit_flipping(n_envs, step_reward="off")  # the buffer alone: no model, no q for step rewards
    replay_buffer = PosteriorHerReplayBuffer(buffer_size=int(1e4), observation_space=venv.observation_space,
                                             action_space=venv.action_space, env=venv, n_envs=n_envs, n_sampled_goal=2,
                                             goal_selection_strategy="future",
                                             handle_timeout_termination=handle_timeout_termination)
    rng = np.random.default_rng(0)
    observations = venv.reset()
    for _ in range(n_steps):
        actions = rng.random((n_envs, N_BITS))
        next_observations, rewards, dones, infos = venv.step(actions)
        replay_buffer.add(observations, next_observations, actions, rewards, dones, infos)
        observations = next_observations
    old_replay_buffer = deepcopy(replay_buffer)
    pos = replay_buffer.pos
    if handle_timeout_termination:
        env_idx_not_finished = np.where(replay_buffer._current_ep_start != pos)[0]
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        replay_buffer.truncate_last_trajectory()
    if (old_replay_buffer.dones[pos - 1] == 0).any():
        assert len(truncation_warnings(record)) == 1
    else:
        assert truncation_warnings(record) == []
    assert (replay_buffer._current_ep_start == pos).all()
    assert (replay_buffer.dones[pos - 1] == 1).all()
    if handle_timeout_termination:
        assert (replay_buffer.timeouts[pos - 1, env_idx_not_finished] == 1).all()
    assert (replay_buffer.ep_length[pos - 1] != 0).all()
    for key in ["observation", "desired_goal", "achieved_goal"]:
        assert np.allclose(old_replay_buffer.observations[key], replay_buffer.observations[key])
        assert np.allclose(old_replay_buffer.next_observations[key], replay_buffer.next_observations[key])
    assert np.allclose(old_replay_buffer.actions, replay_buffer.actions)
    assert np.allclose(old_replay_buffer.rewards, replay_buffer.rewards)
    assert np.allclose(old_replay_buffer.dones[: pos - 1], replay_buffer.dones[: pos - 1])
    assert np.allclose(old_replay_buffer.dones[pos:], replay_buffer.dones[pos:])
    for _ in range(10):
        actions = rng.random((n_envs, N_BITS))
        next_observations, rewards, dones, infos = venv.step(actions)
        replay_buffer.add(observations, next_observations, actions, rewards, dones, infos)
        observations = next_observations
    end_pos = replay_buffer.pos
    for key in ["observation", "desired_goal", "achieved_goal"]:
        assert np.allclose(old_replay_buffer.observations[key][:pos], replay_buffer.observations[key][:pos])
        assert not np.allclose(old_replay_buffer.observations[key][pos:end_pos],
                               replay_buffer.observations[key][pos:end_pos])
        assert np.allclose(old_replay_buffer.observations[key][end_pos:], replay_buffer.observations[key][end_pos:])
    assert np.allclose(old_replay_buffer.actions[:pos], replay_buffer.actions[:pos])
    assert not np.allclose(old_replay_buffer.actions[pos:end_pos], replay_buffer.actions[pos:end_pos])
    assert np.allclose(old_replay_buffer.dones[end_pos:], replay_buffer.dones[end_pos:])


# SB3's tests/test_save_load.py, SAC's cases


def test_set_env(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv

    def one():
        return LatentGoalWrapper(FloatBits(BitFlippingEnv(n_bits=N_BITS, continuous=True)))

    env, env2, env3, env4 = DummyVecEnv([one]), DummyVecEnv([one]), one(), DummyVecEnv([one, one])
    model = VGCRLSAC("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[16]), learning_starts=50, train_freq=4)
    model.learn(total_timesteps=64)
    model.set_env(env2, force_reset=True)
    assert model._last_obs is None
    model.learn(total_timesteps=64, reset_num_timesteps=True)
    assert model.num_timesteps == 64
    model.set_env(env3)
    model.learn(total_timesteps=64)
    with pytest.raises(AssertionError):  # num_envs must be the same
        model.set_env(env4)
    model.set_env(model.get_env(), force_reset=False)
    assert model._last_obs is not None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 2 * 64
    current_env = model.get_env()
    model.save(tmp_path / "test_save.zip")
    del model
    model = VGCRLSAC.load(tmp_path / "test_save.zip", env=current_env, force_reset=False)
    assert model._last_obs is not None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 3 * 64
    del model
    model = VGCRLSAC.load(tmp_path / "test_save.zip", env=env3, force_reset=True)
    assert model._last_obs is None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 3 * 64
    del model
    model = VGCRLSAC.load(tmp_path / "test_save.zip", env=env4)  # another number of envs
    model.learn(total_timesteps=64)


def test_exclude_include_saved_params(tmp_path):
    model = VGCRLSAC("MultiInputPolicy", bit_flipping(1), policy_kwargs=dict(net_arch=[16]), verbose=2)
    model.save(tmp_path / "test_save", exclude=["verbose"])
    del model
    model = VGCRLSAC.load(str(tmp_path / "test_save.zip"))
    assert model.verbose != 2
    model.verbose = 2
    model.save(tmp_path / "test_save", exclude=["verbose"], include=["verbose"])
    del model
    custom_objects = dict(learning_rate=2e-5, dummy=1.0)
    model = VGCRLSAC.load(str(tmp_path / "test_save.zip"), custom_objects=custom_objects, print_system_info=True)
    assert model.verbose == 2
    assert model.learning_rate == custom_objects["learning_rate"]
    assert not hasattr(model, "dummy")


@pytest.mark.parametrize("to", ["str", "pathlib", "bytes"])
def test_save_to_a_path_or_a_file_object_and_load_it(tmp_path, to):
    import io
    import pathlib

    model = VGCRLSAC("MultiInputPolicy", bit_flipping(1), policy_kwargs=dict(net_arch=[16]), learning_starts=20, seed=0)
    model.learn(40)
    target = {"str": str(tmp_path / "m"), "pathlib": pathlib.Path(tmp_path / "m"), "bytes": io.BytesIO()}[to]
    model.save(target)
    if to == "bytes":
        target.seek(0)
    else:
        assert (tmp_path / "m.zip").is_file() and not list(tmp_path.glob("*.tmp*")), "SB3's suffix, nothing half-written"
    loaded = VGCRLSAC.load(target if to == "bytes" else f"{tmp_path / 'm'}.zip")
    for name, value in model.posterior.state_dict().items():
        assert th.equal(value, loaded.posterior.state_dict()[name])
    for name, value in model.policy.state_dict().items():
        assert th.equal(value, loaded.policy.state_dict()[name])


# SB3's tests/test_buffers.py, the cases of a dict replay buffer


def test_replay_buffer_normalization():
    """Observations (z and goals included) and the recomputed rewards come out of sample() normalised."""
    from stable_baselines3.common.vec_env import VecNormalize

    env = VecNormalize(bit_flipping(1, step_reward="step"))
    model = VGCRLSAC("MultiInputPolicy", env, learning_starts=1000, buffer_size=100, seed=0)
    model.learn(100)  # random actions only: the buffer fills, nothing trains
    sample = model.replay_buffer.sample(50, env)
    for observations in [sample.observations, sample.next_observations]:
        for key in observations.keys():
            assert th.allclose(observations[key].mean(0), th.zeros(1), atol=1)
    assert np.allclose(sample.rewards.mean(0), np.zeros(1), atol=1)


@pytest.mark.parametrize("device", ["cpu", "auto"])
def test_device_buffer(device):
    from stable_baselines3.common.utils import get_device

    model = VGCRLSAC("MultiInputPolicy", bit_flipping(1), learning_starts=1000, buffer_size=100, device=device)
    model.learn(100)
    desired_device = get_device(device).type
    for value in model.replay_buffer.sample(50):
        if isinstance(value, dict):
            for key in value.keys():
                assert value[key].device.type == desired_device
        elif isinstance(value, th.Tensor):
            assert value.device.type == desired_device
        else:
            assert value is None  # discounts are only set for an n-step buffer
