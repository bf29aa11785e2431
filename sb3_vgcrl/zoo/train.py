"""Train VGCRL-SAC from an rl-zoo-style hyperparameter file.

    python -m sb3_vgcrl.train --env WindyPointMass2D-v0
    python -m sb3_vgcrl.train --env Ant-v4 -n 200000 --eval-freq 20000 -params spectral_norm:0.95
    python -m sb3_vgcrl.train --resume logs/vgcrl_sac/Ant-v4_3      (after a crash, a kill or a signal)
"""

import argparse
import functools
import os
import pathlib
import shutil
import signal
import sys
import threading
import time
import uuid
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3.common.vec_env import VecNormalize

from sb3_vgcrl.atomic import atomic_open, atomic_path, remove_stale_temp_files
from sb3_vgcrl.callbacks import IntrinsicEvalCallback, SafeCheckpointCallback
from sb3_vgcrl.checks import MAX_SEED, UserError, busy_machine_warning, check_device, check_int, check_writable_folder
from sb3_vgcrl.stopping import STOP_SIGNALS, StopOnSignal, lock_run_folder, release_run_folder, stop_signals_held
from sb3_vgcrl.target_states import target_states_for
from sb3_vgcrl.vgcrl_sac import VGCRLSAC, NonFiniteError
from sb3_vgcrl.zoo.cli import Interrupted, exit_on_user_error, raise_interrupted
from sb3_vgcrl.zoo.hyperparams import (
    KEYS,
    RunConfig,
    changeable_on_load,
    check_values,
    for_eval_env,
    load_classes,
    model_arguments,
    parse_key_values,
    resolve,
    resolve_saved,
)
from sb3_vgcrl.zoo.run_metrics import training_metrics
from sb3_vgcrl.zoo.runs import (
    ALGO,
    CHECKPOINT_PREFIX,
    EVAL_SEED_OFFSET,
    RunNotFound,
    load_run_config,
    make_vec_envs,
    model_data,
    newest_checkpoint,
    normalized,
    probe_env,
    run_folder,
    saved_with,
)
from sb3_vgcrl.zoo.tracking import TrackingCallback, add_tracking_flags, check_tracking, finish_tracking

# Decision: this is our own command, not rl_zoo3's ExperimentManager. rl_zoo3 would judge
# evaluations and the best model by the env's reward, treat our keys as unknown and pull in
# optuna and more; the flags and the layout are kept so that its users feel at home.
# User errors (unknown env or key, wrong type, bad value) exit with code 2 and one line, before
# any folder is made.

#: the rest of ``--help`` below the module docstring
USAGE = """Flags follow rl_zoo3's ``train.py``; runs are laid out as rl_zoo3 lays them::

    logs/vgcrl_sac/<Env>_<N>/<Env>.zip            final model (also written on SIGINT, SIGTERM or a crash)
                            best_model.zip        best by the intrinsic objective (--eval-freq)
                            evaluations.npz       timesteps, results (intrinsic returns), ep_lengths, F
                            0.monitor.csv ...     one per env: r = intrinsic return, env_return beside it
                            rl_model_<T>_steps.zip  checkpoints (--save-freq), with their
                            rl_model_replay_buffer_<T>_steps.pkl  (--save-replay-buffer; the newest
                                                  --keep-replay-buffers of them) and VecNormalize
                            replay_buffer.pkl     with --save-replay-buffer
                            learning_curve.png    intrinsic return (and eval F) against env steps
                            <Env>/config.yml, args.yml, command.txt, vecnormalize.pkl

Stopping: SIGINT (Ctrl-C) or SIGTERM (schedulers, ``timeout``, Ray) finishes the current step,
writes the model (and the buffer, if asked) atomically, prints where, and exits 130 or 143; a
second signal does not interrupt that save. Every file is written to a temporary name and
renamed, so SIGKILL leaves the last checkpoint intact; ``--resume`` removes the temporary files
a killed process left. A non-finite reward, q loss or SAC loss stops training with exit 1, one
line naming it, the run's other files untouched, and the failing state in ``<Env>_nonfinite.zip``.

Continuing: ``-i MODEL.zip`` starts a new run from a model or checkpoint, with the replay buffer
saved together with it (none: it collects ``learning_starts`` fresh transitions first) and the
hyperparameters of its run; ``--resume RUN_FOLDER`` continues a run in its own folder, from its
newest intact model, with the command it was started with, up to its original budget.
"""

#: flags that may be given beside --resume (the rest comes from the run's args.yml)
RESUME_FLAGS = ("resume", "device", "num_threads", "verbose", "progress")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.train", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default=None, help="environment id (needs an entry in the hyperparameter file)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1, help="overwrite the number of timesteps")
    parser.add_argument("--seed", type=int, default=-1, help="random seed (-1: drawn at random)")
    parser.add_argument("-f", "--log-folder", default="logs", help="log folder")
    parser.add_argument("-tb", "--tensorboard-log", default="", help="tensorboard log dir")
    parser.add_argument("--eval-freq", type=int, default=25000, help="evaluate every n env steps (-1: never)")
    parser.add_argument("--eval-episodes", type=int, default=10,
                        help="episodes per evaluation (10: rl_zoo3 has 5; the standard error of F is logged as eval/F_sem)")
    parser.add_argument("--n-eval-envs", type=int, default=1, help="envs for evaluation")
    parser.add_argument("--eval-target-states", default="auto",
                        help="also log LGR(z), LGR_v(s) and coverage at each evaluation, on this target-state "
                             "set (a name such as Ant-v4, or a .npz path); auto: the set shipped for --env if "
                             "there is one; none: off")
    parser.add_argument("--eval-lgr-targets", type=int, default=16, help="targets per LGR evaluation (a subset)")
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every n env steps (-1: never)")
    parser.add_argument("--save-replay-buffer", action="store_true", help="save the replay buffer too")
    parser.add_argument("--keep-replay-buffers", type=int, default=1,
                        help="checkpoint buffers to keep, newest first (0: all); each is the buffer's filled part")
    parser.add_argument("-params", "--hyperparams", nargs="+", metavar="KEY:VALUE", help="overwrite hyperparameters")
    parser.add_argument("--env-kwargs", nargs="+", metavar="KEY:VALUE", help="extra keyword arguments for gym.make")
    parser.add_argument("--eval-env-kwargs", nargs="+", metavar="KEY:VALUE",
                        help="keyword arguments for the eval env's gym.make, over --env-kwargs (rl_zoo3's flag)")
    parser.add_argument("--truncate-last-trajectory", type=_bool_flag, default=True, metavar="true|false",
                        help="-i with a replay buffer: cut its unfinished last episode when it is loaded (rl_zoo3's flag)")
    parser.add_argument("-i", "--trained-agent", default="", help="continue training from this .zip (a new run)")
    parser.add_argument("--resume", default=None, metavar="RUN_FOLDER",
                        help="continue this run in its folder from its newest intact model, with its own command")
    parser.add_argument("--device", default="auto", help="PyTorch device: auto, cpu, cuda, cuda:1, mps, ...")
    parser.add_argument("--num-threads", type=int, default=1,
                        help="PyTorch CPU threads (-1: torch's default, one per core), rl_zoo3's flag; default 1 (decision): "
                             "SAC's small networks gain little from more, and two runs with torch's default on 2 cores "
                             "took 4.4x as long as one (docs/install.md, Threads)")
    parser.add_argument("--vec-env", default="dummy", choices=["dummy", "subproc"], help="VecEnv type")
    parser.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm, rich)")
    parser.add_argument("-conf", "--conf-file", default=None, help="hyperparameter YAML in the same format")
    parser.add_argument("--gym-packages", nargs="+", default=[], help="modules to import to register more envs")
    parser.add_argument("--log-interval", type=int, default=-1, help="episodes between logs (-1: SB3's default)")
    parser.add_argument("--algo", default=ALGO, help=f"rl_zoo3's flag: {ALGO} (the only algorithm here)")
    parser.add_argument("-uuid", "--uuid", action="store_true",
                        help="append a UUID to the run folder (<Env>_<N>_<uuid>), as rl_zoo3 does, so that "
                             "parallel runs sharing a log folder never collide")
    parser.add_argument("--verbose", type=int, default=1, help="0 quiet, 1 info")
    add_tracking_flags(parser)
    return parser


def _bool_flag(text: str) -> bool:
    if text.lower() in ("true", "1", "yes"):
        return True
    if text.lower() in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def check_flags(args: argparse.Namespace) -> None:
    """Counts, the device and the log folder, before anything is read or made."""
    if args.env is None:
        raise UserError("--env: required (or --resume RUN_FOLDER)")
    if args.n_timesteps != -1:
        check_int("-n", args.n_timesteps, minimum=1, message="must be an integer >= 1 (or -1: the file's budget)")
    for flag, value in (("--eval-freq", args.eval_freq), ("--save-freq", args.save_freq)):
        if value != -1:
            check_int(flag, value, minimum=1, message="must be an integer >= 1 (or -1: off)")
    if args.log_interval != -1:
        check_int("--log-interval", args.log_interval, minimum=1, message="must be an integer >= 1 (or -1: SB3's default)")
    if args.algo != ALGO:
        raise UserError(f"--algo: this package trains {ALGO} only, got {args.algo!r}; other algorithms are rl_zoo3's")
    for flag, value in (("--eval-episodes", args.eval_episodes), ("--n-eval-envs", args.n_eval_envs),
                        ("--eval-lgr-targets", args.eval_lgr_targets)):
        check_int(flag, value, minimum=1)
    check_int("--keep-replay-buffers", args.keep_replay_buffers, minimum=0)
    if args.seed != -1:
        check_int("--seed", args.seed, minimum=0, maximum=MAX_SEED,
                  message=f"must be an integer in 0..{MAX_SEED} (or -1: drawn at random)")
    if args.num_threads != -1:
        check_int("--num-threads", args.num_threads, minimum=1, message="must be an integer >= 1 (or -1: torch's default)")
    check_device(args.device)
    check_writable_folder("-f", pathlib.Path(args.log_folder))
    check_tracking(args)


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """Everything checked before an env is built: env id, entry, keys, types, values (:func:`resolve`)."""
    return resolve(args.env, args.conf_file, parse_key_values(args.hyperparams, "-params"),
                   parse_key_values(args.env_kwargs, "--env-kwargs"), args.n_timesteps if args.n_timesteps > 0 else None,
                   gym_packages=args.gym_packages)


def continued_config(args: argparse.Namespace, trained_agent: pathlib.Path) -> RunConfig:
    """With ``-i``: the hyperparameters of the model's own run (its config.yml, else the file's entry), with
    ``-params`` over them as rl-zoo3 applies them to a loaded model (what it cannot change is refused, named:
    :func:`~sb3_vgcrl.zoo.hyperparams.changeable_on_load`), ``-n`` as the budget to add and ``--env-kwargs``."""
    overrides = changeable_on_load(parse_key_values(args.hyperparams, "-params"))
    try:
        model_data(trained_agent)  # a damaged or foreign zip: one line, before any folder
    except UserError as error:
        raise UserError(f"-i: {error}") from None
    source_config = trained_agent.parent / args.env / "config.yml"
    if not source_config.is_file():
        return resolve_config(args)
    config = resolve_saved(source_config, parse_key_values(args.env_kwargs, "--env-kwargs"),
                           args.n_timesteps if args.n_timesteps > 0 else None, overrides)
    check_values(config)
    return config


def next_run_folder(log_folder: str, env_id: str, with_uuid: bool = False) -> pathlib.Path:
    """``<log_folder>/vgcrl_sac/<Env>_<N>`` with N one past the latest (rl_zoo3's numbering), and
    ``_<uuid4>`` after it with ``with_uuid`` (such folders, as in rl_zoo3, are not counted)."""
    try:
        latest = int(run_folder(log_folder, env_id).name[len(env_id) + 1:])
    except RunNotFound:
        latest = 0
    suffix = f"_{uuid.uuid4()}" if with_uuid else ""
    return pathlib.Path(log_folder) / ALGO / f"{env_id}_{latest + 1}{suffix}"


def resumed_args(args: argparse.Namespace, argv: List[str]) -> argparse.Namespace:
    """The recorded flags of the run in ``args.resume`` (its ``<Env>/args.yml``), with the few that
    may change (``RESUME_FLAGS``) taken from this command line."""
    folder = pathlib.Path(args.resume)
    recorded_files = sorted(folder.glob("*/args.yml")) if folder.is_dir() else []
    if len(recorded_files) != 1:
        raise UserError(f"--resume: {folder} is not a run folder written by sb3_vgcrl.train (no <Env>/args.yml)")
    defaults = vars(build_parser().parse_args([]))
    given = [key for key, value in vars(args).items() if key not in RESUME_FLAGS and value != defaults[key]]
    if given:
        flags = ", ".join(_flag(key) for key in given)
        *others, last = [_flag(key) for key in RESUME_FLAGS if key != "resume"]
        raise UserError(f"--resume: runs the command the run was started with; drop {flags} "
                        f"(only {', '.join(others)} and {last} may change)")
    recorded = yaml.safe_load(recorded_files[0].read_text())
    resumed = argparse.Namespace(**{**defaults, **recorded})
    for key in RESUME_FLAGS:
        flag = _flag(key)
        if key == "resume" or any(word == flag or word.startswith(flag + "=") for word in argv):
            setattr(resumed, key, getattr(args, key))
    resumed.resume = str(folder)
    return resumed


def _flag(key: str) -> str:
    """The command-line flag of an ``args`` key: ``num_threads`` -> ``--num-threads``."""
    return "--" + key.replace("_", "-")


def atomic_text(path: pathlib.Path, text: str) -> None:
    with atomic_open(path, "w") as file:
        file.write(text)


def build_env_and_model(args: argparse.Namespace, config: RunConfig, run: pathlib.Path, seed: int,
                        trained_agent: Optional[pathlib.Path], append_monitor: bool = False):
    """The training VecEnv and a new (or, with ``trained_agent``, a loaded) model. Bad values raise UserError."""
    try:
        # a resumed run's monitor rows end where its checkpoint was saved (a crash may have left more)
        saved = trained_agent.stat().st_mtime if append_monitor and trained_agent is not None else None
        env = make_vec_envs(args.env, config, config.n_envs, seed, str(run), args.vec_env, append_monitor, saved)
    except (ValueError, TypeError) as error:
        raise UserError(str(error)) from None
    tensorboard_log = str(pathlib.Path(args.tensorboard_log) / args.env) if args.tensorboard_log else None
    if trained_agent is not None:
        return load_to_continue(args, config, env, trained_agent, tensorboard_log)
    if not isinstance(env.action_space, gym.spaces.Box):
        raise UserError(f"--env: {args.env} has a {type(env.action_space).__name__} action space; SAC needs a "
                        f"continuous (Box) one")
    if config.normalize:
        env = normalized(env, training=True, options=config.normalize)
    model_kwargs = config.model_arguments()
    policy = model_kwargs.pop("policy", "MultiInputPolicy")
    try:
        model = VGCRLSAC(policy, env, seed=seed, device=args.device, tensorboard_log=tensorboard_log,
                         verbose=args.verbose, **model_kwargs)
    except (ValueError, TypeError) as error:  # TypeError: a keyword the policy or SAC does not take
        raise UserError(f"hyperparameters: {error}") from None
    return env, model


def load_to_continue(args: argparse.Namespace, config: RunConfig, env: Any, trained_agent: pathlib.Path,
                     tensorboard_log: Optional[str]):
    """A saved model with the replay buffer and VecNormalize statistics saved together with it."""
    buffer_path, vecnormalize_path = saved_with(trained_agent, args.env)
    if config.normalize:
        if vecnormalize_path.is_file():
            env = VecNormalize.load(str(vecnormalize_path), env)
            env.training = True
        else:
            env = normalized(env, training=True, options=config.normalize)
    # -params over the saved values, as rl-zoo3 passes them to load (continued_config refused what cannot change)
    # (a resumed run's checkpoint holds them already)
    applied = {} if args.resume else model_arguments({key: value for key, value in changeable_on_load(
        parse_key_values(args.hyperparams, "-params")).items() if KEYS[key][1] == "model"})
    try:
        model = VGCRLSAC.load(trained_agent, env=env, device=args.device, tensorboard_log=tensorboard_log,
                              verbose=args.verbose, **applied)
    except ValueError as error:  # SB3: the env's spaces differ from the model's
        raise UserError(f"-i: {trained_agent} does not fit --env {args.env}: {error}") from None
    if buffer_path.is_file():
        model.load_replay_buffer(buffer_path, truncate_last_traj=getattr(args, "truncate_last_trajectory", True))
        assert model.replay_buffer is not None
        saved_at = model.replay_buffer.saved_at_timestep
        if saved_at is not None and saved_at != model.num_timesteps:
            model.empty_replay_buffer()  # training collects fresh transitions first
            print(f"Not using {buffer_path}: saved at step {saved_at}, the model at step {model.num_timesteps}",
                  file=sys.stderr)
        elif args.verbose:
            print(f"Loaded the replay buffer from {buffer_path}")
    return env, model


def build_callbacks(args: argparse.Namespace, config: RunConfig, run: pathlib.Path, seed: int, env: Any,
                    target_states: Any, n_envs: int) -> List[Any]:
    """The run's checkpoint and evaluation callbacks, as the flags ask."""
    callbacks: List[Any] = []
    if args.save_freq > 0:
        callbacks.append(SafeCheckpointCallback(save_freq=max(args.save_freq // n_envs, 1), save_path=str(run),
                                                name_prefix=CHECKPOINT_PREFIX, save_replay_buffer=args.save_replay_buffer,
                                                save_vecnormalize=True, verbose=args.verbose,
                                                keep_replay_buffers=args.keep_replay_buffers))
    if args.eval_freq > 0:
        config = for_eval_env(config, getattr(args, "eval_env_kwargs", None))
        eval_env = make_vec_envs(args.env, config, args.n_eval_envs, seed + EVAL_SEED_OFFSET, None, "dummy")
        # coverage where the episodes have positions, LGR where there are target states ({} where neither)
        extra_metrics = functools.partial(training_metrics, env_id=args.env, config=config, target_states=target_states,
                                          n_targets=args.eval_lgr_targets, seed=seed,
                                          normalize_obs=env.normalize_obs if isinstance(env, VecNormalize) else None)
        if isinstance(env, VecNormalize):
            eval_env = normalized(eval_env, training=False, options=config.normalize)
        callbacks.append(IntrinsicEvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                               eval_freq=max(args.eval_freq // n_envs, 1), log_path=str(run),
                                               best_model_save_path=str(run), deterministic=True,
                                               verbose=args.verbose, extra_metrics=extra_metrics,
                                               eval_seed=seed + EVAL_SEED_OFFSET, final_evaluation=True))
    callbacks += [callback_class(**kwargs) for callback_class, kwargs in load_classes("callback", config.callback)]
    if getattr(args, "track", False):
        callbacks.append(TrackingCallback(run, args.env, args, config.hyperparams()))
    return callbacks


def write_run_files(run: pathlib.Path, args: argparse.Namespace, config: RunConfig, argv: List[str]) -> None:
    config_dir = run / args.env
    config_dir.mkdir(parents=True, exist_ok=True)
    atomic_text(config_dir / "config.yml", yaml.safe_dump(config.hyperparams(), sort_keys=False))
    atomic_text(config_dir / "args.yml", yaml.safe_dump(dict(sorted(vars(args).items())), sort_keys=False))
    if not args.resume:
        atomic_text(config_dir / "command.txt", " ".join(["python -m sb3_vgcrl.train", *argv]) + "\n")


def make_run_folder(run: pathlib.Path, args: argparse.Namespace, config: RunConfig, argv: List[str]) -> None:
    """The run folder with its config.yml, args.yml and command.txt, made under a temporary name and
    renamed: it never exists without them, so a run killed from then on can be resumed."""
    if run.parent.is_dir():
        remove_stale_temp_files(run.parent)  # staging folders of killed processes
    staging = run.with_name(f".{run.name}.tmp-{os.getpid()}")
    try:
        write_run_files(staging, args, config, argv)
        os.rename(staging, run)
    except OSError as error:
        raise UserError(f"-f: cannot make the run folder {run}: {error.strerror}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def save_run(model: VGCRLSAC, env: Any, run: pathlib.Path, args: argparse.Namespace) -> pathlib.Path:
    """The run's final files, each atomically, the model last (its zip marks them complete)."""
    if isinstance(env, VecNormalize):
        with atomic_path(run / args.env / "vecnormalize.pkl") as tmp:
            env.save(str(tmp))
    if args.save_replay_buffer:
        model.save_replay_buffer(run / "replay_buffer.pkl")
    model.save(run / f"{args.env}.zip")
    return run / f"{args.env}.zip"


def prepare(args: argparse.Namespace, argv: List[str]) -> Tuple[argparse.Namespace, RunConfig, pathlib.Path,
                                                                 Optional[pathlib.Path], bool]:
    """Check everything, then find or make the run folder.

    :return: the flags, the config, the run folder, the model to continue (or None) and whether
        the run folder is an existing one (``--resume``).
    """
    if args.resume:
        args = resumed_args(args, argv)
        run = pathlib.Path(args.resume)
        check_flags(args)
        config = load_run_config(run, args.env)
        trained_agent = newest_checkpoint(run, args.env)
        if trained_agent is None and args.trained_agent:
            trained_agent = pathlib.Path(args.trained_agent)  # killed before its first save: from -i's model again
        return args, config, run, trained_agent, True
    check_flags(args)
    trained_agent = pathlib.Path(args.trained_agent) if args.trained_agent else None
    if trained_agent is not None:
        if trained_agent.suffix != ".zip" or not trained_agent.is_file():
            raise UserError(f"-i: {args.trained_agent!r} is not an existing .zip file")
        config = continued_config(args, trained_agent)
    else:
        config = resolve_config(args)
    probe_env(args.env, config)
    load_classes("callback", config.callback)  # a name that does not import fails here, before any folder
    if args.seed < 0:
        args.seed = int(np.random.randint(2**31 - 1))  # recorded in args.yml: a resumed run reuses it
    return args, config, next_run_folder(args.log_folder, args.env, args.uuid), trained_agent, False


def train(args: argparse.Namespace, argv: Optional[List[str]] = None) -> int:
    """Run the train command. Signal handlers are installed in the main thread only (in another,
    as under a Ray Tune function trainable, the caller owns the signals) and restored at the end,
    unless a stop signal came: everything is saved by then, and later ones are ignored so that
    the exit code stays 128 + the first one's number."""
    argv = sys.argv[1:] if argv is None else argv
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
    stop = StopOnSignal()
    try:
        if in_main_thread:
            for signum in STOP_SIGNALS:  # until learn() starts there is nothing to save: stop at once
                signal.signal(signum, raise_interrupted)
        return _train(args, argv, stop if in_main_thread else None)
    finally:
        if in_main_thread:
            for signum, handler in previous.items():
                signal.signal(signum, handler if stop.signum is None else signal.SIG_IGN)


def _train(args: argparse.Namespace, argv: List[str], stop: Optional["StopOnSignal"]) -> int:
    args, config, run, trained_agent, resuming = prepare(args, argv)
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    busy = busy_machine_warning(th.get_num_threads())
    if busy and args.verbose:
        print(busy, file=sys.stderr)
    target_states, states_name = None, args.eval_target_states
    if states_name != "none" and args.eval_freq > 0:
        try:
            target_states = target_states_for(args.env, None if states_name == "auto" else states_name)
        except ValueError as error:
            raise UserError(f"--eval-target-states: {error}") from None

    if resuming:
        lock_run_folder(run)
        for folder in (run, run / args.env):
            for path in remove_stale_temp_files(folder):
                print(f"Removed {path.name}, left by a process that was killed", file=sys.stderr)
        args.target_timesteps = getattr(args, "target_timesteps", config.n_timesteps)
    else:
        start = int(model_data(trained_agent)["num_timesteps"]) if trained_agent is not None else 0
        assert config.n_timesteps is not None, "resolve_config and continued_config set it"
        args.target_timesteps = start + config.n_timesteps
    made = False
    try:
        if not resuming:
            with stop_signals_held():  # the folder and the word that it is ours appear together
                make_run_folder(run, args, config, argv)
                made = True
            lock_run_folder(run)
        env, model = build_env_and_model(args, config, run, args.seed, trained_agent,
                                         append_monitor=resuming and trained_agent is not None)
        callbacks = build_callbacks(args, config, run, args.seed, env, target_states, config.n_envs)
        if resuming:
            for callback in callbacks:
                callback.n_calls = model.num_timesteps // config.n_envs  # evaluations and checkpoints keep their steps
                if isinstance(callback, IntrinsicEvalCallback):
                    callback.restore(until_step=model.num_timesteps)
        n_steps = args.target_timesteps - model.num_timesteps
        if stop is not None:  # from here a signal stops learn() at its first step, which saves the model
            for signum in STOP_SIGNALS:
                signal.signal(signum, stop.handle)
    except BaseException as error:
        if made:
            shutil.rmtree(run, ignore_errors=True)  # nothing was trained: leave no half-made run behind
            if isinstance(error, (Interrupted, KeyboardInterrupt)):
                print(f"Stopped before training started; removed {run}", file=sys.stderr)
        raise
    if n_steps <= 0:
        print(f"{run}: already trained for {model.num_timesteps} of {args.target_timesteps} steps; nothing to do")
        return 0
    return learn_and_save(model, env, run, args, callbacks, n_steps, resuming or trained_agent is not None, stop)


def learn_and_save(model: VGCRLSAC, env: Any, run: pathlib.Path, args: argparse.Namespace, callbacks: List[Any],
                   n_steps: int, continuing: bool, stop: Optional["StopOnSignal"] = None) -> int:
    """Train, then save, whatever stopped the training.

    :return: the exit code: 0 done, 1 non-finite,
        128 + the signal's number when a signal stopped it.

    :param stop: installed as the handler of the stop signals (None: the caller owns the signals).
    """
    if stop is None:
        stop = StopOnSignal()
    else:
        for signum in STOP_SIGNALS:
            signal.signal(signum, stop.handle)
    learn_kwargs: Dict[str, Any] = dict(callback=[*callbacks, stop], progress_bar=args.progress,
                                        reset_num_timesteps=not continuing, tb_log_name="VGCRLSAC")
    if args.log_interval > 0:
        learn_kwargs["log_interval"] = args.log_interval
    if args.verbose:
        at = f" at step {model.num_timesteps}" if continuing else ""
        threads = th.get_num_threads()
        print(f"{'Resuming' if args.resume else 'Training'} VGCRL-SAC on {args.env}{at} for {n_steps} steps, "
              f"seed {args.seed}, {threads} torch thread{'s' if threads > 1 else ''}; logs in {run}")
    start = time.time()
    try:
        model.learn(n_steps, **learn_kwargs)
    except NonFiniteError as error:
        failed = run / f"{args.env}_nonfinite.zip"
        model.save(failed)
        print(f"error: training stopped at step {model.num_timesteps}: {error}. The run's checkpoints and best "
              f"model are untouched; the failing state is in {failed}", file=sys.stderr)
        finish_tracking(callbacks)
        return 1
    except BaseException:
        save_run(model, env, run, args)  # a crash still leaves a loadable model
        finish_tracking(callbacks)
        raise
    model_path = save_run(model, env, run, args)
    from sb3_vgcrl.zoo.plots import plot_learning_curve  # on use: matplotlib takes a second of every start

    plot = plot_learning_curve([run], run / "learning_curve.png", title=args.env)
    finish_tracking(callbacks)
    release_run_folder(run)  # the run is written whole: its lock file goes
    if args.verbose:
        stopped = f"Stopped by {signal.Signals(stop.signum).name}" if stop.signum else "Done"
        print(f"{stopped} at step {model.num_timesteps} after {time.time() - start:.0f} s")
        print(f"  model:          {model_path}")
        if args.save_replay_buffer:
            print(f"  replay buffer:  {run / 'replay_buffer.pkl'}")
        if (run / "best_model.zip").is_file():
            print(f"  best model:     {run / 'best_model.zip'} (by the intrinsic objective)")
        elif args.eval_freq > 0:
            print("  best model:     none (the run stopped before its first evaluation)")
        written = [name for name, there in (("monitor files", any(run.glob("*.monitor.csv"))),
                                            ("evaluations.npz", (run / "evaluations.npz").is_file())) if there]
        print(f"  logs:           {run} ({', '.join([*written, f'{args.env}/config.yml'])})")
        if plot is not None:
            print(f"  learning curve: {plot}")
        if stop.signum:
            print(f"  continue with:  python -m sb3_vgcrl.train --resume {run}")
    elif stop.signum:
        print(f"{signal.Signals(stop.signum).name}: stopped at step {model.num_timesteps}; model saved to {model_path}",
              file=sys.stderr)
    return 128 + int(stop.signum) if stop.signum else 0


def main(argv: Optional[List[str]] = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    return exit_on_user_error(lambda a: train(build_parser().parse_args(a), a), argv)


if __name__ == "__main__":
    sys.exit(main())
