"""Grids of train runs on Ray Tune: the paper's Table 5 and smaller ones.

    python -m sb3_vgcrl.sweep GRID.yml                       # local Ray: one trial per core
    python -m sb3_vgcrl.sweep GRID.yml --address auto        # an existing Ray cluster
    python -m sb3_vgcrl.sweep GRID.yml --list                # the trials, nothing run
"""

import argparse
import ctypes
import importlib.resources
import json
import os
import pathlib
import shlex
import shutil
import signal
import subprocess
import sys
import time
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np
import yaml

try:  # the [sweep] extra
    import ray
    from ray import tune
except ImportError as error:
    ray = tune = None  # type: ignore[assignment]
    _RAY_MISSING: Optional[ImportError] = error
else:
    _RAY_MISSING = None

from sb3_vgcrl.atomic import atomic_open, atomic_path
from sb3_vgcrl.checks import UserError, check_int, check_int_flags, check_number
from sb3_vgcrl.metrics import EVALUATION_METRICS, intrinsic_objective_of
from sb3_vgcrl.target_states import REFERENCE_KEYS
from sb3_vgcrl.zoo import train
from sb3_vgcrl.zoo.cli import exit_on_user_error
from sb3_vgcrl.zoo.conf_files import close_matches
from sb3_vgcrl.zoo.runs import ALGO, model_data

# Decision: the grid's state lives in the trials' run folders, not in Tune's experiment state, so that
# the same command (not Tuner.restore) continues it, on this machine or a cluster sharing the folder.

#: the rest of ``--help`` below the module docstring
USAGE = """A grid file, in the hyperparameter file's YAML style (``sb3_vgcrl/data/grids/`` has ``table5.yml``, the
paper's full grid, and ``halfcheetah_small.yml``, which fits 2 CPU cores)::

    name: halfcheetah_small        # the grid's log folder: <-f>/<name>
    envs: [HalfCheetah-v4]
    latent_dims: [2]               # |G|
    variants: [learned+pher, learned+pher+sn, fixed+pher]   # names of VARIANTS, or a mapping name -> hyperparameters
    seeds: [0, 1]
    env_variants: {Ant-v4: [learned+pher+sn]}   # optional: an env's own variants instead of ``variants``
    n_timesteps: 100000
    hyperparams: {learning_starts: 5000}   # over each env's entry, for every trial
    env_hyperparams: {Ant-v4: {goal_indices: null, train_freq: 1}}   # optional: over one env's entry, under the variant's
    eval_freq: 10000
    eval_episodes: 10
    save_freq: 10000               # checkpoints with their replay buffers: what a stopped grid continues from
    cells: [{env: Ant-v4, latent_dim: 5, seed: 0}]   # optional: these env x |G| x seed cells, in this order,
                                   # instead of the product of envs, latent_dims and seeds (each with every variant)

Each trial is an ordinary ``train`` run in its own rl-zoo log folder, ``<-f>/<grid>/<trial>/vgcrl_sac/<Env>_1``,
named by its settings (``HalfCheetah-v4_G2_learned+pher+sn_s0``), run as a subprocess (it dies with its
Ray worker). Tune receives ``timesteps``, ``F``, ``F_sem`` (standard error of the mean of F over the
evaluation episodes), ``LGR_z``, ``LGR_v``, ``coverage`` (and ``coverage_fine`` in mazes) at every evaluation, read from the run's
``evaluations.npz``. Stopping the grid (Ctrl-C, a crash, a machine going away) and running the same command
again continues every unfinished trial from its newest intact checkpoint and replay buffer
(``train --resume``), counting steps on; finished trials only report their evaluations again.

``--publish DIR`` copies each trial, as it finishes, into ``DIR``: ``evaluations_<trial>.npz`` and a slim copy
of its run folder (``DIR/<trial>/vgcrl_sac/<Env>_1``: the final model without replay buffer or checkpoints,
``evaluations.npz``, monitor files, ``<Env>/`` with args and config), enough for ``table DIR``, ``plot`` and
``enjoy``/``evaluate``, and its training logs (``DIR/<trial>/tensorboard``: every trial runs with ``-tb``,
``tensorboard --logdir DIR`` shows them all). A trial published there counts as finished and is not run again, so a grid whose log
folder is lost (a fresh machine) but whose ``DIR`` is committed continues with the trials that are not; a
trial that another sweep publishes there while this one waits is not run either.
"""

#: Table 5's variants of q: family and std, P-HER on (n_sampled_goal 4) or off (0), spectral norm c = 2 or off
VARIANTS: Dict[str, Dict[str, Any]] = {
    "fixed": {"posterior": {"family": "gaussian", "std": "fixed", "fixed_log_std": 0.0, "mapping": "mlp"},
              "n_sampled_goal": 0, "spectral_norm": 0.0},
    "fixed+pher": {"posterior": {"family": "gaussian", "std": "fixed", "fixed_log_std": 0.0, "mapping": "mlp"},
                   "n_sampled_goal": 4, "spectral_norm": 0.0},
    "learned": {"posterior": {"family": "gaussian", "std": "learned", "mapping": "mlp"}, "n_sampled_goal": 0,
                "spectral_norm": 0.0},
    "learned+pher": {"posterior": {"family": "gaussian", "std": "learned", "mapping": "mlp"}, "n_sampled_goal": 4,
                     "spectral_norm": 0.0},
    "learned+sn": {"posterior": {"family": "gaussian", "std": "learned", "mapping": "mlp"}, "n_sampled_goal": 0,
                   "spectral_norm": 2.0},
    "learned+pher+sn": {"posterior": {"family": "gaussian", "std": "learned", "mapping": "mlp"}, "n_sampled_goal": 4,
                        "spectral_norm": 2.0},
    "gmm": {"posterior": {"family": "gmm", "n_components": 8, "mapping": "mlp"}, "n_sampled_goal": 0,
            "spectral_norm": 0.0},
    "gmm+pher": {"posterior": {"family": "gmm", "n_components": 8, "mapping": "mlp"}, "n_sampled_goal": 4,
                 "spectral_norm": 0.0},
}

GRID_KEYS: Dict[str, Union[type, Tuple[type, ...]]] = {
    "name": str, "envs": list, "latent_dims": list, "variants": (list, dict), "seeds": list, "n_timesteps": (int, float),
    "hyperparams": dict, "eval_freq": int, "eval_episodes": int, "save_freq": int, "eval_target_states": str,
    "eval_lgr_targets": int, "env_variants": dict, "env_hyperparams": dict, "cells": list,
}
CELL_KEYS = ("env", "latent_dim", "seed")
METRICS = ("F", "F_sem", *EVALUATION_METRICS[1:], *REFERENCE_KEYS)


def read_checked_yaml(path: pathlib.Path, what: str, keys: Dict[str, Union[type, Tuple[type, ...]]],
                      required: Tuple[str, ...]) -> Dict[str, Any]:
    """A YAML mapping whose keys are ``keys``' (each of its types) and hold ``required`` (a grid, a search space).

    :raises UserError: naming the file, the key, the value and what is allowed.
    """
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise UserError(f"{what}: cannot read {path}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise UserError(f"{what}: {path} is not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise UserError(f"{what}: {path} must be a mapping of {', '.join(keys)}")
    for key, value in data.items():
        if key not in keys:
            raise UserError(f"{path}: unknown key {key!r}{close_matches(key, keys)}; allowed: {', '.join(keys)}")
        if isinstance(value, bool) or not isinstance(value, keys[key]):
            allowed = keys[key]
            names = " or ".join(t.__name__ for t in (allowed if isinstance(allowed, tuple) else (allowed,)))
            raise UserError(f"{path}: {key!r} must be {names}, got {type(value).__name__} {value!r}")
    for key in required:
        if key not in data:
            raise UserError(f"{path}: missing required key {key!r}")
    return data


def shipped_file(name_or_path: Union[str, pathlib.Path], kind: str) -> pathlib.Path:
    """A grid or search file: an existing path, else the one shipped in the package under that name
    (``halfcheetah_small``, or a path whose file is not here but whose name is shipped, as the docs write
    ``sb3_vgcrl/data/grids/halfcheetah_small.yml`` from a checkout), from any folder.

    :param kind: ``"grids"`` or ``"searches"`` (the folder of ``sb3_vgcrl/data``).
    :raises UserError: neither, naming the shipped ones.
    """
    path = pathlib.Path(name_or_path)
    if path.is_file():
        return path
    folder = importlib.resources.files("sb3_vgcrl.data").joinpath(kind)
    shipped = folder.joinpath(f"{path.stem if path.suffix in ('.yml', '.yaml') else path.name}.yml")
    if shipped.is_file():
        return pathlib.Path(str(shipped))
    names = sorted(p.name[:-len(".yml")] for p in folder.iterdir() if p.name.endswith(".yml"))
    raise UserError(f"{kind[:-1]}: {str(name_or_path)!r} is not a file nor a shipped {kind[:-1]}; shipped: {', '.join(names)}")


def load_grid(path: pathlib.Path) -> Dict[str, Any]:
    """The grid file, checked: known keys, types, variants, counts.

    :raises UserError: naming the file, the key, the value and what is allowed.
    """
    grid = read_checked_yaml(path, "grid", GRID_KEYS, ())
    for key in ("n_timesteps",) if "cells" in grid else ("envs", "seeds", "n_timesteps"):
        if key not in grid:
            raise UserError(f"{path}: missing required key {key!r}")
    grid.setdefault("name", path.stem)
    if "cells" in grid:
        for key in ("envs", "latent_dims", "seeds"):
            if key in grid:
                raise UserError(f"{path}: {key!r} and 'cells' exclude each other: the cells name their envs, goal "
                                f"sizes and seeds")
        for cell in grid["cells"]:
            if not isinstance(cell, dict) or sorted(cell) != sorted(CELL_KEYS):
                raise UserError(f"{path}: cells: {cell!r} must be a mapping of exactly {', '.join(CELL_KEYS)}")
            check_int(f"{path}: cells: latent_dim", cell["latent_dim"], minimum=1)
        grid["envs"] = list(dict.fromkeys(cell["env"] for cell in grid["cells"]))
        grid["seeds"] = [cell["seed"] for cell in grid["cells"]]
    grid.setdefault("latent_dims", [None])
    grid.setdefault("variants", {"preset": {}})
    grid["n_timesteps"] = int(grid["n_timesteps"])
    check_int(f"{path}: n_timesteps", grid["n_timesteps"], minimum=1)
    if isinstance(grid["variants"], list):
        unknown = [name for name in grid["variants"] if name not in VARIANTS]
        if unknown:
            raise UserError(f"{path}: unknown variant(s) {unknown}; allowed: {', '.join(VARIANTS)}, or a mapping "
                            f"name -> hyperparameters")
        grid["variants"] = {name: VARIANTS[name] for name in grid["variants"]}
    for env_id, names in grid.get("env_variants", {}).items():
        if env_id not in grid["envs"]:
            raise UserError(f"{path}: env_variants: {env_id!r} is not one of the grid's envs {grid['envs']}")
        unknown = [name for name in names if name not in grid["variants"] and name not in VARIANTS] \
            if isinstance(names, list) else names
        if unknown:
            raise UserError(f"{path}: env_variants: {env_id}: {unknown!r} must be a list of the grid's variants or of "
                            f"{', '.join(VARIANTS)}")
    for env_id, overrides in grid.get("env_hyperparams", {}).items():
        if env_id not in grid["envs"]:
            raise UserError(f"{path}: env_hyperparams: {env_id!r} is not one of the grid's envs {grid['envs']}")
        if not isinstance(overrides, dict):
            raise UserError(f"{path}: env_hyperparams: {env_id}: {overrides!r} must be a mapping of hyperparameters")
    for seed in grid["seeds"]:
        check_int(f"{path}: seeds", seed, minimum=0)
    return grid


def _cells_of(grid: Dict[str, Any]) -> List[Tuple[str, Optional[int], Tuple[str, Dict[str, Any]], int]]:
    if "cells" in grid:
        return [(cell["env"], cell["latent_dim"], variant, cell["seed"]) for cell in grid["cells"]
                for variant in _variants_of(grid, cell["env"])]
    return [(env_id, latent_dim, variant, seed) for env_id in grid["envs"] for latent_dim in grid["latent_dims"]
            for variant in _variants_of(grid, env_id) for seed in grid["seeds"]]


def trials_of(grid: Dict[str, Any]) -> List[Dict[str, Any]]:
    """One trial per env x goal size x variant x seed (the env's own list of ``env_variants`` where it has one),
    or per cell x variant in the order of ``cells``: its name and the train command's arguments."""
    trials = []
    for env_id, latent_dim, (variant, overrides), seed in _cells_of(grid):
        # the grid's, then the env's, then the variant's: a variant's own setting always holds
        hyperparams = {**grid.get("hyperparams", {}), **grid.get("env_hyperparams", {}).get(env_id, {}), **overrides}
        if latent_dim is not None:
            hyperparams["latent_dim"] = latent_dim
        size = f"_G{latent_dim}" if latent_dim is not None else ""
        name = f"{env_id}{size}_{variant}_s{seed}"
        argv = ["--env", env_id, "-n", str(grid["n_timesteps"]), "--seed", str(seed), "--verbose", "0",
                "--save-replay-buffer"]
        for key, flag in (("eval_freq", "--eval-freq"), ("eval_episodes", "--eval-episodes"),
                          ("save_freq", "--save-freq"), ("eval_target_states", "--eval-target-states"),
                          ("eval_lgr_targets", "--eval-lgr-targets")):
            if key in grid:
                argv += [flag, str(grid[key])]
        if "save_freq" not in grid:
            argv += ["--save-freq", str(grid.get("eval_freq", 25_000))]
        if hyperparams:
            argv += ["-params", *(f"{key}:{json.dumps(value)}" for key, value in hyperparams.items())]
        trials.append({"name": name, "env": env_id, "latent_dim": latent_dim, "variant": variant, "seed": seed,
                       "argv": argv})
    return trials


def _variants_of(grid: Dict[str, Any], env_id: str) -> List[Tuple[str, Dict[str, Any]]]:
    names = grid.get("env_variants", {}).get(env_id)
    if names is None:
        return list(grid["variants"].items())
    return [(name, grid["variants"].get(name, VARIANTS.get(name, {}))) for name in names]


def check_trials(trials: List[Dict[str, Any]]) -> None:
    """Every trial's flags and hyperparameters, checked as ``train`` checks them, before Ray starts."""
    for trial in trials:
        args = train.build_parser().parse_args(trial["argv"] + ["-f", "."])
        try:
            train.check_flags(args)
            train.resolve_config(args)
        except ValueError as error:
            raise UserError(f"trial {trial['name']}: {error}") from None


def trial_folder_of(log_root: pathlib.Path, trial: Dict[str, Any]) -> pathlib.Path:
    """A trial's folder under a grid's log (or publish) root: its ``train.log``, TensorBoard logs and run folder."""
    return log_root / trial["name"]


def run_folder_of(log_root: pathlib.Path, trial: Dict[str, Any]) -> pathlib.Path:
    return trial_folder_of(log_root, trial) / ALGO / f"{trial['env']}_1"


#: a trial's TensorBoard folder (beside its run folder): SB3's logger records (``train/F_batch``,
#: ``train/intrinsic_reward``, q's std, ``eval/*``), which ``--verbose 0`` keeps off the trial's ``train.log``
TENSORBOARD = "tensorboard"

#: a run folder's files that ``--publish`` copies (globs; ``{env}``: the env id)
PUBLISHED_FILES = ("{env}.zip", "evaluations.npz", "*.monitor.csv", "{env}/*.yml", "{env}/*.txt", "{env}/*.pkl")


def finished_steps(run: pathlib.Path, env_id: str) -> int:
    """The env steps of a run's final model ``<Env>.zip`` (0 without one, or a damaged one)."""
    model = run / f"{env_id}.zip"
    try:
        return int(model_data(model)["num_timesteps"]) if model.is_file() else 0
    except UserError:
        return 0


def is_published(publish_root: pathlib.Path, trial: Dict[str, Any], n_timesteps: int) -> bool:
    """Whether ``publish_root`` holds the trial's final model of ``n_timesteps`` env steps (or more)."""
    return finished_steps(run_folder_of(publish_root, trial), trial["env"]) >= n_timesteps


def publish_trial(log_root: pathlib.Path, publish_root: pathlib.Path, trial: Dict[str, Any],
                  n_timesteps: int) -> bool:
    """Copy a finished trial (see ``--publish``) unless it is published already. Each file appears
    complete (copied to a temporary name, then renamed) and the model last, so a published model
    means a complete copy.

    :return: whether the trial is published now."""
    target = run_folder_of(publish_root, trial)
    if is_published(publish_root, trial, n_timesteps):
        return True
    run = run_folder_of(log_root, trial)
    if finished_steps(run, trial["env"]) < n_timesteps:
        return False
    model = run / f"{trial['env']}.zip"
    copies = sorted({(path, target / path.relative_to(run))
                     for pattern in PUBLISHED_FILES for path in run.glob(pattern.format(env=trial["env"]))})
    if (run / "evaluations.npz").is_file():
        copies.insert(0, (run / "evaluations.npz", publish_root / f"evaluations_{trial['name']}.npz"))
    events = trial_folder_of(log_root, trial) / TENSORBOARD
    copies += [(path, trial_folder_of(publish_root, trial) / TENSORBOARD / path.relative_to(events))
               for path in sorted(events.rglob("*")) if path.is_file()]
    for source, copy in sorted(copies, key=lambda pair: pair[0] == model):  # the model last
        with atomic_path(copy) as tmp:
            shutil.copyfile(source, tmp)
    return True


def evaluation_rows(run: pathlib.Path) -> List[Dict[str, float]]:
    """``evaluations.npz`` as one dict per evaluation: timesteps and :data:`METRICS` (missing: NaN)."""
    path = run / "evaluations.npz"
    if not path.is_file():
        return []
    with np.load(path) as data:
        results = np.asarray(data["results"], dtype=float)
        lengths = np.asarray(data["ep_lengths"], dtype=float)
        rows = []
        for i, step in enumerate(data["timesteps"]):
            f, f_sem = intrinsic_objective_of(results[i], lengths[i])
            row = {"timesteps": int(step), "F": f, "F_sem": f_sem}
            for key in METRICS[2:]:
                row[key] = float(data[key][i]) if key in data.files else float("nan")
            rows.append(row)
    return rows


def _die_with_parent() -> None:
    """In the trial's child: receive SIGTERM when the Ray worker that started it dies (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def run_trial(config: Dict[str, Any]) -> None:
    """Tune's function trainable: run (or resume) one trial's train command and report its evaluations."""
    trial, log_root = config["trial"], pathlib.Path(config["log_root"])
    run = run_folder_of(log_root, trial)
    publish_root = pathlib.Path(config["publish_root"]) if config.get("publish_root") else None
    folder = trial_folder_of(log_root, trial)
    if publish_root is not None and is_published(publish_root, trial, config["n_timesteps"]):
        # published since this sweep started (by another driver): its results stand, it does not run again
        rows = evaluation_rows(run_folder_of(publish_root, trial))
        for row in rows or [{"timesteps": 0}]:
            tune.report({**row, "trial": trial["name"]})
        return
    if (run / trial["env"] / "args.yml").is_file():
        argv = ["--resume", str(run), "--verbose", "0"]
    else:
        argv = [*trial["argv"], "-f", str(folder), "-tb", str(folder / TENSORBOARD)]
    log = folder / "train.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(config["cpus_per_trial"]), "PYTHONWARNINGS": "ignore"}
    reported = 0
    with open(log, "a") as output:
        output.write(f"\n$ python -m sb3_vgcrl.train {' '.join(argv)}\n")
        output.flush()
        process = subprocess.Popen([sys.executable, "-m", "sb3_vgcrl.train", *argv], stdout=output, stderr=output,
                                   env=env, preexec_fn=_die_with_parent,
                                   start_new_session=True)  # out of the worker's process group: Ray's kill of it
                                                            # must not cut the run's final save short
        try:
            while True:
                finished = process.poll() is not None
                rows = evaluation_rows(run)
                for row in rows[reported:]:
                    tune.report({**row, "trial": trial["name"]})
                reported = len(rows)
                if finished:
                    break
                time.sleep(config["poll_s"])
        finally:
            if process.poll() is None:
                process.terminate()  # Tune stopped this trial: the run saves and can be resumed
                process.wait()
    if process.returncode != 0:
        raise RuntimeError(f"trial {trial['name']}: train exited {process.returncode}; see {log}")
    if publish_root is not None:
        publish_trial(log_root, publish_root, trial, config["n_timesteps"])
    if reported == 0:
        tune.report({"timesteps": 0, "trial": trial["name"]})


def add_ray_flags(parser: argparse.ArgumentParser) -> None:
    """Where trials run and how many at once (``sweep`` and ``tune``)."""
    parser.add_argument("--address", default=None, help="an existing Ray cluster (auto, or host:port); default: local Ray")
    parser.add_argument("--cpus-per-trial", type=int, default=1, help="CPUs per trial (torch threads too)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all cores)")
    parser.add_argument("--max-concurrent", type=int, default=None, help="trials at once (default: as CPUs allow)")
    parser.add_argument("--poll", type=float, default=5.0, help="seconds between reads of a trial's evaluations")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.sweep", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("grid", help="grid YAML (see above), or a shipped grid's name (table5, halfcheetah_small, seeds_200k, ...)")
    parser.add_argument("-f", "--log-folder", default="logs", help="the grid's runs go to <log folder>/<grid name>")
    add_ray_flags(parser)
    parser.add_argument("--publish", type=pathlib.Path, default=None, metavar="DIR",
                        help="copy each finished trial's slim run folder and evaluations to DIR; trials published "
                             "there are not run again (see above)")
    parser.add_argument("--list", action="store_true", help="print the trials and exit")
    return parser


def check_ray_flags(args: argparse.Namespace) -> None:
    """The numbers of :func:`add_ray_flags` (sweep and tune), before Ray starts.

    :raises ValueError: naming the flag, the value and what is allowed."""
    check_int_flags(args, {"cpus_per_trial": 1, "num_cpus": 1, "max_concurrent": 1})
    check_number("--poll", args.poll, minimum=0.0, strict_minimum=True)


def sweep(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    check_ray_flags(args)
    grid = load_grid(shipped_file(args.grid, "grids"))
    trials = trials_of(grid)
    log_root = (pathlib.Path(args.log_folder) / grid["name"]).resolve()
    if args.list:
        for trial in trials:
            print(f"{trial['name']:48} {shlex.join(['python', '-m', 'sb3_vgcrl.train', *trial['argv']])}")
        print(f"{len(trials)} trials; logs in {log_root}")
        return 0
    if _RAY_MISSING is not None:
        raise UserError(f"sweep: needs Ray Tune ({_RAY_MISSING}); install it with pip install -e \".[sweep]\"")
    check_working_directory()
    check_trials(trials)
    log_root.mkdir(parents=True, exist_ok=True)
    with atomic_open(log_root / "grid.yml", "w") as file:
        yaml.safe_dump({**grid, "trials": [t["name"] for t in trials]}, file, sort_keys=False)

    publish_root = args.publish.resolve() if args.publish is not None else None
    published = {t["name"] for t in trials
                 if publish_root is not None and publish_trial(log_root, publish_root, t, grid["n_timesteps"])}
    to_run = [t for t in trials if t["name"] not in published]
    n_errors = 0
    if published:
        print(f"Grid {grid['name']}: {len(published)} trial(s) published in {publish_root} already, not run again")
    if to_run:
        ray.init(address=args.address, num_cpus=args.num_cpus if args.address is None else None,
                 include_dashboard=False, log_to_driver=False, configure_logging=False)
        print(f"Grid {grid['name']}: {len(to_run)} trials on Ray ({ray.cluster_resources().get('CPU', 0):.0f} CPUs, "
              f"{args.cpus_per_trial} per trial); runs in {log_root}", flush=True)
        tuner = tune.Tuner(
            tune.with_resources(run_trial, {"cpu": args.cpus_per_trial}),
            param_space={"trial": tune.grid_search(to_run), "log_root": str(log_root), "poll_s": args.poll,
                         "cpus_per_trial": args.cpus_per_trial, "n_timesteps": grid["n_timesteps"],
                         "publish_root": str(publish_root) if publish_root is not None else None},
            tune_config=tune.TuneConfig(max_concurrent_trials=args.max_concurrent,
                                        trial_name_creator=lambda t: t.config["trial"]["name"],
                                        trial_dirname_creator=lambda t: t.config["trial"]["name"]),
            run_config=tune.RunConfig(name=grid["name"], storage_path=str(log_root / "_tune"), verbose=1,
                                      failure_config=tune.FailureConfig(max_failures=0)),
        )
        n_errors = tuner.fit().num_errors
    summary, n_finished = [], 0
    for trial in trials:
        published_now = publish_root is not None and is_published(publish_root, trial, grid["n_timesteps"])
        run = run_folder_of(publish_root if published_now else log_root, trial)  # type: ignore[arg-type]
        rows = evaluation_rows(run)
        steps = finished_steps(run, trial["env"])
        n_finished += steps >= grid["n_timesteps"]
        summary.append({"trial": trial["name"], "num_timesteps": steps, **(rows[-1] if rows else {"timesteps": 0})})
    with atomic_open(log_root / "summary.json", "w") as file:
        json.dump(summary, file, indent=1)
    where = publish_root if publish_root is not None else log_root
    print(f"Grid {grid['name']}: {n_finished}/{len(trials)} trials finished ({n_errors} failed); summary "
          f"in {log_root / 'summary.json'}; table: python -m sb3_vgcrl.table {where}")
    if n_finished < len(trials):
        print(f"Continue the others with the same command: python -m sb3_vgcrl.sweep {' '.join(argv or sys.argv[1:])}")
    return 0 if n_finished == len(trials) and n_errors == 0 else 1


def check_working_directory(cwd: Optional[pathlib.Path] = None) -> None:
    """Ray puts the driver's working directory first on its workers' ``sys.path``: a sweep started in another
    checkout than the ``sb3_vgcrl`` it imports (``PYTHONPATH`` set to a worktree, say) would run that checkout's
    code in every trial a worker starts.

    :raises UserError: the working directory holds an ``sb3_vgcrl`` package that is not the imported one.
    """
    here = (cwd or pathlib.Path.cwd()) / "sb3_vgcrl"
    imported = pathlib.Path(__file__).resolve().parents[1]
    if (here / "__init__.py").is_file() and here.resolve() != imported:
        raise UserError(f"sweep: the working directory holds another sb3_vgcrl ({here}) than the one imported "
                        f"({imported}), and Ray's workers would import it first; run the sweep from {imported.parent}")


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(sweep, argv)


if __name__ == "__main__":
    sys.exit(main())
