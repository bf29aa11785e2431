"""Finding and rebuilding trained runs from an rl-zoo-style log folder (train, enjoy, evaluate)."""

import dataclasses
import functools
import json
import pathlib
import re
import signal
import sys
import warnings
import zipfile
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import gymnasium as gym
import yaml
from gymnasium.envs.registration import find_highest_version, parse_env_id
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.vgcrl_sac import VGCRLSAC
from sb3_vgcrl.wrapper import LatentGoalWrapper
from sb3_vgcrl.zoo.hyperparams import RunConfig, for_eval_env, load_classes, resolve_saved

try:
    import mujoco
except ImportError:  # an extra of Gymnasium's: the point-mass and maze-free envs need none
    mujoco = None

ALGO = "vgcrl_sac"
#: the eval envs of a run are seeded ``seed + EVAL_SEED_OFFSET`` (its training envs ``seed``)
EVAL_SEED_OFFSET = 10_000


class RunNotFound(UserError):
    """A run or model the user named does not exist; the message is one line."""


class NormalizedPolicy:
    """A policy fed normalised observations (runs trained under VecNormalize); q still sees raw ones."""

    def __init__(self, policy: Any, normalize_obs: Callable[[Any], Any]):
        self.policy, self.normalize_obs = policy, normalize_obs

    def predict(self, obs: Any, deterministic: bool = True):
        return self.policy.predict(self.normalize_obs(obs), deterministic=deterministic)


def evaluation_folders(path: pathlib.Path) -> List[pathlib.Path]:
    """The run folders at or below ``path`` that hold an ``evaluations.npz`` (a run, a trial or a grid folder)."""
    if not path.is_dir():
        return []
    if (path / "evaluations.npz").is_file():
        return [path]
    return sorted(npz.parent for npz in path.rglob("evaluations.npz"))


def quiet_upstream_warnings(env_id: Optional[str] = None) -> None:
    """Each of MuJoCo's warnings once per process, and one line of ours per outdated env id in place of
    Gymnasium's deprecation: MuJoCo's XML compiler warns at every env built (``settotalmass`` on the v4 files, 35
    times in a short HalfCheetah run) and Gymnasium at every ``gym.make`` of a v4 id. A MuJoCo warning handler
    the user installed is kept."""
    _install_warning_hooks()
    if env_id is not None and env_id in gym.registry:
        _note_if_outdated(env_id)


@functools.cache  # once per process
def _install_warning_hooks() -> None:
    # Gymnasium's own "once" filter forgets at every change of the filters (SB3 and torch make some)
    warnings.filterwarnings("ignore", message=r".*is out of date\. You should consider upgrading")
    if getattr(mujoco, "get_mju_user_warning", lambda: True)() is None:  # releases without the hook: as they are
        mujoco.set_mju_user_warning(functools.cache(
            lambda message: print(f"MuJoCo WARNING (shown once per process): {message}", file=sys.stderr)))


@functools.cache  # once per env id
def _note_if_outdated(env_id: str) -> None:
    namespace, name, version = parse_env_id(env_id)
    newest = find_highest_version(namespace, name)
    if version is not None and newest is not None and newest > version:
        print(f"note: {env_id} is an older version of {name} (Gymnasium's newest: v{newest}); the paper's envs "
              f"and this package's MuJoCo presets are v4", file=sys.stderr)


def make_latent_env(env_id: str, config: RunConfig, **make_kwargs: Any) -> LatentGoalWrapper:
    """``gym.make(env_id, **env_kwargs)`` in a LatentGoalWrapper, both as ``config`` says."""
    quiet_upstream_warnings(env_id)
    env = gym.make(env_id, **{**config.env_kwargs, **make_kwargs})
    for wrapper_class, kwargs in load_classes("env_wrapper", config.env_wrapper):
        env = wrapper_class(env, **kwargs)  # rl-zoo's env_wrapper, on the env inside the latent wrapper
    return LatentGoalWrapper(env, **config.wrapper)


#: what a user can do when an env of a known family cannot be built here
_ENV_HINTS = {"Fetch": "Gymnasium-Robotics' Fetch envs do not reset with mujoco >= 4 (docs/limitations.md); "
                       "the mazes (PointMaze, AntMaze) work"}


def probe_env(env_id: str, config: RunConfig) -> None:
    """Build and reset the run's env once, before any folder or long work.

    :raises UserError: one line naming the env and what failed (the library's error, and a hint for known
        families), instead of the library's traceback mid-run.
    """
    try:
        env = make_latent_env(env_id, config)
        try:
            env.reset(seed=0)
        finally:
            env.close()
    except UserError:
        raise  # already one line (an env_wrapper that does not import, say)
    except Exception as error:
        hint = next((h for family, h in _ENV_HINTS.items() if env_id.startswith(family)), None)
        raise UserError(f"--env {env_id}: the env cannot be built and reset here ({type(error).__name__} in "
                        f"{_origin(error)}{': ' + str(error) if str(error) else ''})" + (f"; {hint}" if hint else "")) from None


def _origin(error: BaseException) -> str:
    """The module of the innermost frame that raised ``error``."""
    tb = error.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb.tb_frame.f_globals.get("__name__", "?") if tb is not None else "?"


CHECKPOINT_PREFIX = "rl_model"
_CHECKPOINT = re.compile(rf"{CHECKPOINT_PREFIX}_(\d+)_steps\.zip")


def make_vec_envs(env_id: str, config: RunConfig, n_envs: int, seed: Optional[int], monitor_dir: Optional[str],
              vec_env: str, append_monitor: bool = False, continued_from: Optional[float] = None):
    """``n_envs`` copies of the run's env in a VecEnv, each in SB3's Monitor (outside the wrapper, so it
    records the intrinsic return; ``env_return`` beside it), seeded ``seed, seed + 1, ...``.

    :param append_monitor: ``--resume``: the Monitors append to ``monitor_dir``'s files, after
        :func:`continue_monitor_files` kept their rows up to ``continued_from`` (when the checkpoint was
        saved, seconds since the epoch; None: all)."""
    appending = append_monitor and monitor_dir is not None
    t_starts = continue_monitor_files(pathlib.Path(str(monitor_dir)), continued_from) if appending else {}
    if vec_env == "subproc":
        # Workers ignore Ctrl-C (inherited when they start): the main process stops them after its save.
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        venv = make_vec_env(
            lambda: make_latent_env(env_id, config),
            n_envs=n_envs,
            seed=seed,
            monitor_dir=monitor_dir,
            vec_env_cls=SubprocVecEnv if vec_env == "subproc" else DummyVecEnv,
            monitor_kwargs=dict(info_keywords=("env_return",), override_existing=not appending),
        )
    finally:
        if vec_env == "subproc":
            signal.signal(signal.SIGINT, previous)
    for rank, t_start in t_starts.items():
        if rank < venv.num_envs:
            venv.set_attr("t_start", t_start, indices=rank)
    return venv


def continue_monitor_files(monitor_dir: pathlib.Path, until: Optional[float] = None) -> Dict[int, float]:
    """Ready SB3's monitor files (``<rank>.monitor.csv``) for a resumed run to append to.

    A crash after the checkpoint left rows of episodes whose steps the resumed run takes again: only the rows
    written by ``until`` (when the checkpoint was saved, seconds since the epoch; None: all) are kept, and a
    file that loses rows is rewritten whole. The checkpoint's ``_episode_num`` cannot say how many: SB3 saves
    it before counting the episodes that end at the checkpoint's step, whose rows are already written.
    SB3's Monitor also restarts ``t`` (seconds since its own start) where the file keeps the first start's
    ``t_start``, so ``load_results`` (which sorts by ``t_start + t``) would put the resumed episodes among the
    first ones: the caller sets each Monitor's ``t_start`` to its file's, returned here.

    :return: ``{rank: t_start}`` of the files found.
    """
    t_starts = {}
    for path in monitor_dir.glob("*.monitor.csv"):
        rank = path.name.split(".")[0]
        if not rank.isdigit():
            continue
        text = path.read_text().splitlines(keepends=True)
        if len(text) < 2:  # no header to continue from: the Monitor appends, load_results will say what is wrong
            continue
        header, columns, *lines = text
        t_start = t_starts[int(rank)] = float(json.loads(header.lstrip("#"))["t_start"])
        t_column = columns.strip().split(",").index("t")
        kept = []
        for line in lines:
            if not line.endswith("\n"):
                break  # cut short by the crash: the last line
            try:
                written = t_start + float(line.rstrip("\n").split(",")[t_column])
            except (IndexError, ValueError):  # cut short before its t
                break
            if until is None or written <= until:
                kept.append(line)
        if len(kept) < len(lines):
            with atomic_open(path, "w") as handle:
                handle.writelines([header, columns, *kept])
    return t_starts


def normalized(venv, training: bool, options: Union[bool, Dict[str, Any]] = True):
    """VecNormalize of the policy's observation only: q and the rewards read the raw goal features.

    :param options: ``normalize``'s value: True, or VecNormalize's options (``norm_obs``, ``norm_reward``, ...)."""
    kwargs = {"norm_obs": True, "norm_reward": False, **(options if isinstance(options, dict) else {})}
    return VecNormalize(venv, training=training, norm_obs_keys=["observation"], **kwargs)


def checkpoint_step(model_path: pathlib.Path) -> Optional[int]:
    """T of a checkpoint ``rl_model_<T>_steps.zip``, else None."""
    match = _CHECKPOINT.fullmatch(model_path.name)
    return int(match.group(1)) if match else None


def saved_with(model_path: pathlib.Path, env_id: str) -> Tuple[pathlib.Path, pathlib.Path]:
    """The replay buffer and VecNormalize statistics written together with a model: a checkpoint's
    ``rl_model_replay_buffer_<T>_steps.pkl`` / ``rl_model_vecnormalize_<T>_steps.pkl``, or, for a run's
    final model (or any other zip), ``replay_buffer.pkl`` / ``<Env>/vecnormalize.pkl`` beside it."""
    folder, step = model_path.parent, checkpoint_step(model_path)
    if step is not None:
        return (folder / f"{CHECKPOINT_PREFIX}_replay_buffer_{step}_steps.pkl",
                folder / f"{CHECKPOINT_PREFIX}_vecnormalize_{step}_steps.pkl")
    return folder / "replay_buffer.pkl", folder / env_id / "vecnormalize.pkl"


def model_data(model_path: pathlib.Path) -> Dict[str, Any]:
    """The ``data`` entry of a VGCRL-SAC zip (SB3's JSON of the model's attributes).

    :raises UserError: one line naming the file: not a complete zip (damaged, cut short), or an SB3
        model without q or phi (a plain SAC, say).
    """
    try:
        with zipfile.ZipFile(model_path) as archive:
            names = set(archive.namelist())
            if archive.testzip() is not None or "data" not in names:
                raise zipfile.BadZipFile("a damaged entry")
            if not names & {"posterior.pth", "discriminator.pth", "representation.pth"}:  # q's (or before the rename), phi's
                raise UserError(f"{model_path} is not a VGCRL-SAC model: a Stable-Baselines3 model without q or phi "
                                f"(no posterior.pth or representation.pth)")
            return json.loads(archive.read("data"))
    except (zipfile.BadZipFile, OSError, ValueError) as error:
        if isinstance(error, UserError):
            raise
        raise UserError(f"{model_path} is not a VGCRL-SAC model: not a complete zip (damaged or cut short: {error})") from None


def newest_checkpoint(folder: pathlib.Path, env_id: str) -> Optional[pathlib.Path]:
    """The intact model of a run with the most env steps: its final ``<Env>.zip`` (written at the end,
    on a signal and on a crash) or a checkpoint ``rl_model_<T>_steps.zip``; None when it has none."""
    best: Optional[Tuple[int, pathlib.Path]] = None
    for path in [folder / f"{env_id}.zip", *folder.glob(f"{CHECKPOINT_PREFIX}_*_steps.zip")]:
        if not path.is_file() or (path.name != f"{env_id}.zip" and checkpoint_step(path) is None):
            continue
        try:
            steps = int(model_data(path)["num_timesteps"])
        except (UserError, KeyError, TypeError, ValueError):
            continue  # damaged: an older one takes its place
        if best is None or steps > best[0]:
            best = (steps, path)
    return None if best is None else best[1]


def run_folder(log_folder: str, env_id: str, exp_id: int = 0) -> pathlib.Path:
    """``<log_folder>/vgcrl_sac/<Env>_<exp_id>``; ``exp_id = 0`` takes the latest run."""
    algo_folder = pathlib.Path(log_folder) / ALGO
    if exp_id == 0:
        ids = [int(p.name[len(env_id) + 1:]) for p in algo_folder.glob(f"{env_id}_*") if p.name[len(env_id) + 1:].isdigit()]
        if not ids:
            raise RunNotFound(f"-f/--env: no run of {env_id} in {algo_folder}")
        exp_id = max(ids)
    folder = algo_folder / f"{env_id}_{exp_id}"
    if not folder.is_dir():
        raise RunNotFound(f"--exp-id: no run folder {folder}")
    return folder


def find_model(log_folder: str, env_id: str, exp_id: int = 0, load_best: bool = False,
               load_checkpoint: Optional[int] = None) -> Tuple[pathlib.Path, pathlib.Path]:
    """:return: the run folder and the model's zip (final, ``best_model.zip`` or a checkpoint)."""
    folder = run_folder(log_folder, env_id, exp_id)
    if load_checkpoint is not None:
        model = folder / f"rl_model_{load_checkpoint}_steps.zip"
    elif load_best:
        model = folder / "best_model.zip"
    else:
        model = folder / f"{env_id}.zip"
    if not model.is_file():
        raise RunNotFound(f"no model {model}")
    return folder, model


def load_run_config(folder: pathlib.Path, env_id: str) -> RunConfig:
    """The hyperparameters a run was trained with (``<run>/<Env>/config.yml``)."""
    path = folder / env_id / "config.yml"
    if not path.is_file():
        raise RunNotFound(f"no {path}: not a run folder written by sb3_vgcrl.train")
    return resolve_saved(path)


def recorded_flags(folder: pathlib.Path, env_id: str) -> Dict[str, Any]:
    """The train command's flags as the run in ``folder`` recorded them (``<Env>/args.yml``; empty if absent)."""
    path = pathlib.Path(folder) / env_id / "args.yml"
    return (yaml.safe_load(path.read_text()) or {}) if path.is_file() else {}


def training_eval_of(flags: Dict[str, Any]) -> Tuple[int, int, int]:
    """The seed, episode count and env count of a run's own evaluations from its recorded flags (``--eval-episodes``,
    ``--n-eval-envs``; seed ``--seed + EVAL_SEED_OFFSET``); 10 episodes, 1 env, seed 0 if unrecorded."""
    seed = flags["seed"] + EVAL_SEED_OFFSET if isinstance(flags.get("seed"), int) and flags["seed"] >= 0 else 0
    return seed, int(flags.get("eval_episodes", 10)), int(flags.get("n_eval_envs", 1))


@dataclasses.dataclass
class TrainedRun:
    """A run written by ``train`` and its loaded model (enjoy, evaluate, plot)."""

    env_id: str
    folder: pathlib.Path
    model_path: pathlib.Path
    #: the hyperparameters it was trained with
    config: RunConfig
    #: the loaded :class:`~sb3_vgcrl.VGCRLSAC` (no env)
    model: Any

    def make_env(self, **make_kwargs: Any) -> LatentGoalWrapper:
        """One env built as the run's hyperparameters say."""
        return make_latent_env(self.env_id, self.config, **make_kwargs)

    def vecnormalize_path(self) -> Optional[pathlib.Path]:
        """The VecNormalize statistics saved together with this model (:func:`saved_with`: a checkpoint's
        own ``rl_model_vecnormalize_<T>_steps.pkl``, not the end of training's); None without ``normalize``.

        :raises RunNotFound: the run was trained with ``normalize`` and they are missing (any other
            statistics would feed the policy observations scaled unlike the ones it was trained on).
        """
        path = saved_with(self.model_path, self.env_id)[1]
        if path.is_file():
            return path
        if self.config.normalize:
            raise RunNotFound(f"no {path}: the VecNormalize statistics saved with {self.model_path.name} "
                              f"(the run was trained with normalize)")
        return None

    def observation_normalizer(self, env: Optional[LatentGoalWrapper] = None):
        """The run's ``VecNormalize`` (not training) when it was trained with ``normalize``, else None.

        The policy must see ``normalizer.normalize_obs(obs)``; q reads the raw goal features.
        """
        path = self.vecnormalize_path()
        if path is None:
            return None
        env = self.make_env() if env is None else env
        normalizer = VecNormalize.load(str(path), DummyVecEnv([lambda: env]))
        normalizer.training = False
        return normalizer

    def recorded_flags(self) -> Dict[str, Any]:
        """The train command's flags as the run recorded them (``<Env>/args.yml``; empty if absent)."""
        return recorded_flags(self.folder, self.env_id)

    def training_eval(self) -> Tuple[int, int, int]:
        """The seed, episode count and env count of the run's own evaluations (:func:`training_eval_of`)."""
        return training_eval_of(self.recorded_flags())

    def eval_env(self, n_envs: int = 1, seed: Optional[int] = None) -> Any:
        """The run's eval VecEnv as ``train`` builds it (Monitor, seeds; the saved VecNormalize statistics,
        not training, when it was trained with ``normalize``), with the run's ``--eval-env-kwargs``."""
        config = for_eval_env(self.config, self.recorded_flags().get("eval_env_kwargs"))
        venv = make_vec_envs(self.env_id, config, n_envs, seed, None, "dummy")
        path = self.vecnormalize_path()
        if path is not None:
            venv = VecNormalize.load(str(path), venv)
            venv.training = False
        return venv

    def policy(self) -> Any:
        """The model as a policy of raw observations: it normalises them first when the run was
        trained with ``normalize`` (``predict(obs, deterministic=True)``)."""
        normalizer = self.observation_normalizer()
        return self.model if normalizer is None else NormalizedPolicy(self.model, normalizer.normalize_obs)


def load_run(log_folder: str, env_id: str, exp_id: int = 0, load_best: bool = False,
             load_checkpoint: Optional[int] = None, device: str = "auto") -> TrainedRun:
    """Find a run (see :func:`find_model`), read its hyperparameters and load its model.

    :raises RunNotFound: no such run, model or config.
    :raises UserError: the model's zip is damaged or not VGCRL-SAC's.
    """
    folder, model_path = find_model(log_folder, env_id, exp_id, load_best, load_checkpoint)
    model_data(model_path)  # a damaged or foreign zip: one line naming it
    config = load_run_config(folder, env_id)
    return TrainedRun(env_id, folder, model_path, config, VGCRLSAC.load(model_path, device=device))
