"""Expert target states for latent goal reaching (the paper's appendix D.2).

A single SAC expert conditioned on the target velocity (the target is appended to its
observation) is trained across all targets, instead of 49 separate experts (the paper's
route, too costly on 2 CPU cores). Its rollouts give 6 states per target velocity, saved
to a versioned ``.npz`` with the target of each state, the observation layout, the budget
and how well the expert tracked each target.

    python -m sb3_vgcrl.experts train   --env HalfCheetah-v4 -n 50000 -o experts/HalfCheetah-v4.zip
    python -m sb3_vgcrl.experts collect --env HalfCheetah-v4 --model experts/HalfCheetah-v4.zip \\
        -o sb3_vgcrl/data/target_states_HalfCheetah-v4.npz

``load_target_states("HalfCheetah-v4")`` loads a set shipped in the package.
"""

import argparse
import dataclasses
import importlib.resources
import itertools
import json
import pathlib
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.monitor import Monitor

from sb3_vgcrl.atomic import atomic_open, with_suffix
from sb3_vgcrl.envs.layouts import VELOCITY_LAYOUTS, VelocityLayout, velocity_layout

FORMAT_VERSION = 1
TARGET_SPEEDS = (-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0)
STATES_PER_TARGET = 6


def target_velocities(n_axes: int) -> np.ndarray:
    """Every target in ``TARGET_SPEEDS^n_axes``: ``(7, 1)`` or ``(49, 2)``."""
    return np.array(list(itertools.product(TARGET_SPEEDS, repeat=n_axes)), dtype=np.float32)


def huber(x: np.ndarray, delta: float = 1.0) -> np.ndarray:
    abs_x = np.abs(x)
    return np.where(abs_x <= delta, 0.5 * x**2, delta * (abs_x - 0.5 * delta))


class TargetVelocityWrapper(gym.Wrapper):
    """The target-velocity task: reward ``alive_bonus - sum_axes Huber(v_target - v)``.

    The target is drawn from ``TARGET_SPEEDS^axes`` at each reset (or given as
    ``options["target_velocity"]``) and appended to the observation. The alive bonus
    (decision, default 1) keeps the reward of staying up positive, so the env's own
    termination on falling is a penalty, not a way out.
    """

    def __init__(self, env: gym.Env, layout: VelocityLayout, alive_bonus: float = 1.0):
        super().__init__(env)
        self.layout, self.alive_bonus = layout, float(alive_bonus)
        self.targets = target_velocities(len(layout.info_keys))
        assert isinstance(env.observation_space, spaces.Box), "a Box observation"
        low, high = env.observation_space.low, env.observation_space.high
        speed = max(abs(s) for s in TARGET_SPEEDS)
        n_axes = len(layout.info_keys)
        self.observation_space = spaces.Box(np.concatenate([low, np.full(n_axes, -speed)]).astype(np.float32),
                                            np.concatenate([high, np.full(n_axes, speed)]).astype(np.float32),
                                            dtype=np.float32)
        self.target = self.targets[0]

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if options is not None and options.get("target_velocity") is not None:
            self.target = np.asarray(options["target_velocity"], dtype=np.float32).reshape(len(self.layout.info_keys))
        else:
            self.target = self.targets[self.np_random.integers(len(self.targets))]
        return self._obs(obs), info

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self.target]).astype(np.float32)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        velocity = np.array([info[key] for key in self.layout.info_keys])
        info["velocity_error"] = np.abs(self.target - velocity)
        reward = self.alive_bonus - float(huber(self.target - velocity).sum())
        return self._obs(obs), reward, terminated, truncated, info


def make_task_env(env_id: str, **kwargs: Any) -> TargetVelocityWrapper:
    return TargetVelocityWrapper(gym.make(env_id, **kwargs), velocity_layout(env_id))


def train_expert(env_id: str, n_timesteps: int, out: pathlib.Path, seed: int = 0, verbose: int = 0,
                 **sac_kwargs: Any):
    """SB3 SAC (default hyperparameters) on the target-velocity task; saved to ``out``."""
    model = SAC("MlpPolicy", Monitor(make_task_env(env_id)), seed=seed, verbose=verbose, **sac_kwargs)
    start = time.time()
    model.learn(n_timesteps, progress_bar=False)
    with atomic_open(with_suffix(out, "zip")) as file:
        model.save(file)  # type: ignore[arg-type]  # a binary file
    return model, time.time() - start


def collect_target_states(env_id: str, model, states_per_target: int = STATES_PER_TARGET, episode_steps: int = 1000,
                          seed: int = 0) -> Dict[str, Any]:
    """Roll the expert out once per target velocity and sample states from the second half.

    :return: arrays ``observations`` ``(n, obs_dim)`` (the env's own observation, without the
        target), ``target_velocity`` ``(n, axes)``, ``positions`` ``(n, axes)`` (torso x(-y)),
        ``tracking_error`` ``(targets, axes)`` (mean |v - v_target| over each episode's second half).
    """
    layout = velocity_layout(env_id)
    env = make_task_env(env_id, max_episode_steps=episode_steps)
    rng = np.random.default_rng(seed)
    observations, targets, positions, errors = [], [], [], []
    for index, target in enumerate(env.targets):
        obs, _ = env.reset(seed=seed + index, options={"target_velocity": target})
        trajectory, pos, errs = [], [], []
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            trajectory.append(obs[: -len(target)])
            pos.append([info[key] for key in layout.position_keys])
            errs.append(info["velocity_error"])
            done = terminated or truncated
        half = len(trajectory) // 2
        chosen = rng.choice(np.arange(half, len(trajectory)), size=states_per_target, replace=len(trajectory) - half < states_per_target)
        observations += [trajectory[i] for i in chosen]
        positions += [pos[i] for i in chosen]
        targets += [target] * states_per_target
        errors.append(np.mean(errs[half:], axis=0))
    return {
        "observations": np.array(observations, dtype=np.float32),
        "target_velocity": np.array(targets, dtype=np.float32),
        "positions": np.array(positions, dtype=np.float32),
        "tracking_error": np.array(errors, dtype=np.float32),
    }


def save_target_states(path: pathlib.Path, env_id: str, data: Dict[str, Any], metadata: Dict[str, Any]) -> None:
    """Write a versioned set: arrays plus ``metadata`` (JSON) with env id, layout, budget, errors."""
    layout = velocity_layout(env_id)
    meta = {
        "format_version": FORMAT_VERSION,
        "env_id": env_id,
        "velocity_obs_indices": list(layout.obs_indices),
        "velocity_info_keys": list(layout.info_keys),
        "position_info_keys": list(layout.position_keys),
        "observation_layout": f"{env_id} default observation ({data['observations'].shape[1]} values)",
        "mean_tracking_error": float(np.mean(data["tracking_error"])),
        **metadata,
    }
    with atomic_open(path) as file:
        np.savez(file, metadata=np.array(json.dumps(meta)), **data)


@dataclasses.dataclass
class TargetStates:
    """A loaded set. Shapes: ``observations`` ``(n, obs_dim)``, ``target_velocity`` and ``positions``
    ``(n, axes)``, ``tracking_error`` ``(targets, axes)``; ``metadata`` as saved."""

    observations: np.ndarray
    target_velocity: np.ndarray
    positions: np.ndarray
    tracking_error: np.ndarray
    metadata: Dict[str, Any]

    @property
    def velocity_obs_indices(self) -> List[int]:
        return list(self.metadata["velocity_obs_indices"])

    def goal_features(self, goal_indices: Optional[Sequence[int]] = None,
                      goal_info_keys: Optional[Sequence[str]] = None) -> np.ndarray:
        """g(s*) for each target state, as a LatentGoalWrapper with these settings computes it."""
        if goal_info_keys is not None:
            keys = list(self.metadata["position_info_keys"])
            missing = [k for k in goal_info_keys if k not in keys]
            if missing:
                raise ValueError(f"goal_info_keys: {missing} are not stored in the target states (stored: {keys})")
            return self.positions[:, [keys.index(k) for k in goal_info_keys]]
        if goal_indices is not None:
            return self.observations[:, list(goal_indices)]
        return self.observations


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
        if metadata.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"target states: {path} has format {metadata.get('format_version')}, expected {FORMAT_VERSION}")
        return TargetStates(data["observations"], data["target_velocity"], data["positions"], data["tracking_error"],
                            metadata)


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


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.experts", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train_p = sub.add_parser("train", help="train a velocity-conditioned expert with SB3 SAC")
    collect_p = sub.add_parser("collect", help="roll an expert out and save the target states")
    for p in (train_p, collect_p):
        p.add_argument("--env", required=True, choices=sorted(VELOCITY_LAYOUTS))
        p.add_argument("--seed", type=int, default=0)
    train_p.add_argument("-n", "--n-timesteps", type=int, default=100_000)
    train_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="expert .zip")
    train_p.add_argument("--learning-starts", type=int, default=10_000)
    collect_p.add_argument("--model", type=pathlib.Path, required=True, help="expert .zip from 'train'")
    collect_p.add_argument("-o", "--out", type=pathlib.Path, required=True, help="target-state .npz")
    collect_p.add_argument("--states-per-target", type=int, default=STATES_PER_TARGET)
    collect_p.add_argument("--episode-steps", type=int, default=1000)
    args = parser.parse_args(argv)

    if args.command == "train":
        _, seconds = train_expert(args.env, args.n_timesteps, args.out, seed=args.seed,
                                  learning_starts=args.learning_starts)
        meta = {"env_id": args.env, "n_timesteps": args.n_timesteps, "seconds": round(seconds, 1), "seed": args.seed,
                "learning_starts": args.learning_starts}
        with atomic_open(args.out.with_suffix(".json"), "w") as file:
            file.write(json.dumps(meta, indent=2) + "\n")
        print(f"expert: {args.out} ({args.n_timesteps} steps, {seconds:.0f} s)")
        return 0
    if not args.model.is_file():
        print(f"error: --model: no file {args.model}", file=sys.stderr)
        return 2
    model = SAC.load(args.model, device="cpu")
    data = collect_target_states(args.env, model, args.states_per_target, args.episode_steps, args.seed)
    sidecar = args.model.with_suffix(".json")
    budget = json.loads(sidecar.read_text()) if sidecar.is_file() else {}
    save_target_states(args.out, args.env, data, {
        "expert": "one SAC policy conditioned on the target velocity, trained across all targets",
        "expert_budget_timesteps": budget.get("n_timesteps"), "expert_train_seconds": budget.get("seconds"),
        "states_per_target": args.states_per_target, "episode_steps": args.episode_steps, "seed": args.seed,
        "tracking_error_per_target": {",".join(f"{v:g}" for v in t): e.tolist()
                                      for t, e in zip(target_velocities(data["target_velocity"].shape[1]),
                                                      data["tracking_error"])},
    })
    print(f"{len(data['observations'])} target states -> {args.out}; mean |v - v*| = {np.mean(data['tracking_error']):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
