"""What ``python -m sb3_vgcrl.train --env ENV`` builds, from Python: a preset's hyperparameters, its env and its model.

    from sb3_vgcrl import make_env, preset_config, preset_model
    model = preset_model("Ant-v4", seed=0)                      # the model and env train --env Ant-v4 builds
    model.learn(preset_config("Ant-v4").n_timesteps)           # the preset's budget
    env = make_env("HalfCheetah-v4", n_envs=2, latent_dim=3)   # the env alone, one hyperparameter changed

A preset is an env's entry in the shipped hyperparameter file (``sb3_vgcrl/data/vgcrl_sac.yml``; ``conf_file`` takes
another). Overrides are hyperparameter keys, each replacing the entry's value as ``-params`` does (``env_kwargs`` is
merged, as ``--env-kwargs``), checked as ``train`` checks them before an env is built.
"""

import sys
from typing import Any, Dict, Optional, Tuple, Union

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_vgcrl.checks import MAX_SEED, UserError, check_int
from sb3_vgcrl.discriminator import PosteriorConfig
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.vgcrl_sac import VGCRLSAC
from sb3_vgcrl.zoo.hyperparams import RunConfig, check, check_ranges, close_matches, entry_for, read_file, uses_default_entry
from sb3_vgcrl.zoo.runs import make_vec_envs, normalized

#: how the errors name what was passed (the command line's -params and --env otherwise)
_FLAGS = ("overrides", "env_id")


def config_for(env_id: str, conf_file: Optional[str] = None, overrides: Optional[Dict[str, Any]] = None,
               env_kwargs: Optional[Dict[str, Any]] = None, n_timesteps: Optional[int] = None,
               flags: Tuple[str, str] = ("-params", "--env")) -> RunConfig:
    """The run's hyperparameters: the entry of ``env_id`` in ``conf_file`` (default: the shipped file), ``overrides``
    over it (keys replaced whole, as ``-params``), ``env_kwargs`` merged over its ``env_kwargs`` (as ``--env-kwargs``)
    and ``n_timesteps`` as the budget (as ``-n``); checked as ``train`` checks them, before any env is built.

    :param flags: how the errors name the overrides and the env id (the command line's flags by default).
    :raises UserError: an unknown env id, key or value, naming it.
    """
    overrides_flag, env_flag = flags
    if env_id not in gym.registry:
        raise UserError(f"{env_flag}: unknown environment id {env_id!r}{close_matches(env_id, gym.registry)}")
    source = conf_file or "the package's vgcrl_sac.yml"
    data = read_file(conf_file)
    hyperparams = check(entry_for(env_id, data, source), where=f"{source} [{env_id}]")
    if uses_default_entry(env_id, data):
        print(f"{env_flag} {env_id}: no entry in {source}; using its 'default' entry (g = the whole observation, "
              f"or a GoalEnv's achieved_goal)", file=sys.stderr)
    hyperparams.update(check(dict(overrides or {}), where=overrides_flag))
    hyperparams["env_kwargs"] = {**hyperparams.get("env_kwargs", {}), **(env_kwargs or {})}
    if n_timesteps is not None:
        hyperparams["n_timesteps"] = n_timesteps
    if "n_timesteps" not in hyperparams:
        raise UserError(f"{source} [{env_id}]: missing required hyperparameter 'n_timesteps'")
    config = RunConfig.from_hyperparams(hyperparams, where=f"{source} [{env_id}]")
    check_values(config)
    check_learning_starts(env_id, config)
    return config


def check_learning_starts(env_id: str, config: RunConfig) -> None:
    """P-HER samples finished episodes only: SAC's first update needs one in every env. A budget at or
    below ``learning_starts`` runs no gradient step: a warning names both."""
    episode_steps = config.env_kwargs.get("max_episode_steps") or gym.spec(env_id).max_episode_steps
    n_envs = config.n_envs
    learning_starts = config.model.get("learning_starts", 100)  # SAC's default
    if episode_steps is not None and learning_starts < episode_steps * n_envs:
        raise UserError(
            f"learning_starts: must be at least {episode_steps * n_envs} (episodes of {episode_steps} steps in "
            f"{n_envs} env(s); P-HER samples finished episodes only), got {learning_starts}"
        )
    if config.n_timesteps is not None and config.n_timesteps <= learning_starts:
        print(f"warning: n_timesteps {config.n_timesteps} <= learning_starts {learning_starts}: the run collects "
              f"transitions only, with no gradient step", file=sys.stderr)


def check_values(config: RunConfig) -> None:
    """Value checks that need no env (the prior, q's choices, counts). The rest (P-HER options,
    scales, dims) is checked by the wrapper and the model as they are built, before training."""
    try:
        prior = make_prior(config.wrapper.get("prior", "uniform"), config.wrapper.get("latent_dim", 2))
        PosteriorConfig.from_any(config.model.get("posterior")).check_choices(prior)
        check_ranges(config.hyperparams())
    except (ValueError, TypeError) as error:
        raise UserError(str(error)) from None


def preset_config(env_id: str, conf_file: Optional[str] = None, **overrides: Any) -> RunConfig:
    """The hyperparameters ``train --env env_id`` resolves, with ``overrides`` (see the module docstring).

    :return: the checked :class:`~sb3_vgcrl.zoo.hyperparams.RunConfig`; ``.n_timesteps`` is the preset's budget and
        ``.hyperparams()`` is what ``train`` writes in the run's ``config.yml``.
    :raises UserError: an unknown env id, key or value, naming it.
    """
    env_kwargs = overrides.pop("env_kwargs", None)
    n_timesteps = overrides.pop("n_timesteps", None)
    return config_for(env_id, conf_file, overrides, env_kwargs, None if n_timesteps is None else int(n_timesteps),
                      flags=_FLAGS)


def env_of(env_id: str, config: RunConfig, n_envs: Optional[int] = None,
           seed: Optional[int] = None) -> Union[VecEnv, VecNormalize]:
    """The training env ``train`` builds for ``config``: ``n_envs`` (default: the config's) LatentGoalWrapper
    envs in SB3's Monitor, in a DummyVecEnv seeded ``seed, seed + 1, ...``, in VecNormalize when the config says
    ``normalize``.

    :raises UserError: ``n_envs`` not an integer >= 1, or ``seed`` not ``None`` nor an integer in 0..2**31 - 1.
    """
    try:
        if n_envs is not None:
            check_int("n_envs", n_envs, minimum=1)
        if seed is not None:
            check_int("seed", seed, minimum=0, maximum=MAX_SEED)
    except ValueError as error:
        raise UserError(str(error)) from None
    env = make_vec_envs(env_id, config, config.n_envs if n_envs is None else n_envs, seed, None, "dummy")
    return normalized(env, training=True, options=config.normalize) if config.normalize else env


def make_env(env_id: str, n_envs: int = 1, seed: Optional[int] = None, conf_file: Optional[str] = None,
             **overrides: Any) -> Union[VecEnv, VecNormalize]:
    """The preset's wrapped env alone, as a VecEnv (:func:`env_of` of :func:`preset_config`), e.g. for
    ``VGCRLSAC(policy, env, ...)`` with settings of your own or for ``evaluate_policy``."""
    return env_of(env_id, preset_config(env_id, conf_file, **overrides), n_envs, seed)


def preset_model(env_id: str, seed: Optional[int] = None, n_envs: Optional[int] = None,
                 conf_file: Optional[str] = None, device: str = "auto", verbose: int = 0,
                 tensorboard_log: Optional[str] = None, **overrides: Any) -> VGCRLSAC:
    """The model (and its env, ``model.get_env()``) that ``python -m sb3_vgcrl.train --env env_id`` builds from
    the shipped hyperparameter file: its q, goal features, prior, P-HER and SAC settings.

    >>> model = preset_model("WindyPointMass2D-v0", seed=0, learning_starts=500)
    >>> model.learn(1_000)

    :param n_envs: envs in the DummyVecEnv (default: the preset's ``n_envs``); ``seed`` seeds them and the model.
    :param conf_file: another hyperparameter file (``train -conf``).
    :param overrides: hyperparameter keys over the preset's, as ``train -params key:value`` (``env_kwargs`` is
        merged over the preset's, as ``--env-kwargs``). The budget is ``preset_config(env_id).n_timesteps``.
    :raises UserError: an unknown env id, key or value, naming it (before any env is built).
    """
    config = preset_config(env_id, conf_file, **overrides)
    env = env_of(env_id, config, n_envs, seed)
    arguments = config.model_arguments()
    policy = arguments.pop("policy", "MultiInputPolicy")
    return VGCRLSAC(policy, env, seed=seed, device=device, verbose=verbose, tensorboard_log=tensorboard_log, **arguments)
