"""Train VGCRL-SAC from an rl-zoo-style hyperparameter file.

    python -m sb3_vgcrl.train --env WindyPointMass2D-v0
    python -m sb3_vgcrl.train --env Ant-v4 -n 200000 --eval-freq 20000 -params spectral_norm:0.95

Flags follow rl_zoo3's ``train.py``; runs are laid out as rl_zoo3 lays them::

    logs/vgcrl_sac/<Env>_<N>/<Env>.zip            final model (also written on Ctrl-C or a crash)
                            best_model.zip        best by the intrinsic objective (--eval-freq)
                            evaluations.npz       timesteps, results (intrinsic returns), ep_lengths, F
                            0.monitor.csv ...     one per env: r = intrinsic return, env_return beside it
                            rl_model_<T>_steps.zip  checkpoints (--save-freq)
                            replay_buffer.pkl     with --save-replay-buffer
                            learning_curve.png    intrinsic return (and eval F) against env steps
                            <Env>/config.yml, args.yml, command.txt, vecnormalize.pkl

Decision: this is our own command, not rl_zoo3's ExperimentManager. rl_zoo3 would judge
evaluations and the best model by the env's reward, treat our keys as unknown and pull in
optuna and more; the flags and the layout are kept so that its users feel at home.
User errors (unknown env or key, wrong type, bad value) exit with code 2 and one line.
"""

import argparse
import functools
import importlib
import pathlib
import shutil
import sys
import time
import uuid
from typing import Any, Dict, List, Optional

import gymnasium as gym
import numpy as np
import yaml
from stable_baselines3.common.callbacks import CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

import sb3_vgcrl  # noqa: F401  (registers our envs)
from sb3_vgcrl.atomic import atomic_open, atomic_path
from sb3_vgcrl.callbacks import IntrinsicEvalCallback
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.cli import exit_on_user_error
from sb3_vgcrl.discriminator import PosteriorConfig
from sb3_vgcrl.experts import target_states_for
from sb3_vgcrl.hyperparams import (
    RunConfig,
    check,
    check_ranges,
    close_matches,
    entry_for,
    parse_key_values,
    read_file,
)
from sb3_vgcrl.metrics import model_metrics
from sb3_vgcrl.plots import plot_learning_curve
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.runs import ALGO, RunNotFound, make_latent_env, run_folder
from sb3_vgcrl.vgcrl_sac import VGCRLSAC


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.train", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", required=True, help="environment id (needs an entry in the hyperparameter file)")
    parser.add_argument("-n", "--n-timesteps", type=int, default=-1, help="overwrite the number of timesteps")
    parser.add_argument("--seed", type=int, default=-1, help="random seed (-1: drawn at random)")
    parser.add_argument("-f", "--log-folder", default="logs", help="log folder")
    parser.add_argument("-tb", "--tensorboard-log", default="", help="tensorboard log dir")
    parser.add_argument("--eval-freq", type=int, default=25000, help="evaluate every n env steps (-1: never)")
    parser.add_argument("--eval-episodes", type=int, default=5, help="episodes per evaluation")
    parser.add_argument("--n-eval-envs", type=int, default=1, help="envs for evaluation")
    parser.add_argument("--eval-target-states", default="auto",
                        help="also log LGR(z), LGR_v(s) and coverage at each evaluation, on this target-state "
                             "set (a name such as Ant-v4, or a .npz path); auto: the set shipped for --env if "
                             "there is one; none: off")
    parser.add_argument("--eval-lgr-targets", type=int, default=16, help="targets per LGR evaluation (a subset)")
    parser.add_argument("--save-freq", type=int, default=-1, help="checkpoint every n env steps (-1: never)")
    parser.add_argument("--save-replay-buffer", action="store_true", help="save the replay buffer too")
    parser.add_argument("-params", "--hyperparams", nargs="+", metavar="KEY:VALUE", help="overwrite hyperparameters")
    parser.add_argument("--env-kwargs", nargs="+", metavar="KEY:VALUE", help="extra keyword arguments for gym.make")
    parser.add_argument("-i", "--trained-agent", default="", help="continue training from this .zip")
    parser.add_argument("--device", default="auto", help="PyTorch device: auto, cpu, cuda, ...")
    parser.add_argument("--vec-env", default="dummy", choices=["dummy", "subproc"], help="VecEnv type")
    parser.add_argument("--progress", action="store_true", help="show a progress bar (tqdm, rich)")
    parser.add_argument("-conf", "--conf-file", default=None, help="hyperparameter YAML in the same format")
    parser.add_argument("--gym-packages", nargs="+", default=[], help="modules to import to register more envs")
    parser.add_argument("--log-interval", type=int, default=-1, help="episodes between logs (-1: SB3's default)")
    parser.add_argument("-uuid", "--uuid", action="store_true",
                        help="append a UUID to the run folder (<Env>_<N>_<uuid>), as rl_zoo3 does, so that "
                             "parallel runs sharing a log folder never collide")
    parser.add_argument("--verbose", type=int, default=1, help="0 quiet, 1 info")
    return parser


def resolve_config(args: argparse.Namespace) -> RunConfig:
    """Everything checked before an env is built: env id, entry, keys, types, values."""
    for module in args.gym_packages:
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise UserError(f"--gym-packages: cannot import {module!r}: {error}") from None

    if args.env not in gym.registry:
        raise UserError(f"--env: unknown environment id {args.env!r}{close_matches(args.env, gym.registry)}")
    source = args.conf_file or "the package's vgcrl_sac.yml"
    hyperparams = check(entry_for(args.env, read_file(args.conf_file), source), where=f"{source} [{args.env}]")
    overrides = check(parse_key_values(args.hyperparams, "-params"), where="-params")
    hyperparams.update(overrides)
    env_kwargs = dict(hyperparams.get("env_kwargs", {}))
    env_kwargs.update(parse_key_values(args.env_kwargs, "--env-kwargs"))
    hyperparams["env_kwargs"] = env_kwargs
    if args.n_timesteps > 0:
        hyperparams["n_timesteps"] = args.n_timesteps
    if "n_timesteps" not in hyperparams:
        raise UserError(f"{source} [{args.env}]: missing required hyperparameter 'n_timesteps'")
    config = RunConfig.from_hyperparams(hyperparams, where=f"{source} [{args.env}]")
    check_values(config)
    check_learning_starts(args.env, config)
    return config


def check_learning_starts(env_id: str, config: RunConfig) -> None:
    """P-HER samples finished episodes only: SAC's first update needs one in every env."""
    episode_steps = config.env_kwargs.get("max_episode_steps") or gym.spec(env_id).max_episode_steps
    n_envs = config.n_envs
    learning_starts = config.model.get("learning_starts", 100)  # SAC's default
    if episode_steps is not None and learning_starts < episode_steps * n_envs:
        raise UserError(
            f"learning_starts: must be at least {episode_steps * n_envs} (episodes of {episode_steps} steps in "
            f"{n_envs} env(s); P-HER samples finished episodes only), got {learning_starts}"
        )


def check_values(config: RunConfig) -> None:
    """Value checks that need no env (the prior, q's choices, counts). The rest (P-HER options,
    scales, dims) is checked by the wrapper and the model as they are built, before training."""
    try:
        prior = make_prior(config.wrapper.get("prior", "uniform"), config.wrapper.get("latent_dim", 2))
        PosteriorConfig.from_any(config.model.get("posterior")).check_choices(prior)
        check_ranges(config.hyperparams())
    except (ValueError, TypeError) as error:
        raise UserError(str(error)) from None


def next_run_folder(log_folder: str, env_id: str, with_uuid: bool = False) -> pathlib.Path:
    """``<log_folder>/vgcrl_sac/<Env>_<N>`` with N one past the latest (rl_zoo3's numbering), and
    ``_<uuid4>`` after it with ``with_uuid`` (such folders, as in rl_zoo3, are not counted)."""
    try:
        latest = int(run_folder(log_folder, env_id).name[len(env_id) + 1:])
    except RunNotFound:
        latest = 0
    suffix = f"_{uuid.uuid4()}" if with_uuid else ""
    return pathlib.Path(log_folder) / ALGO / f"{env_id}_{latest + 1}{suffix}"


def make_envs(env_id: str, config: RunConfig, n_envs: int, seed: Optional[int],
              monitor_dir: Optional[str], vec_env: str):
    # A callable, so that SB3's Monitor goes outside the wrapper and records the intrinsic reward.
    return make_vec_env(
        lambda: make_latent_env(env_id, config),
        n_envs=n_envs,
        seed=seed,
        monitor_dir=monitor_dir,
        vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
        monitor_kwargs=dict(info_keywords=("env_return",)),
    )


def normalized(venv, training: bool):
    """VecNormalize of the policy's observation only: q and the rewards read the raw goal features."""
    return VecNormalize(venv, training=training, norm_obs=True, norm_reward=False, norm_obs_keys=["observation"])


def atomic_text(path: pathlib.Path, text: str) -> None:
    with atomic_open(path, "w") as file:
        file.write(text)


def build_env_and_model(args: argparse.Namespace, config: RunConfig, run: pathlib.Path, seed: int,
                        trained_agent: Optional[pathlib.Path]):
    """The training VecEnv and a new (or, with ``-i``, a loaded) model. Bad values raise UserError."""
    try:
        env = make_envs(args.env, config, config.n_envs, seed, str(run), args.vec_env)
    except (ValueError, TypeError) as error:
        raise UserError(str(error)) from None
    if config.normalize:
        env = normalized(env, training=True)
    tensorboard_log = str(pathlib.Path(args.tensorboard_log) / args.env) if args.tensorboard_log else None
    if trained_agent is not None:
        try:
            model = VGCRLSAC.load(trained_agent, env=env, device=args.device, tensorboard_log=tensorboard_log,
                                  verbose=args.verbose)
        except (ValueError, KeyError, AttributeError, OSError, RuntimeError) as error:
            raise UserError(f"-i: {trained_agent} is not a VGCRL-SAC model ({type(error).__name__}: {error})") from None
        buffer_path = trained_agent.parent / "replay_buffer.pkl"
        if buffer_path.is_file():
            model.load_replay_buffer(buffer_path)
            if args.verbose:
                print(f"Loaded the replay buffer from {buffer_path}")
        return env, model
    model_kwargs = config.model_arguments()
    policy = model_kwargs.pop("policy", "MultiInputPolicy")
    try:
        model = VGCRLSAC(policy, env, seed=seed, device=args.device, tensorboard_log=tensorboard_log,
                         verbose=args.verbose, **model_kwargs)
    except (ValueError, TypeError) as error:  # TypeError: a keyword the policy or SAC does not take
        raise UserError(f"hyperparameters: {error}") from None
    return env, model


def build_callbacks(args: argparse.Namespace, config: RunConfig, run: pathlib.Path, seed: int, env: Any,
                    target_states: Any, n_envs: int) -> List[Any]:
    """The run's checkpoint and evaluation callbacks, as the flags ask."""
    callbacks: List[Any] = []
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(save_freq=max(args.save_freq // n_envs, 1), save_path=str(run),
                                            name_prefix="rl_model", save_replay_buffer=args.save_replay_buffer,
                                            save_vecnormalize=True, verbose=args.verbose))
    if args.eval_freq > 0:
        extra_metrics = None
        if target_states is not None:
            extra_metrics = functools.partial(model_metrics, env_id=args.env, config=config,
                                              target_states=target_states, n_episodes=args.eval_episodes,
                                              n_targets=args.eval_lgr_targets, seed=seed,
                                              normalize_obs=env.normalize_obs if isinstance(env, VecNormalize) else None)
        eval_env = make_envs(args.env, config, args.n_eval_envs, seed + 10_000, None, "dummy")
        if isinstance(env, VecNormalize):
            eval_env = normalized(eval_env, training=False)
        callbacks.append(IntrinsicEvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                               eval_freq=max(args.eval_freq // n_envs, 1), log_path=str(run),
                                               best_model_save_path=str(run), deterministic=True,
                                               verbose=args.verbose, extra_metrics=extra_metrics))
    return callbacks


def train(args: argparse.Namespace) -> int:
    config = resolve_config(args)

    target_states, states_name = None, args.eval_target_states
    if states_name != "none" and args.eval_freq > 0:
        try:
            target_states = target_states_for(args.env, None if states_name == "auto" else states_name)
        except ValueError as error:
            raise UserError(f"--eval-target-states: {error}") from None
    trained_agent = pathlib.Path(args.trained_agent) if args.trained_agent else None
    if trained_agent is not None:
        if trained_agent.suffix != ".zip" or not trained_agent.is_file():
            raise UserError(f"-i: {args.trained_agent!r} is not an existing .zip file")

    seed = args.seed if args.seed >= 0 else int(np.random.randint(2**31 - 1))
    run = next_run_folder(args.log_folder, args.env, args.uuid)
    config_dir = run / args.env
    config_dir.mkdir(parents=True, exist_ok=False)
    atomic_text(config_dir / "config.yml", yaml.safe_dump(config.hyperparams(), sort_keys=False))
    atomic_text(config_dir / "args.yml", yaml.safe_dump(dict(sorted(vars(args).items())), sort_keys=False))
    atomic_text(config_dir / "command.txt", " ".join(["python -m sb3_vgcrl.train", *sys.argv[1:]]) + "\n")

    try:
        env, model = build_env_and_model(args, config, run, seed, trained_agent)
        callbacks = build_callbacks(args, config, run, seed, env, target_states, config.n_envs)
    except BaseException:
        shutil.rmtree(run, ignore_errors=True)  # nothing was trained: leave no half-made run behind
        raise

    learn_kwargs: Dict[str, Any] = dict(callback=callbacks, progress_bar=args.progress,
                                        reset_num_timesteps=trained_agent is None, tb_log_name="VGCRLSAC")
    if args.log_interval > 0:
        learn_kwargs["log_interval"] = args.log_interval
    if args.verbose:
        print(f"Training VGCRL-SAC on {args.env} for {config.n_timesteps} steps, seed {seed}; logs in {run}")
    start = time.time()
    interrupted = False
    try:
        model.learn(config.n_timesteps, **learn_kwargs)
    except KeyboardInterrupt:
        interrupted = True
        print("Interrupted: saving the model.", file=sys.stderr)
    finally:
        # Reached on Ctrl-C and on a crash too: the run always leaves a loadable model.
        model.save(run / f"{args.env}.zip")
        if args.save_replay_buffer:
            model.save_replay_buffer(run / "replay_buffer.pkl")
        if isinstance(env, VecNormalize):
            with atomic_path(config_dir / "vecnormalize.pkl") as tmp:
                env.save(str(tmp))
    plot = plot_learning_curve([run], run / "learning_curve.png", title=args.env)
    if args.verbose:
        print(f"{'Stopped' if interrupted else 'Done'} after {model.num_timesteps} steps in {time.time() - start:.0f} s")
        print(f"  model:          {run / (args.env + '.zip')}")
        if (run / "best_model.zip").is_file():
            print(f"  best model:     {run / 'best_model.zip'} (by the intrinsic objective)")
        elif args.eval_freq > 0:
            print(f"  best model:     none (no evaluation ran: the run was shorter than --eval-freq {args.eval_freq})")
        print(f"  logs:           {run} (monitor files, evaluations.npz, {args.env}/config.yml)")
        if plot is not None:
            print(f"  learning curve: {plot}")
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(lambda args: train(build_parser().parse_args(args)), argv)


if __name__ == "__main__":
    sys.exit(main())
