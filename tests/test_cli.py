"""The train, enjoy, evaluate and plot commands, through the real command line (subprocess)."""

import json
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
import yaml

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.runs import RunNotFound, load_run
from tests.helpers import pendulum

ENV = "WindyPointMass2D-v0"
# disc_batch_size:None (the default, spelled as rl-zoo users write it): q trains on SAC's batch.
TINY = ["-params", "learning_starts:150", "batch_size:32", "disc_batch_size:None", "policy_kwargs:dict(net_arch=[32, 32])"]


def run(*args, timeout=300, check=True):
    result = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if check and result.returncode != 0:
        raise AssertionError(f"exit {result.returncode}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny run with evaluation, checkpoints and the replay buffer."""
    logs = tmp_path_factory.mktemp("logs")
    run("sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(logs), "--seed", "3", "--eval-freq", "200",
        "--eval-episodes", "2", "--save-freq", "200", "--save-replay-buffer", "--verbose", "0", "--num-threads", "1", *TINY)
    return logs


def test_train_writes_the_rl_zoo_layout(trained):
    folder = trained / "vgcrl_sac" / f"{ENV}_1"
    for name in (f"{ENV}.zip", "best_model.zip", "evaluations.npz", "0.monitor.csv", "replay_buffer.pkl",
                 "rl_model_200_steps.zip", "rl_model_400_steps.zip", "learning_curve.png",
                 f"{ENV}/config.yml", f"{ENV}/args.yml", f"{ENV}/command.txt"):
        assert (folder / name).is_file(), name
    config = yaml.safe_load((folder / ENV / "config.yml").read_text())
    assert config["n_timesteps"] == 400 and config["learning_starts"] == 150 and config["latent_dim"] == 2
    assert config["policy_kwargs"] == {"net_arch": [32, 32]}
    assert "disc_batch_size" in config and config["disc_batch_size"] is None
    assert "sb3_vgcrl.train" in (folder / ENV / "command.txt").read_text()
    assert yaml.safe_load((folder / ENV / "args.yml").read_text())["num_threads"] == 1
    evaluations = np.load(folder / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [200, 400])
    assert evaluations["results"].shape == (2, 2) and evaluations["F"].shape == (2,)
    np.testing.assert_allclose(evaluations["F"], evaluations["results"].sum(1) / evaluations["ep_lengths"].sum(1))
    monitor = (folder / "0.monitor.csv").read_text().splitlines()
    assert monitor[1] == "r,l,t,env_return" and len(monitor) == 2 + 4  # four 100-step episodes
    assert (folder / "learning_curve.png").stat().st_size > 1000

    model = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert model.num_timesteps == 400 and model.disc_batch_size is None and model.shares_sac_batch
    obs = {"observation": np.zeros(4, np.float32), "achieved_goal": np.zeros(2, np.float32),
           "desired_goal": np.full(2, 0.5, np.float32)}
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,)


def test_tensorboard_log(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "200", "-f", str(tmp_path / "logs"), "-tb", str(tmp_path / "tb"),
        "--eval-freq", "-1", "--verbose", "0", *TINY)
    assert list((tmp_path / "tb" / ENV).glob("VGCRLSAC_1/events.out.tfevents.*"))


def test_continue_training_with_i(trained):
    saved = trained / "vgcrl_sac" / f"{ENV}_1" / f"{ENV}.zip"
    before = VGCRLSAC.load(saved)
    run("sb3_vgcrl.train", "--env", ENV, "-n", "100", "-f", str(trained), "-i", str(saved), "--eval-freq", "-1",
        "--verbose", "0")
    after = VGCRLSAC.load(trained / "vgcrl_sac" / f"{ENV}_2" / f"{ENV}.zip")
    assert after.num_timesteps == 500, "timesteps continue from the saved count"
    assert after.disc_n_updates == before.disc_n_updates + 100
    fresh = VGCRLSAC("MultiInputPolicy", pendulum(latent_dim=2, goal_indices=[0, 1]))
    # An Adam step moves a weight by at most about lr (1 - beta1) / sqrt(1 - beta2) = 3.16 lr.
    bound = 100 * 3.2 * before.disc_learning_rate
    for key, value in before.discriminator.state_dict().items():
        moved = (after.discriminator.state_dict()[key] - value).abs().max().item()
        assert moved < bound, f"{key} must start from the saved weights"
    assert any((fresh.discriminator.state_dict()[k] - v).abs().max() > 2 * bound
               for k, v in before.discriminator.state_dict().items())


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "Antt-v4"], "--env: unknown environment id 'Antt-v4' (did you mean Ant-v4"),
        (["--env", "CartPole-v1"], "--env: CartPole-v1 has a Discrete action space; SAC needs a continuous (Box) one"),
        (["--env", ENV, "-params", "lerning_rate:0.1"], "unknown hyperparameter 'lerning_rate' (did you mean learning_rate"),
        (["--env", ENV, "-params", "learning_starts:abc"], "'learning_starts' must be int, got str 'abc'"),
        (["--env", ENV, "-params", "posterior:{family: flow}"], "posterior.family: unknown value 'flow'"),
        (["--env", ENV, "-params", "spectral_norm:-1.0"], "spectral_norm: the Lipschitz scale c must be a finite number >= 0 (0 = off), got -1.0"),
        (["--env", ENV, "-i", "missing.zip"], "-i: 'missing.zip' is not an existing .zip file"),
        (["--env", ENV, "-params", "prior:gauss"], "prior: unknown prior 'gauss'; allowed: uniform, categorical"),
        (["--env", ENV, "-params", "n_envs:2", "learning_starts:150"], "learning_starts: must be at least 200"),
        (["--env", ENV, "--num-threads", "0"], "--num-threads: must be an integer >= 1 (or -1: torch's default), got 0"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, message):
    result = run("sb3_vgcrl.train", *args, "-f", str(tmp_path), check=False, timeout=120)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.glob("vgcrl_sac/*")), "a refused run leaves no folder"


def test_unknown_key_in_a_conf_file(tmp_path):
    conf = tmp_path / "my.yml"
    conf.write_text(yaml.safe_dump({ENV: {"n_timesteps": 100, "latnet_dim": 2}}))
    result = run("sb3_vgcrl.train", "--env", ENV, "-conf", str(conf), "-f", str(tmp_path), check=False)
    assert result.returncode == 2
    assert f"{conf} [{ENV}]: unknown hyperparameter 'latnet_dim' (did you mean latent_dim?)" in result.stderr


def test_i_on_a_file_that_is_not_a_vgcrl_model(tmp_path):
    fake = tmp_path / "model.zip"
    fake.write_bytes(b"not a zip")
    result = run("sb3_vgcrl.train", "--env", ENV, "-i", str(fake), "-f", str(tmp_path), check=False)
    assert result.returncode == 2
    assert "is not a VGCRL-SAC model" in result.stderr and "Traceback" not in result.stderr


def test_enjoy_for_a_latent_and_a_video(trained):
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--z", "0.5,-0.2",
                 "--n-episodes", "2", "--video")
    lines = [line for line in result.stdout.splitlines() if line.strip().startswith(("0", "1"))]
    assert len(lines) == 2 and "[ 0.5,-0.2]" in lines[0]
    assert all(np.isfinite(float(line.split()[-4])) for line in lines)  # intrinsic return
    video = trained / "vgcrl_sac" / f"{ENV}_1" / "videos" / f"{ENV}-z0.5,-0.2.mp4"
    assert video.stat().st_size > 1000


def test_enjoy_for_a_skill(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "250", "-f", str(tmp_path), "--eval-freq", "-1", "--verbose", "0",
        *TINY, "prior:categorical", "latent_dim:4", "posterior:{family: categorical, mapping: mlp}")
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--skill", "3", "--n-episodes", "1",
                 "--exp-id", "1")
    assert "[0.,0.,0.,1.]" in result.stdout
    bad = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--skill", "7", check=False)
    assert bad.returncode == 2 and "--skill: must be in [0, 3], got 7" in bad.stderr


def test_evaluate_writes_json(trained, tmp_path):
    out = tmp_path / "metrics.json"
    result = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--n-episodes", "3",
                 "--json", str(out))
    assert "F / LGR_v(s) /   LGR(z)" in result.stdout
    metrics = json.loads(out.read_text())
    assert set(metrics) == {"F", "F_sem", "LGR_z", "LGR_v", "coverage", "settings"}
    assert np.isfinite(metrics["F"]) and metrics["LGR_z"] is None and metrics["coverage"] is None
    assert metrics["settings"]["n_episodes"] == 3


@pytest.fixture(scope="module")
def cheetah_states(tmp_path_factory):
    """A HalfCheetah target-state set from an expert of a tiny budget."""
    from sb3_vgcrl.experts import collect_target_states, reference_rollouts, save_target_states, train_expert

    folder = tmp_path_factory.mktemp("states")
    expert, _ = train_expert("HalfCheetah-v4", 110, folder / "expert.zip", learning_starts=100, batch_size=16)
    states = folder / "states.npz"
    data, _ = collect_target_states("HalfCheetah-v4", expert, episode_steps=10, tolerance=float("inf"))
    data.update(reference_rollouts("HalfCheetah-v4", expert, np.unique(data["target_velocity"], axis=0), episode_steps=20))
    save_target_states(states, "HalfCheetah-v4", data, {})
    return states


def test_evaluate_reproduces_the_runs_last_evaluation(trained, tmp_path):
    """The same model, the same episodes: the same F. The evaluation at step 400 sees the model before
    SB3's gradient step of that step, which is what the checkpoint of step 400 holds."""
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--load-checkpoint", "400",
        "--json", str(out))
    metrics = json.loads(out.read_text())
    evaluations = np.load(trained / "vgcrl_sac" / f"{ENV}_1" / "evaluations.npz")
    assert evaluations["timesteps"][-1] == 400
    assert metrics["settings"]["n_episodes"] == 2 and metrics["settings"]["eval_seed"] == 3 + 10_000
    assert metrics["F"] == pytest.approx(float(evaluations["F"][-1]), rel=1e-6)
    assert metrics["F_sem"] == pytest.approx(float(evaluations["F_sem"][-1]), rel=1e-6) and metrics["F_sem"] > 0


def test_evaluate_bad_target_states(trained, cheetah_states):
    for args, message in [
        (["--target-states", "Nope-v0"], "no set named 'Nope-v0'"),
        (["--target-states", str(cheetah_states)], "env: no velocity layout for 'WindyPointMass2D-v0'"),
    ]:
        result = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), *args, check=False)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


def test_evaluate_lgr_on_halfcheetah(tmp_path, cheetah_states):
    states = cheetah_states
    run("sb3_vgcrl.train", "--env", "HalfCheetah-v4", "-n", "300", "-f", str(tmp_path), "--eval-freq", "300",
        "--eval-episodes", "2", "--verbose", "0", "--env-kwargs", "max_episode_steps:50", *TINY)
    # During training, the evaluation used the shipped HalfCheetah set by default.
    evaluations = np.load(tmp_path / "vgcrl_sac" / "HalfCheetah-v4_1" / "evaluations.npz")
    assert {"F", "LGR_z", "LGR_v", "coverage"} <= set(evaluations.files)
    assert np.isfinite(evaluations["LGR_z"]).all() and evaluations["coverage"][0] >= 1
    out = tmp_path / "m.json"
    printed = run("sb3_vgcrl.evaluate", "--env", "HalfCheetah-v4", "-f", str(tmp_path), "--target-states", str(states),
                  "--n-targets", "3", "--n-episodes", "2", "--episode-steps", "20", "--json", str(out))
    metrics = json.loads(out.read_text())
    assert all(np.isfinite(metrics[k]) and metrics[k] >= 0 for k in ("LGR_z", "LGR_v"))
    assert isinstance(metrics["coverage"], int) and metrics["coverage"] >= 1
    # the set's reference scores sit beside the metrics, in the JSON, the printed rows and the eval logs
    assert all(np.isfinite(metrics[k]) and metrics[k] >= 0 for k in ("LGR_v_zero", "LGR_v_expert", "LGR_z_zero", "LGR_z_expert"))
    assert np.isfinite(evaluations["LGR_v_zero"]).all() and np.isfinite(evaluations["LGR_z_expert"]).all()
    assert "zero-action policy" in printed.stdout and "expert" in printed.stdout
    # An mp4 of a MuJoCo env, rendered offscreen.
    video = tmp_path / "cheetah.mp4"
    run("sb3_vgcrl.enjoy", "--env", "HalfCheetah-v4", "-f", str(tmp_path), "--sweep", "2", "-n", "5",
        "--video", str(video))
    assert video.stat().st_size > 1000


def test_plot_curves_and_skills(trained, tmp_path):
    runs = trained / "vgcrl_sac"
    curves = tmp_path / "curves.png"
    # c: a folder above the run folders (as a sweep's trial folder) stands for the runs below it
    run("sb3_vgcrl.plot", "curves", f"a={runs}/{ENV}_1", f"b={runs}/{ENV}_*", f"c={trained}", "-o", str(curves))
    assert curves.stat().st_size > 5000
    iqm = tmp_path / "iqm.png"
    run("sb3_vgcrl.plot", "curves", f"b={runs}/{ENV}_*", "-o", str(iqm), "--aggregate", "iqm", "--metrics", "F", "LGR_z")
    assert iqm.stat().st_size > 5000
    skills = tmp_path / "skills.png"
    run("sb3_vgcrl.plot", "skills", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--sweep", "4",
        "--episode-steps", "30", "-o", str(skills))
    assert skills.stat().st_size > 5000
    bad = run("sb3_vgcrl.plot", "curves", str(tmp_path / "none_*"), "-o", str(curves), check=False)
    assert bad.returncode == 2 and "no run folder with an evaluations.npz matches" in bad.stderr


def test_normalize_writes_statistics_that_evaluate_uses_for_the_final_model_and_each_checkpoint(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(tmp_path), "--eval-freq", "-1", "--save-freq", "200",
        "--verbose", "0", *TINY, "normalize:true")
    assert (tmp_path / "vgcrl_sac" / f"{ENV}_1" / ENV / "vecnormalize.pkl").is_file()
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(tmp_path), "--n-episodes", "2", "--json", str(out))
    assert np.isfinite(json.loads(out.read_text())["F"])
    # What plot skills rolls out: the policy fed the run's normalised observations.
    trained = load_run(str(tmp_path), ENV)
    normalizer = trained.observation_normalizer()
    assert normalizer is not None and not normalizer.training
    obs, _ = trained.make_env().reset(seed=0)
    expected, _ = trained.model.predict(normalizer.normalize_obs(obs), deterministic=True)
    np.testing.assert_array_equal(trained.policy().predict(obs, deterministic=True)[0], expected)
    # A checkpoint is evaluated with the statistics saved beside it, not with the end of training's.
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    at_200 = pickle.loads((folder / "rl_model_vecnormalize_200_steps.pkl").read_bytes())
    final = pickle.loads((folder / ENV / "vecnormalize.pkl").read_bytes())
    assert at_200.obs_rms["observation"].count < final.obs_rms["observation"].count
    checkpoint = load_run(str(tmp_path), ENV, load_checkpoint=200)
    for normalizer in (checkpoint.observation_normalizer(), checkpoint.eval_env()):
        np.testing.assert_array_equal(normalizer.obs_rms["observation"].mean, at_200.obs_rms["observation"].mean)
        assert not normalizer.training
    (folder / "rl_model_vecnormalize_200_steps.pkl").unlink()
    with pytest.raises(RunNotFound, match="rl_model_vecnormalize_200_steps.pkl: the VecNormalize statistics saved "
                                          "with rl_model_200_steps.zip"):
        checkpoint.observation_normalizer()
    bad = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(tmp_path), "--load-checkpoint", "200", check=False)
    assert bad.returncode == 2 and "rl_model_vecnormalize_200_steps.pkl" in bad.stderr


def train_tiny(folder, *extra, n="400", seed="5"):
    return run("sb3_vgcrl.train", "--env", ENV, "-n", n, "-f", str(folder), "--seed", seed, "--eval-freq", "200",
               "--eval-episodes", "2", "--verbose", "0", *TINY, *extra)


def test_two_processes_with_the_same_seed_give_the_same_run(tmp_path):
    for name in ("a", "b"):
        train_tiny(tmp_path / name)
    a, b = (tmp_path / name / "vgcrl_sac" / f"{ENV}_1" for name in ("a", "b"))
    model_a, model_b = VGCRLSAC.load(a / f"{ENV}.zip"), VGCRLSAC.load(b / f"{ENV}.zip")
    for module in ("policy", "discriminator"):
        state_a, state_b = getattr(model_a, module).state_dict(), getattr(model_b, module).state_dict()
        for key, value in state_a.items():
            assert th_equal(value, state_b[key]), f"{module}.{key}"
    monitor_a, monitor_b = (np.genfromtxt(f / "0.monitor.csv", delimiter=",", skip_header=2)[:, :2] for f in (a, b))
    np.testing.assert_array_equal(monitor_a, monitor_b)  # r and l (t is wall-clock time)
    eval_a, eval_b = np.load(a / "evaluations.npz"), np.load(b / "evaluations.npz")
    assert eval_a.files == eval_b.files
    for key in eval_a.files:
        np.testing.assert_array_equal(eval_a[key], eval_b[key], err_msg=key)


def th_equal(a, b):
    import torch as th

    return th.equal(a, b)


def test_evaluation_metrics_are_logged_at_their_own_step(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    train_tiny(tmp_path / "logs", "-tb", str(tmp_path / "tb"))
    (events,) = (tmp_path / "tb" / ENV).glob("VGCRLSAC_1/events.out.tfevents.*")
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    f_events = accumulator.Scalars("eval/F")
    reward_events = accumulator.Scalars("eval/mean_reward")
    assert [e.step for e in f_events] == [e.step for e in reward_events] == [200, 400], "the last one included"
    stored = np.load(tmp_path / "logs" / "vgcrl_sac" / f"{ENV}_1" / "evaluations.npz")
    np.testing.assert_allclose([e.value for e in f_events], stored["F"], rtol=1e-6)
    np.testing.assert_allclose([e.value for e in f_events],
                               stored["results"].mean(axis=1) / stored["ep_lengths"].mean(axis=1), rtol=1e-5)


def test_rl_zoo_schedules_train_freq_lists_and_numbers_as_strings(tmp_path):
    train_tiny(tmp_path, "learning_rate:lin_3e-4", "train_freq:[1, episode]", "disc_learning_rate:1e-4",
               "learning_starts:2e2", n="300")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    model = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert model.lr_schedule(0.5) == pytest.approx(1.5e-4) and model.lr_schedule(1.0) == pytest.approx(3e-4)
    assert model.train_freq.frequency == 1 and model.train_freq.unit.value == "episode"
    assert model.disc_learning_rate == pytest.approx(1e-4) and model.learning_starts == 200
    config = yaml.safe_load((folder / ENV / "config.yml").read_text())
    assert config["learning_rate"] == "lin_3e-4", "config.yml records what the user wrote"


@pytest.mark.parametrize(
    "params, message",
    [
        (["learning_rate:fast"], "'learning_rate' must be a number or rl-zoo's lin_<initial value>, got 'fast'"),
        (["gamma:2"], "gamma: must be a finite number >= 0.0 and <= 1.0, got 2"),
        (["tau:5"], "tau: must be a finite number > 0.0 and <= 1.0, got 5"),
        (["batch_size:0"], "batch_size: must be an integer >= 1, got 0"),
        (["ent_coef:autox"], "ent_coef: must be a number > 0, 'auto' or 'auto_<initial value > 0>', got 'autox'"),
        (["policy_kwargs:dict(net_arch=[0])"], "policy_kwargs.net_arch: layer sizes must be integers >= 1"),
        (["train_freq:[1, epoch]"], "train_freq: must be an integer >= 1 or [n >= 1, step|episode], got [1, 'epoch']"),
        (["policy_kwargs:dict(net_arch=[8], foo=1)"], "foo"),
    ],
)
def test_bad_values_exit_2_before_a_run_folder_is_left(tmp_path, params, message):
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "300", "-f", str(tmp_path), "-params", *params,
                 check=False, timeout=120)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not list(tmp_path.glob("vgcrl_sac/*")), "a refused run leaves no folder"


def test_continue_with_i_without_a_saved_buffer(tmp_path):
    train_tiny(tmp_path, n="300")
    saved = tmp_path / "vgcrl_sac" / f"{ENV}_1" / f"{ENV}.zip"
    assert not (saved.parent / "replay_buffer.pkl").exists()
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "200", "-f", str(tmp_path), "-i", str(saved),
                 "--eval-freq", "-1")
    assert "empty replay buffer; collecting 150 transitions" in result.stdout
    after = VGCRLSAC.load(tmp_path / "vgcrl_sac" / f"{ENV}_2" / f"{ENV}.zip")
    assert after.num_timesteps == 500 and after._n_updates == VGCRLSAC.load(saved)._n_updates + 50


def test_enjoy_sums_an_episode_cut_short_and_train_names_only_written_files(tmp_path):
    result = train_tiny(tmp_path, "--verbose", "1", n="200")  # --eval-freq 200: one evaluation
    assert "best_model.zip (by the intrinsic objective)" in result.stdout
    short = run("sb3_vgcrl.train", "--env", ENV, "-n", "160", "-f", str(tmp_path), "--eval-freq", "1000", *TINY)
    assert "best model:     none (no evaluation ran" in short.stdout
    assert not (tmp_path / "vgcrl_sac" / f"{ENV}_2" / "best_model.zip").exists()
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--exp-id", "1", "--z", "0.5,-0.2",
                 "--n-episodes", "1", "-n", "30")
    (line,) = [line for line in result.stdout.splitlines() if line.strip().startswith("0")]
    assert line.split()[-1] == "30" and float(line.split()[-4]) != 0.0


@pytest.mark.parametrize("command, args, message", [
    ("sb3_vgcrl.enjoy", ["--z", "5,-7", "-n", "3"], "--z: 5,-7 is outside the prior's support, the box [-1, 1]^2"),
    ("sb3_vgcrl.enjoy", ["--n-episodes", "-1"], "--n-episodes: must be"),
    ("sb3_vgcrl.evaluate", ["--json", "{folder}"], "is a folder; give the path of a file to write"),
])
def test_bad_inputs_to_a_trained_run_get_one_line_and_exit_2(trained, tmp_path, command, args, message):
    args = [a.replace("{folder}", str(tmp_path)) for a in args]
    before = sorted(p.name for p in trained.rglob("*"))
    result = run(command, "--env", ENV, "-f", str(trained), *args, check=False)
    assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in trained.rglob("*")) == before, "nothing written"


def test_an_env_that_cannot_be_built_here_is_refused_before_any_folder(tmp_path):
    result = run("sb3_vgcrl.train", "--env", "FetchReach-v4", "-n", "10", "-f", str(tmp_path), check=False)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "--env FetchReach-v4: the env cannot be built and reset here (AssertionError in gymnasium_robotics" in result.stderr
    assert "Traceback" not in result.stderr and "mujoco >= 4" in result.stderr
    assert not list(tmp_path.rglob("*")), "no run folder"


def test_one_torch_thread_by_default_said_in_the_start_line(tmp_path):
    from sb3_vgcrl.train import build_parser, busy_machine_warning

    assert build_parser().parse_args(["--env", ENV]).num_threads == 1
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "120", "-f", str(tmp_path), "--eval-freq", "-1", *TINY)
    assert f"Training VGCRL-SAC on {ENV} for 120 steps, seed" in result.stdout and ", 1 torch thread; logs in" in result.stdout
    assert busy_machine_warning(1, load=0.9, cores=2) is None
    warning = busy_machine_warning(2, load=2.1, cores=2)
    assert warning is not None and "already busy (load 2.1 on 2 cores)" in warning and "2 torch threads" in warning


def test_rl_zoo_flags_load_last_checkpoint_gym_packages_and_P(trained, tmp_path):
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--load-last-checkpoint", "--gym-packages", "json",
        "--n-episodes", "2", "--json", str(out))
    assert json.loads(out.read_text())["settings"]["model"].endswith("rl_model_400_steps.zip")
    bad = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--gym-packages", "no_such_module_xyz", check=False)
    assert bad.returncode == 2 and "--gym-packages: cannot import 'no_such_module_xyz'" in bad.stderr
    both = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--load-best", "--load-last-checkpoint", check=False)
    assert both.returncode == 2 and "give one of --load-best, --load-checkpoint, --load-last-checkpoint" in both.stderr
    from sb3_vgcrl.train import build_parser

    assert build_parser().parse_args(["--env", ENV, "-P"]).progress


def test_eval_env_kwargs_shape_the_evaluations_and_evaluate_reproduces_them(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "300", "-f", str(tmp_path), "--eval-freq", "300", "--eval-episodes", "2",
        "--eval-env-kwargs", "max_episode_steps:30", "--truncate-last-trajectory", "false", "--save-freq", "300",
        "--verbose", "0", *TINY)
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    evaluations = np.load(folder / "evaluations.npz")
    assert (evaluations["ep_lengths"] == 30).all(), "the eval env's own episode length"
    assert yaml.safe_load((folder / ENV / "args.yml").read_text())["truncate_last_trajectory"] is False
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(tmp_path), "--load-checkpoint", "300", "--json", str(out))
    assert json.loads(out.read_text())["F"] == pytest.approx(float(evaluations["F"][-1]), rel=1e-6)
    bad = run("sb3_vgcrl.train", "--env", ENV, "--truncate-last-trajectory", "maybe", "-f", str(tmp_path), check=False)
    assert bad.returncode == 2 and "expected true or false, got 'maybe'" in bad.stderr


def test_rl_zoo_yaml_normalize_dict_env_wrapper_and_callback(tmp_path):
    params = ["normalize:dict(norm_obs=True, norm_reward=False)",
              "env_wrapper:{gymnasium.wrappers.TimeLimit: {max_episode_steps: 40}}",
              "callback:{stable_baselines3.common.callbacks.StopTrainingOnMaxEpisodes: {max_episodes: 4}}"]
    run("sb3_vgcrl.train", "--env", ENV, "-n", "1000", "-f", str(tmp_path), "--eval-freq", "-1", "--verbose", "0",
        *TINY, *params)
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    lengths = [int(line.split(",")[1]) for line in (folder / "0.monitor.csv").read_text().splitlines()[2:]]
    assert lengths and set(lengths) == {40}, "the env wrapper's time limit"
    assert VGCRLSAC.load(folder / f"{ENV}.zip").num_timesteps == 160, "the callback stopped training after 4 episodes"
    assert (folder / ENV / "vecnormalize.pkl").is_file()
    config = yaml.safe_load((folder / ENV / "config.yml").read_text())
    assert config["normalize"] == {"norm_obs": True, "norm_reward": False} and "env_wrapper" in config
    bad = run("sb3_vgcrl.train", "--env", ENV, "-f", str(tmp_path / "bad"), *TINY, "callback:no_such.Module", check=False)
    assert bad.returncode == 2 and "callback: cannot load 'no_such.Module'" in bad.stderr and not (tmp_path / "bad").exists()
    shape = run("sb3_vgcrl.train", "--env", ENV, "-f", str(tmp_path / "bad"), *TINY, "normalize:dict(norm_x=True)", check=False)
    assert shape.returncode == 2 and "normalize: unknown VecNormalize option(s) ['norm_x']" in shape.stderr
