"""Rolling a trained expert out: the target states it reaches, its reference episodes, and probes
(``experts collect`` and ``experts probe``)."""

import dataclasses
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from sb3_vgcrl import metrics
from sb3_vgcrl.envs.layouts import velocity_layout
from sb3_vgcrl.envs.rotation import TurnedStepper
from sb3_vgcrl.experts.training import STATES_PER_TARGET, TargetVelocityWrapper, make_task_env, speeds_along_x, target_velocities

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


def model_obs_dim(env_id: str, model: Any) -> int:
    """How many env observation entries ``model`` (an expert) reads: its input less the target."""
    return int(model.observation_space.shape[0]) - len(velocity_layout(env_id).info_keys)


def _expert_env(env_id: str, model: Any, rotate: bool = False, max_tilt: Optional[float] = None,
                speed_only: bool = False, **kwargs: Any) -> TargetVelocityWrapper:
    """The task env whose expert observation has the width ``model`` reads (an expert of either version)."""
    return make_task_env(env_id, obs_dim=model_obs_dim(env_id, model), targets=speeds_along_x() if rotate else None,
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
