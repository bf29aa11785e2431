"""Skills for goals (issue 23, item 5): model.latent_for, enjoy --goal, evaluate --goals, and SkillEnv under an
SB3 algorithm."""

import json

import numpy as np
import pytest
import torch as th
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import SAC

from sb3_vgcrl.skills import SkillEnv
from sb3_vgcrl.zoo.runs import load_run
from tests.helpers import ENV, TINY, run


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    logs = tmp_path_factory.mktemp("skills")
    run("sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(logs), "--seed", "1", "--eval-freq", "-1",
        "--verbose", "0", *TINY)
    return logs, load_run(str(logs), ENV)


@pytest.mark.slow
def test_latent_for_is_the_mode_of_q_single_and_batched(trained):
    _, run_ = trained
    model = run_.model
    goals = np.array([[0.5, -0.5], [2.0, 1.0], [0.0, 0.0]], dtype=np.float32)
    z = model.latent_for(goals)
    assert z.shape == (3, model.prior.dim) and z.dtype == np.float32
    np.testing.assert_allclose(z, model.posterior.mode(th.as_tensor(goals)).detach().numpy(), rtol=1e-6)
    np.testing.assert_array_equal(model.latent_for(goals[1]), z[1])
    assert run_.config.model["posterior"]["mapping"] == "identity"
    np.testing.assert_array_equal(z, goals), "the point mass's preset is identity GCRL (no tanh): z* = g*"
    with pytest.raises(ValueError, match=r"goal: expected finite goal features of shape \(2,\) or \(n, 2\), got shape \(3,\)"):
        model.latent_for([1.0, 2.0, 3.0])


@pytest.mark.slow
def test_enjoy_goal_and_evaluate_goals_report_the_distance_reached(trained, tmp_path):
    logs, run_ = trained
    shown = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(logs), "--goal", "0.5,-0.5", "--n-episodes", "1", "-n", "30")
    z_star = run_.model.latent_for(np.array([0.5, -0.5], dtype=np.float32))
    assert "goal g* = [ 0.5,-0.5]: z* = mode q(z | g*) = " in shown.stdout and "|g - g*| at end" in shown.stdout
    distance = float(shown.stdout.strip().splitlines()[-1].split()[-1])
    assert 0 <= distance < 100
    bad = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(logs), "--goal", "1,2,3", check=False)
    assert bad.returncode == 2 and "--goal: the run's goal features have 2 finite values, got '1,2,3'" in bad.stderr

    goals = tmp_path / "goals.csv"
    goals.write_text("0.5,-0.5\n-1.0,1.0\n")
    out = tmp_path / "reached.json"
    printed = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(logs), "--goals", str(goals), "--episode-steps", "30",
                  "--json", str(out))
    result = json.loads(out.read_text())
    assert [row["goal"] for row in result["goals"]] == [[0.5, -0.5], [-1.0, 1.0]]
    np.testing.assert_allclose(result["goals"][0]["latent"], z_star, rtol=1e-6)
    assert all(row["steps"] == 30 and 0 <= row["final_distance"] < 100 for row in result["goals"])
    assert "mean over 2 goals" in printed.stdout
    (tmp_path / "bad.csv").write_text("1,2,3\n")
    bad = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(logs), "--goals", str(tmp_path / "bad.csv"), check=False)
    assert bad.returncode == 2 and "must hold rows of 2 finite goal features, got shape (1, 3)" in bad.stderr


def test_skill_env_runs_k_skill_steps_and_an_sb3_algorithm_learns_on_it(trained):
    _, run_ = trained
    env = SkillEnv.from_run(run_, skill_steps=5)
    check_env(env, skip_render_check=True)
    assert env.action_space.shape == (run_.model.prior.dim,) and env.observation_space == run_.make_env().observation_space["observation"]

    # one skill step = 5 env steps of the frozen policy on that z, and the env's own rewards summed
    obs, _ = env.reset(seed=3)
    z = np.array([0.3, -0.6], dtype=np.float32)
    high_obs, reward, terminated, truncated, info = env.step(z)
    replay = run_.make_env()
    replay.step_reward = "off"
    low_obs, _ = replay.reset(seed=3, options={"latent": z})
    np.testing.assert_array_equal(low_obs["observation"], obs)
    total = 0.0
    for _ in range(5):
        action, _ = run_.model.predict(low_obs, deterministic=True)
        low_obs, _, _, _, low_info = replay.step(action)
        total += low_info["env_reward"]
    np.testing.assert_array_equal(high_obs, low_obs["observation"])
    assert reward == pytest.approx(total) and np.array_equal(info["latent"], z)

    downstream = SAC("MlpPolicy", env, learning_starts=10, batch_size=16, policy_kwargs=dict(net_arch=[16]), seed=0)
    downstream.learn(30)
    assert downstream.num_timesteps == 30 and downstream.replay_buffer.size() == 30
