"""The envs users run (issue 10): Gymnasium-Robotics GoalEnvs and mazes, MuJoCo v5, the default entry."""

import pathlib
import re

import gymnasium as gym
import numpy as np
import pytest
import torch as th
import yaml
from gymnasium.utils.env_checker import check_env

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.envs import layouts
from sb3_vgcrl.metrics import Rollouts, coverage, fine_coverage
from sb3_vgcrl.posterior import intrinsic_reward
from sb3_vgcrl.skills import SkillEnv
from tests.helpers import run

FLAGS = ["--eval-episodes", "2", "--verbose", "0"]


def tiny(learning_starts):
    return [*FLAGS, "-params", "batch_size:32", "policy_kwargs:dict(net_arch=[32, 32])", f"learning_starts:{learning_starts}"]


def test_a_goal_env_gives_the_policy_its_observation_and_q_its_achieved_goal():
    maze = gym.make("PointMaze_UMaze-v3")
    env = LatentGoalWrapper(gym.make("PointMaze_UMaze-v3"))
    assert env.observation_space["observation"] == maze.observation_space["observation"]
    assert env.observation_space["achieved_goal"].shape == (2,) and env.observation_space["desired_goal"].shape == (2,)
    obs, _ = env.reset(seed=3)
    maze_obs, _ = maze.reset(seed=3)
    np.testing.assert_allclose(obs["observation"], maze_obs["observation"])
    np.testing.assert_allclose(obs["achieved_goal"], maze_obs["achieved_goal"], rtol=1e-6)
    assert not np.allclose(obs["desired_goal"], maze_obs["desired_goal"]), "z, not the maze's goal"
    with_goal = LatentGoalWrapper(gym.make("PointMaze_UMaze-v3"), keep_env_goal=True)
    assert with_goal.observation_space["observation"].shape == (6,)
    np.testing.assert_allclose(with_goal.reset(seed=3)[0]["observation"][4:], maze_obs["desired_goal"])
    check_env(LatentGoalWrapper(gym.make("PointMaze_UMaze-v3")), skip_render_check=True)
    with pytest.raises(ValueError, match="keep_env_goal: only for a GoalEnv"):
        LatentGoalWrapper(gym.make("Pendulum-v1"), keep_env_goal=True)


def test_a_goal_envs_rewards_are_vectorised_and_are_q_s():
    env = LatentGoalWrapper(gym.make("PointMaze_UMaze-v3"))
    model = VGCRLSAC("MultiInputPolicy", env, learning_starts=300, buffer_size=2000, batch_size=32,
                     policy_kwargs=dict(net_arch=[16]), seed=0)
    model.learn(400)
    goals = np.random.default_rng(0).uniform(-2, 2, (5, 2)).astype(np.float32)
    latents = np.random.default_rng(1).uniform(-1, 1, (5, 2)).astype(np.float32)
    rewards = env.compute_reward(goals, latents, None)
    with th.no_grad():
        expected = intrinsic_reward(model.posterior, model.prior, th.as_tensor(latents), th.as_tensor(goals))
    np.testing.assert_allclose(rewards, expected.numpy(), rtol=1e-6)
    assert rewards[2] == pytest.approx(float(env.compute_reward(goals[2], latents[2], None)), rel=1e-6)
    np.testing.assert_array_equal(env.compute_terminated(goals, latents, None), np.zeros(5, dtype=bool))
    np.testing.assert_array_equal(env.compute_truncated(goals, latents[0], None), np.zeros(5, dtype=bool))
    batch = model.replay_buffer.sample(16)  # the buffer's rewards of real and relabelled rows are q's too
    with th.no_grad():
        recomputed = env.compute_reward(batch.next_observations["achieved_goal"].numpy(),
                                        batch.observations["desired_goal"].numpy(), None)
    np.testing.assert_allclose(batch.rewards.numpy().ravel(), recomputed, rtol=1e-5, atol=1e-5)


def test_maze_cells_and_walls_follow_the_maze():
    maze = layouts.maze_of(gym.make("PointMaze_UMaze-v3"))
    assert maze is not None and layouts.maze_of(gym.make("Pendulum-v1")) is None
    centre = maze.cell_rowcol_to_xy(np.array([1, 1]))
    assert tuple(layouts.maze_cells(maze, [centre])[0]) == (1, 1)
    assert tuple(layouts.maze_cells(maze, [centre + [1.0, 0.0]])[0]) == (1, 2)
    walls = layouts.maze_walls(maze)
    assert len(walls) == sum(cell == 1 for row in maze.maze_map for cell in row) and walls[0][2] == 1.0


def test_maze_coverage_counts_cells_and_quarter_cell_bins():
    maze = layouts.maze_of(gym.make("PointMaze_UMaze-v3"))
    centre = maze.cell_rowcol_to_xy(np.array([1, 1]))  # a free cell of side maze_size_scaling = 1
    offsets = np.array([[-0.4, -0.4], [-0.3, -0.3], [0.1, -0.4], [0.4, 0.4]])  # 3 quarter bins of one cell
    positions = [(centre + offsets).astype(np.float32), (centre + [[1.0, 0.0]]).astype(np.float32)]
    episodes = Rollouts(np.zeros((2, 2)), [np.zeros((4, 2)), np.zeros((1, 2))], [np.zeros((4, 4)), np.zeros((1, 4))],
                        positions, maze)
    assert coverage(episodes) == 2 and fine_coverage(episodes) == 3 + 1
    outside = Rollouts(episodes.latents, episodes.goals, episodes.observations, positions)
    assert fine_coverage(outside) is None and coverage(outside) == len({tuple(c) for p in positions for c in np.floor(p)})


@pytest.mark.slow
def test_a_point_maze_trains_evaluates_and_plots_through_the_cli(tmp_path):
    run("sb3_vgcrl.train", "--env", "PointMaze_UMaze-v3", "-n", "700", "-f", str(tmp_path), "--seed", "1",
        "--eval-freq", "700", *tiny(300))
    result = run("sb3_vgcrl.evaluate", "--env", "PointMaze_UMaze-v3", "-f", str(tmp_path), "--n-episodes", "3",
                 "--episode-steps", "50")
    lines = {line.split()[0]: line for line in result.stdout.strip().splitlines()[-3:]}
    header, row, random = lines["env"].split(), lines["PointMaze_UMaze-v3"].split(), lines["random"].split()
    assert header[header.index("coverage") + 1:header.index("coverage") + 7] == [
        "coverage_fine", "goal", "distance", "/", "success", "distance"]
    cells, fine, goal_distance, _, goal_success, distance = row[-6:]
    # zero-shot goal reaching toward the 7 free cells' centres (maze units; share within half a cell)
    assert 0.0 <= float(goal_distance) < 5.0 and float(goal_success) * 7 == pytest.approx(round(float(goal_success) * 7))
    assert row[0] == "PointMaze_UMaze-v3" and 1 <= int(cells) <= 7, "coverage in maze cells (7 free cells)"
    assert int(cells) <= int(fine) <= 16 * 7, "coverage_fine in quarter-cell bins"
    assert 0.0 <= float(distance) <= 5.0, "distance in maze units (the U-maze is 3 x 3 cells of 1)"
    # random actions beside, on as many episodes of the same maze (3), the same columns
    assert random[:2] == ["random", "actions"] and len(random) == 2 + 6 and 1 <= int(random[2]) <= 7
    assert int(random[2]) <= int(random[3]) and 0.0 <= float(random[4]) < 5.0 and 0.0 <= float(random[-1]) <= 5.0
    evaluations = np.load(tmp_path / "vgcrl_sac" / "PointMaze_UMaze-v3_1" / "evaluations.npz")
    assert 1 <= evaluations["coverage"][-1] <= 7 and evaluations["coverage"][-1] <= evaluations["coverage_fine"][-1]
    assert 0.0 <= evaluations["goal_distance"][-1] < 5.0 and 0.0 <= evaluations["goal_success"][-1] <= 1.0
    out = tmp_path / "skills.png"
    run("sb3_vgcrl.plot", "skills", "--env", "PointMaze_UMaze-v3", "-f", str(tmp_path), "--sweep", "4",
        "--episode-steps", "30", "-o", str(out))
    assert out.stat().st_size > 5000
    # reaching a given x-y with the trained skills: docs/skills.md's example, on this run and a tiny budget
    reached = run("sb3_vgcrl.enjoy", "--env", "PointMaze_UMaze-v3", "-f", str(tmp_path), "--goal", "1.0,-1.0",
                  "--n-episodes", "1", "-n", "40")
    assert "goal g* = [ 1.,-1.]: z* = mode q(z | g*)" in reached.stdout and 0 <= float(reached.stdout.split()[-1]) < 10
    page = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "skills.md").read_text()
    code = re.search(r"# Skills for goals\n\n```python\n(.*?)```", page, re.S).group(1)
    short = (code.replace('"logs"', repr(str(tmp_path))).replace("PointMaze_Medium-v3", "PointMaze_UMaze-v3")
             .replace(".learn(20_000)", ".learn(40)"))
    assert short.count("\n") == code.count("\n") and ".learn(40)" in short
    namespace: dict = {}
    exec(compile(short, "docs/skills.md", "exec"), namespace)
    assert namespace["z"].shape == (2,) and isinstance(namespace["env"], SkillEnv)


@pytest.mark.slow
def test_an_ant_maze_and_a_v5_locomotion_env_train_through_the_cli(tmp_path):
    for env_id in ("AntMaze_UMaze-v5", "HalfCheetah-v5"):
        run("sb3_vgcrl.train", "--env", env_id, "-n", "250", "-f", str(tmp_path), "--eval-freq", "-1",
            "--env-kwargs", "max_episode_steps:100", *tiny(200), timeout=600)
        model = VGCRLSAC.load(tmp_path / "vgcrl_sac" / f"{env_id}_1" / f"{env_id}.zip")
        assert model.num_timesteps == 250 and model._n_updates > 0
    assert layouts.velocity_layout("Ant-v5").obs_indices == (13, 14)


@pytest.mark.slow
def test_an_env_without_an_entry_trains_from_the_default_entry(tmp_path):
    result = run("sb3_vgcrl.train", "--env", "Pendulum-v1", "-n", "450", "-f", str(tmp_path), "--eval-freq", "-1",
                 *tiny(400))
    assert "--env Pendulum-v1: no entry in the package's vgcrl_sac.yml; using its 'default' entry" in result.stderr
    config = yaml.safe_load((tmp_path / "vgcrl_sac" / "Pendulum-v1_1" / "Pendulum-v1" / "config.yml").read_text())
    assert config["latent_dim"] == 2 and config["spectral_norm"] == 2.0 and "goal_indices" not in config
