"""What ``python -m sb3_vgcrl.train --env ENV`` builds, from Python: a preset's hyperparameters, its env and its model.

    from sb3_vgcrl import make_env, preset_config, preset_model
    model = preset_model("Ant-v4", seed=0)                      # the model and env train --env Ant-v4 builds
    model.learn(preset_config("Ant-v4").n_timesteps)           # the preset's budget
    env = make_env("HalfCheetah-v4", n_envs=2, latent_dim=3)   # the env alone, one hyperparameter changed

A preset is an env's entry in the shipped hyperparameter file (``sb3_vgcrl/data/vgcrl_sac.yml``; ``conf_file`` takes
another). Overrides are hyperparameter keys, each replacing the entry's value as ``-params`` does (``env_kwargs`` is
merged, as ``--env-kwargs``), checked as ``train`` checks them before an env is built.
"""

from typing import Any, Dict, Optional, Tuple, Union

import gymnasium as gym
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from sb3_vgcrl.checks import MAX_SEED, UserError, check_int
from sb3_vgcrl.vgcrl_sac import VGCRLSAC
from sb3_vgcrl.wrapper import LatentGoalWrapper
from sb3_vgcrl.zoo.hyperparams import RunConfig, load_classes, resolve
from sb3_vgcrl.zoo.runs import make_vec_envs, normalized, quiet_upstream_warnings

#: how the errors name what was passed (the command line's -params and --env otherwise)
_FLAGS = ("overrides", "env_id")


def preset_config(env_id: str, conf_file: Optional[str] = None, **overrides: Any) -> RunConfig:
    """The hyperparameters ``train --env env_id`` resolves, with ``overrides`` (see the module docstring).

    :return: the checked :class:`~sb3_vgcrl.zoo.hyperparams.RunConfig`; ``.n_timesteps`` is the preset's budget and
        ``.hyperparams()`` is what ``train`` writes in the run's ``config.yml``.
    :raises UserError: an unknown env id, key or value, naming it.
    """
    quiet_upstream_warnings()
    env_kwargs = overrides.pop("env_kwargs", None)
    n_timesteps = overrides.pop("n_timesteps", None)
    return resolve(env_id, conf_file, overrides, env_kwargs, None if n_timesteps is None else int(n_timesteps),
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


def latent_env_for(env: Union[str, gym.Env], seed: Optional[int] = None) -> Tuple[Union[VecEnv, gym.Env], str]:
    """What ``VGCRLSAC(policy, env)`` trains on when ``env`` is an env id or a plain Gymnasium env (its
    ``ENV_FACTORY``): for an id, the preset's env (:func:`make_env`); for an env, that env wrapped as its id's
    preset wraps it (rl-zoo's ``env_wrapper``, then the LatentGoalWrapper; the file's ``default`` entry for an id
    without one, the wrapper's defaults for an env without an id).

    :return: the env and one line saying what was built.
    """
    if isinstance(env, str):
        config = preset_config(env)
        return env_of(env, config, seed=seed), (f"built the preset's env for {env!r}, as sb3_vgcrl.make_env({env!r}) "
                                                f"does: LatentGoalWrapper({_arguments(config.wrapper)})")
    env_id = env.spec.id if env.spec is not None else None
    if env_id is None or env_id not in gym.registry:
        return LatentGoalWrapper(env), "wrapped the env (no registered id) in LatentGoalWrapper's defaults"
    config = preset_config(env_id)
    for wrapper_class, kwargs in load_classes("env_wrapper", config.env_wrapper):
        env = wrapper_class(env, **kwargs)
    ignored = f"; its env_kwargs {config.env_kwargs} apply only to an env id" if config.env_kwargs else ""
    return LatentGoalWrapper(env, **config.wrapper), (f"wrapped {env_id} as its preset does: "
                                                      f"LatentGoalWrapper({_arguments(config.wrapper)}){ignored}")


def _arguments(kwargs: Dict[str, Any]) -> str:
    return ", ".join(f"{key}={value!r}" for key, value in kwargs.items())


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
