"""python -m sb3_vgcrl.tune: Optuna samples on Ray Tune, ASHA stops trials early, the same command continues
a stopped search, and the best entry trains as it is (issue 23, item 1)."""

import csv
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import yaml

import sb3_vgcrl
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.experiments.tune import check_space, load_space, with_sample
from tests.helpers import ENV, run

BUDGET = 1200
SPACE = {"name": "tiny", "env": ENV, "n_timesteps": BUDGET, "eval_freq": 300, "eval_episodes": 2, "seed": 0,
         "hyperparams": {"learning_starts": 150, "batch_size": 32, "policy_kwargs": "dict(net_arch=[32, 32])"},
         "space": {"posterior_learning_rate": {"loguniform": [1.0e-5, 1.0e-2]},
                   "posterior.log_std_min": {"uniform": [-2.0, -0.5]},
                   "spectral_norm": {"choice": [0.0, 2.0]}},
         "num_samples": 6, "asha": {"grace_period": 300, "reduction_factor": 2}}


def write_space(folder, **changes):
    path = folder / "tiny.yml"
    path.write_text(yaml.safe_dump({**SPACE, **changes}))
    return path


@pytest.mark.slow
def test_a_search_stopped_then_continued_stops_trials_early_and_its_best_entry_trains(tmp_path):
    space, logs = write_space(tmp_path), tmp_path / "logs"
    command = [sys.executable, "-m", "sb3_vgcrl.tune", str(space), "-f", str(logs), "--num-cpus", "2", "--poll", "0.5"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                              start_new_session=True)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((logs / "tiny").glob("*/vgcrl_sac/*/rl_model_*_steps.zip"))) < 2:
        time.sleep(0.5)
    driver.send_signal(signal.SIGINT)
    time.sleep(1.0)
    os.killpg(driver.pid, signal.SIGKILL)  # the driver and its local Ray
    driver.communicate(timeout=60)
    started = {path.name for path in (logs / "tiny").iterdir() if (path / "conf.yml").is_file()}
    assert 1 <= len(started) < SPACE["num_samples"] + 1

    result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "Search tiny: continuing" in result.stdout
    rows = list(csv.DictReader((logs / "tiny" / "trials.csv").open()))
    assert len(rows) == SPACE["num_samples"] and started <= {r["trial"] for r in rows}
    assert any(r["stopped_early"] == "True" for r in rows), "ASHA stopped at least one trial early"
    for r in rows:
        steps = int(r["timesteps"])
        assert steps in (300, 600, BUDGET) and (steps < BUDGET) == (r["stopped_early"] == "True")
        assert 1e-5 <= float(r["posterior_learning_rate"]) <= 1e-2 and float(r["spectral_norm"]) in (0.0, 2.0)
        entry = yaml.safe_load((logs / "tiny" / r["trial"] / "conf.yml").read_text())[ENV]
        assert entry["posterior"]["log_std_min"] == pytest.approx(float(r["posterior.log_std_min"]))
        assert entry["posterior"]["family"] == "gaussian", "a nested key keeps its mapping's other keys"
    resumed = [r["trial"] for r in rows if "--resume" in (logs / "tiny" / r["trial"] / "train.log").read_text()]
    assert resumed, "the second command continued the trials the first had started"

    best = logs / "tiny" / "best.yml"
    finished = [r for r in rows if r["stopped_early"] == "False"]
    best_row = max(finished, key=lambda r: float(r["F"]))
    assert f"trial {best_row['trial']}" in best.read_text().splitlines()[0]
    trained = run("sb3_vgcrl.train", "--env", ENV, "-conf", str(best), "-n", "200", "-f", str(tmp_path / "best"),
                  "--eval-freq", "-1", "--verbose", "0")
    assert trained.returncode == 0
    config = yaml.safe_load((tmp_path / "best" / "vgcrl_sac" / f"{ENV}_1" / ENV / "config.yml").read_text())
    assert config["posterior_learning_rate"] == pytest.approx(float(best_row["posterior_learning_rate"]))


@pytest.mark.slow
def test_space_files_are_checked_before_ray_starts(tmp_path):
    shipped = load_space(pathlib.Path(sb3_vgcrl.__file__).parent / "data" / "searches" / "halfcheetah_q.yml")
    check_space(shipped, str(tmp_path))
    assert shipped["env"] == "HalfCheetah-v4" and "posterior.log_std_min" in shipped["space"]
    with pytest.raises(UserError, match="unknown key 'spaces'.*did you mean space"):
        load_space(write_space(tmp_path, spaces={}))
    with pytest.raises(UserError, match=r"space: ent_coef: \{'normal': \[0, 1\]\} must be one of"):
        load_space(write_space(tmp_path, space={"ent_coef": {"normal": [0, 1]}}))
    with pytest.raises(UserError, match=r"loguniform needs \[low, high\] with low < high and low > 0, got \[0, 1\]"):
        load_space(write_space(tmp_path, space={"posterior_learning_rate": {"loguniform": [0, 1]}}))
    with pytest.raises(UserError, match="metric: 'reward' is not a reported metric"):
        load_space(write_space(tmp_path, metric="reward"))
    with pytest.raises(UserError, match="asha: grace_period 5000 is over n_timesteps 400: ASHA could never stop"):
        load_space(write_space(tmp_path, n_timesteps=400, asha={"grace_period": 5000}))
    with pytest.raises(UserError, match=r"eval_freq \(ASHA's grace period by default\) 500 is over n_timesteps 400"):
        load_space(write_space(tmp_path, n_timesteps=400, eval_freq=500, asha={}))
    short = run("sb3_vgcrl.tune", str(write_space(tmp_path, n_timesteps=400, asha={"grace_period": 5000})),
                "-f", str(tmp_path / "l"), check=False)
    assert short.returncode == 2 and len(short.stderr.strip().splitlines()) == 1 and "grace_period" in short.stderr
    result = run("sb3_vgcrl.tune", str(write_space(tmp_path, space={"gamma": {"uniform": [0.9, 1.5]}})),
                 "-f", str(tmp_path / "l"), check=False)
    assert result.returncode == 2 and "space: gamma = 1.5: gamma: must be" in result.stderr, result.stderr
    assert not (tmp_path / "l").exists(), "refused before Ray started or any folder was made"


def test_with_sample_sets_nested_keys_and_keeps_the_rest():
    entry = {"posterior": {"family": "gaussian", "log_std_min": -1.0}, "policy_kwargs": "dict(net_arch=[8])"}
    result = with_sample(entry, {"posterior.log_std_min": -2.0, "policy_kwargs.n_critics": 3, "gamma": 0.9})
    assert result == {"posterior": {"family": "gaussian", "log_std_min": -2.0},
                      "policy_kwargs": {"net_arch": [8], "n_critics": 3}, "gamma": 0.9}
    assert entry["posterior"]["log_std_min"] == -1.0, "the base entry is not changed"
