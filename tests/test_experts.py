"""Target-velocity task, expert pipeline on a tiny budget, shipped target-state sets."""

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from sb3_vgcrl.envs.layouts import velocity_layout
from sb3_vgcrl.experts import (
    VELOCITY_LAYOUTS,
    available_target_states,
    collect_target_states,
    huber,
    load_target_states,
    make_task_env,
    save_target_states,
    target_states_for,
    target_velocities,
    train_expert,
)


def test_target_velocities():
    assert target_velocities(1).shape == (7, 1)
    grid = target_velocities(2)
    assert grid.shape == (49, 2) and len({tuple(t) for t in grid}) == 49
    assert set(grid[:, 0]) == {-2, -1, -0.5, 0, 0.5, 1, 2}


def test_task_reward_is_alive_bonus_minus_huber():
    env = make_task_env("Ant-v4")
    obs, _ = env.reset(seed=0, options={"target_velocity": [1.0, -0.5]})
    assert obs.shape == (29,) and np.array_equal(obs[-2:], [1.0, -0.5])
    obs, reward, _, _, info = env.step(env.action_space.sample())
    error = np.array([1.0, -0.5]) - np.array([info["x_velocity"], info["y_velocity"]])
    assert reward == pytest.approx(1.0 - huber(error).sum())
    np.testing.assert_allclose(info["velocity_error"], np.abs(error))
    assert huber(np.array([0.5, 3.0])).tolist() == [0.125, 2.5]


@pytest.mark.parametrize("env_id, n_states", [("HalfCheetah-v4", 42), ("Ant-v4", 294)])
def test_pipeline_end_to_end_on_a_tiny_budget(tmp_path, env_id, n_states):
    model, _ = train_expert(env_id, 150, tmp_path / "expert.zip", learning_starts=100, batch_size=32,
                            policy_kwargs=dict(net_arch=[32, 32]))
    assert (tmp_path / "expert.zip").is_file()
    data = collect_target_states(env_id, model, episode_steps=12)
    path = tmp_path / "states.npz"
    save_target_states(path, env_id, data, {"expert_budget_timesteps": 150})
    states = load_target_states(str(path))
    n_axes = len(VELOCITY_LAYOUTS[env_id].info_keys)
    assert states.observations.shape == (n_states, gym.make(env_id).observation_space.shape[0])
    assert states.target_velocity.shape == (n_states, n_axes) and states.positions.shape == (n_states, n_axes)
    assert states.tracking_error.shape == (n_states // 6, n_axes) and (states.tracking_error >= 0).all()
    # six states per target, every target present
    targets, counts = np.unique(states.target_velocity, axis=0, return_counts=True)
    assert len(targets) == n_states // 6 and set(counts) == {6}
    assert states.metadata["env_id"] == env_id and states.metadata["expert_budget_timesteps"] == 150
    assert states.metadata["mean_tracking_error"] == pytest.approx(float(states.tracking_error.mean()))
    assert states.velocity_obs_indices == list(VELOCITY_LAYOUTS[env_id].obs_indices)


def test_the_command_line(tmp_path):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    expert = tmp_path / "hc.zip"
    subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "train", "--env", "HalfCheetah-v4", "-n", "120",
                    "--learning-starts", "100", "-o", str(expert)], check=True, env=env, capture_output=True)
    assert json.loads(expert.with_suffix(".json").read_text())["n_timesteps"] == 120
    out = tmp_path / "states.npz"
    subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "HalfCheetah-v4", "--model",
                    str(expert), "-o", str(out), "--episode-steps", "10"], check=True, env=env, capture_output=True)
    assert load_target_states(str(out)).metadata["expert_budget_timesteps"] == 120


def test_unknown_set_name():
    with pytest.raises(ValueError, match=r"target states: no set named 'Hopper-v4'; available: "):
        load_target_states("Hopper-v4")


def test_unknown_env_layout():
    with pytest.raises(ValueError, match=r"env: no velocity layout for 'Hopper-v4'"):
        make_task_env("Hopper-v4")


@pytest.mark.parametrize("env_id, n_states", [(f"{name}-{version}", n) for version in ("v4", "v5")
                                               for name, n in (("HalfCheetah", 42), ("Ant", 294), ("Humanoid", 294))])
def test_shipped_sets(env_id, n_states):
    assert env_id in available_target_states()
    states = load_target_states(env_id)
    assert states.observations.shape == (n_states, *gym.make(env_id).observation_space.shape), "the env's own observations"
    assert states.metadata["velocity_obs_indices"] == list(velocity_layout(env_id).obs_indices)
    for key in ("expert_budget_timesteps", "mean_tracking_error", "tracking_error_per_target", "velocity_obs_indices"):
        assert key in states.metadata


def test_target_states_for_an_env():
    assert target_states_for("WindyPointMass2D-v0") is None, "no set is shipped for it: LGR is skipped"
    assert target_states_for("Ant-v4").observations.shape[0] == 294
    assert target_states_for("Ant-v4", "HalfCheetah-v4").observations.shape[0] == 42
    with pytest.raises(ValueError, match=r"env: no velocity layout for 'WindyPointMass2D-v0'"):
        target_states_for("WindyPointMass2D-v0", "Ant-v4")
