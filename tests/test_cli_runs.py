"""train's options (rl-zoo flags, schedules, normalize, seeds, threads) through the real command line
(subprocess), each test on a tiny run of its own: apart from ``test_cli.py`` so that ``pytest -n 2 --dist
loadfile`` can give the two halves to two workers."""

import json
import pickle

import numpy as np
import pytest
import yaml

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.zoo.runs import RunNotFound, load_run
from tests.helpers import ENV, TINY, run

#: every test here runs the commands in subprocesses: the full suite only (pytest -m "not slow" leaves them out)
pytestmark = pytest.mark.slow


def test_tensorboard_log(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "200", "-f", str(tmp_path / "logs"), "-tb", str(tmp_path / "tb"),
        "--eval-freq", "-1", "--verbose", "0", *TINY)
    assert list((tmp_path / "tb" / ENV).glob("VGCRLSAC_1/events.out.tfevents.*"))


def test_enjoy_for_a_skill(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "250", "-f", str(tmp_path), "--eval-freq", "-1", "--verbose", "0",
        *TINY, "prior:categorical", "latent_dim:4", "posterior:{family: categorical, mapping: mlp}")
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--skill", "3", "--n-episodes", "1",
                 "--exp-id", "1")
    assert "[0.,0.,0.,1.]" in result.stdout
    bad = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--skill", "7", check=False)
    assert bad.returncode == 2 and "--skill: must be in [0, 3], got 7" in bad.stderr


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
    for module in ("policy", "posterior"):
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
    train_tiny(tmp_path, "learning_rate:lin_3e-4", "train_freq:[1, episode]", "posterior_learning_rate:1e-4",
               "learning_starts:2e2", n="300")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    model = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert model.lr_schedule(0.5) == pytest.approx(1.5e-4) and model.lr_schedule(1.0) == pytest.approx(3e-4)
    assert model.train_freq.frequency == 1 and model.train_freq.unit.value == "episode"
    assert model.posterior_learning_rate == pytest.approx(1e-4) and model.learning_starts == 200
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
    # shorter than --eval-freq: the final model is evaluated all the same (rl-zoo3 users expect evaluations.npz)
    short = run("sb3_vgcrl.train", "--env", ENV, "-n", "160", "-f", str(tmp_path), "--eval-freq", "1000", *TINY)
    assert (tmp_path / "vgcrl_sac" / f"{ENV}_2" / "best_model.zip").is_file()
    with np.load(tmp_path / "vgcrl_sac" / f"{ENV}_2" / "evaluations.npz") as evaluations:
        assert list(evaluations["timesteps"]) == [160] and np.isfinite(evaluations["F"]).all()
    (logs,) = [line for line in short.stdout.splitlines() if line.strip().startswith("logs:")]
    assert logs.endswith(f"(monitor files, evaluations.npz, {ENV}/config.yml)")
    assert "evaluations.npz" in [line for line in result.stdout.splitlines() if line.strip().startswith("logs:")][0]
    assert not list(tmp_path.rglob(".lock")), "a finished run leaves no lock file"
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(tmp_path), "--exp-id", "1", "--z", "0.5,-0.2",
                 "--n-episodes", "1", "-n", "30")
    (line,) = [line for line in result.stdout.splitlines() if line.strip().startswith("0")]
    assert line.split()[-1] == "30" and float(line.split()[-4]) != 0.0


def test_an_env_that_cannot_be_built_here_is_refused_before_any_folder(tmp_path):
    result = run("sb3_vgcrl.train", "--env", "FetchReach-v4", "-n", "10", "-f", str(tmp_path), check=False)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "--env FetchReach-v4: the env cannot be built and reset here (AssertionError in gymnasium_robotics" in result.stderr
    assert "Traceback" not in result.stderr and "mujoco >= 4" in result.stderr
    assert not list(tmp_path.rglob("*")), "no run folder"


def test_one_torch_thread_by_default_said_in_the_start_line(tmp_path):
    from sb3_vgcrl.zoo.train import build_parser, busy_machine_warning

    assert build_parser().parse_args(["--env", ENV]).num_threads == 1
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "120", "-f", str(tmp_path), "--eval-freq", "-1", *TINY)
    assert f"Training VGCRL-SAC on {ENV} for 120 steps, seed" in result.stdout and ", 1 torch thread; logs in" in result.stdout
    assert busy_machine_warning(1, load=0.9, cores=2) is None
    warning = busy_machine_warning(2, load=2.1, cores=2)
    assert warning is not None and "already busy (load 2.1 on 2 cores)" in warning and "2 torch threads" in warning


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
