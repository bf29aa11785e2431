"""Runs that survive (issue 14): signals, kills, continuing, resuming, refused values, non-finite guards.

Signals go to real training subprocesses; files are real files on disk.
"""

import json
import os
import pickle
import signal
import subprocess
import sys
import time
import zipfile

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import load_results

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.atomic import remove_stale_temp_files
from sb3_vgcrl.zoo.runs import newest_checkpoint
from tests.helpers import ENV, TINY, run

SMALL = [*TINY, "--eval-freq", "500", "--eval-episodes", "2", "--verbose", "0"]


def start_training(log_folder, *extra, n="1000000"):
    return subprocess.Popen([sys.executable, "-m", "sb3_vgcrl.train", "--env", ENV, "-n", n, "-f", str(log_folder),
                             "--seed", "1", *SMALL, *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})


def wait_for_episodes(folder, n_episodes, timeout=120):
    """Until the monitor file shows ``n_episodes`` finished episodes (100 steps each)."""
    monitor = folder / "0.monitor.csv"
    deadline = time.time() + timeout
    while time.time() < deadline and (not monitor.exists() or len(monitor.read_text().splitlines()) < 2 + n_episodes):
        time.sleep(0.2)
    assert monitor.exists(), "training did not start"


def dead_pid():
    """The id of a process that has exited."""
    process = subprocess.Popen([sys.executable, "-c", "pass"])
    process.wait()
    return process.pid


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.slow
def test_a_stop_signal_saves_the_model_and_buffer_and_exits_128_plus_its_number(tmp_path, signum, code):
    process = start_training(tmp_path, "--save-replay-buffer", "--verbose", "1")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    wait_for_episodes(folder, 3)
    process.send_signal(signum)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == code, stderr[-2000:]
    name = signal.Signals(signum).name
    assert f"{name}: finishing this step, then saving" in stderr and f"Stopped by {name} at step" in stdout
    assert f"continue with:  python -m sb3_vgcrl.train --resume {folder}" in stdout
    model = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert 300 <= model.num_timesteps < 1_000_000
    model.set_env(LatentGoalWrapper(gym.make(ENV), goal_indices=[0, 1]))
    model.load_replay_buffer(folder / "replay_buffer.pkl")
    # SB3 stops learn() before it stores the transition of the step it stops at.
    assert model.replay_buffer.pos == model.num_timesteps - 1
    assert model.replay_buffer.saved_at_timestep == model.num_timesteps
    assert not list(folder.glob(".*tmp*")), "no temporary file is left behind"


@pytest.mark.slow
def test_more_signals_during_the_save_do_not_lose_the_file(tmp_path):
    process = start_training(tmp_path, "--save-replay-buffer", "-params", "buffer_size:300000")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    wait_for_episodes(folder, 3)
    process.send_signal(signal.SIGTERM)
    for _ in range(10):
        time.sleep(0.03)
        if process.poll() is not None:
            break
        process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 143, stderr[-2000:]
    assert VGCRLSAC.load(folder / f"{ENV}.zip").num_timesteps >= 300
    with open(folder / "replay_buffer.pkl", "rb") as file:
        assert pickle.load(file).saved_at_timestep >= 300


@pytest.mark.slow
def test_sigkill_leaves_the_last_checkpoint_and_resume_continues_to_the_budget(tmp_path):
    process = start_training(tmp_path, "--save-freq", "200", "--save-replay-buffer", n="2500")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    wait_for_episodes(folder, 8)
    process.kill()
    process.communicate(timeout=60)
    stale = folder / f".rl_model_999_steps.tmp-{dead_pid()}.zip"
    stale.write_bytes(b"half a zip")  # what a kill during a save leaves
    live = folder / f".notes.tmp-{os.getppid()}.txt"
    live.write_text("a live process's temporary file")
    checkpoint = newest_checkpoint(folder, ENV)
    step = VGCRLSAC.load(checkpoint).num_timesteps
    t_start = json.loads((folder / "0.monitor.csv").read_text().splitlines()[0][1:])["t_start"]
    with open(folder / "0.monitor.csv", "a") as file:  # episodes finished after the checkpoint, the last cut short
        file.write(f"-1.0,100,{time.time() - t_start:.6f},-1.0\n-2.0,10")
    assert checkpoint.name == f"rl_model_{step}_steps.zip" and step >= 600
    assert (folder / f"rl_model_replay_buffer_{step}_steps.pkl").is_file()
    buffer_steps = sorted(int(p.name.split("_")[4]) for p in folder.glob("rl_model_replay_buffer_*_steps.pkl"))
    # --keep-replay-buffers 1: one buffer up to the newest checkpoint; a kill between the next buffer's write
    # and its zip's (the zip is written last, then older buffers are pruned) leaves that one newer buffer too.
    assert [s for s in buffer_steps if s <= step] == [step], "--keep-replay-buffers 1"
    assert len(buffer_steps) <= 2 and all(s in (step, step + 200) for s in buffer_steps), buffer_steps

    result = run("sb3_vgcrl.train", "--resume", str(folder), "--verbose", "1")
    assert f"Removed {stale.name}, left by a process that was killed" in result.stderr
    assert not stale.exists() and live.exists()
    assert f"Loaded the replay buffer from {folder / f'rl_model_replay_buffer_{step}_steps.pkl'}" in result.stdout
    assert f"Resuming VGCRL-SAC on {ENV} at step {step} for {2500 - step} steps, seed 1, 1 torch thread" in result.stdout
    final = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert final.num_timesteps == 2500, "the original budget"
    # one row per episode of the 2500 steps (of 100 each; the checkpoint's step ends one), the rows after the
    # checkpoint dropped; the resumed rows go on from the first part's in time (SB3's load_results sorts by it)
    rows = pd.read_csv(folder / "0.monitor.csv", skiprows=1)
    assert len(rows) == 25 and rows["l"].sum() == 2500 and (rows["r"] != -1.0).all()
    assert (np.diff(rows["t"].to_numpy()) >= 0).all(), rows["t"].to_numpy()
    np.testing.assert_array_equal(load_results(str(folder))["r"].to_numpy(), rows["r"].to_numpy())
    evaluations = np.load(folder / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [500, 1000, 1500, 2000, 2500])
    assert not list(folder.glob(".evaluations*")), "SB3's own write goes to a scratch file that is removed"
    again = run("sb3_vgcrl.train", "--resume", str(folder))
    assert "already trained for 2500 of 2500 steps; nothing to do" in again.stdout


@pytest.mark.slow
def test_resume_refuses_a_run_folder_in_use(tmp_path):
    process = start_training(tmp_path)
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    try:
        wait_for_episodes(folder, 1)
        result = run("sb3_vgcrl.train", "--resume", str(folder), check=False, timeout=120)
        assert result.returncode == 2 and f"--resume: {folder} is in use by another train process" in result.stderr
    finally:
        process.kill()
        process.communicate(timeout=60)


@pytest.mark.slow
def test_resume_refuses_other_flags_and_other_folders(tmp_path):
    result = run("sb3_vgcrl.train", "--resume", str(tmp_path), check=False)
    assert result.returncode == 2 and "is not a run folder written by sb3_vgcrl.train" in result.stderr
    (tmp_path / ENV).mkdir()
    (tmp_path / ENV / "args.yml").write_text(yaml.safe_dump({"env": ENV}))
    result = run("sb3_vgcrl.train", "--resume", str(tmp_path), "-n", "5", "--seed", "2", check=False)
    assert result.returncode == 2
    assert "--resume: runs the command the run was started with; drop --n-timesteps, --seed" in result.stderr
    assert "(only --device, --num-threads, --verbose and --progress may change)" in result.stderr


@pytest.mark.parametrize("given, expected", [([], (1, "cpu")), (["--num-threads", "2", "--device=cuda"], (2, "cuda"))])
def test_resume_takes_the_flags_that_may_change_from_its_command_line(tmp_path, given, expected):
    """Multi-word flags (``--num-threads``) and ``--flag=value`` count as given; the rest comes from args.yml."""
    from sb3_vgcrl.zoo.train import build_parser, resumed_args

    (tmp_path / ENV).mkdir()
    (tmp_path / ENV / "args.yml").write_text(yaml.safe_dump({"env": ENV, "num_threads": 1, "device": "cpu", "seed": 4}))
    argv = ["--resume", str(tmp_path), *given]
    resumed = resumed_args(build_parser().parse_args(argv), argv)
    assert (resumed.num_threads, resumed.device) == expected and resumed.seed == 4 and resumed.env == ENV


@pytest.mark.slow
def test_i_on_a_checkpoint_takes_its_own_buffer_and_never_another(tmp_path):
    run("sb3_vgcrl.train", "--env", ENV, "-n", "600", "-f", str(tmp_path), "--seed", "1", *SMALL, "--save-freq",
        "300", "--save-replay-buffer", "--keep-replay-buffers", "0")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    checkpoint = folder / "rl_model_300_steps.zip"
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "100", "-f", str(tmp_path), "-i", str(checkpoint),
                 "--eval-freq", "-1")
    assert f"Loaded the replay buffer from {folder / 'rl_model_replay_buffer_300_steps.pkl'}" in result.stdout
    continued = load_config(tmp_path / "vgcrl_sac" / f"{ENV}_2")
    assert continued == {**load_config(folder), "n_timesteps": 100}, "config.yml records what the run used"
    assert VGCRLSAC.load(tmp_path / "vgcrl_sac" / f"{ENV}_2" / f"{ENV}.zip").num_timesteps == 400

    # A buffer of another step under the checkpoint's name is not used.
    os.replace(folder / "rl_model_replay_buffer_600_steps.pkl", folder / "rl_model_replay_buffer_300_steps.pkl")
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "200", "-f", str(tmp_path), "-i", str(checkpoint),
                 "--eval-freq", "-1")
    assert "saved at step 600, the model at step 300" in result.stderr
    assert "empty replay buffer; collecting 150 transitions" in result.stdout

    # -params over a loaded model, as rl-zoo3 applies them; what it cannot change is refused, named
    result = run("sb3_vgcrl.train", "--env", ENV, "-i", str(checkpoint), "-f", str(tmp_path), "-params",
                 "latent_dim:3", "policy_kwargs:dict(net_arch=[8])", "gamma:0.9", check=False)
    assert result.returncode == 2 and "-params: latent_dim, policy_kwargs cannot change on a loaded model (-i)" \
        in result.stderr
    assert not (tmp_path / "vgcrl_sac" / f"{ENV}_4").exists()
    run("sb3_vgcrl.train", "--env", ENV, "-i", str(checkpoint), "-f", str(tmp_path), "-n", "50", "--eval-freq", "-1",
        "-params", "gamma:0.9", "posterior_learning_rate:1e-4")
    changed = VGCRLSAC.load(tmp_path / "vgcrl_sac" / f"{ENV}_4" / f"{ENV}.zip")
    assert (changed.gamma, changed.posterior_learning_rate, changed.num_timesteps) == (0.9, 1e-4, 350)
    assert changed.posterior_optimizer.param_groups[0]["lr"] == 1e-4
    recorded = load_config(tmp_path / "vgcrl_sac" / f"{ENV}_4")
    assert (recorded["gamma"], recorded["posterior_learning_rate"]) == (0.9, 1e-4)


def load_config(run_folder):
    return yaml.safe_load((run_folder / ENV / "config.yml").read_text())


@pytest.fixture(scope="module")
def foreign_zips(tmp_path_factory):
    folder = tmp_path_factory.mktemp("zips")
    SAC("MultiInputPolicy", LatentGoalWrapper(gym.make(ENV)), buffer_size=100).save(folder / "plain_sac.zip")
    model = VGCRLSAC("MultiInputPolicy", LatentGoalWrapper(gym.make(ENV)), buffer_size=100)
    model.save(folder / "whole.zip")
    data = (folder / "whole.zip").read_bytes()
    (folder / "cut.zip").write_bytes(data[: len(data) - 200])
    return folder


@pytest.mark.parametrize(
    "args, message",
    [
        (["-n", "0"], "-n: must be an integer >= 1 (or -1: the file's budget), got 0"),
        (["--eval-episodes", "0"], "--eval-episodes: must be an integer >= 1, got 0"),
        (["--n-eval-envs", "0"], "--n-eval-envs: must be an integer >= 1, got 0"),
        (["--save-freq", "0"], "--save-freq: must be an integer >= 1 (or -1: off), got 0"),
        (["--keep-replay-buffers", "-1"], "--keep-replay-buffers: must be an integer >= 0, got -1"),
        (["--device", "tpu"], "--device: unknown device 'tpu'; allowed: auto, cpu, cuda"),
        (["-params", "n_steps:3"], "n_steps: n-step returns are not supported"),
        (["-params", "learning_rate:1e-4", "buffer_size:0"], "buffer_size: must be an integer >= 1, got 0"),
    ],
)
@pytest.mark.slow
def test_bad_flags_exit_2_before_any_folder(tmp_path, args, message):
    result = run("sb3_vgcrl.train", "--env", ENV, "-f", str(tmp_path / "logs"), *args, check=False, timeout=120)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.slow
def test_a_log_folder_that_is_a_file_or_not_writable(tmp_path):
    a_file = tmp_path / "file"
    a_file.write_text("")
    result = run("sb3_vgcrl.train", "--env", ENV, "-f", str(a_file / "logs"), check=False, timeout=120)
    assert result.returncode == 2 and f"-f: {a_file} is a file, not a folder" in result.stderr
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        result = run("sb3_vgcrl.train", "--env", ENV, "-f", str(locked), check=False, timeout=120)
        assert result.returncode == 2 and "permission denied" in result.stderr


@pytest.mark.parametrize("name, message", [("plain_sac.zip", "a Stable-Baselines3 model without q"),
                                           ("cut.zip", "not a complete zip (damaged or cut short")])
def test_a_foreign_or_damaged_zip_gets_one_line(tmp_path, foreign_zips, name, message):
    result = run("sb3_vgcrl.train", "--env", ENV, "-i", str(foreign_zips / name), "-f", str(tmp_path), check=False,
                 timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"-i: {foreign_zips / name} is not a VGCRL-SAC model: {message}" in result.stderr
    assert not list(tmp_path.glob("vgcrl_sac/*"))


@pytest.mark.slow
def test_a_budget_at_or_below_learning_starts_is_warned_about(tmp_path):
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "150", "-f", str(tmp_path), *SMALL, "--eval-freq", "-1")
    assert "warning: n_timesteps 150 <= learning_starts 150: the run collects transitions only" in result.stderr


@pytest.mark.slow
def test_a_non_finite_reward_stops_with_one_line_and_keeps_the_good_files(tmp_path):
    result = run("sb3_vgcrl.train", "--env", ENV, "-n", "2000", "-f", str(tmp_path), *SMALL, "--save-freq", "100",
                 "-params", "learning_starts:100",
                 "posterior:dict(family='gaussian', std='fixed', fixed_log_std=-50.0, mapping='identity')",
                 check=False)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "error: training stopped at step 101: non-finite intrinsic reward (train/F_batch) (-inf)" in result.stderr
    assert "raise the posterior's fixed_log_std" in result.stderr
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    assert not (folder / f"{ENV}.zip").exists(), "no final model is written over the good ones"
    assert VGCRLSAC.load(folder / "rl_model_100_steps.zip").num_timesteps == 100
    assert VGCRLSAC.load(folder / f"{ENV}_nonfinite.zip").num_timesteps == 101


def test_a_buffer_checkpoint_stores_only_the_filled_part_and_reads_back_equal():
    model = VGCRLSAC("MultiInputPolicy", LatentGoalWrapper(gym.make(ENV)), buffer_size=50_000, learning_starts=100,
                     batch_size=16, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.learn(250)
    buffer = model.replay_buffer
    data = pickle.dumps(buffer)
    capacity = sum(a.nbytes for a in (*buffer.observations.values(), *buffer.next_observations.values()))
    assert len(data) < capacity / 50
    copy = pickle.loads(data)
    for key, value in vars(buffer).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(getattr(copy, key), value, err_msg=key)
        elif isinstance(value, dict) and value and all(isinstance(v, np.ndarray) for v in value.values()):
            for name, array in value.items():
                np.testing.assert_array_equal(getattr(copy, key)[name], array, err_msg=f"{key}[{name}]")
    assert copy.size() == buffer.size() == 250 and copy.buffer_size == 50_000


def test_stale_temp_files_of_dead_processes_only_are_removed(tmp_path):
    dead = tmp_path / f".model.tmp-{dead_pid()}.zip"
    live = tmp_path / f".model.tmp-{os.getppid()}.zip"
    mine = tmp_path / f".model.tmp-{os.getpid()}.zip"
    other = tmp_path / "model.tmp-1.zip"  # not one of ours: no leading dot
    for path in (dead, live, mine, other):
        path.write_bytes(b"x")
    assert remove_stale_temp_files(tmp_path) == [dead]
    assert all(path.exists() for path in (live, mine, other))


@pytest.mark.slow
def test_a_checkpoint_zip_exists_only_once_complete(tmp_path):
    """The model's zip is written last: every checkpoint zip in a folder is a whole zip with its buffer."""
    run("sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(tmp_path), *SMALL, "--save-freq", "200",
        "--save-replay-buffer", "--keep-replay-buffers", "0")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    for step in (200, 400):
        with zipfile.ZipFile(folder / f"rl_model_{step}_steps.zip") as archive:
            assert archive.testzip() is None and "posterior.pth" in archive.namelist()
        with open(folder / f"rl_model_replay_buffer_{step}_steps.pkl", "rb") as file:
            assert pickle.load(file).saved_at_timestep == step


@pytest.mark.slow
def test_an_evaluation_missing_at_the_checkpoint_step_runs_first_on_resume(tmp_path):
    """A run stopped between a checkpoint and the evaluation of the same step (issue 20: a sweep trial held
    [300, 900, 1200, 1500]): the resumed run evaluates that step first, on the checkpoint's model, so it holds
    every evaluation of an uninterrupted run, with the same F."""
    args = [*TINY, "--eval-freq", "300", "--eval-episodes", "2", "--verbose", "0", "--save-freq", "300", "--seed", "1"]
    run("sb3_vgcrl.train", "--env", ENV, "-n", "900", "-f", str(tmp_path), *args)
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    reference = dict(np.load(folder / "evaluations.npz"))
    np.testing.assert_array_equal(reference["timesteps"], [300, 600, 900])
    # what the stop left: the checkpoint of step 600, the evaluations before it
    (folder / f"{ENV}.zip").unlink()
    (folder / "rl_model_900_steps.zip").unlink()
    keep = reference["timesteps"] < 600
    np.savez(folder / "evaluations.npz", **{key: value[keep] for key, value in reference.items()})
    run("sb3_vgcrl.train", "--resume", str(folder))
    evaluations = np.load(folder / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [300, 600, 900])
    assert evaluations["F"][1] == pytest.approx(float(reference["F"][1]), rel=1e-6), "the checkpoint's model, the same episodes"
    assert evaluations["F"][0] == reference["F"][0]


@pytest.mark.parametrize("after", ["make_run_folder", "lock_run_folder", "build_callbacks"])
@pytest.mark.slow
def test_a_signal_in_the_setup_window_leaves_no_half_made_folder(tmp_path, after):
    """SIGINT delivered right after each setup step (the folder renamed into place, locked, callbacks made),
    before training: exit 130 and no run folder (faults.py once found one left without a model)."""
    script = (f"import os, signal, sys\nimport sb3_vgcrl.zoo.train as t\nreal = t.{after}\n"
              f"def patched(*a, **k):\n    out = real(*a, **k)\n    os.kill(os.getpid(), signal.SIGINT)\n    return out\n"
              f"t.{after} = patched\n"
              f"sys.exit(t.main(['--env', '{ENV}', '-n', '500', '-f', {str(tmp_path)!r}, '--verbose', '0', *{TINY!r}]))\n")
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 130, result.stderr[-2000:]
    assert "Stopped before training started; removed" in result.stderr and "Traceback" not in result.stderr
    assert not list((tmp_path / "vgcrl_sac").glob("*")), "no run folder, no staging folder"
