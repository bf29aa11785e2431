"""Sweeps on local Ray Tune through the CLI, stopped and continued, and the Table 5 layout (issue 11)."""

import csv
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import sb3_vgcrl
from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.experiments.sweep import VARIANTS, check_trials, check_working_directory, load_grid, shipped_file, trials_of
from sb3_vgcrl.experiments.table import paper_table, variant_of
from tests.helpers import ENV, run

BUDGET = 1500


def write_grid(folder, **changes):
    grid = {"name": "tiny", "envs": [ENV], "variants": ["learned+pher", "learned+pher+sn"], "seeds": [0],
            "n_timesteps": BUDGET, "eval_freq": 300, "eval_episodes": 2, "save_freq": 300,
            "hyperparams": {"learning_starts": 150, "batch_size": 32, "policy_kwargs": "dict(net_arch=[32, 32])"}}
    grid.update(changes)
    path = folder / "tiny.yml"
    path.write_text(yaml.safe_dump(grid))
    return path


def sweep_command(grid, logs, *flags):
    return [sys.executable, "-m", "sb3_vgcrl.sweep", str(grid), "-f", str(logs), "--num-cpus", "2", "--poll", "0.5",
            *flags]


def run_folders(logs):
    return sorted((logs / "tiny").glob(f"*/vgcrl_sac/{ENV}_1"))


@pytest.mark.slow
def test_a_grid_stopped_by_sigint_then_sigkill_continues_with_the_same_command(tmp_path):
    grid, logs, published = write_grid(tmp_path), tmp_path / "logs", tmp_path / "results"
    command = sweep_command(grid, logs, "--publish", str(published))
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                              env={**os.environ, "PYTHONWARNINGS": "ignore"}, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and not (len(run_folders(logs)) == 2
                                          and all(list(f.glob("rl_model_*_steps.zip")) for f in run_folders(logs))):
        time.sleep(0.5)
    assert len(run_folders(logs)) == 2, "both trials started"
    driver.send_signal(signal.SIGINT)
    time.sleep(1.0)
    os.killpg(driver.pid, signal.SIGKILL)  # the driver and the local Ray it started
    driver.communicate(timeout=60)
    steps_at_stop = {f.parent.parent.name: max(int(p.name.split("_")[2]) for p in f.glob("rl_model_*_steps.zip"))
                     for f in run_folders(logs)}
    assert all(0 < step < BUDGET for step in steps_at_stop.values()), steps_at_stop

    assert not published.exists(), "nothing is published before a trial finishes"
    result = subprocess.run(command, capture_output=True, text=True, timeout=600,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "Grid tiny: 2/2 trials finished" in result.stdout
    for folder in run_folders(logs):
        assert VGCRLSAC.load(folder / f"{ENV}.zip").num_timesteps == BUDGET
        timesteps = np.load(folder / "evaluations.npz")["timesteps"]
        np.testing.assert_array_equal(timesteps, np.arange(300, BUDGET + 1, 300)), "evaluations continue"
        log = (folder.parent.parent / "train.log").read_text()
        assert "--resume" in log, "the second command continued the run, not a new one"

    for folder in run_folders(logs):  # --publish: the slim copy, without replay buffer or checkpoints
        copy = published / folder.relative_to(logs / "tiny")
        assert sorted(p.name for p in copy.iterdir()) == sorted([ENV, f"{ENV}.zip", "0.monitor.csv", "evaluations.npz"])
        assert (copy / ENV / "config.yml").read_text() == (folder / ENV / "config.yml").read_text()
        assert VGCRLSAC.load(copy / f"{ENV}.zip").num_timesteps == BUDGET
        np.testing.assert_array_equal(np.load(published / f"evaluations_{folder.parent.parent.name}.npz")["results"],
                                      np.load(folder / "evaluations.npz")["results"])
        # the training logs, in one TensorBoard run over both parts (q's records at SB3's log steps)
        events = published / folder.parent.parent.name / "tensorboard" / ENV / "VGCRLSAC_1"
        assert len(list(events.glob("events.out.tfevents.*"))) == 2, "one file per part"
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        assert {"train/F_batch", "train/intrinsic_reward", "train/posterior_std", "eval/F"} <= set(accumulator.Tags()["scalars"])
        assert [e.step for e in accumulator.Scalars("eval/F")][-1] == BUDGET

    shutil.rmtree(logs)  # a fresh machine with the published results committed: nothing runs again
    result = subprocess.run(command, capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "2 trial(s) published in" in result.stdout and "Grid tiny: 2/2 trials finished" in result.stdout
    assert "trials on Ray" not in result.stdout and not run_folders(logs)

    table = run("sb3_vgcrl.table", str(published), "-o", str(tmp_path / "t5"))
    lines = [line for line in table.stdout.splitlines() if line.startswith("| 2 | learned+pher")]
    assert len(lines) == 2 and all(f"| {ENV} | observation[0, 1] | 1 | {BUDGET} |" in line for line in lines)
    assert (tmp_path / "t5.md").is_file() and (tmp_path / "t5.csv").read_text().startswith("G,variant,env,q_reads,n_runs")
    assert "| F IQM [95% CI] |" in table.stdout, "IQM beside mean +- std (one seed a cell here: no interval)"
    rows = list(csv.DictReader((tmp_path / "t5.csv").open()))
    assert all(float(r["F_iqm"]) == pytest.approx(float(r["F_mean"])) and r["F_ci_low"] == "nan" for r in rows)


def test_grid_files_are_checked_before_ray_starts(tmp_path):
    with pytest.raises(UserError, match="unknown key 'seed' .*did you mean seeds"):
        load_grid(write_grid(tmp_path, seed=[1]))
    with pytest.raises(UserError, match=r"unknown variant\(s\) \['learned\+shn'\]"):
        load_grid(write_grid(tmp_path, variants=["learned+shn"]))
    with pytest.raises(UserError, match="'n_timesteps' must be int or float"):
        load_grid(write_grid(tmp_path, n_timesteps="many"))
    result = run("sb3_vgcrl.sweep", str(write_grid(tmp_path, hyperparams={"gamma": 2})), "-f", str(tmp_path / "l"),
                 check=False)
    assert result.returncode == 2 and "trial WindyPointMass2D-v0_learned+pher_s0: gamma: must be" in result.stderr
    assert not (tmp_path / "l").exists()


def test_a_sweep_started_in_another_checkout_than_the_imported_package_is_refused(tmp_path):
    other = tmp_path / "other_checkout"
    shutil.copytree(pathlib.Path(sb3_vgcrl.__file__).parent, other / "sb3_vgcrl",
                    ignore=shutil.ignore_patterns("__pycache__", "*.py[co]", "data"))
    check_working_directory(pathlib.Path(sb3_vgcrl.__file__).parents[1])  # the checkout imported: fine
    check_working_directory(tmp_path)  # no package there: fine
    with pytest.raises(UserError, match="another sb3_vgcrl .* Ray's workers would import it first"):
        check_working_directory(other)
    # the command refuses it before Ray starts: run in that checkout, the package imported from PYTHONPATH
    env = {**os.environ, "PYTHONPATH": str(pathlib.Path(sb3_vgcrl.__file__).parents[1]), "PYTHONWARNINGS": "ignore"}
    code = ("import sys; sys.path.remove(''); from sb3_vgcrl.experiments.sweep import main; "
            f"sys.exit(main([{str(write_grid(tmp_path))!r}, '-f', {str(tmp_path / 'l2')!r}]))")
    result = subprocess.run([sys.executable, "-c", code], cwd=other, capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 2 and "another sb3_vgcrl" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "l2").exists()


def test_the_shipped_grids_name_their_trials_by_their_settings():
    table5 = load_grid(pathlib.Path(sb3_vgcrl.__file__).parent / "data" / "grids" / "table5.yml")
    trials = trials_of(table5)
    assert len(trials) == 3 * 4 * 8 * 3
    names = {t["name"] for t in trials}
    assert "Ant-v4_G10_learned+pher+sn_s2" in names and len(names) == len(trials)
    assert len(paper_table()) == 4 * 8 * 3
    for name, hyperparams in VARIANTS.items():
        assert variant_of(hyperparams) == name, "table reads back the variant a sweep ran"
    assert paper_table()[(2, "learned+pher+sn", "HalfCheetah")] == {"F": 2.724, "LGR_v": 1.074, "LGR_z": 0.009}
    maze = trials_of(load_grid(pathlib.Path(sb3_vgcrl.__file__).parent / "data" / "grids" / "maze_fixed_start.yml"))
    assert [t["name"] for t in maze] == ["PointMaze_Medium-v3_preset_s0", "PointMaze_Medium-v3_diayn16_s0"]
    check_trials(maze)


def test_the_seeds_grid_has_its_twelve_trials_and_env_variants_are_checked(tmp_path):
    grid = load_grid(pathlib.Path(sb3_vgcrl.__file__).parent / "data" / "grids" / "seeds_200k.yml")
    names = sorted(t["name"] for t in trials_of(grid))
    assert len(names) == 12 and all(t["argv"][t["argv"].index("-n") + 1] == "200000" for t in trials_of(grid))
    assert [n for n in names if n.startswith("Ant")] == [f"Ant-v4_G2_learned+pher+sn_s{s}" for s in range(3)]
    assert sum(n.startswith("HalfCheetah-v4_G2_") for n in names) == 9
    check_trials(trials_of(grid))
    with pytest.raises(UserError, match=r"env_variants: 'Hopper-v5' is not one of the grid's envs"):
        load_grid(write_grid(tmp_path, env_variants={"Hopper-v5": ["learned+pher"]}))
    with pytest.raises(UserError, match=r"env_variants: WindyPointMass2D-v0: \['nope'\] must be a list"):
        load_grid(write_grid(tmp_path, env_variants={ENV: ["nope"]}))
    with pytest.raises(UserError, match=r"env_hyperparams: 'Hopper-v5' is not one of the grid's envs"):
        load_grid(write_grid(tmp_path, env_hyperparams={"Hopper-v5": {"train_freq": 2}}))
    with pytest.raises(UserError, match=r"env_hyperparams: WindyPointMass2D-v0: 3 must be a mapping"):
        load_grid(write_grid(tmp_path, env_hyperparams={ENV: 3}))
    # the grid's hyperparams, then the env's, then the variant's
    layered = load_grid(write_grid(tmp_path, hyperparams={"train_freq": 2, "batch_size": 64},
                                   env_hyperparams={ENV: {"train_freq": 3, "tau": 0.01}},
                                   variants={"v": {"tau": 0.02}}))
    (trial,) = trials_of(layered)[:1]
    params = trial["argv"][trial["argv"].index("-params") + 1:]
    assert {"train_freq:3", "batch_size:64", "tau:0.02"} <= set(params) and "tau:0.01" not in params
    table5 = trials_of(load_grid(shipped_file("table5", "grids")))
    ant = next(t for t in table5 if t["name"] == "Ant-v4_G2_learned+pher+sn_s0")["argv"]
    assert {"goal_indices:null", "goal_info_keys:null", "train_freq:1"} <= set(ant), "Table 5's Ant: the paper's q(z|s)"


def test_a_grid_of_cells_runs_them_in_order_and_is_checked(tmp_path):
    grid = load_grid(shipped_file("table5_beyond", "grids"))
    names = [t["name"] for t in trials_of(grid)]
    assert names == ["Humanoid-v4_G2_learned+pher+sn_s0", "HalfCheetah-v4_G5_learned+pher+sn_s0",
                     "Ant-v4_G5_learned+pher+sn_s0", "HalfCheetah-v4_G10_learned+pher+sn_s0",
                     "Ant-v4_G10_learned+pher+sn_s0", "Humanoid-v4_G2_learned+pher+sn_s1",
                     "Humanoid-v4_G2_learned+pher+sn_s2"], "issue 45's order: Humanoid s0 and HalfCheetah G5 first"
    table5 = {t["name"]: t["argv"] for t in trials_of(load_grid(shipped_file("table5", "grids")))}
    for trial in trials_of(grid):
        assert trial["argv"][trial["argv"].index("-params") + 1:] == \
            table5[trial["name"]][table5[trial["name"]].index("-params") + 1:], "the table5 grid's settings"
    check_trials(trials_of(grid))
    with pytest.raises(UserError, match="'envs' and 'cells' exclude each other"):
        load_grid(write_grid(tmp_path, cells=[{"env": ENV, "latent_dim": 2, "seed": 0}]))
    path = tmp_path / "cells.yml"
    path.write_text("n_timesteps: 10\ncells: [{env: X, seed: 0}]\n")
    with pytest.raises(UserError, match="must be a mapping of exactly env, latent_dim, seed"):
        load_grid(path)


def test_shipped_grids_and_searches_load_by_bare_name_from_any_folder(tmp_path, monkeypatch, capsys):
    from sb3_vgcrl.experiments.sweep import main, shipped_file

    monkeypatch.chdir(tmp_path)  # outside the checkout: no sb3_vgcrl/data/... here
    for name, trials in (("halfcheetah_small", 3), ("seeds_200k", 12), ("sb3_vgcrl/data/grids/seeds_200k.yml", 12)):
        assert main([name, "--list"]) == 0
        assert capsys.readouterr().out.strip().splitlines()[-1].startswith(f"{trials} trials;")
    assert shipped_file("halfcheetah_q", "searches").name == "halfcheetah_q.yml"
    assert main(["halfcheetah_smal", "--list"]) == 2
    err = capsys.readouterr().err
    assert "'halfcheetah_smal' is not a file nor a shipped grid; shipped: ant, ant_pilot, halfcheetah_small" in err


def test_every_shipped_grid_passes_trains_checks():
    import importlib.resources

    from sb3_vgcrl.experiments.sweep import check_trials, load_grid, trials_of

    folder = importlib.resources.files("sb3_vgcrl.data").joinpath("grids")
    names = sorted(p.name for p in folder.iterdir() if p.name.endswith(".yml"))
    assert {"ant.yml", "ant_pilot.yml", "seeds_200k.yml", "table5.yml"} <= set(names)
    for name in names:
        check_trials(trials_of(load_grid(pathlib.Path(str(folder.joinpath(name))))))


@pytest.mark.parametrize("results, grid", [("ant_pilot", "ant_pilot"), ("seeds_200k", "seeds_200k"), ("ant", "ant"),
                                           ("table5", "table5_beyond")])
def test_published_trials_are_what_their_grid_runs_today(results, grid):
    """A grid's variants are written against the presets; when a preset changes, every published trial must
    still be the trial its grid file names (spelled-out settings, env_hyperparams), or rerunning it would
    silently run something else."""
    from sb3_vgcrl.zoo import train
    from sb3_vgcrl.zoo.hyperparams import RunConfig

    root = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results" / results
    trials = {t["name"]: t for t in trials_of(load_grid(shipped_file(grid, "grids")))}
    published = sorted(root.glob("*/vgcrl_sac/*/*/config.yml"))
    assert published
    for path in published:
        trial = trials[path.parents[3].name]
        today = train.resolve_config(train.build_parser().parse_args(trial["argv"])).hyperparams()
        ran = RunConfig.from_hyperparams(yaml.safe_load(path.read_text())).hyperparams()
        assert settled(today) == settled(ran), path.parents[3].name


def settled(hyperparams):
    """Hyperparameters with what leaving a key out means filled in: SB3 SAC's default update ratio
    (train_freq 1, gradient_steps 1), and a null key (goal_indices: null) dropped."""
    import inspect

    from stable_baselines3 import SAC

    defaults = {name: p.default for name, p in inspect.signature(SAC.__init__).parameters.items()}
    filled = {**{k: defaults[k] for k in ("train_freq", "gradient_steps")}, **hyperparams}
    return {k: v for k, v in filled.items() if v is not None}


def test_a_trial_published_after_the_sweep_started_does_not_run_again(tmp_path, monkeypatch):
    """Two drivers on one publish folder: a trial the other published meanwhile reports the published
    evaluations and starts no training (it would take its core for 20-90 minutes)."""
    from sb3_vgcrl.experiments import sweep

    root = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results" / "ant_pilot"
    (trial,) = [t for t in trials_of(load_grid(shipped_file("ant_pilot", "grids"))) if t["name"] == "Ant-v4_G2_vel_r8_s0"]
    reports = []
    monkeypatch.setattr(sweep.tune, "report", reports.append)

    def would_train(*args, **kwargs):
        raise RuntimeError("would train")

    monkeypatch.setattr(sweep.subprocess, "Popen", would_train)  # a wrong answer fails at once, not after 200k steps
    config = {"trial": trial, "log_root": str(tmp_path), "publish_root": str(root), "n_timesteps": 200_000,
              "poll_s": 0.1, "cpus_per_trial": 1}
    sweep.run_trial(config)
    assert not list(tmp_path.iterdir()), "no train.log, no run folder"
    published = np.load(root / trial["name"] / "vgcrl_sac" / "Ant-v4_1" / "evaluations.npz")
    assert [r["timesteps"] for r in reports] == list(published["timesteps"])
    assert [r["trial"] for r in reports] == [trial["name"]] * len(published["timesteps"])
    with pytest.raises(RuntimeError, match="would train"):  # published at a smaller budget than asked: it trains
        sweep.run_trial({**config, "n_timesteps": 300_000})
    assert (tmp_path / trial["name"] / "train.log").is_file()
