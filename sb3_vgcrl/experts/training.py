"""Training the velocity-conditioned expert: the task wrapper, its rewards and the SAC run (``experts train``)."""

import itertools
import json
import pathlib
import signal
import time
from typing import Any, Dict, Optional, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor

from sb3_vgcrl.atomic import atomic_open, with_suffix
from sb3_vgcrl.callbacks import SafeCheckpointCallback
from sb3_vgcrl.envs.layouts import VelocityLayout, velocity_layout
from sb3_vgcrl.envs.rotation import has_free_root, tilt_degrees
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.stopping import stopping_at_a_step
from sb3_vgcrl.zoo.runs import CHECKPOINT_PREFIX, checkpoint_step

TARGET_SPEEDS = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0)
STATES_PER_TARGET = 6


def target_velocities(n_axes: int) -> np.ndarray:
    """Every target in ``TARGET_SPEEDS^n_axes``: ``(7, 1)`` or ``(49, 2)``."""
    return np.array(list(itertools.product(TARGET_SPEEDS, repeat=n_axes)), dtype=np.float32)


def speeds_along_x(max_speed: Optional[float] = None) -> np.ndarray:
    """The distinct speeds ``|v*|`` of the 2-D grid as targets along +x, ``(k, 2)`` rows ``(s, 0)``, ``s <= max_speed``:
    what a rotating expert (``experts train --rotate``; :mod:`sb3_vgcrl.envs.rotation`) trains on. 10 speeds
    from 0 to ``2 sqrt 2`` for the full grid."""
    norms = np.linalg.norm(target_velocities(2), axis=1)
    speeds = norms[np.unique(np.round(norms, 6), return_index=True)[1]]
    if max_speed is not None:
        speeds = speeds[speeds <= max_speed + 1e-6]
    return np.stack([speeds, np.zeros_like(speeds)], axis=1).astype(np.float32)


def huber(x: np.ndarray, delta: float = 1.0) -> np.ndarray:
    abs_x = np.abs(x)
    return np.where(abs_x <= delta, 0.5 * x**2, delta * (abs_x - 0.5 * delta))


def smooth_l1(x: np.ndarray, beta: float = 1.0) -> np.ndarray:
    """PyTorch's ``SmoothL1Loss`` of ``x`` elementwise: ``x^2 / (2 beta)`` below ``beta``, ``|x| - beta / 2`` above
    (Huber divided by its delta: slope 1 whatever ``beta``; ``beta = 1`` is Huber with delta 1)."""
    return huber(x, beta) / beta


#: The observation prefix an expert reads, per robot: ``qpos[2:]`` then ``qvel``, the entries that
#: v4 and v5 share (v5's default observation adds contact forces, Humanoid's both versions add
#: inertias and forces that are functions of these or of the action). One expert per robot then
#: serves both versions, whose dynamics are the same; the sets still store each env's own observation.
EXPERT_OBS_DIMS: Dict[str, int] = {"HalfCheetah": 17, "Ant": 27, "Humanoid": 45}


def expert_obs_dim(env_id: str, full_dim: int) -> int:
    """How many leading observation entries the expert of ``env_id``'s robot reads."""
    return min(EXPERT_OBS_DIMS.get(env_id.split("-")[0], full_dim), full_dim)


#: what ``alive_bonus`` may say besides a number (see :class:`TargetVelocityWrapper`)
ALIVE_BONUS_RULES = ("auto", "per-target")


def alive_bonuses(alive_bonus: Union[float, str], targets: np.ndarray, penalty_beta: float = 1.0,
                  speed_only: bool = False) -> np.ndarray:
    """The alive bonus of each target ``(n, axes)``, ``(n,)``: a number for all, or ``"per-target"``'s
    ``1 + sum_axes penalty(v_target)`` (``speed_only``: ``1 + penalty(|v_target|)``; ``"auto"`` is resolved
    to a number by the wrapper)."""
    targets = np.asarray(targets, dtype=np.float64).reshape(len(targets), -1)
    if speed_only:
        targets = np.linalg.norm(targets, axis=1, keepdims=True)
    if alive_bonus == "per-target":
        return 1.0 + smooth_l1(targets, penalty_beta).sum(axis=1)
    return np.full(len(targets), float(alive_bonus))


class TargetVelocityWrapper(gym.Wrapper):
    """The target-velocity task: reward ``alive_bonus - sum_axes penalty(v_target - v)``, the penalty
    :func:`smooth_l1` with ``penalty_beta`` (1 by default: Huber with delta 1).

    The target is drawn from ``targets`` (default ``TARGET_SPEEDS^axes``) at each reset (or given as
    ``options["target_velocity"]``) and appended to the first ``obs_dim`` entries of the env's
    observation (all by default). The alive bonus (decision, default 1; ``"auto"``: ``1 + max_targets sum
    penalty(v_target)``, so that standing still earns at least 1 per step on every target; ``"per-target"``:
    ``1 + sum penalty(v_target)`` of the episode's own target, so that standing still earns exactly 1 on
    every target and tracking it well up to ``1 + penalty(v_target)``) keeps the reward of
    staying up positive, so the env's own termination on falling is a penalty, not a way out.
    ``penalty_beta`` (m/s, decision, default 1): below it the penalty is quadratic, above it ``|x| - beta/2``;
    a small beta makes it about ``|v_target - v|``, whose gain from standing to tracking a slow target is
    about ``|v_target|`` rather than ``v_target^2 / 2`` (0.125 at 0.5 m/s).
    ``ctrl_cost`` (decision, default 0): a control cost ``w sum(action^2)`` subtracted from the reward, a
    weight or ``"env"`` for the env's own (Ant-v4 0.5, Humanoid-v4 0.1): without it SAC's high-entropy
    actions are full torques, which flip an Ant within 50-150 steps of trying to move.
    ``max_tilt`` (degrees, free-root robots; decision, default None: off) also ends the episode when
    the root's z axis tilts further than that from the vertical: an Ant on its back cannot get up, and
    without this its reward there equals standing still on its feet (measured: a 230k-step Ant expert
    flipped within 50-500 steps on every speed above 1 m/s and stayed on its back).
    ``speed_only`` (x-y robots; decision, default False) tracks the speed ``|v_target|`` in any direction:
    the penalty is ``penalty(|v_target| - |v|)`` and ``info["velocity_error"]`` is ``|v_turned - v_target|``
    per axis, ``v`` turned about the vertical onto the target's direction (``(||v| - |v_target||, 0)`` for a
    target along +x). A free-root robot on a flat floor moves the same whichever way it faces, so a state at
    speed ``|v_target|`` turned to the target's direction is at the target (``collect`` turns each state by its
    own velocity's direction); the expert need not hold a heading (an Ant drifts sideways as it speeds up).
    ``info["observation"]`` holds the env's whole observation, ``info["tilt_deg"]`` the tilt when ``max_tilt`` is set.
    """

    def __init__(self, env: gym.Env, layout: VelocityLayout, alive_bonus: Union[float, str] = 1.0,
                 obs_dim: Optional[int] = None, targets: Optional[np.ndarray] = None,
                 max_tilt: Optional[float] = None, penalty_beta: float = 1.0, ctrl_cost: Union[float, str] = 0.0,
                 speed_only: bool = False):
        super().__init__(env)
        if ctrl_cost == "env" and not hasattr(env.unwrapped, "_ctrl_cost_weight"):
            raise ValueError("ctrl_cost='env': the env has no control cost weight of its own")
        #: w of the control cost w sum(action^2)
        self.ctrl_cost_weight = float(env.unwrapped._ctrl_cost_weight if ctrl_cost == "env" else ctrl_cost)  # type: ignore[attr-defined]
        if max_tilt is not None and not has_free_root(env):
            raise ValueError(f"max_tilt={max_tilt}: the env has no free root joint whose tilt it could read")
        self.max_tilt = None if max_tilt is None else float(max_tilt)
        self.layout = layout
        n_axes = len(layout.info_keys)
        if speed_only and n_axes != 2:
            raise ValueError(f"speed_only=True: the env has {n_axes} velocity axis; a speed in any direction needs x-y")
        self.speed_only = bool(speed_only)
        self.targets = target_velocities(n_axes) if targets is None else np.asarray(targets, dtype=np.float32).reshape(-1, n_axes)
        if not (isinstance(alive_bonus, (int, float)) or alive_bonus in ALIVE_BONUS_RULES):
            raise ValueError(f"alive_bonus={alive_bonus!r}: a number or one of {', '.join(ALIVE_BONUS_RULES)}")
        if not penalty_beta > 0:
            raise ValueError(f"penalty_beta={penalty_beta}: must be positive (m/s)")
        self.penalty_beta = float(penalty_beta)
        #: a number, or "per-target" (see alive_bonuses)
        self.alive_bonus: Union[float, str] = (1.0 + float(smooth_l1(self.targets, self.penalty_beta).sum(axis=1).max())
                                               if alive_bonus == "auto" else
                                               alive_bonus if alive_bonus == "per-target" else float(alive_bonus))
        assert isinstance(env.observation_space, spaces.Box), "a Box observation"
        self.obs_dim = env.observation_space.shape[0] if obs_dim is None else int(obs_dim)
        low, high = env.observation_space.low[: self.obs_dim], env.observation_space.high[: self.obs_dim]
        speed = max(max(abs(s) for s in TARGET_SPEEDS), float(np.abs(self.targets).max()))
        self.observation_space = spaces.Box(np.concatenate([low, np.full(n_axes, -speed)]).astype(np.float32),
                                            np.concatenate([high, np.full(n_axes, speed)]).astype(np.float32),
                                            dtype=np.float32)
        self._set_target(self.targets[0])

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if options is not None and options.get("target_velocity") is not None:
            self._set_target(np.asarray(options["target_velocity"], dtype=np.float32).reshape(len(self.layout.info_keys)))
        else:
            self._set_target(self.targets[self.np_random.integers(len(self.targets))])
        info["observation"] = obs
        return self._obs(obs), info

    def _set_target(self, target: np.ndarray) -> None:
        """The episode's target ``(axes,)`` and its alive bonus, computed once per episode."""
        self.target = target
        self._bonus = float(alive_bonuses(self.alive_bonus, target[None], self.penalty_beta, self.speed_only)[0])

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs[: self.obs_dim], self.target]).astype(np.float32)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        velocity = np.array([info[key] for key in self.layout.info_keys])
        if self.speed_only:
            velocity = turned_onto(velocity, self.target)
        info["velocity_error"] = np.abs(self.target - velocity)
        info["observation"] = obs
        penalty = (smooth_l1(np.array(np.linalg.norm(self.target) - np.linalg.norm(velocity)), self.penalty_beta) if self.speed_only
                   else smooth_l1(self.target - velocity, self.penalty_beta).sum())
        reward = self._bonus - float(penalty)
        if self.ctrl_cost_weight:
            reward -= self.ctrl_cost_weight * float(np.sum(np.square(action)))
        if self.max_tilt is not None:
            info["tilt_deg"] = float(tilt_degrees(self.env.unwrapped.data.qpos[3:7]))  # type: ignore[attr-defined]
            terminated = terminated or info["tilt_deg"] > self.max_tilt
        return self._obs(obs), reward, terminated, truncated, info


def turned_onto(velocity: np.ndarray, target: np.ndarray) -> np.ndarray:
    """An x-y ``velocity`` ``(2,)`` turned about the vertical onto ``target``'s direction (as it is when either is 0)."""
    if not (np.any(velocity) and np.any(target)):
        return np.asarray(velocity, dtype=np.float64)
    return np.asarray(target, dtype=np.float64) * (np.linalg.norm(velocity) / np.linalg.norm(target))


def make_task_env(env_id: str, obs_dim: Optional[int] = None, targets: Optional[np.ndarray] = None,
                  alive_bonus: Union[float, str] = 1.0, max_tilt: Optional[float] = None, penalty_beta: float = 1.0,
                  ctrl_cost: Union[float, str] = 0.0, speed_only: bool = False, **kwargs: Any) -> TargetVelocityWrapper:
    """The task on ``gym.make(env_id, **kwargs)``; the expert reads ``obs_dim`` entries (by default
    :func:`expert_obs_dim`'s prefix) and is asked for ``targets`` (default: the paper's grid)."""
    env = gym.make(env_id, **kwargs)
    assert env.observation_space.shape is not None
    obs_dim = expert_obs_dim(env_id, env.observation_space.shape[0]) if obs_dim is None else obs_dim
    return TargetVelocityWrapper(env, velocity_layout(env_id), alive_bonus=alive_bonus, obs_dim=obs_dim, targets=targets,
                                 max_tilt=max_tilt, penalty_beta=penalty_beta, ctrl_cost=ctrl_cost, speed_only=speed_only)


#: Steps of a loaded expert's own policy that refill its replay buffer when a checkpoint is continued without it
#: (at most the buffer's size). A few thousand are not enough: a Humanoid expert continued at 830k steps with a
#: 5,000-step refill fell from 707-step episodes to 95 within 30k steps of training on so narrow a buffer.
REFILL_STEPS = 100_000


class _ExpertCheckpoint(SafeCheckpointCallback):
    """Checkpoints (model and replay buffer, the newest only) that also record the training seconds spent so far
    and the refill steps taken over all calls (``refill_steps``)."""

    def __init__(self, *args: Any, seconds_before: float = 0.0, task: Optional[Dict[str, Any]] = None,
                 refill_steps: int = 0, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.seconds_before, self.started, self.task, self.refill_steps = seconds_before, time.time(), task, refill_steps

    def seconds(self) -> float:
        return self.seconds_before + time.time() - self.started

    def save_checkpoint(self) -> pathlib.Path:
        path = super().save_checkpoint()
        with atomic_open(pathlib.Path(self.save_path) / "progress.json", "w") as file:
            json.dump({"num_timesteps": self.model.num_timesteps, "seconds": round(self.seconds(), 1),
                       "checkpoint": path.name, "task": self.task, "refill_steps": self.refill_steps}, file)
        for older in path.parent.glob(f"{self.name_prefix}_*_steps.zip"):
            if older != path:  # the newest one is all that resuming reads
                older.unlink(missing_ok=True)
        return path


def checkpoint_folder(out: pathlib.Path) -> pathlib.Path:
    """Where the expert ``out`` keeps its checkpoints: ``<out without .zip>_checkpoints/``."""
    out = with_suffix(out, "zip")
    return out.with_name(f"{out.stem}_checkpoints")


#: Where the root's orientation quaternion ``qpos[3:7]`` sits in an expert's observation (``qpos[2:]`` first)
EXPERT_OBS_QUATERNION = slice(1, 5)


def task_record(env: TargetVelocityWrapper, env_kwargs: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """What a stored transition's reward and termination depend on (kept with each checkpoint)."""
    return {"alive_bonus": env.alive_bonus, "max_tilt": env.max_tilt, "env_kwargs": dict(env_kwargs or {}),
            "penalty_beta": env.penalty_beta, "ctrl_cost_weight": env.ctrl_cost_weight, "speed_only": env.speed_only}


#: what a task recorded before a field was added meant by it
TASK_DEFAULTS = {"penalty_beta": 1.0, "ctrl_cost_weight": 0.0, "speed_only": False}


def recorded_task(progress: Dict[str, Any]) -> Dict[str, Any]:
    """The task a ``progress.json`` records, every field present (a checkpoint from before tasks were
    recorded trained in the env's own termination, without a tilt limit)."""
    return {**TASK_DEFAULTS, "env_kwargs": {}, "max_tilt": None, **(progress.get("task") or {})}


def _bonus_text(alive_bonus: Union[float, str]) -> str:
    return alive_bonus if isinstance(alive_bonus, str) else f"{alive_bonus:.4f}"


def retask_replay_buffer(buffer: Any, before: Dict[str, Any], after: Dict[str, Any], n_axes: int = 2,
                         action_space: Optional[spaces.Box] = None) -> str:
    """Rewrite a replay buffer's stored transitions (in place) from the task ``before`` to ``after``
    (:func:`task_record`'s), so that a checkpoint continues under a changed task without relearning its
    steps. Exact for the changes it accepts: the alive bonus is a constant per step of an episode (the
    same for all, or the episode's target's, read off the observation's last ``n_axes`` entries), so the
    rewards shift by its change; a changed control cost weight shifts each by ``-dw sum(a^2)`` of its env
    action (``action_space`` unscales the stored action, as SAC stores it in [-1, 1]; None: stored as is);
    a new or lower ``max_tilt`` marks as terminal every transition whose
    next state tilts further (its quaternion, :data:`EXPERT_OBS_QUATERNION`). Anything else (other env
    kwargs, penalty beta or ``speed_only``, a looser ``max_tilt``) would need what the buffer does not hold: ``ValueError``.

    :return: one line saying what was rewritten.
    """
    delta_before, delta_after = before.get("penalty_beta", 1.0), after.get("penalty_beta", 1.0)
    if delta_before != delta_after:
        raise ValueError(f"penalty_beta: the checkpoint trained with {delta_before}, asked {delta_after}; the penalty "
                         "depends on the step's velocity, which the buffer does not hold: train a new expert")
    if before.get("speed_only", False) != after.get("speed_only", False):
        raise ValueError(f"speed_only: the checkpoint trained with {before.get('speed_only', False)}, asked "
                         f"{after.get('speed_only', False)}; the penalty depends on the step's velocity, which the buffer "
                         "does not hold: train a new expert")
    if before["env_kwargs"] != after["env_kwargs"]:
        raise ValueError(f"env_kwargs: the checkpoint trained with {before['env_kwargs']}, asked {after['env_kwargs']}; "
                         "a change of the env's termination cannot be relabelled: train a new expert")
    old_tilt, new_tilt = before["max_tilt"], after["max_tilt"]
    if new_tilt is None and old_tilt is not None or (None not in (old_tilt, new_tilt) and new_tilt > old_tilt):
        raise ValueError(f"max_tilt: the checkpoint ended episodes beyond {old_tilt} degrees, asked {new_tilt}; "
                         "a looser limit needs the steps after those ends: train a new expert")
    n = buffer.buffer_size if buffer.full else buffer.pos
    targets = buffer.observations[:n, :, -n_axes:].reshape(-1, n_axes)
    speed_only = bool(after.get("speed_only", False))
    shift = (alive_bonuses(after["alive_bonus"], targets, delta_after, speed_only)
             - alive_bonuses(before["alive_bonus"], targets, delta_before, speed_only)).reshape(n, -1)
    said = [f"{n} transitions"]
    if np.any(shift):
        said.append(f"rewards shifted by {shift.min():+.4f} to {shift.max():+.4f} "
                    f"(alive bonus {_bonus_text(before['alive_bonus'])} -> {_bonus_text(after['alive_bonus'])})")
    ctrl_change = float(after.get("ctrl_cost_weight", 0.0)) - float(before.get("ctrl_cost_weight", 0.0))
    if ctrl_change:
        actions = buffer.actions[:n].astype(np.float64)
        if action_space is not None:  # SAC stores actions scaled to [-1, 1]
            actions = action_space.low + 0.5 * (actions + 1.0) * (action_space.high - action_space.low)
        shift = shift - ctrl_change * np.square(actions).sum(axis=-1)
        said.append(f"control cost weight {before.get('ctrl_cost_weight', 0.0):g} -> {after['ctrl_cost_weight']:g}")
    buffer.rewards[:n] += shift.astype(buffer.rewards.dtype)
    if new_tilt is not None and new_tilt != old_tilt:
        tilted = tilt_degrees(buffer.next_observations[:n, :, EXPERT_OBS_QUATERNION]) > new_tilt
        newly = tilted & (buffer.dones[:n] == 0)
        buffer.dones[:n][tilted] = 1.0
        if getattr(buffer, "timeouts", None) is not None:
            buffer.timeouts[:n][tilted] = 0.0  # a fall at the time limit is a fall
        said.append(f"{int(newly.sum())} whose next state tilts over {new_tilt:g} degrees made terminal")
    return "; ".join(said)


def train_expert(env_id: str, n_timesteps: int, out: pathlib.Path, seed: int = 0, verbose: int = 0,
                 save_freq: int = 10_000, targets: Optional[np.ndarray] = None, alive_bonus: Union[float, str] = 1.0,
                 checkpoints: Optional[pathlib.Path] = None, env_kwargs: Optional[Dict[str, Any]] = None,
                 max_tilt: Optional[float] = None, penalty_beta: float = 1.0, ctrl_cost: Union[float, str] = 0.0,
                 speed_only: bool = False, refill_steps: int = REFILL_STEPS, **sac_kwargs: Any) -> Tuple[SAC, float]:
    """SAC (:class:`~sb3_vgcrl.lean_sac.LeanSAC`, SB3's update; default hyperparameters) on the target-velocity
    task (``targets``, ``alive_bonus``, ``max_tilt``, ``penalty_beta``, ``ctrl_cost``, ``speed_only``:
    :class:`TargetVelocityWrapper`'s; ``env_kwargs`` go to
    ``gym.make``, e.g. ``terminate_when_unhealthy=False``), saved to ``out``. Resumable: a
    checkpoint (model and replay buffer) every ``save_freq`` steps in ``checkpoints`` (default
    :func:`checkpoint_folder`), of which only the newest is kept; the same call continues from it to
    ``n_timesteps`` in all (``sac_kwargs`` then apply only to a new model). A checkpoint without its
    replay buffer (one committed without it, which is as large as the filled buffer) continues after
    ``refill_steps`` (at least ``learning_starts``, at most the buffer's size) steps of the loaded policy refill
    the buffer, without updates; they are not training steps (``num_timesteps`` and the budget count only those)
    and ``progress.json`` adds them up in ``refill_steps``.
    A checkpoint made under another alive bonus, control cost or a looser ``max_tilt`` continues with its buffer
    rewritten for the new task (:func:`retask_replay_buffer`).
    SIGINT or SIGTERM stops it at the next env step with a checkpoint of that step, then raises
    :class:`ExpertStopped` (``experts train``: one line, exit 130 or 143); during a refill nothing is saved.

    :return: the model and the training seconds over all calls.
    """
    out = with_suffix(out, "zip")
    folder = checkpoint_folder(out) if checkpoints is None else pathlib.Path(checkpoints)
    task_env = make_task_env(env_id, targets=targets, alive_bonus=alive_bonus, max_tilt=max_tilt, penalty_beta=penalty_beta,
                             ctrl_cost=ctrl_cost, speed_only=speed_only, **(env_kwargs or {}))
    task = task_record(task_env, env_kwargs)
    env = Monitor(task_env)
    progress_file = folder / "progress.json"
    progress = json.loads(progress_file.read_text()) if progress_file.is_file() else None
    newest = folder / progress["checkpoint"] if progress is not None else None
    refill, refilled_before = 0, 0
    if progress is not None and newest is not None and newest.is_file():
        model = LeanSAC.load(newest, env=env, device="cpu")
        step = checkpoint_step(newest)
        buffer = folder / f"{CHECKPOINT_PREFIX}_replay_buffer_{step}_steps.pkl"
        # checkpoints before the task was recorded: the asked one; before a field was recorded: its default
        before = {**TASK_DEFAULTS, **progress["task"]} if progress.get("task") else task
        if buffer.is_file():
            model.load_replay_buffer(buffer)
            if before != task:
                said = retask_replay_buffer(model.replay_buffer, before, task, n_axes=len(task_env.layout.info_keys),
                                            action_space=task_env.action_space)  # type: ignore[arg-type]
                if verbose:
                    print(f"expert: the task changed since {newest.name}: {said}")
        elif model.num_timesteps < n_timesteps:  # at its budget already: nothing to train, nothing to refill
            refill = min(max(int(refill_steps), int(model.learning_starts)), int(model.buffer_size))
        seconds_before, refilled_before = float(progress["seconds"]), int(progress.get("refill_steps", 0))
        if verbose:
            print(f"expert: continuing {newest} ({model.num_timesteps} of {n_timesteps} steps"
                  + (f"; no replay buffer, {refill} steps of the policy refill it)" if refill else ")"))
    else:
        model = LeanSAC("MlpPolicy", env, seed=seed, verbose=verbose, device="cpu", **sac_kwargs)
        seconds_before = 0.0
    checkpoints_cb = _ExpertCheckpoint(save_freq, str(folder), CHECKPOINT_PREFIX, save_replay_buffer=True,
                                       seconds_before=seconds_before, task=task, refill_steps=refilled_before)
    with stopping_at_a_step() as stop:
        if refill and model.num_timesteps < n_timesteps:
            gradient_steps, model.gradient_steps, trained = model.gradient_steps, 0, model.num_timesteps
            model.learn(refill, callback=stop, reset_num_timesteps=False, progress_bar=False)
            model.gradient_steps, model.num_timesteps = gradient_steps, trained
            if stop.signum is not None:  # a part-refilled buffer is not saved: the checkpoint stays as it was
                raise ExpertStopped(stop.signum, model.num_timesteps, newest)
            checkpoints_cb.refill_steps += refill
        remaining = n_timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(remaining, callback=[checkpoints_cb, stop], reset_num_timesteps=False, progress_bar=False)
            path = checkpoints_cb.save_checkpoint()  # the next call continues from exactly here
            if stop.signum is not None:
                raise ExpertStopped(stop.signum, model.num_timesteps, path)
    with atomic_open(out) as file:
        model.save(file)  # type: ignore[arg-type]  # a binary file
    return model, checkpoints_cb.seconds()


class ExpertStopped(Exception):
    """``train_expert`` stopped by a signal (SIGINT, SIGTERM) at ``step``, after saving ``checkpoint`` (the
    checkpoint it continues from; during a refill, the one it had loaded, unchanged)."""

    def __init__(self, signum: int, step: int, checkpoint: Optional[pathlib.Path]):
        super().__init__(f"{signal.Signals(signum).name}: stopped at step {step}")
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
