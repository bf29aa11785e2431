"""Target-velocity task, expert pipeline on a tiny budget, shipped target-state sets."""

import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC

from sb3_vgcrl.envs.layouts import VELOCITY_LAYOUTS, velocity_layout
from sb3_vgcrl.envs.rotation import TurnedStepper, tilt_degrees, turn_state
from sb3_vgcrl.experts import main
from sb3_vgcrl.experts.cli import checkpoint_budget
from sb3_vgcrl.experts.collection import TOLERANCES, collect_target_states, reference_rollouts, state_velocity_errors
from sb3_vgcrl.experts.training import (
    TargetVelocityWrapper,
    alive_bonuses,
    checkpoint_folder,
    huber,
    make_task_env,
    retask_replay_buffer,
    smooth_l1,
    speeds_along_x,
    target_velocities,
    train_expert,
    turned_onto,
)
from sb3_vgcrl.target_states import TargetStates, available_target_states, load_target_states, save_target_states, target_states_for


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


@pytest.mark.parametrize("env_id, n_states", [("HalfCheetah-v4", 42), ("Ant-v5", 294)])
def test_pipeline_end_to_end_on_a_tiny_budget(tmp_path, env_id, n_states):
    # Ant-v5's states come from an expert of Ant-v4, which reads the observation prefix both share
    expert_env = env_id.replace("v5", "v4")
    model, _ = train_expert(expert_env, 150, tmp_path / "expert.zip", learning_starts=100, batch_size=32,
                            policy_kwargs=dict(net_arch=[32, 32]))
    assert (tmp_path / "expert.zip").is_file()
    data, report = collect_target_states(env_id, model, episode_steps=12, tolerance=float("inf"))
    assert report["targets_kept"] == report["targets_total"] == n_states // 6 and report["dropped_targets"] == []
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


def test_a_resumed_expert_continues_from_its_checkpoint(tmp_path):
    out = tmp_path / "expert.zip"
    kwargs = dict(learning_starts=50, batch_size=16, policy_kwargs=dict(net_arch=[16]), save_freq=40)
    first, _ = train_expert("HalfCheetah-v4", 100, out, **kwargs)
    assert first.num_timesteps == 100 and (checkpoint_folder(out) / "rl_model_100_steps.zip").is_file()
    progress = json.loads((checkpoint_folder(out) / "progress.json").read_text())
    assert progress["num_timesteps"] == 100 and progress["seconds"] > 0
    second, seconds = train_expert("HalfCheetah-v4", 130, out, **kwargs)
    assert second.num_timesteps == 130 and second.replay_buffer.size() == 130, "the buffer came back with the model"
    assert seconds > progress["seconds"], "wall time adds up over the calls"
    np.testing.assert_array_equal(first.replay_buffer.observations[:100], second.replay_buffer.observations[:100])


def test_only_states_at_their_targets_are_kept(tmp_path):
    """An untrained expert comes to rest: only the target 0 has steady states within 0.15 m/s."""
    model, _ = train_expert("HalfCheetah-v4", 60, tmp_path / "expert.zip", learning_starts=100,
                            policy_kwargs=dict(net_arch=[8]))
    data, report = collect_target_states("HalfCheetah-v4", model, episode_steps=60, episodes_per_target=2)
    errors = state_velocity_errors(data["observations"], data["target_velocity"], [8])
    assert report["tolerance"] == 0.15 and len(data["observations"]) == 6 * report["targets_kept"]
    assert (errors <= 0.15).all() and len(errors) > 0
    assert [2.0] in report["dropped_targets"] and [-2.0] in report["dropped_targets"]
    assert report["targets_kept"] + len(report["dropped_targets"]) == 7
    assert all(not v["kept"] for k, v in report["per_target"].items() if [float(k)] in report["dropped_targets"])


def test_reference_scores_follow_the_metrics_definitions():
    """LGR_v and LGR(z) of the stored reference segments, recomputed here with numpy and q's mode."""
    from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
    from sb3_vgcrl.priors import make_prior

    rng = np.random.default_rng(0)
    targets = np.array([[-1.0], [1.0]], dtype=np.float32)
    observations = rng.normal(size=(4, 17)).astype(np.float32)
    lengths = np.array([3, 2])
    expert_obs = rng.normal(size=(5, 17)).astype(np.float32)
    zero_obs = rng.normal(size=(4, 17)).astype(np.float32)
    states = TargetStates(observations, np.repeat(targets, 2, axis=0), rng.normal(size=(4, 1)).astype(np.float32),
                          np.zeros((2, 1), np.float32), {"velocity_obs_indices": [8, 9], "position_info_keys": ["x_position"]},
                          {"reference_zero_observations": zero_obs, "reference_zero_positions": np.zeros((4, 1)),
                           "reference_expert_observations": expert_obs, "reference_expert_positions": np.zeros((5, 1)),
                           "reference_expert_lengths": lengths})
    th.manual_seed(0)
    q = FamilyPosterior(2, make_prior("uniform", 2), PosteriorConfig())
    scores = states.reference_scores(posterior=q, goal_indices=[0, 3])
    segment = [expert_obs[:3], expert_obs[:3], expert_obs[3:], expert_obs[3:]]

    def lgr_v(parts):
        return np.mean([np.sqrt(np.mean((p[:, [8, 9]] - s[[8, 9]]) ** 2, axis=1)).mean() for p, s in zip(parts, observations)])

    def lgr_z(parts):
        with th.no_grad():
            mode = lambda x: q.mode(th.as_tensor(x[:, [0, 3]])).numpy()
            return np.mean([np.sqrt(np.mean((mode(p) - mode(s[None])) ** 2, axis=1)).mean() for p, s in zip(parts, observations)])

    assert scores["LGR_v_expert"] == pytest.approx(lgr_v(segment), rel=1e-6)
    assert scores["LGR_v_zero"] == pytest.approx(lgr_v([zero_obs] * 4), rel=1e-6)
    assert scores["LGR_z_expert"] == pytest.approx(lgr_z(segment), rel=1e-5)
    assert scores["LGR_z_zero"] == pytest.approx(lgr_z([zero_obs] * 4), rel=1e-5)
    # chosen targets only; without q, no LGR(z)
    only = states.reference_scores(chosen=np.array([2, 3]))
    by_hand = np.mean([np.sqrt(np.mean((expert_obs[3:, [8, 9]] - s[[8, 9]]) ** 2, axis=1)).mean() for s in observations[2:]])
    assert only["LGR_v_expert"] == pytest.approx(by_hand, rel=1e-6)
    assert only["LGR_z_expert"] is None and only["LGR_z_zero"] is None


def test_a_zero_action_cheetah_comes_to_rest_in_its_reference():
    env_id = "HalfCheetah-v4"
    expert = SAC("MlpPolicy", make_task_env(env_id), policy_kwargs=dict(net_arch=[8]), learning_starts=0, seed=0)
    reference = reference_rollouts(env_id, expert, np.array([[1.0], [-2.0]], np.float32), episode_steps=300)
    assert reference["reference_zero_observations"].shape == (30, 17)
    assert np.abs(reference["reference_zero_observations"][:, 8]).max() < 0.05, "at rest after 270 steps"
    np.testing.assert_array_equal(reference["reference_expert_lengths"], [30, 30])


@pytest.mark.slow
def test_the_command_line(tmp_path):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    expert = tmp_path / "hc.zip"
    subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "train", "--env", "HalfCheetah-v4", "-n", "120",
                    "--learning-starts", "100", "-o", str(expert)], check=True, env=env, capture_output=True)
    assert json.loads(expert.with_suffix(".json").read_text())["n_timesteps"] == 120
    out = tmp_path / "states.npz"
    done = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "HalfCheetah-v4", "--model",
                           str(expert), "-o", str(out), "--episode-steps", "10", "--tolerance", "inf",
                           "--max-expert-ratio", "inf"], check=True, env=env, capture_output=True, text=True)
    states = load_target_states(str(out))
    assert states.metadata["expert_budget_timesteps"] == 120 and "LGR_v(s) of a zero-action policy" in done.stdout
    assert set(states.metadata["reference_scores"]) == {"LGR_v_zero", "LGR_v_expert"}
    assert states.metadata["collection"]["targets_kept"] == 7 and states.reference["reference_expert_lengths"].shape == (7,)
    # nothing within a tolerance of 0: one line, exit 1, no file
    nothing = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "HalfCheetah-v4", "--model",
                              str(expert), "-o", str(tmp_path / "none.npz"), "--episode-steps", "10", "--tolerance", "0"],
                             env=env, capture_output=True, text=True)
    assert nothing.returncode == 1 and "nothing written" in nothing.stderr and not (tmp_path / "none.npz").exists()
    # an expert that does not beat standing still on its kept targets (a ratio of 0 no expert meets): no set either
    worse = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "HalfCheetah-v4", "--model",
                            str(expert), "-o", str(tmp_path / "worse.npz"), "--episode-steps", "10", "--tolerance", "inf",
                            "--max-expert-ratio", "0"], env=env, capture_output=True, text=True)
    assert worse.returncode == 1 and "--max-expert-ratio" in worse.stderr and not (tmp_path / "worse.npz").exists()
    assert len([line for line in worse.stderr.splitlines() if line.startswith("error:")]) == 1, worse.stderr


@pytest.mark.slow
def test_an_expert_stopped_by_sigint_saves_where_it_stopped_and_the_same_command_continues(tmp_path):
    """SIGINT ends `experts train` at the next step with a checkpoint of that step (not the last periodic
    one), one line and exit 130; the same command then continues from exactly that step."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    folder = tmp_path / "checkpoints"
    command = [sys.executable, "-m", "sb3_vgcrl.experts", "train", "--env", "HalfCheetah-v4", "-n", "100000",
               "--learning-starts", "100", "--save-freq", "150", "-o", str(tmp_path / "hc.zip"), "--checkpoints", str(folder)]
    run = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and not (folder / "progress.json").is_file():
        time.sleep(0.2)
    assert (folder / "progress.json").is_file(), "the first checkpoint (150 steps) was written"
    time.sleep(1.0)  # some steps past it
    run.send_signal(signal.SIGINT)
    stdout, stderr = run.communicate(timeout=120)
    assert run.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "the same command continues" in stderr.splitlines()[-1], stderr[-2000:]
    progress = json.loads((folder / "progress.json").read_text())
    stopped = progress["num_timesteps"]
    assert stopped > 150 and progress["checkpoint"] == f"rl_model_{stopped}_steps.zip", progress
    assert SAC.load(folder / progress["checkpoint"]).num_timesteps == stopped
    assert (folder / f"rl_model_replay_buffer_{stopped}_steps.pkl").is_file(), "its buffer beside it"
    assert f"stopped at step {stopped}" in stderr.splitlines()[-1]

    command[command.index("-n") + 1] = str(stopped + 20)
    again = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert f"continuing {folder / progress['checkpoint']} ({stopped} of {stopped + 20} steps)" in again.stdout
    assert json.loads((tmp_path / "hc.json").read_text())["n_timesteps"] == stopped + 20


def test_unknown_set_name():
    with pytest.raises(ValueError, match=r"target states: no set named 'Hopper-v4'; available: "):
        load_target_states("Hopper-v4")


def test_unknown_env_layout():
    with pytest.raises(ValueError, match=r"env: no velocity layout for 'Hopper-v4'"):
        make_task_env("Hopper-v4")


@pytest.mark.parametrize("env_id", available_target_states())
def test_every_shipped_state_is_at_its_target(env_id):
    """Read from the stored observations, not from the metadata: each state's own velocity is within
    0.15 m/s (x) / 0.3 m/s (x-y) of its target; every target of the grid is kept or listed as dropped."""
    states = load_target_states(env_id)
    layout = velocity_layout(env_id)
    n_axes = len(layout.obs_indices)
    assert states.metadata["format_version"] == 2
    assert states.observations.shape[1:] == gym.make(env_id).observation_space.shape, "the env's own observations"
    assert states.metadata["velocity_obs_indices"] == list(layout.obs_indices)
    errors = state_velocity_errors(states.observations, states.target_velocity, layout.obs_indices)
    assert errors.max() <= TOLERANCES[n_axes] + 1e-6, f"{(errors > TOLERANCES[n_axes]).sum()} states off their targets"
    kept, counts = np.unique(states.target_velocity, axis=0, return_counts=True)
    assert set(counts) == {6}
    report = states.metadata["collection"]
    dropped = {tuple(t) for t in report["dropped_targets"]}
    grid = {tuple(t) for t in target_velocities(n_axes)}
    assert {tuple(t) for t in kept} | dropped == grid and not dropped & {tuple(t) for t in kept}
    assert report["targets_kept"] == len(kept) and report["tolerance"] == TOLERANCES[n_axes]
    for key in ("expert_budget_timesteps", "expert_train_seconds", "tracking_error_per_target", "reference_scores"):
        assert states.metadata[key] is not None, key
    # the stored reference rollouts give the scores the metadata records
    scores = states.reference_scores()
    for key, value in states.metadata["reference_scores"].items():
        assert scores[key] == pytest.approx(value, rel=1e-6)


@pytest.mark.parametrize("env_id", ["HalfCheetah-v4", "HalfCheetah-v5"])
def test_the_cheetah_sets_cover_the_paper_grid_and_the_expert_beats_standing_still(env_id):
    states = load_target_states(env_id)
    assert len(np.unique(states.target_velocity, axis=0)) == 7, "all of {-2, -1, -0.5, 0, 0.5, 1, 2}"
    scores = states.reference_scores()
    # issue 21's bar: 0.23 with the 400k-step expert (penalty beta 0.1), 0.37 with the earlier 150k one whose forward
    # gaits ran 0.34-0.94 m/s slow (benchmarks/results/experts/README.md)
    assert scores["LGR_v_expert"] < 0.3 * scores["LGR_v_zero"], scores
    # standing still: the zero-action cheetah's velocity at the end is ~0, so its LGR_v is ~ mean |v*|
    assert scores["LGR_v_zero"] == pytest.approx(np.abs(states.observations[:, 8]).mean(), abs=0.05)


@pytest.mark.parametrize("env_id", ["Ant-v4", "Ant-v5"])
def test_the_ant_sets_cover_the_grid_and_the_expert_beats_standing_still(env_id):
    states = load_target_states(env_id)
    assert len(np.unique(states.target_velocity, axis=0)) >= 45, "issue 21: at least 45 of the 49 targets"
    assert states.metadata["collection"]["speed_only"], "a speed-only expert's states, turned onto their targets"
    scores = states.reference_scores()
    # the 250k-step expert tracks 0.5-1.4 m/s but not 2-2.8 m/s steadily: better than standing still, not by much
    # (benchmarks/results/experts/README.md)
    assert scores["LGR_v_expert"] < scores["LGR_v_zero"], scores


@pytest.mark.parametrize("env_id", ["Humanoid-v4", "Humanoid-v5"])
def test_the_humanoid_sets_hold_the_slow_targets_and_the_expert_beats_standing_still(env_id):
    states = load_target_states(env_id)
    kept = {tuple(t) for t in np.unique(states.target_velocity, axis=0).tolist()}
    slow = {(vx, vy) for vx in (-0.5, 0.0, 0.5) for vy in (-0.5, 0.0, 0.5)}
    assert slow <= kept, f"issue 21: all 9 of {{-0.5, 0, 0.5}}^2; missing {sorted(slow - kept)}"
    assert states.metadata["collection"]["speed_only"], "a speed-only expert's states, turned onto their targets"
    scores = states.reference_scores()
    # the 1,207,201-step expert (trained on speeds up to 0.75 m/s) at 0.65 of standing still on its 21 targets
    # (benchmarks/results/experts/README.md)
    assert scores["LGR_v_expert"] < 0.8 * scores["LGR_v_zero"], scores


def test_target_states_for_an_env():
    assert target_states_for("WindyPointMass2D-v0") is None, "no set is shipped for it: LGR is skipped"
    assert target_states_for("HalfCheetah-v4").observations.shape[0] == 42
    assert target_states_for("Ant-v4", "HalfCheetah-v4").observations.shape[0] == 42
    with pytest.raises(ValueError, match=r"env: no velocity layout for 'WindyPointMass2D-v0'"):
        target_states_for("WindyPointMass2D-v0", "HalfCheetah-v4")


def test_speeds_along_x_are_the_grid_speeds():
    speeds = speeds_along_x()
    assert speeds.shape == (10, 2) and (speeds[:, 1] == 0).all()
    norms = np.linalg.norm(target_velocities(2), axis=1)
    np.testing.assert_allclose(sorted(speeds[:, 0]), sorted(set(np.round(norms, 6))), atol=1e-6)
    assert speeds[:, 0].max() == pytest.approx(2 * np.sqrt(2)) and len(speeds_along_x(1.5)) == 6


def test_the_auto_alive_bonus_pays_for_standing_on_every_target():
    env = make_task_env("Ant-v4", targets=speeds_along_x(), alive_bonus="auto")
    assert env.alive_bonus == pytest.approx(1 + huber(np.array([2 * np.sqrt(2)]))[0])
    assert env.observation_space.high[-2] == pytest.approx(2 * np.sqrt(2)), "the target entry's bound covers the fastest"
    env.reset(seed=0, options={"target_velocity": [2 * np.sqrt(2), 0.0]})
    _, reward, _, _, _ = env.step(np.zeros(8))
    assert reward >= 0.9, "standing still is better than falling on the fastest target"
    assert make_task_env("Ant-v4").alive_bonus == 1.0, "the default stays 1"


# Humanoid's PGS solver with pyramidal friction cones is not exactly rotation invariant (sb3_vgcrl.envs.rotation)
@pytest.mark.parametrize("env_id, velocity, tol, tol_invariant", [("Ant-v4", [13, 14], 1e-9, 1e-9),
                                                                  ("Ant-v5", [13, 14], 1e-9, 1e-9),
                                                                  ("Humanoid-v4", [22, 23], 1e-2, 0.2)])
def test_a_turned_step_is_the_recorded_step_turned(env_id, velocity, tol, tol_invariant):
    """Stepping the turned state gives the recorded observation with its x-y velocity turned and its
    rotation-invariant entries (height, joint angles and speeds) unchanged; turning by 0 gives it exactly."""
    env = gym.make(env_id)
    env.reset(seed=3)
    data, stepper = env.unwrapped.data, TurnedStepper(env_id)
    n_joints = env.unwrapped.model.nq - 7
    invariant = [0, *range(5, 5 + n_joints), *range(velocity[1] + 2, velocity[1] + 5 + n_joints)]  # z, joints, omega + joint speeds
    angle = 2.2
    turn = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    rng = np.random.default_rng(0)
    for _ in range(20):
        qpos, qvel, warm = data.qpos.copy(), data.qvel.copy(), data.qacc_warmstart.copy()
        action = 0.3 * rng.uniform(-1, 1, env.action_space.shape)
        obs, *_ = env.step(action)
        same, _ = stepper.step(qpos, qvel, action, 0.0, warm)
        np.testing.assert_array_equal(same, obs)
        turned, info = stepper.step(qpos, qvel, action, angle, warm)
        np.testing.assert_allclose(turned[velocity], turn @ obs[velocity], atol=tol)
        np.testing.assert_allclose(turned[invariant], obs[invariant], atol=tol_invariant)
        assert np.hypot(info["x_position"], info["y_position"]) == pytest.approx(
            np.hypot(*env.unwrapped.data.qpos[:2]), abs=0.05), "the turn is about the origin"
    qpos, qvel = turn_state(data.qpos, data.qvel, angle)
    assert np.linalg.norm(qpos[3:7]) == pytest.approx(1.0) and np.array_equal(qpos[7:], data.qpos[7:])
    with pytest.raises(ValueError, match="HalfCheetah-v4's robot has no free root joint"):
        TurnedStepper("HalfCheetah-v4")


@pytest.mark.slow
def test_a_rotating_expert_gives_every_direction_from_its_speeds(tmp_path):
    targets = speeds_along_x()
    model, _ = train_expert("Ant-v4", 150, tmp_path / "expert.zip", learning_starts=100, batch_size=32,
                            policy_kwargs=dict(net_arch=[32, 32]), targets=targets, alive_bonus="auto")
    data, report = collect_target_states("Ant-v4", model, episode_steps=16, tolerance=float("inf"), rotate=True,
                                         episodes_per_target=1)
    assert report["targets_kept"] == 49 and report["rotated"] and data["observations"].shape == (294, 27)
    for key, entry in report["per_target"].items():
        target = np.array([float(v) for v in key.split(",")])
        assert entry["asked_velocity"] == pytest.approx([np.linalg.norm(target), 0.0], abs=1e-5)
        assert entry["turned_by_rad"] == pytest.approx(np.arctan2(target[1], target[0]) if target.any() else 0.0, abs=1e-6)
        assert entry["episodes"] == 1, "the targets of one speed share its episodes"
    # the targets of one speed, turned back, are states of the same +x gait: their speeds |v| come from one pool,
    # and their rotation-invariant entries (height, joints) are those of real, different steps
    speed_one = [i for i, t in enumerate(data["target_velocity"]) if np.isclose(np.linalg.norm(t), 1.0)]
    assert len(speed_one) == 4 * 6
    invariant = data["observations"][speed_one][:, [0, *range(5, 13)]]
    assert len(np.unique(invariant.round(6), axis=0)) > 6, "different directions take different states"
    reference = reference_rollouts("Ant-v4", model, np.array([[0.0, 1.0], [1.0, 0.0]], np.float32), episode_steps=30,
                                   rotate=True)
    expert = reference["reference_expert_observations"]
    assert expert.shape == (6, 27)
    # (0, 1) is (1, 0)'s episode turned by 90 degrees: same invariant entries, velocity (vx, vy) -> (-vy, vx)
    np.testing.assert_allclose(expert[:3, [0, *range(5, 13)]], expert[3:, [0, *range(5, 13)]], atol=1e-9)
    np.testing.assert_allclose(expert[:3, [13, 14]], np.stack([-expert[3:, 14], expert[3:, 13]], axis=1), atol=1e-9)
    # collect rolls out in the expert's training env, read from its sidecar: a tilt past max_tilt is a fall
    # (the reset's noise alone tilts the Ant past 0.01 degrees, so every episode ends at its first step)
    _, tilted = collect_target_states("Ant-v4", model, episode_steps=16, tolerance=float("inf"), rotate=True,
                                      episodes_per_target=1, max_tilt=0.01, env_kwargs={"terminate_when_unhealthy": False})
    assert tilted["targets_kept"] == 0 and all(e["steady_states"] == 0 for e in tilted["per_target"].values())
    model.save(tmp_path / "expert.zip")
    (tmp_path / "expert.json").write_text(json.dumps({"rotate": True, "max_tilt": 0.01,
                                                      "train_env_kwargs": {"terminate_when_unhealthy": False}}))
    done = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "Ant-v4", "--model",
                           str(tmp_path / "expert.zip"), "-o", str(tmp_path / "s.npz"), "--episode-steps", "16",
                           "--tolerance", "inf", "--episodes-per-target", "1"],
                          env={**os.environ, "PYTHONWARNINGS": "ignore"}, capture_output=True, text=True)
    assert done.returncode == 1 and "0 target(s) of Ant-v4" in done.stderr, done.stderr


def test_an_expert_can_train_without_the_termination_on_falling(tmp_path):
    model, _ = train_expert("Ant-v4", 60, tmp_path / "expert.zip", learning_starts=30, batch_size=16,
                            policy_kwargs=dict(net_arch=[16]), env_kwargs={"terminate_when_unhealthy": False})
    assert model.get_env().envs[0].unwrapped._terminate_when_unhealthy is False
    assert make_task_env("Ant-v4").unwrapped._terminate_when_unhealthy is True, "the default task keeps the env's termination"


def test_an_expert_checkpoint_without_its_buffer_continues_after_a_refill(tmp_path, capsys):
    folder = tmp_path / "checkpoints"
    kwargs = dict(learning_starts=50, batch_size=16, policy_kwargs=dict(net_arch=[16]), save_freq=40, checkpoints=folder)
    train_expert("HalfCheetah-v4", 100, tmp_path / "expert.zip", **kwargs)
    assert sorted(p.name for p in folder.glob("*.zip")) == ["rl_model_100_steps.zip"], "only the newest is kept"
    (folder / "rl_model_replay_buffer_100_steps.pkl").unlink()  # as committed between sessions
    model, _ = train_expert("HalfCheetah-v4", 200, tmp_path / "expert.zip", refill_steps=80, **kwargs)
    assert model.num_timesteps == 200, "the refill steps are not training steps"
    assert model.replay_buffer.size() == 180, "80 refill steps of the loaded policy, then 100 of training"
    assert model.learning_starts == 50 and model.gradient_steps == 1
    assert json.loads((folder / "progress.json").read_text())["refill_steps"] == 80
    # at its budget without its buffer: the same call saves the expert, with no refill (a set made from a checkpoint)
    (folder / "rl_model_replay_buffer_200_steps.pkl").unlink()
    capsys.readouterr()
    model, _ = train_expert("HalfCheetah-v4", 200, tmp_path / "again.zip", refill_steps=80, verbose=1, **kwargs)
    assert model.num_timesteps == 200 and model.replay_buffer.size() == 0 and (tmp_path / "again.zip").is_file()
    assert "(200 of 200 steps)" in capsys.readouterr().out, "no refill announced"
    assert json.loads((folder / "progress.json").read_text())["refill_steps"] == 80


@pytest.mark.parametrize("flags, message", [
    (["--env", "HalfCheetah-v4", "--rotate"], "--rotate: HalfCheetah-v4 has 1 velocity axis"),
    (["--env", "Ant-v4", "--max-speed", "1"], "--max-speed: only with --rotate"),
    (["--env", "Ant-v4", "--alive-bonus", "lots"], "--alive-bonus: 'lots' is neither a number nor one of auto, per-target"),
    (["--env", "Ant-v4", "--penalty-beta", "0"], "--penalty-beta: 0; allowed: a positive speed (m/s)"),
    (["--env", "HalfCheetah-v4", "--no-termination"], "--no-termination: HalfCheetah-v4 has no termination on falling"),
    (["--env", "HalfCheetah-v4", "--max-tilt", "90"], "--max-tilt: HalfCheetah-v4's robot has no free root joint"),
    (["--env", "Ant-v4", "--max-tilt", "0"], "--max-tilt: 0 degrees; allowed: more than 0, at most 180"),
    (["--env", "Ant-v4", "--ctrl-cost", "-1"], "--ctrl-cost: '-1'; allowed: a weight >= 0 or 'env'"),
    (["--env", "Ant-v4", "--ctrl-cost", "lots"], "--ctrl-cost: 'lots'; allowed: a weight >= 0 or 'env'"),
])
@pytest.mark.slow
def test_bad_expert_flags_are_one_line_and_exit_2(tmp_path, flags, message):
    done = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "train", "-n", "10", "-o", str(tmp_path / "e.zip"),
                           *flags], env={**os.environ, "PYTHONWARNINGS": "ignore"}, capture_output=True, text=True)
    assert done.returncode == 2 and message in done.stderr and not (tmp_path / "e.zip").exists()


def _quaternion(axis, degrees):
    half = np.radians(degrees) / 2
    return np.concatenate([[np.cos(half)], np.sin(half) * np.asarray(axis, dtype=float)])


def test_tilt_is_the_angle_of_the_root_axis_from_the_vertical():
    quats = np.stack([_quaternion([0, 0, 1], 73), _quaternion([1, 0, 0], 30), _quaternion([0, 1, 0], 90),
                      _quaternion([1, 1, 0] / np.sqrt(2), 180), 2 * _quaternion([0, 1, 0], 120)])
    np.testing.assert_allclose(tilt_degrees(quats), [0, 30, 90, 180, 120], atol=1e-9)


def test_an_ant_past_its_max_tilt_ends_the_episode():
    env = make_task_env("Ant-v4", alive_bonus=2.0, max_tilt=90, terminate_when_unhealthy=False)
    env.reset(seed=0)
    zero = np.zeros(8)
    _, reward, terminated, _, info = env.step(zero)
    assert not terminated and info["tilt_deg"] < 30 and reward <= 2.0  # the reset's noise tilts it a little
    data = env.unwrapped.data
    qpos, qvel = data.qpos.copy(), data.qvel.copy()
    qpos[2], qpos[3:7] = 0.3, _quaternion([1, 0, 0], 170)  # on its back, as the 230k-step expert ended up
    env.unwrapped.set_state(qpos, qvel)
    _, _, terminated, _, info = env.step(zero)
    assert terminated and info["tilt_deg"] > 150
    unlimited = make_task_env("Ant-v4", terminate_when_unhealthy=False)
    unlimited.reset(seed=0)
    unlimited.unwrapped.set_state(qpos, qvel)
    _, _, terminated, _, info = unlimited.step(zero)
    assert not terminated and "tilt_deg" not in info, "without max_tilt an Ant on its back goes on"
    with pytest.raises(ValueError, match="max_tilt=90.0: the env has no free root joint"):
        make_task_env("HalfCheetah-v4", max_tilt=90.0)


def test_a_changed_task_rewrites_the_stored_transitions():
    from stable_baselines3.common.buffers import ReplayBuffer

    env = make_task_env("Ant-v4")
    buffer = ReplayBuffer(10, env.observation_space, env.action_space, device="cpu")
    obs = np.zeros(env.observation_space.shape, dtype=np.float32)
    for k, degrees in enumerate([0, 45, 100, 170]):
        next_obs = obs.copy()
        next_obs[1:5] = _quaternion([0, 1, 0], degrees)  # qpos[3:7] in the expert's observation
        buffer.add(obs, next_obs, np.zeros(8), np.array([float(k)]), np.array([k == 3]), [{"TimeLimit.truncated": False}])
    before = {"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {}}
    said = retask_replay_buffer(buffer, before, {"alive_bonus": 3.5, "max_tilt": 90.0, "env_kwargs": {}})
    np.testing.assert_allclose(buffer.rewards[:4, 0], [2.5, 3.5, 4.5, 5.5])
    np.testing.assert_array_equal(buffer.dones[:4, 0], [0, 0, 1, 1])
    assert said == ("4 transitions; rewards shifted by +2.5000 to +2.5000 (alive bonus 1.0000 -> 3.5000); "
                    "1 whose next state tilts over 90 degrees made terminal")
    for after, field in [({"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {"terminate_when_unhealthy": False}}, "env_kwargs"),
                         ({"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {}}, "max_tilt")]:
        with pytest.raises(ValueError, match=f"^{field}: the checkpoint"):
            retask_replay_buffer(buffer, {"alive_bonus": 1.0, "max_tilt": 90.0, "env_kwargs": {}} if field == "max_tilt" else before,
                                 after)
    np.testing.assert_allclose(buffer.rewards[:4, 0], [2.5, 3.5, 4.5, 5.5]), "a refused change leaves the buffer as it was"
    with pytest.raises(ValueError, match="^penalty_beta: the checkpoint trained with 1.0, asked 0.1"):
        retask_replay_buffer(buffer, before, {**before, "penalty_beta": 0.1})


def test_a_per_target_bonus_pays_exactly_one_for_standing_still_on_every_target():
    env = make_task_env("Ant-v4", targets=speeds_along_x(), alive_bonus="per-target", penalty_beta=0.1)
    assert env.alive_bonus == "per-target"
    for target in env.targets:
        env.reset(seed=0, options={"target_velocity": target})
        _, reward, _, _, info = env.step(np.zeros(8))
        # standing still earns exactly 1: the reward is the bonus less the penalty of the step's own velocity
        bonus = 1.0 + smooth_l1(target, 0.1).sum()
        assert bonus == pytest.approx(alive_bonuses("per-target", target[None], 0.1)[0])
        np.testing.assert_allclose(reward, bonus - smooth_l1(info["velocity_error"], 0.1).sum(), atol=1e-6)
    # smooth L1 with beta 0.1: |x| - 0.05 above 0.1 m/s
    np.testing.assert_allclose(alive_bonuses("per-target", np.array([[0.0, 0.0], [0.5, 0.0], [2.0, 2.0]]), 0.1),
                               [1.0, 1.45, 1.0 + 2 * 1.95])
    np.testing.assert_allclose(smooth_l1(np.array([-3.0, 0.05, 0.5]), 1.0), huber(np.array([-3.0, 0.05, 0.5])))
    np.testing.assert_allclose(alive_bonuses(3.0, np.zeros((2, 2))), [3.0, 3.0])
    with pytest.raises(ValueError, match="alive_bonus='lots': a number or one of auto, per-target"):
        make_task_env("Ant-v4", alive_bonus="lots")


def test_a_changed_per_target_bonus_shifts_each_transition_by_its_own_target():
    from stable_baselines3.common.buffers import ReplayBuffer

    env = make_task_env("Ant-v4", targets=speeds_along_x())
    buffer = ReplayBuffer(10, env.observation_space, env.action_space, device="cpu")
    for speed in (0.0, 0.5, 2.0):
        obs = np.zeros(env.observation_space.shape, dtype=np.float32)
        obs[-2:] = (speed, 0.0)  # the target, the observation's last entries
        buffer.add(obs, obs, np.zeros(8), np.array([0.0]), np.array([False]), [{"TimeLimit.truncated": False}])
    task = {"alive_bonus": 3.33, "max_tilt": None, "env_kwargs": {}, "penalty_beta": 1.0}
    retask_replay_buffer(buffer, task, {**task, "alive_bonus": "per-target"}, n_axes=2)
    np.testing.assert_allclose(buffer.rewards[:3, 0], [1.0 - 3.33, 1.125 - 3.33, 2.5 - 3.33], rtol=1e-6)  # 1 + 2 - 1/2


def test_an_expert_continued_under_a_new_alive_bonus_relabels_its_buffer(tmp_path):
    kwargs = dict(learning_starts=30, batch_size=16, policy_kwargs=dict(net_arch=[16]), save_freq=40,
                  env_kwargs={"terminate_when_unhealthy": False}, checkpoints=tmp_path / "checkpoints")
    first, _ = train_expert("Ant-v4", 40, tmp_path / "expert.zip", alive_bonus=1.0, **kwargs)
    progress = json.loads((tmp_path / "checkpoints" / "progress.json").read_text())
    assert progress["task"] == {"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {"terminate_when_unhealthy": False},
                                "penalty_beta": 1.0, "ctrl_cost_weight": 0.0, "speed_only": False}
    second, _ = train_expert("Ant-v4", 50, tmp_path / "expert.zip", alive_bonus=4.0, max_tilt=90.0, **kwargs)
    np.testing.assert_allclose(second.replay_buffer.rewards[:40], first.replay_buffer.rewards[:40] + 3.0, rtol=1e-6)
    assert json.loads((tmp_path / "checkpoints" / "progress.json").read_text())["task"]["max_tilt"] == 90.0
    with pytest.raises(ValueError, match="^max_tilt: the checkpoint ended episodes beyond 90.0 degrees, asked None"):
        train_expert("Ant-v4", 60, tmp_path / "expert.zip", alive_bonus=4.0, **kwargs)


def test_probe_reports_each_speed_of_the_newest_checkpoint(tmp_path, capsys):
    folder = tmp_path / "checkpoints"
    train_expert("Ant-v4", 40, tmp_path / "expert.zip", learning_starts=30, batch_size=16, policy_kwargs=dict(net_arch=[16]),
                 save_freq=40, checkpoints=folder, targets=speeds_along_x(1.0), max_tilt=90.0,
                 env_kwargs={"terminate_when_unhealthy": False})
    assert main(["probe", "--env", "Ant-v4", "--checkpoints", str(folder), "--rotate", "--max-speed", "1",
                 "--episode-steps", "20"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("rl_model_40_steps.zip (40 steps") and "max tilt 90.0" in lines[0]
    assert [line.split(":")[0].strip() for line in lines[1:]] == ["v* 0.00,0.00", "v* 0.50,0.00", "v* 0.71,0.00", "v* 1.00,0.00"]
    assert all("20 steps" in line or "(fell)" in line for line in lines[1:])
    assert main(["probe", "--env", "Ant-v4", "--checkpoints", str(tmp_path)]) == 2
    assert "no progress.json" in capsys.readouterr().err


def test_the_control_cost_is_the_envs_own_and_a_changed_one_rewrites_the_buffer():
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    action = np.full(8, 0.5)
    rewards = {}
    for cost in (0.0, "env"):
        env = make_task_env("Ant-v4", ctrl_cost=cost)
        env.reset(seed=3, options={"target_velocity": np.array([1.0, 0.0])})
        rewards[cost] = env.step(action)[1]
        assert env.ctrl_cost_weight == (0.5 if cost == "env" else 0.0), "Ant-v4's own weight"
    assert rewards[0.0] - rewards["env"] == pytest.approx(0.5 * 8 * 0.25), "the same step, less w sum(a^2)"
    with pytest.raises(ValueError, match="ctrl_cost='env': the env has no control cost weight"):
        TargetVelocityWrapper(gym.make("Pendulum-v1"), velocity_layout("HalfCheetah-v4"), ctrl_cost="env")
    # a stored action 1.0 of a [-0.4, 0.4] box is the env action 0.4 (SAC stores actions scaled to [-1, 1])
    box = spaces.Box(-0.4, 0.4, (2,), np.float32)
    obs_space = spaces.Box(-np.inf, np.inf, (4,), np.float32)
    buffer = ReplayBuffer(4, obs_space, box, device="cpu")
    for stored in ([1.0, 0.0], [-1.0, 1.0]):
        buffer.add(np.zeros(4), np.zeros(4), np.array(stored), np.array([0.0]), np.array([False]), [{}])
    task = {"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {}, "penalty_beta": 1.0, "ctrl_cost_weight": 0.0}
    said = retask_replay_buffer(buffer, task, {**task, "ctrl_cost_weight": 0.1}, action_space=box)
    np.testing.assert_allclose(buffer.rewards[:2, 0], [-0.1 * 0.16, -0.1 * 0.32], rtol=1e-5)
    assert "control cost weight 0 -> 0.1" in said


def test_a_speed_only_task_pays_for_the_speed_in_any_direction():
    env = make_task_env("Ant-v4", speed_only=True, alive_bonus="per-target", penalty_beta=0.1)
    env.reset(seed=1, options={"target_velocity": np.array([1.0, 0.0])})
    assert env._bonus == pytest.approx(1.0 + smooth_l1(np.array(1.0), 0.1))
    _, reward, _, _, info = env.step(env.action_space.sample())
    velocity = np.array([info["x_velocity"], info["y_velocity"]])
    speed = np.linalg.norm(velocity)
    assert reward == pytest.approx(env._bonus - smooth_l1(np.array(1.0 - speed), 0.1))
    np.testing.assert_allclose(info["velocity_error"], [abs(speed - 1.0), 0.0], atol=1e-12)
    assert turned_onto(np.array([0.0, -2.0]), np.array([0.0, 0.5])).tolist() == [0.0, 2.0]
    assert turned_onto(np.array([0.3, 0.4]), np.zeros(2)).tolist() == [0.3, 0.4], "a target at rest: as it is"
    # the per-target bonus of a speed-only task is that of the target's speed, in whatever direction
    np.testing.assert_allclose(alive_bonuses("per-target", np.array([[0.6, 0.8], [1.0, 0.0]]), 0.1, speed_only=True),
                               1.0 + smooth_l1(np.array([1.0, 1.0]), 0.1))
    with pytest.raises(ValueError, match="speed_only=True: the env has 1 velocity axis"):
        make_task_env("HalfCheetah-v4", speed_only=True)
    task = {"alive_bonus": 1.0, "max_tilt": None, "env_kwargs": {}, "penalty_beta": 1.0, "ctrl_cost_weight": 0.0}
    with pytest.raises(ValueError, match="speed_only: the checkpoint trained with False, asked True"):
        retask_replay_buffer(None, task, {**task, "speed_only": True})


def test_a_speed_only_experts_states_are_turned_by_their_own_velocity_onto_their_targets(tmp_path):
    model, _ = train_expert("Ant-v4", 150, tmp_path / "expert.zip", learning_starts=100, batch_size=32,
                            policy_kwargs=dict(net_arch=[32, 32]), targets=speeds_along_x(), speed_only=True)
    loose = 10.0  # an untrained policy: every steady state qualifies
    data, report = collect_target_states("Ant-v4", model, episode_steps=16, tolerance=loose, rotate=True,
                                         episodes_per_target=1, speed_only=True)
    assert report["targets_kept"] == 49 and report["speed_only"]
    velocity = data["observations"][:, [13, 14]]
    moving = np.linalg.norm(data["target_velocity"], axis=1) > 0
    # each kept state now moves along its target's direction (its speed is its own)
    cosine = (velocity[moving] * data["target_velocity"][moving]).sum(axis=1) / (
        np.linalg.norm(velocity[moving], axis=1) * np.linalg.norm(data["target_velocity"][moving], axis=1))
    np.testing.assert_allclose(cosine, 1.0, atol=1e-6)
    reference = reference_rollouts("Ant-v4", model, np.array([[0.0, 1.0]], np.float32), episode_steps=30,
                                   rotate=True, speed_only=True)
    mean = reference["reference_expert_observations"][:, [13, 14]].mean(axis=0)
    assert abs(mean[0]) < 1e-6 * np.linalg.norm(mean) + 1e-9 and mean[1] > 0, "its mean velocity turned onto +y"
    with pytest.raises(ValueError, match="speed_only=True: only for a rotating expert"):
        collect_target_states("Ant-v4", model, episode_steps=16, speed_only=True)


@pytest.mark.slow
def test_collect_on_a_checkpoint_reads_its_task_from_progress_json(tmp_path):
    folder = tmp_path / "checkpoints"
    train_expert("Ant-v4", 120, tmp_path / "expert.zip", learning_starts=100, batch_size=16, save_freq=60,
                 policy_kwargs=dict(net_arch=[16]), checkpoints=folder, targets=speeds_along_x(), speed_only=True,
                 env_kwargs={"terminate_when_unhealthy": False})
    budget = checkpoint_budget(folder / "rl_model_120_steps.zip")
    assert budget["speed_only"] is True and budget["n_timesteps"] == 120
    assert budget["train_env_kwargs"] == {"terminate_when_unhealthy": False} and budget["max_tilt"] is None
    assert checkpoint_budget(folder / "rl_model_60_steps.zip") == {}, "progress.json names another checkpoint"
    out = tmp_path / "s.npz"
    done = subprocess.run([sys.executable, "-m", "sb3_vgcrl.experts", "collect", "--env", "Ant-v4", "--model",
                           str(folder / "rl_model_120_steps.zip"), "-o", str(out), "--episode-steps", "16",
                           "--tolerance", "10", "--episodes-per-target", "1", "--max-expert-ratio", "inf"],
                          env={**os.environ, "PYTHONWARNINGS": "ignore"}, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    metadata = load_target_states(str(out)).metadata
    assert metadata["collection"]["speed_only"] and metadata["collection"]["rotated"], "speed_only implies rotate"
    assert metadata["expert_checkpoint"] == "rl_model_120_steps.zip" and metadata["expert_budget_timesteps"] == 120
