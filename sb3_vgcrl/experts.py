"""Expert target states for latent goal reaching (the paper's appendix D.2).

A single SAC expert conditioned on the target velocity (the target is appended to its
observation) is trained across all targets, instead of 49 separate experts (the paper's
route, too costly on 2 CPU cores). Its rollouts give 6 states per target velocity, saved
to a versioned ``.npz`` with the target of each state, the observation layout, the budget
and how well the expert tracked each target::

    python -m sb3_vgcrl.experts train   --env HalfCheetah-v4 -n 50000 -o experts/HalfCheetah-v4.zip
    python -m sb3_vgcrl.experts collect --env HalfCheetah-v4 --model experts/HalfCheetah-v4.zip \\
        -o sb3_vgcrl/data/target_states_HalfCheetah-v4.npz
    python -m sb3_vgcrl.experts probe --env Ant-v4 --checkpoints benchmarks/results/experts/checkpoints/Ant-v4 --rotate

``load_target_states("HalfCheetah-v4")`` loads a set shipped in the package.
"""

import argparse
import dataclasses
import importlib.resources
import itertools
import json
import pathlib
import signal
import sys
import time
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor

from sb3_vgcrl import metrics
from sb3_vgcrl.atomic import atomic_open, with_suffix
from sb3_vgcrl.callbacks import SafeCheckpointCallback
from sb3_vgcrl.envs.layouts import VELOCITY_LAYOUTS, VelocityLayout, velocity_layout
from sb3_vgcrl.envs.rotation import TurnedStepper, has_free_root, tilt_degrees
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.runs import CHECKPOINT_PREFIX, checkpoint_step
from sb3_vgcrl.stopping import stopping_at_a_step

FORMAT_VERSION = 2
#: formats ``load_target_states`` reads (1: no reference rollouts)
READABLE_FORMATS = (1, 2)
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
    """SAC (:class:`~sb3_vgcrl.LeanSAC`, SB3's update; default hyperparameters) on the target-velocity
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


#: How close a kept state's own velocity (its observation's velocity entries) is to its target, m/s:
#: ``|v_x - v*|`` for one axis (HalfCheetah), the Euclidean distance in x-y for two (Ant, Humanoid).
TOLERANCES: Dict[int, float] = {1: 0.15, 2: 0.3}
#: Steps before a termination (a fall) that are not steady gait.
FALL_MARGIN = 100
#: m/s a state must sit inside the tolerance before it is turned (the turn itself can move it, 1e-2 at most measured)
TURN_MARGIN = 0.02


def state_velocity_errors(observations: np.ndarray, targets: np.ndarray, velocity_indices: Sequence[int]) -> np.ndarray:
    """``||s[velocity_indices] - v*||`` per state, ``(n,)`` m/s, from observations ``(n, obs_dim)``
    and their targets ``(n, axes)``."""
    return np.linalg.norm(observations[:, list(velocity_indices)] - targets, axis=1)


def state_speed_errors(observations: np.ndarray, targets: np.ndarray, velocity_indices: Sequence[int]) -> np.ndarray:
    """``| ||s[velocity_indices]|| - ||v*|| |`` per state, ``(n,)`` m/s: the error of a state turned onto its
    target's direction (a ``speed_only`` expert's)."""
    return np.abs(np.linalg.norm(observations[:, list(velocity_indices)], axis=1) - np.linalg.norm(targets, axis=1))


def _turn_angles(observations: np.ndarray, target: np.ndarray, velocity_indices: Sequence[int]) -> np.ndarray:
    """Per state ``(n,)``, the angle about the vertical that turns its own x-y velocity onto ``target``'s
    direction (0 for a target at rest)."""
    if not np.any(target):
        return np.zeros(len(observations))
    velocity = observations[:, list(velocity_indices)]
    return np.arctan2(target[1], target[0]) - np.arctan2(velocity[:, 1], velocity[:, 0])


def _model_obs_dim(env_id: str, model: Any) -> int:
    """How many env observation entries ``model`` (an expert) reads: its input less the target."""
    return int(model.observation_space.shape[0]) - len(velocity_layout(env_id).info_keys)


def _expert_env(env_id: str, model: Any, rotate: bool = False, max_tilt: Optional[float] = None,
                speed_only: bool = False, **kwargs: Any) -> TargetVelocityWrapper:
    """The task env whose expert observation has the width ``model`` reads (an expert of either version)."""
    return make_task_env(env_id, obs_dim=_model_obs_dim(env_id, model), targets=speeds_along_x() if rotate else None,
                         max_tilt=max_tilt, speed_only=speed_only, **kwargs)


@dataclasses.dataclass
class _Step:
    """One recorded step: the env's observation and torso position after it, ``|v - v*|`` of the info
    velocity, and what turning it needs (the MuJoCo state before it, the solver's warm start, the action)."""

    observation: np.ndarray
    position: List[float]
    velocity_error: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc_warmstart: np.ndarray
    action: np.ndarray


def _episode(env: TargetVelocityWrapper, model: Any, target: np.ndarray, seed: int) -> Tuple[List[_Step], bool]:
    """One deterministic episode of ``model`` asked for ``target`` (``model=None``: zero actions).
    :return: its steps and whether it ended in a fall (termination)."""
    layout, data = env.layout, env.unwrapped.data  # type: ignore[attr-defined]
    obs, _ = env.reset(seed=seed, options={"target_velocity": target})
    zero = np.zeros(env.action_space.shape or (), dtype=np.float32)
    trace: List[_Step] = []
    terminated = truncated = False
    while not (terminated or truncated):
        action = zero if model is None else model.predict(obs, deterministic=True)[0]
        before = (data.qpos.copy(), data.qvel.copy(), data.qacc_warmstart.copy())
        obs, _, terminated, truncated, info = env.step(action)
        trace.append(_Step(info["observation"], [info[key] for key in layout.position_keys], info["velocity_error"],
                           *before, np.array(action, copy=True)))
    return trace, bool(terminated)


def _turned(steps: Sequence[_Step], stepper: Optional[TurnedStepper], angle: Union[float, np.ndarray],
            position_keys: Sequence[str]) -> Tuple[np.ndarray, np.ndarray]:
    """The observations ``(n, obs_dim)`` and positions ``(n, axes)`` of ``steps``, turned by ``angle``
    (one for all, or one per step ``(n,)``; as recorded when ``stepper`` is None)."""
    if stepper is None:
        return (np.array([s.observation for s in steps], dtype=np.float32),
                np.array([s.position for s in steps], dtype=np.float32))
    angles = np.broadcast_to(np.asarray(angle, dtype=np.float64), (len(steps),))
    observations, positions = [], []
    for s, turn in zip(steps, angles):
        obs, info = stepper.step(s.qpos, s.qvel, s.action, float(turn), s.qacc_warmstart)
        observations.append(obs)
        positions.append([info[key] for key in position_keys])
    return np.array(observations, dtype=np.float32), np.array(positions, dtype=np.float32)


def _direction(target: np.ndarray) -> Tuple[np.ndarray, float]:
    """What a rotating expert is asked for to reach ``target`` (x-y): ``(|target|, 0)``, and the angle to turn by."""
    return (np.array([np.linalg.norm(target), 0.0], dtype=np.float32),
            float(np.arctan2(target[1], target[0])) if np.any(target) else 0.0)


def collect_target_states(env_id: str, model: Any, states_per_target: int = STATES_PER_TARGET, episode_steps: int = 1000,
                          seed: int = 0, tolerance: Optional[float] = None, episodes_per_target: int = 5,
                          warmup_steps: Optional[int] = None, rotate: bool = False,
                          env_kwargs: Optional[Dict[str, Any]] = None, max_tilt: Optional[float] = None,
                          speed_only: bool = False) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
    """Roll the expert out on each target velocity and keep states of its steady gait that sit at the target.

    Per target, up to ``episodes_per_target`` episodes (deterministic policy); steady gait is every step
    from ``warmup_steps`` (default half the episode) on, less the last ``FALL_MARGIN`` steps of an
    episode that ended in a fall. A state qualifies when its own velocity, read from its observation,
    is within ``tolerance`` (default ``TOLERANCES[axes]``; ``inf`` keeps every steady state) of the
    target; ``states_per_target`` of them, evenly spaced through the qualifying ones, are kept. A target
    with fewer qualifying states is dropped (and reported). The expert may be trained on the other
    version of the env (:data:`EXPERT_OBS_DIMS`): the states are always ``env_id``'s own observations.
    The rollouts run in the env the expert trained in (``env_kwargs``, ``max_tilt``: what ``experts train``
    recorded; a tilt past ``max_tilt`` is a fall).

    ``rotate`` (an expert trained with ``--rotate``, on speeds along +x): the expert runs at each
    target's speed along +x (one set of episodes per speed, shared by the targets of that speed), and
    the kept states are turned about the vertical axis to the target's direction
    (:mod:`sb3_vgcrl.envs.rotation`; the targets of one speed get different states of those episodes);
    a turned state is checked against the tolerance again. ``speed_only`` (a rotating expert trained with
    ``--speed-only``): a state qualifies when its speed is within the tolerance of the target's, and it is
    turned by the angle that takes its own velocity onto the target's direction.

    :return: the arrays (``observations`` ``(n, obs_dim)``, ``target_velocity`` and ``positions``
        ``(n, axes)``, ``tracking_error`` ``(kept targets, axes)``: mean ``|v - v*|`` of the info velocity over
        the steady steps, along +x for a rotating expert) and a report for the metadata (tolerance,
        dropped targets, per-target errors).
    """
    layout = velocity_layout(env_id)
    n_axes = len(layout.info_keys)
    tolerance = TOLERANCES[n_axes] if tolerance is None else float(tolerance)
    warmup = episode_steps // 2 if warmup_steps is None else int(warmup_steps)
    if speed_only and not rotate:
        raise ValueError("speed_only=True: only for a rotating expert (rotate=True), whose states are turned")
    env = _expert_env(env_id, model, rotate, max_tilt, speed_only, max_episode_steps=episode_steps, **(env_kwargs or {}))
    stepper = TurnedStepper(env_id, **(env_kwargs or {})) if rotate else None
    errors_of = state_speed_errors if speed_only else state_velocity_errors
    enough = 20 * states_per_target
    grid = target_velocities(n_axes)
    asked = [_direction(t) if rotate else (t, 0.0) for t in grid]
    # per asked velocity (the target itself, or a rotating expert's speed along +x): steady steps, their errors
    keys = [tuple(np.round(velocity, 6).tolist()) for velocity, _ in asked]
    rollouts: Dict[Tuple[float, ...], Tuple[List[_Step], np.ndarray, int]] = {}

    def steady_gait(velocity: np.ndarray, key: Tuple[float, ...], index: int) -> Tuple[List[_Step], np.ndarray, int]:
        if key not in rollouts:
            steady: List[_Step] = []
            parts: List[np.ndarray] = []  # ||s[velocity] - v*|| of each steady state, per episode
            episodes = 0
            while episodes < episodes_per_target and sum(int((part <= tolerance).sum()) for part in parts) < enough:
                trace, fell = _episode(env, model, velocity, seed + 1000 * index + episodes)
                new = trace[warmup: len(trace) - (FALL_MARGIN if fell else 0)]
                if new:
                    parts.append(errors_of(np.array([s.observation for s in new], dtype=np.float32),
                                           np.tile(velocity, (len(new), 1)), layout.obs_indices))
                steady += new
                episodes += 1
            rollouts[key] = (steady, np.concatenate(parts) if parts else np.zeros(0), episodes)
        return rollouts[key]

    observations, targets, positions, errors = [], [], [], []
    per_target: Dict[str, Dict[str, Any]] = {}
    dropped: List[List[float]] = []
    for index, (target, (velocity, angle), key) in enumerate(zip(grid, asked, keys)):
        steady, state_errors, episodes = steady_gait(velocity, key, index)
        # the targets that share this asked velocity, and how many of them came before this one
        n_sharing, turn = keys.count(key), keys[:index].count(key)
        tracking = np.mean([s.velocity_error for s in steady], axis=0) if steady else None
        # a turn moves Humanoid's velocity by up to 1e-2 m/s (sb3_vgcrl.envs.rotation): keep a margin for it
        turns = bool(angle) or (speed_only and bool(np.any(target)))
        qualifying = np.flatnonzero(state_errors <= tolerance - (TURN_MARGIN if turns else 0.0))
        report = {"episodes": episodes, "steady_states": len(steady), "qualifying_states": int(len(qualifying)),
                  "steady_tracking_error": tracking.round(4).tolist() if tracking is not None else None}
        if rotate:
            report.update(asked_velocity=velocity.round(6).tolist(), turned_by_rad=round(angle, 6))
        name = ",".join(f"{v:g}" for v in target)
        if len(qualifying) < states_per_target:
            dropped.append([float(v) for v in target])
            per_target[name] = {**report, "kept": False}
            continue
        # the targets of one speed deal evenly spaced qualifying states round-robin (the same ones when too few)
        spread = qualifying[np.linspace(0, len(qualifying) - 1, n_sharing * states_per_target).round().astype(int)]
        chosen = [steady[i] for i in spread[turn::n_sharing][:states_per_target]]
        turn_by = (_turn_angles(np.array([s.observation for s in chosen]), target, layout.obs_indices) if speed_only
                   else angle)
        obs, pos = _turned(chosen, stepper, turn_by, layout.position_keys)
        kept_errors = state_velocity_errors(obs, np.tile(target, (len(obs), 1)), layout.obs_indices)
        if (kept_errors > tolerance).any():  # a turned state must still sit at its target
            dropped.append([float(v) for v in target])
            per_target[name] = {**report, "kept": False, "turned_state_error_max": round(float(kept_errors.max()), 4)}
            continue
        observations += list(obs)
        positions += list(pos)
        targets += [target] * states_per_target
        errors.append(tracking)
        per_target[name] = {**report, "kept": True, "kept_state_error_mean": round(float(kept_errors.mean()), 4),
                            "kept_state_error_max": round(float(kept_errors.max()), 4)}
    if stepper is not None:
        stepper.close()
    obs_dim = env.env.observation_space.shape[0]  # type: ignore[index]
    data = {
        "observations": np.array(observations, dtype=np.float32).reshape(-1, obs_dim),
        "target_velocity": np.array(targets, dtype=np.float32).reshape(-1, n_axes),
        "positions": np.array(positions, dtype=np.float32).reshape(-1, n_axes),
        "tracking_error": np.array(errors, dtype=np.float32).reshape(-1, n_axes),
    }
    report = {"tolerance": tolerance, "episodes_per_target": episodes_per_target, "warmup_steps": warmup,
              "targets_kept": len(grid) - len(dropped), "targets_total": len(grid),
              "dropped_targets": dropped, "per_target": per_target, "rotated": rotate, "speed_only": speed_only}
    return data, report


def reference_rollouts(env_id: str, model: Any, targets: np.ndarray, episode_steps: int = 1000,
                       seed: int = 0, rotate: bool = False, env_kwargs: Optional[Dict[str, Any]] = None,
                       max_tilt: Optional[float] = None, speed_only: bool = False) -> Dict[str, np.ndarray]:
    """The last ``metrics.LAST_FRACTION`` of one episode of the zero-action policy and one of the expert
    per target ``(k, axes)``: the steps LGR reads, for the reference scores of :meth:`TargetStates.reference_scores`.
    A rotating expert's episode runs along +x at the target's speed and its steps are turned to the
    target's direction, as :func:`collect_target_states` turns the states (``speed_only``: by the angle that takes
    the mean velocity of those steps onto it, one turn for the whole segment). ``env_kwargs`` and ``max_tilt``:
    the expert's training env, as for :func:`collect_target_states`.

    :return: ``reference_zero_observations`` ``(L, obs_dim)`` and ``reference_zero_positions`` ``(L, axes)``;
        ``reference_expert_observations`` / ``_positions`` (the targets' segments one after the other) and
        ``reference_expert_lengths`` ``(k,)``.
    """
    layout = velocity_layout(env_id)
    env = _expert_env(env_id, model, rotate, max_tilt, speed_only, max_episode_steps=episode_steps, **(env_kwargs or {}))
    stepper = TurnedStepper(env_id, **(env_kwargs or {})) if rotate else None

    def last(policy: Any, target: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        velocity, angle = _direction(target) if rotate and policy is not None else (target, 0.0)
        trace, _ = _episode(env, policy, velocity, seed)
        steps: List[_Step] = metrics.last_steps(trace)  # type: ignore[arg-type,assignment]  # a list slices as an array does
        if speed_only and policy is not None and np.any(target):
            mean = np.mean([s.observation for s in steps], axis=0, keepdims=True)
            angle = float(_turn_angles(mean, target, layout.obs_indices)[0])
        return _turned(steps, stepper if angle else None, angle, layout.position_keys)

    zero_obs, zero_pos = last(None, np.asarray(targets[0]))
    expert = [last(model, np.asarray(t)) for t in targets]
    if stepper is not None:
        stepper.close()
    return {"reference_zero_observations": zero_obs, "reference_zero_positions": zero_pos,
            "reference_expert_observations": np.concatenate([o for o, _ in expert]),
            "reference_expert_positions": np.concatenate([p for _, p in expert]),
            "reference_expert_lengths": np.array([len(o) for o, _ in expert], dtype=np.int64)}


def probe_expert(env_id: str, model: Any, targets: np.ndarray, episode_steps: int = 1000, seed: int = 0,
                 env_kwargs: Optional[Dict[str, Any]] = None, max_tilt: Optional[float] = None,
                 speed_only: bool = False) -> List[Dict[str, Any]]:
    """Where an expert stands: one deterministic episode per asked velocity ``targets`` ``(k, axes)`` in
    its training env (``env_kwargs``, ``max_tilt``, ``speed_only``: its errors are of the speed), as ``collect``
    rolls it out but without turning or keeping anything.

    :return: per target: ``steps``, ``fell`` (ended by a termination), ``mean_velocity_error`` (mean
        ``|v - v*|`` per axis of the info velocity over the episode's second half, m/s) and ``within_tolerance``
        (the share of those steps whose observation's velocity is within :data:`TOLERANCES` of the target).
    """
    layout = velocity_layout(env_id)
    env = _expert_env(env_id, model, False, max_tilt, speed_only, max_episode_steps=episode_steps, **(env_kwargs or {}))
    tolerance = TOLERANCES[len(layout.info_keys)]
    errors_of = state_speed_errors if speed_only else state_velocity_errors
    rows = []
    for target in np.asarray(targets, dtype=np.float32):
        trace, fell = _episode(env, model, target, seed)
        steady = trace[len(trace) // 2:]
        errors = errors_of(np.array([s.observation for s in steady], dtype=np.float32),
                           np.tile(target, (len(steady), 1)), layout.obs_indices)
        rows.append({"target": target.tolist(), "steps": len(trace), "fell": fell,
                     "mean_velocity_error": np.mean([s.velocity_error for s in steady], axis=0).round(3).tolist(),
                     "within_tolerance": round(float(np.mean(errors <= tolerance)), 3)})
    return rows


def save_target_states(path: pathlib.Path, env_id: str, data: Dict[str, Any], metadata: Dict[str, Any]) -> None:
    """Write a versioned set (compressed): arrays plus ``metadata`` (JSON) with env id, layout, budget, errors."""
    layout = velocity_layout(env_id)
    meta = {
        "format_version": FORMAT_VERSION,
        "env_id": env_id,
        "velocity_obs_indices": list(layout.obs_indices),
        "velocity_info_keys": list(layout.info_keys),
        "position_info_keys": list(layout.position_keys),
        "observation_layout": f"{env_id} default observation ({data['observations'].shape[1]} values)",
        "mean_tracking_error": float(np.mean(data["tracking_error"])) if len(data["tracking_error"]) else None,
        **metadata,
    }
    with atomic_open(path) as file:
        np.savez_compressed(file, metadata=np.array(json.dumps(meta)), **data)


#: The reference scores next to LGR: a zero-action policy's and the expert's, on the same targets.
REFERENCE_KEYS = ("LGR_v_zero", "LGR_v_expert", "LGR_z_zero", "LGR_z_expert")


@dataclasses.dataclass
class TargetStates:
    """A loaded set. Shapes: ``observations`` ``(n, obs_dim)``, ``target_velocity`` and ``positions``
    ``(n, axes)``, ``tracking_error`` ``(targets, axes)``; ``metadata`` as saved; ``reference``: the
    arrays of :func:`reference_rollouts` (empty for a set without them)."""

    observations: np.ndarray
    target_velocity: np.ndarray
    positions: np.ndarray
    tracking_error: np.ndarray
    metadata: Dict[str, Any]
    reference: Dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def velocity_obs_indices(self) -> List[int]:
        return list(self.metadata["velocity_obs_indices"])

    def goal_features(self, goal_indices: Optional[Sequence[int]] = None,
                      goal_info_keys: Optional[Sequence[str]] = None, observations: Optional[np.ndarray] = None,
                      positions: Optional[np.ndarray] = None) -> np.ndarray:
        """g(s) as a LatentGoalWrapper with these settings computes it, for each target state (or for the
        given ``observations`` / ``positions`` of other states of this env)."""
        observations = self.observations if observations is None else observations
        positions = self.positions if positions is None else positions
        if goal_info_keys is not None:
            keys = list(self.metadata["position_info_keys"])
            missing = [k for k in goal_info_keys if k not in keys]
            if missing:
                raise ValueError(f"goal_info_keys: {missing} are not stored in the target states (stored: {keys})")
            return positions[:, [keys.index(k) for k in goal_info_keys]]
        if goal_indices is not None:
            return observations[:, list(goal_indices)]
        return observations

    def reference_scores(self, chosen: Optional[np.ndarray] = None, discriminator: Any = None,
                         goal_indices: Optional[Sequence[int]] = None,
                         goal_info_keys: Optional[Sequence[str]] = None) -> Dict[str, Optional[float]]:
        """LGR_v(s) and LGR(z) of the zero-action policy and of the expert on the target states ``chosen``
        (indices, all by default), with the definitions of :mod:`sb3_vgcrl.metrics` applied to the stored
        last steps of their episodes. LGR(z) needs the model's q (``discriminator``: z* = mode q(z | g(s*))
        against mode q(z | g(s_t))); without it, or for a set without reference rollouts, those are None.
        """
        scores: Dict[str, Optional[float]] = dict.fromkeys(REFERENCE_KEYS)
        if not self.reference:
            return scores
        chosen = np.arange(len(self.observations)) if chosen is None else np.asarray(chosen)
        targets = np.unique(self.target_velocity, axis=0)
        ends = np.cumsum(self.reference["reference_expert_lengths"])
        segments: Dict[str, List[Tuple[np.ndarray, np.ndarray]]] = {"zero": [], "expert": []}
        for i in chosen:
            k = int(np.flatnonzero((targets == self.target_velocity[i]).all(axis=1))[0])
            start = ends[k] - self.reference["reference_expert_lengths"][k]
            segments["expert"].append((self.reference["reference_expert_observations"][start:ends[k]],
                                       self.reference["reference_expert_positions"][start:ends[k]]))
            segments["zero"].append((self.reference["reference_zero_observations"], self.reference["reference_zero_positions"]))
        z_star = None if discriminator is None else \
            metrics.target_latents(discriminator, self.goal_features(goal_indices, goal_info_keys)[chosen])
        for name, parts in segments.items():
            goals = [self.goal_features(goal_indices, goal_info_keys, o, p) for o, p in parts]
            episodes = metrics.Rollouts(np.zeros((len(parts), 0)) if z_star is None else z_star, goals,
                                        [o for o, _ in parts], [p for _, p in parts])
            scores[f"LGR_v_{name}"] = metrics.velocity_goal_reaching(episodes, self.observations[chosen],
                                                                     self.velocity_obs_indices, last_fraction=1.0)
            if discriminator is not None:
                scores[f"LGR_z_{name}"] = metrics.latent_goal_reaching(episodes, discriminator, last_fraction=1.0)
        return scores


def available_target_states() -> List[str]:
    folder = importlib.resources.files("sb3_vgcrl.data")
    return sorted(p.name[len("target_states_"):-len(".npz")] for p in folder.iterdir()
                  if p.name.startswith("target_states_") and p.name.endswith(".npz"))


def load_target_states(name_or_path: str) -> TargetStates:
    """A shipped set by env id (``"HalfCheetah-v4"``), or a ``.npz`` file by path."""
    path = pathlib.Path(name_or_path)
    if not (path.suffix == ".npz" and path.is_file()):
        if name_or_path not in available_target_states():
            raise ValueError(f"target states: no set named {name_or_path!r}; available: "
                             f"{', '.join(available_target_states()) or 'none'} (or give a .npz path)")
        path = pathlib.Path(str(importlib.resources.files("sb3_vgcrl.data").joinpath(f"target_states_{name_or_path}.npz")))
    with np.load(path) as data:
        metadata = json.loads(str(data["metadata"]))
        if metadata.get("format_version") not in READABLE_FORMATS:
            raise ValueError(f"target states: {path} has format {metadata.get('format_version')}, "
                             f"expected one of {READABLE_FORMATS}")
        reference = {key: data[key] for key in data.files if key.startswith("reference_")}
        return TargetStates(data["observations"], data["target_velocity"], data["positions"], data["tracking_error"],
                            metadata, reference)


def target_states_for(env_id: str, name: Optional[str] = None) -> Optional[TargetStates]:
    """The set to judge ``env_id`` on: ``name`` (a shipped set or a ``.npz`` path), or by default
    the set shipped for ``env_id`` (None when there is none).

    :raises ValueError: an unknown set, or an env without a velocity layout (LGR_v needs one).
    """
    if name is None:
        if env_id not in available_target_states():
            return None
        name = env_id
    states = load_target_states(name)
    velocity_layout(env_id)
    return states


def checkpoint_budget(model_path: pathlib.Path) -> Dict[str, Any]:
    """What ``experts train``'s sidecar would say of a checkpoint, read from the ``progress.json`` beside it when
    that names this checkpoint (its steps, seconds and task; whether it rotates is not recorded there, but a
    ``speed_only`` expert always does); else ``{}``."""
    progress_file = model_path.parent / "progress.json"
    if not progress_file.is_file():
        return {}
    progress = json.loads(progress_file.read_text())
    if progress.get("checkpoint") != model_path.name:
        return {}
    task = recorded_task(progress)
    return {"n_timesteps": progress["num_timesteps"], "seconds": progress["seconds"], "checkpoint": model_path.name,
            "train_env_kwargs": task["env_kwargs"], "max_tilt": task["max_tilt"], "penalty_beta": task["penalty_beta"],
            "ctrl_cost_weight": task["ctrl_cost_weight"], "speed_only": task["speed_only"],
            "alive_bonus": task.get("alive_bonus"), "refill_steps": progress.get("refill_steps", 0)}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.experts", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train_p = sub.add_parser("train", help="train a velocity-conditioned expert with SB3 SAC")
    collect_p = sub.add_parser("collect", help="roll an expert out and save the target states")
    probe_p = sub.add_parser("probe", help="one episode per training speed of an expert's newest checkpoint: "
                                           "how long it stays up and how well it tracks")
    for p in (train_p, collect_p, probe_p):
        p.add_argument("--env", required=True, choices=sorted(VELOCITY_LAYOUTS))
        p.add_argument("--seed", type=int, default=0)
    probe_p.add_argument("--checkpoints", type=pathlib.Path, required=True, help="an expert's checkpoint folder")
    probe_p.add_argument("--rotate", action="store_true", help="the expert trains with --rotate (its speeds along +x)")
    probe_p.add_argument("--max-speed", type=float, default=None, help="with --rotate: its --max-speed")
    probe_p.add_argument("--episode-steps", type=int, default=1000)
    train_p.add_argument("-n", "--n-timesteps", type=int, default=100_000)
    train_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="expert .zip")
    train_p.add_argument("--learning-starts", type=int, default=10_000)
    train_p.add_argument("--save-freq", type=int, default=10_000, help="checkpoint every N steps (the same command continues)")
    train_p.add_argument("--refill-steps", type=int, default=REFILL_STEPS,
                         help="continuing a checkpoint without its replay buffer: steps of its policy that refill it first")
    train_p.add_argument("--checkpoints", type=pathlib.Path, default=None,
                         help="checkpoint folder (default: next to --out, <out>_checkpoints)")
    train_p.add_argument("--rotate", action="store_true",
                         help="x-y robots: train on the grid's speeds along +x only; collect rotates the states "
                              "about the vertical axis to each target's direction")
    train_p.add_argument("--max-speed", type=float, default=None, help="with --rotate: train on speeds up to this (m/s)")
    train_p.add_argument("--no-termination", action="store_true",
                         help="train without the env's termination on falling (terminate_when_unhealthy=False: "
                              "a fall is no way out, and trying to move no risk); collect rolls out in the same env")
    train_p.add_argument("--max-tilt", type=float, default=None,
                         help="free-root robots: also end an episode when the torso tilts more than this many degrees "
                              "from the vertical (90: on its side or back, where an Ant cannot get up)")
    train_p.add_argument("--alive-bonus", default="1", help="reward per step alive, or 'auto': 1 + the largest Huber "
                         "penalty of standing still, so that falling never pays, or 'per-target': 1 + that penalty "
                         "on the episode's own target, so that standing still earns exactly 1 on every target")
    train_p.add_argument("--penalty-beta", type=float, default=1.0,
                         help="m/s where the tracking penalty turns from quadratic to linear (small: about |v* - v|)")
    train_p.add_argument("--speed-only", action="store_true",
                         help="with --rotate: track the speed in any direction (collect turns each state by its own "
                              "velocity's direction onto its target's)")
    train_p.add_argument("--ctrl-cost", default="0", help="weight w of a control cost w sum(action^2) in the reward, "
                         "or 'env': the env's own weight (Ant-v4 0.5)")
    collect_p.add_argument("--model", type=pathlib.Path, required=True, help="expert .zip from 'train'")
    collect_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="target-state .npz")
    collect_p.add_argument("--states-per-target", type=int, default=STATES_PER_TARGET)
    collect_p.add_argument("--episode-steps", type=int, default=1000)
    collect_p.add_argument("--tolerance", type=float, default=None,
                           help="m/s a kept state's own velocity may be off its target (default 0.15 for x, 0.3 for x-y)")
    collect_p.add_argument("--episodes-per-target", type=int, default=5)
    collect_p.add_argument("--rotate", action="store_true",
                           help="the expert was trained with --rotate (read from its .json sidecar when there is one; "
                                "a checkpoint's task is read from the progress.json beside it)")
    collect_p.add_argument("--max-expert-ratio", type=float, default=1.0,
                           help="write no set on whose targets the expert's LGR_v(s) is not below this share of a "
                                "zero-action policy's (1: the expert must beat standing still)")
    collect_p.add_argument("--min-targets", type=int, default=2,
                           help="write no set that keeps fewer targets (one target at rest scores a motionless agent perfect)")
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)

    if args.command == "train":
        n_axes = len(velocity_layout(args.env).info_keys)
        if args.rotate and n_axes != 2:
            parser.error(f"--rotate: {args.env} has {n_axes} velocity axis; rotation needs the two of x-y")
        if args.max_speed is not None and not args.rotate:
            parser.error("--max-speed: only with --rotate")
        if args.speed_only and not args.rotate:
            parser.error("--speed-only: only with --rotate (its states are turned onto their targets)")
        try:
            alive_bonus: Union[float, str] = args.alive_bonus if args.alive_bonus in ALIVE_BONUS_RULES else float(args.alive_bonus)
        except ValueError:
            parser.error(f"--alive-bonus: {args.alive_bonus!r} is neither a number nor one of {', '.join(ALIVE_BONUS_RULES)}")
        if not args.penalty_beta > 0:
            parser.error(f"--penalty-beta: {args.penalty_beta:g}; allowed: a positive speed (m/s)")
        ctrl_cost: Union[float, str] = args.ctrl_cost
        if ctrl_cost != "env":
            try:
                ctrl_cost = float(args.ctrl_cost)
            except ValueError:
                ctrl_cost = float("nan")  # refused below
            if not ctrl_cost >= 0:
                parser.error(f"--ctrl-cost: {args.ctrl_cost!r}; allowed: a weight >= 0 or 'env'")
        if args.max_tilt is not None and not 0 < args.max_tilt <= 180:
            parser.error(f"--max-tilt: {args.max_tilt:g} degrees; allowed: more than 0, at most 180")
        targets = speeds_along_x(args.max_speed) if args.rotate else None
        env_kwargs = {"terminate_when_unhealthy": False} if args.no_termination else {}
        robot = gym.make(args.env)  # what the flags below ask of the env, checked before any long work
        if ctrl_cost == "env" and not hasattr(robot.unwrapped, "_ctrl_cost_weight"):
            parser.error(f"--ctrl-cost env: {args.env} has no control cost weight of its own")
        if env_kwargs and not hasattr(robot.unwrapped, "_terminate_when_unhealthy"):
            parser.error(f"--no-termination: {args.env} has no termination on falling to turn off")
        if args.max_tilt is not None and not has_free_root(robot):
            parser.error(f"--max-tilt: {args.env}'s robot has no free root joint whose tilt it could read")
        robot.close()
        try:
            model, seconds = train_expert(args.env, args.n_timesteps, args.out, seed=args.seed, verbose=1,
                                          save_freq=args.save_freq, targets=targets, alive_bonus=alive_bonus,
                                          checkpoints=args.checkpoints, env_kwargs=env_kwargs, max_tilt=args.max_tilt,
                                          penalty_beta=args.penalty_beta, ctrl_cost=ctrl_cost, speed_only=args.speed_only,
                                          refill_steps=args.refill_steps,
                                          learning_starts=args.learning_starts)
        except ExpertStopped as stopped:
            print(f"{stopped}; checkpoint {stopped.checkpoint or 'none yet'}; the same command continues from it",
                  file=sys.stderr)
            return 128 + int(stopped.signum)
        task = model.get_env()  # what it trained on, for the record
        assert task is not None
        meta = {"env_id": args.env, "n_timesteps": int(model.num_timesteps), "seconds": round(seconds, 1), "seed": args.seed,
                "learning_starts": args.learning_starts, "algorithm": "LeanSAC (SB3 SAC's update), SB3 defaults",
                "expert_obs_dim": _model_obs_dim(args.env, model), "rotate": bool(args.rotate),
                "train_env_kwargs": env_kwargs, "max_tilt": args.max_tilt, "penalty_beta": args.penalty_beta,
                "ctrl_cost_weight": task.get_attr("ctrl_cost_weight")[0], "speed_only": bool(args.speed_only),
                "train_targets": task.get_attr("targets")[0].tolist(), "alive_bonus": task.get_attr("alive_bonus")[0]}
        with atomic_open(args.out.with_suffix(".json"), "w") as file:
            file.write(json.dumps(meta, indent=2) + "\n")
        print(f"expert: {args.out} ({args.n_timesteps} steps, {seconds:.0f} s)")
        return 0
    if args.command == "probe":
        progress_file = args.checkpoints / "progress.json"
        if not progress_file.is_file():
            print(f"error: --checkpoints: no progress.json in {args.checkpoints}", file=sys.stderr)
            return 2
        progress = json.loads(progress_file.read_text())
        recorded = recorded_task(progress)
        model = SAC.load(args.checkpoints / progress["checkpoint"], device="cpu")
        targets = speeds_along_x(args.max_speed) if args.rotate else target_velocities(len(velocity_layout(args.env).info_keys))
        print(f"{progress['checkpoint']} ({progress['num_timesteps']} steps, {progress['seconds']:.0f} s), "
              f"env kwargs {recorded['env_kwargs']}, max tilt {recorded['max_tilt']}:")
        for row in probe_expert(args.env, model, targets, args.episode_steps, args.seed, recorded["env_kwargs"], recorded["max_tilt"],
                                recorded["speed_only"]):
            print(f"  v* {','.join(f'{v:.2f}' for v in row['target'])}: {row['steps']} steps"
                  f"{' (fell)' if row['fell'] else ''}, mean |v - v*| {row['mean_velocity_error']} m/s, "
                  f"{100 * row['within_tolerance']:.0f} % of the second half within tolerance")
        return 0
    if not args.model.is_file():
        print(f"error: --model: no file {args.model}", file=sys.stderr)
        return 2
    model = SAC.load(args.model, device="cpu")
    sidecar = args.model.with_suffix(".json")
    budget = json.loads(sidecar.read_text()) if sidecar.is_file() else checkpoint_budget(args.model)
    rotate = bool(args.rotate or budget.get("rotate", False) or budget.get("speed_only", False))
    started = time.time()
    rollout_env: Dict[str, Any] = {"env_kwargs": budget.get("train_env_kwargs") or {}, "max_tilt": budget.get("max_tilt"),
                                   "speed_only": bool(budget.get("speed_only", False))}
    data, report = collect_target_states(args.env, model, args.states_per_target, args.episode_steps, args.seed,
                                         args.tolerance, args.episodes_per_target, rotate=rotate, **rollout_env)
    if report["targets_kept"] < args.min_targets:
        print(f"error: {report['targets_kept']} target(s) of {args.env} have {args.states_per_target} states within "
              f"{report['tolerance']} m/s, fewer than --min-targets {args.min_targets}: nothing written", file=sys.stderr)
        return 1
    kept = np.unique(data["target_velocity"], axis=0)
    data.update(reference_rollouts(args.env, model, kept, args.episode_steps, args.seed, rotate=rotate, **rollout_env))
    metadata = {
        "expert": "one SAC policy conditioned on the target velocity, trained across all targets" if not rotate else
                  "one SAC policy conditioned on the target speed along +x (the grid's 2-D speeds); its steady-gait "
                  "states turned about the vertical axis to each target's direction (sb3_vgcrl.envs.rotation)"
                  if not rollout_env["speed_only"] else
                  "one SAC policy conditioned on the target speed, in any direction (the grid's 2-D speeds); each "
                  "steady-gait state at its target's speed turned about the vertical axis so that its own velocity "
                  "points in its target's direction (sb3_vgcrl.envs.rotation)",
        "expert_train_targets": budget.get("train_targets"), "expert_alive_bonus": budget.get("alive_bonus"),
        "expert_penalty_beta": budget.get("penalty_beta"), "expert_speed_only": budget.get("speed_only", False),
        "expert_train_env_kwargs": budget.get("train_env_kwargs"), "expert_max_tilt": budget.get("max_tilt"),
        "expert_env_id": budget.get("env_id"), "expert_obs_dim": budget.get("expert_obs_dim"),
        "expert_budget_timesteps": budget.get("n_timesteps"), "expert_train_seconds": budget.get("seconds"),
        "expert_checkpoint": budget.get("checkpoint"),
        "states_per_target": args.states_per_target, "episode_steps": args.episode_steps, "seed": args.seed,
        "collection": report, "collect_seconds": None, "velocity_obs_indices": list(velocity_layout(args.env).obs_indices),
        "tracking_error_per_target": {",".join(f"{v:g}" for v in t): e.tolist() for t, e in zip(kept, data["tracking_error"])},
    }
    states = TargetStates(data["observations"], data["target_velocity"], data["positions"], data["tracking_error"],
                          metadata, {k: v for k, v in data.items() if k.startswith("reference_")})
    metadata["reference_scores"] = {k: v for k, v in states.reference_scores().items() if v is not None}
    refs = metadata["reference_scores"]
    if not refs["LGR_v_expert"] < args.max_expert_ratio * refs["LGR_v_zero"]:
        print(f"error: on the {len(kept)} kept targets of {args.env} the expert's LGR_v(s) {refs['LGR_v_expert']:.3f} is not below "
              f"{args.max_expert_ratio:g} x a zero-action policy's {refs['LGR_v_zero']:.3f} (--max-expert-ratio): "
              "these states would not tell reaching from standing still; nothing written", file=sys.stderr)
        return 1
    metadata["reference_episode_steps"] = args.episode_steps
    metadata["collect_seconds"] = round(time.time() - started, 1)
    save_target_states(args.out, args.env, data, metadata)
    print(f"{len(data['observations'])} target states ({report['targets_kept']}/{report['targets_total']} targets within "
          f"{report['tolerance']} m/s) -> {args.out}; LGR_v(s) of a zero-action policy {refs['LGR_v_zero']:.3f}, "
          f"of the expert {refs['LGR_v_expert']:.3f}; dropped: {report['dropped_targets'] or 'none'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
