"""Evaluation metrics of Choi et al. 2021 (section 5 and appendix D.2): F, LGR(z), LGR_v(s), and state coverage (ours).

All rollouts run the deterministic policy in a ``DummyVecEnv`` of up to ``batch_envs``
copies of the env, one latent each, so that the policy and q see whole batches; an env
stops being read after its first episode. Results are deterministic given ``seed``.
The definitions: :func:`evaluate_metrics`.
"""

import dataclasses
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_vgcrl.envs import layouts
from sb3_vgcrl.posterior import Posterior, intrinsic_reward
from sb3_vgcrl.priors import Prior
from sb3_vgcrl.wrapper import LatentGoalWrapper

LAST_FRACTION = 0.1
#: what a run's evaluations record (``evaluations.npz``; F from its returns, the rest by these names), as
#: ``plot curves`` offers them and the sweep reports them
EVALUATION_METRICS = ("F", "LGR_z", "LGR_v", "coverage", "coverage_fine", "distance", "goal_distance", "goal_success")


def intrinsic_objective_of(returns: Sequence[float], lengths: Sequence[int]) -> Tuple[float, float]:
    """F of evaluation episodes and its standard error, nats per step.

    F = sum of intrinsic returns / sum of lengths (the mean return over the mean length); the standard
    error is that of the mean of the per-episode F_i = return_i / length_i (NaN for one episode).
    """
    returns_, lengths_ = np.asarray(returns, dtype=float), np.asarray(lengths, dtype=float)
    per_episode = returns_ / np.maximum(lengths_, 1)
    sem = float(per_episode.std(ddof=1) / np.sqrt(len(per_episode))) if len(per_episode) > 1 else float("nan")
    return float(returns_.sum() / lengths_.sum()), sem


def evaluate_intrinsic(model: Any, eval_env: Any, n_episodes: int, seed: Optional[int],
                       position_keys: Sequence[str] = ()) -> Tuple[float, float, "Rollouts"]:
    """F and its standard error on ``n_episodes`` of SB3's ``evaluate_policy`` (deterministic), the
    eval env seeded with ``seed`` first, and those episodes (:class:`EvaluationEpisodes`): what
    :class:`~sb3_vgcrl.IntrinsicEvalCallback` computes at each evaluation, so that the same model, seed and
    count give the same F and coverage."""
    if seed is not None:
        eval_env.seed(seed)
    model.attach(eval_env)
    episodes = EvaluationEpisodes(eval_env.num_envs, position_keys, maze_of_vec_env(eval_env))
    evaluate_policy(model, eval_env, n_eval_episodes=n_episodes, deterministic=True, callback=episodes.record)
    return (*intrinsic_objective_of(episodes.returns, episodes.lengths), episodes.rollouts())


@dataclasses.dataclass
class Rollouts:
    """One episode per latent. Lists of arrays, one per episode, ``T_i`` steps each:
    ``goals`` ``(T_i, dim_g)`` and ``observations`` ``(T_i, n_obs)`` of the reached states,
    ``positions`` ``(T_i, axes)`` (torso position from ``info``, empty when absent; in a maze,
    its x-y position), and ``maze``: the env's Gymnasium-Robotics ``Maze`` (None elsewhere)."""

    latents: np.ndarray
    goals: List[np.ndarray]
    observations: List[np.ndarray]
    positions: List[np.ndarray]
    maze: Optional[Any] = None


def rollout(policy: Any, make_env: Callable[[], LatentGoalWrapper], latents: np.ndarray, seed: int = 0,
            max_steps: Optional[int] = None, batch_envs: int = 32, position_keys: Sequence[str] = ()) -> Rollouts:
    """Run ``policy.predict(obs, deterministic=True)`` for one episode per latent ``(n, G)``."""
    goals: List[np.ndarray] = []
    observations: List[np.ndarray] = []
    positions: List[np.ndarray] = []
    maze = None
    for start in range(0, len(latents), batch_envs):
        chunk = latents[start: start + batch_envs]
        vec_env = DummyVecEnv([make_env for _ in chunk])
        maze = layouts.maze_of(vec_env.envs[0])
        vec_env.set_attr("step_reward", "off")  # q is evaluated in batch below, not per step
        vec_env.seed(seed + start)
        vec_env.set_options([{"latent": z} for z in chunk])
        obs = vec_env.reset()
        live = np.ones(len(chunk), dtype=bool)
        trace_g: List[List[np.ndarray]] = [[] for _ in chunk]
        trace_o: List[List[np.ndarray]] = [[] for _ in chunk]
        trace_p: List[List[List[float]]] = [[] for _ in chunk]
        steps = 0
        while live.any() and (max_steps is None or steps < max_steps):
            actions, _ = policy.predict(obs, deterministic=True)
            obs, _, dones, infos = vec_env.step(actions)
            steps += 1
            for i in np.flatnonzero(live):
                reached = _reached(obs, bool(dones[i]), infos[i], int(i))
                trace_g[i].append(reached["achieved_goal"])
                trace_o[i].append(reached["observation"])
                trace_p[i].append(_position(reached, infos[i], maze, position_keys))
                if dones[i]:
                    live[i] = False
        vec_env.close()
        goals += [np.array(t, dtype=np.float32) for t in trace_g]
        observations += [np.array(t, dtype=np.float32) for t in trace_o]
        positions += [np.array(t, dtype=np.float32) for t in trace_p]
    return Rollouts(np.asarray(latents, dtype=np.float32), goals, observations, positions, maze)


def _reached(obs: Any, done: bool, info: Dict[str, Any], i: int) -> Dict[str, np.ndarray]:
    """Env ``i``'s state after a VecEnv step: after a ``done`` the VecEnv has reset, so it is the info's
    ``terminal_observation``."""
    return info["terminal_observation"] if done else {key: value[i] for key, value in obs.items()}


def _position(reached: Dict[str, np.ndarray], info: Dict[str, Any], maze: Optional[Any],
              position_keys: Sequence[str]) -> List[float]:
    """The torso position coverage counts: a maze's x-y (its achieved goal), else the ``info`` entries."""
    if maze is not None:
        return list(reached["achieved_goal"][:2])
    return [info[k] for k in position_keys if k in info]


class EvaluationEpisodes:
    """The episodes of one SB3 ``evaluate_policy`` call, recorded by its per-step ``callback``
    (``callback=episodes.record``): each finished episode's return and length as SB3 counts them
    (the Monitor's ``info["episode"]`` where there is one, else the sum of the rewards), and its reached
    states, so that F, coverage and the rest describe the same episodes.

    :param n_envs: the eval VecEnv's number of envs.
    :param position_keys: ``info`` entries of the torso position (:func:`sb3_vgcrl.envs.layouts.position_keys`).
    :param maze: the env's Gymnasium-Robotics ``Maze`` (its position is the achieved goal's x-y), or None.
    """

    def __init__(self, n_envs: int, position_keys: Sequence[str] = (), maze: Optional[Any] = None):
        self.position_keys, self.maze = tuple(position_keys), maze
        #: intrinsic return and length of every finished episode, in the order they finished
        self.returns: List[float] = []
        self.lengths: List[int] = []
        self._finished: List[Dict[str, list]] = []
        self._running: List[Dict[str, list]] = [self._empty() for _ in range(n_envs)]

    @staticmethod
    def _empty() -> Dict[str, list]:
        return {"rewards": [], "latent": [], "goals": [], "observations": [], "positions": []}

    def record(self, locals_: Dict[str, Any], globals_: Optional[Dict[str, Any]] = None) -> None:
        """One env's step, from ``evaluate_policy``'s callback: its locals ``i``, ``reward``, ``done``, ``info``
        and ``new_observations`` (after a ``done`` the VecEnv has reset: the reached state is the info's
        ``terminal_observation``)."""
        i, done, info = locals_["i"], bool(locals_["done"]), locals_["info"]
        reached = _reached(locals_["new_observations"], done, info, i)
        episode = self._running[i]
        episode["rewards"].append(float(locals_["reward"]))
        episode["latent"] = [reached["desired_goal"]]
        episode["goals"].append(reached["achieved_goal"])
        episode["observations"].append(reached["observation"])
        episode["positions"].append(_position(reached, info, self.maze, self.position_keys))
        if done:
            monitor = info.get("episode")
            self.returns.append(float(monitor["r"]) if monitor else float(np.sum(episode["rewards"])))
            self.lengths.append(int(monitor["l"]) if monitor else len(episode["rewards"]))
            self._finished.append(episode)
            self._running[i] = self._empty()

    def rollouts(self) -> Rollouts:
        """The finished episodes as :class:`Rollouts` (latents ``(n, G)``; goals, observations, positions per episode)."""
        episodes = self._finished
        latents = np.array([e["latent"][0] for e in episodes], dtype=np.float32)
        return Rollouts(latents, [np.array(e["goals"], dtype=np.float32) for e in episodes],
                        [np.array(e["observations"], dtype=np.float32) for e in episodes],
                        [np.array(e["positions"], dtype=np.float32) for e in episodes], self.maze)


def maze_of_vec_env(vec_env: Any) -> Optional[Any]:
    """The Gymnasium-Robotics ``Maze`` of a (wrapped) DummyVecEnv's envs, or None (no maze, or envs in other processes)."""
    envs = vec_env.unwrapped
    return layouts.maze_of(envs.envs[0]) if isinstance(envs, DummyVecEnv) else None


def _torch(x: np.ndarray, posterior: Posterior) -> th.Tensor:
    return th.as_tensor(x, dtype=th.float32, device=posterior.device)


def intrinsic_objective(rollouts: Rollouts, posterior: Posterior, prior: Prior) -> float:
    """F in nats: the mean of ``log q(z | g_t) - log p(z)`` over all steps of all episodes."""
    total, count = 0.0, 0
    with th.no_grad():
        for z, goals in zip(rollouts.latents, rollouts.goals):
            latents = _torch(np.repeat(z[None], len(goals), axis=0), posterior)
            values = intrinsic_reward(posterior, prior, latents, _torch(goals, posterior))
            total, count = total + float(values.sum()), count + len(goals)
    return total / max(count, 1)


def last_steps(values: np.ndarray, fraction: float = LAST_FRACTION) -> np.ndarray:
    """The last ``fraction`` of an episode's steps (at least one): the steps LGR reads."""
    return values[-max(1, int(round(fraction * len(values)))):]


def _rms(difference: np.ndarray) -> np.ndarray:
    """RMS over the last axis."""
    return np.sqrt(np.mean(np.square(difference), axis=-1))


def target_latents(posterior: Posterior, target_goals: np.ndarray) -> np.ndarray:
    """z* = mode q(z | g(s*)) for each target, ``(n, G)``."""
    with th.no_grad():
        return posterior.mode(_torch(target_goals, posterior)).cpu().numpy()


def latent_goal_reaching(rollouts: Rollouts, posterior: Posterior, last_fraction: float = LAST_FRACTION) -> float:
    """LGR(z) for rollouts run on z* = ``rollouts.latents`` (``last_fraction=1`` for episodes already cut to their last steps)."""
    errors = []
    with th.no_grad():
        for z_star, goals in zip(rollouts.latents, rollouts.goals):
            modes = posterior.mode(_torch(last_steps(goals, last_fraction), posterior)).cpu().numpy()
            errors.append(_rms(modes - z_star).mean())
    return float(np.mean(errors))


def velocity_goal_reaching(rollouts: Rollouts, target_observations: np.ndarray, velocity_indices: Sequence[int],
                           last_fraction: float = LAST_FRACTION) -> float:
    """LGR_v(s): RMS over the velocity entries between ``s_t`` and ``s*``, last 10 %, mean over targets."""
    index = list(velocity_indices)
    errors = [_rms(last_steps(obs, last_fraction)[:, index] - s_star[index]).mean()
              for obs, s_star in zip(rollouts.observations, target_observations)]
    return float(np.mean(errors))


@dataclasses.dataclass
class GoalReaching:
    """Episodes run on z* = mode q(z | g*) for goals a user gives (goal features g*, ``(n, goal_dim)``), or (METRA's
    objective) on METRA's zero-shot skill toward g*, recomputed at every step (:class:`TowardGoals`).

    ``final_distance`` and ``last_distance``: the Euclidean distance ``|g_t - g*|`` in goal-feature units
    at the last step, and its mean over the last 10 % of steps (the steps LGR reads), ``(n,)``.
    """

    goals: np.ndarray
    latents: np.ndarray
    final_distance: np.ndarray
    last_distance: np.ndarray
    steps: np.ndarray


class TowardGoals:
    """METRA's zero-shot goal reaching as a policy (Park et al. 2024, section 5): at every step the skill is
    ``z = (phi(g*) - phi(g)) / ||phi(g*) - phi(g)||`` from the goal features g the agent is at, and ``policy``
    acts on it. Env ``i`` of the VecEnv heads for ``goals[i]`` ``(n_envs, goal_dim)``; ``predict`` as SB3's."""

    def __init__(self, representation: Any, goals: np.ndarray, policy: Any):
        self.representation, self.policy = representation, policy
        self.goals = th.as_tensor(np.asarray(goals, dtype=np.float32), device=representation.device)
        #: the skills of the first step, ``(n_envs, G)`` (None before it)
        self.first_latents: Optional[np.ndarray] = None

    def predict(self, obs: Dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> Tuple[np.ndarray, Any]:
        g = th.as_tensor(np.asarray(obs["achieved_goal"], dtype=np.float32), device=self.representation.device)
        z = self.representation.latents_toward(g, self.goals[: len(g)]).cpu().numpy()
        if self.first_latents is None:
            self.first_latents = z
        return self.policy.predict({**obs, "desired_goal": z}, state, episode_start, deterministic)


def reach_goals(model: Any, make_env: Callable[[], LatentGoalWrapper], goals: np.ndarray, seed: int = 0,
                max_steps: Optional[int] = None, policy: Any = None,
                last_fraction: float = LAST_FRACTION) -> GoalReaching:
    """One deterministic episode per goal on ``model.latent_for(goal)`` (``policy``: the model, or its
    observation-normalised wrapper); with METRA's objective on :class:`TowardGoals` (``latents``: the skill of
    the first step)."""
    policy = model if policy is None else policy
    representation = getattr(model, "representation", None)
    if representation is None:
        goals = np.asarray(goals, dtype=np.float32).reshape(-1, model.posterior.goal_dim)
        latents = model.latent_for(goals)
        result = rollout(policy, make_env, latents, seed=seed, max_steps=max_steps)
    else:
        goals = np.asarray(goals, dtype=np.float32).reshape(-1, representation.goal_dim)
        # one chunk: env i heads for goal i; the wrapper's own z (a placeholder) is never read
        placeholder = np.stack([model.prior.sample_numpy(np.random.default_rng(seed))] * len(goals))
        toward = TowardGoals(representation, goals, policy)
        result = rollout(toward, make_env, placeholder, seed=seed, max_steps=max_steps, batch_envs=len(goals))
        latents = toward.first_latents
    distances = [np.linalg.norm(g - goal, axis=-1) for g, goal in zip(result.goals, goals)]
    return GoalReaching(goals, latents, np.array([d[-1] for d in distances]),
                        np.array([last_steps(d, last_fraction).mean() for d in distances]),
                        np.array([len(d) for d in distances]))


def maze_goal_reaching(model: Any, make_env: Callable[[], LatentGoalWrapper], maze: Any, seed: int = 0,
                       max_steps: Optional[int] = None, policy: Any = None) -> Tuple[GoalReaching, np.ndarray]:
    """Zero-shot goal reaching in a maze: :func:`reach_goals` toward the centre of every free cell, and which of
    them end within half a cell of their goal, ``(n_free,)`` bool."""
    reached = reach_goals(model, make_env, layouts.free_cell_centres(maze), seed=seed, max_steps=max_steps,
                          policy=policy)
    return reached, reached_goal(reached.final_distance, maze)


def reached_goal(final_distance: np.ndarray, maze: Any) -> np.ndarray:
    """Whether each episode ended within half a maze cell of its goal (``goal_success``)."""
    return np.asarray(final_distance) < 0.5 * float(maze.maze_size_scaling)


#: bins per maze cell side for ``coverage_fine``
FINE_BINS_PER_CELL = 4


def coverage(rollouts: Rollouts) -> Optional[int]:
    """Distinct unit cells of the torso position over all episodes (maze cells in a maze); None without positions."""
    if rollouts.maze is not None:
        return _distinct_bins(rollouts, lambda p: layouts.maze_cells(rollouts.maze, p))
    return _distinct_bins(rollouts, lambda p: np.floor(p).astype(np.int64))


def fine_coverage(rollouts: Rollouts) -> Optional[int]:
    """Distinct x-y bins of side ``maze_size_scaling / FINE_BINS_PER_CELL`` over all episodes; None outside a maze."""
    if rollouts.maze is None:
        return None
    side = float(rollouts.maze.maze_size_scaling) / FINE_BINS_PER_CELL
    return _distinct_bins(rollouts, lambda p: np.floor(p / side).astype(np.int64))


def _distinct_bins(rollouts: Rollouts, bins_of: Callable[[np.ndarray], np.ndarray]) -> Optional[int]:
    """Distinct rows of ``bins_of(positions)`` (integer bins ``(T_i, axes)``) over all episodes; None without positions."""
    positions = [p for p in rollouts.positions if p.size]
    if not positions:
        return None
    return int(len(np.unique(np.concatenate([bins_of(p) for p in positions]), axis=0)))


def evaluate_metrics(policy: Any, posterior: Posterior, prior: Prior, make_env: Callable[[], LatentGoalWrapper],
                     n_episodes: int = 10, target_goals: Optional[np.ndarray] = None,
                     target_observations: Optional[np.ndarray] = None, velocity_indices: Optional[Sequence[int]] = None,
                     max_steps: Optional[int] = None, seed: int = 0, batch_envs: int = 32,
                     position_keys: Sequence[str] = ()) -> Dict[str, Optional[float]]:
    """F and coverage over ``n_episodes`` with z ~ p(z); LGR(z) over target states given by their
    goal features ``target_goals`` ``(n, dim_g)``; LGR_v(s) when ``target_observations``
    ``(n, n_obs)`` and ``velocity_indices`` are given too.

    :return: ``{"F", "LGR_z", "LGR_v", "coverage", "distance"}``, ``None`` where a metric does not apply, and
        ``coverage_fine`` in a maze.

    The metrics (Choi et al. 2021, section 5 and appendix D.2; coverage is ours):

    - **F** (nats): mean over episodes (z ~ p(z)) and steps of ``log q(z | s_t) - log p(z)``.
    - **LGR(z)**: per target state s*, z* = mode q(z | g(s*)); one episode on z*; the RMS over
      latent dimensions of ``mode q(z | g(s_t)) - z*``, averaged over the last 10 % of steps,
      then over targets.
    - **LGR_v(s)**: the same rollouts, RMS over the velocity entries of the observation
      (torso x-y velocity; x only for HalfCheetah) of ``s_t - s*``.
    - **coverage**: distinct unit cells of the torso position (x-y; x for HalfCheetah)
      visited over the F episodes; in a Gymnasium-Robotics maze, distinct maze cells of the x-y position.
    - **coverage_fine** (mazes only): distinct x-y bins of a quarter of a maze cell's side (16 per cell)
      visited over the same episodes, which tells apart policies that reach the same cells.
    - **distance**: the mean over the same episodes of the position's straight-line distance from the first
      step to the last (:func:`travel`; METRA's measure of skills that go far, with coverage).
    """
    rng = np.random.default_rng(seed)
    latents = np.stack([prior.sample_numpy(rng) for _ in range(n_episodes)])
    episodes = rollout(policy, make_env, latents, seed, max_steps, batch_envs, position_keys)
    result: Dict[str, Optional[float]] = {"F": intrinsic_objective(episodes, posterior, prior), "LGR_z": None,
                                          "LGR_v": None, **episode_metrics(episodes)}
    if target_goals is not None:
        result["LGR_z"], result["LGR_v"] = goal_reaching(policy, posterior, make_env, target_goals,
                                                         target_observations, velocity_indices, max_steps, seed,
                                                         batch_envs)
    return result


def goal_reaching(policy: Any, posterior: Posterior, make_env: Callable[[], LatentGoalWrapper],
                  target_goals: np.ndarray, target_observations: Optional[np.ndarray] = None,
                  velocity_indices: Optional[Sequence[int]] = None, max_steps: Optional[int] = None, seed: int = 0,
                  batch_envs: int = 32) -> Tuple[float, Optional[float]]:
    """LGR(z) and LGR_v(s) (None without ``target_observations`` and ``velocity_indices``) of one episode per
    target, on z* = mode q(z | g(s*)), seeded ``seed + 100_000`` (apart from the evaluation's own episodes)."""
    z_star = target_latents(posterior, target_goals)
    reaching = rollout(policy, make_env, z_star, seed + 100_000, max_steps, batch_envs)
    lgr_v = None
    if target_observations is not None and velocity_indices is not None:
        lgr_v = velocity_goal_reaching(reaching, target_observations, velocity_indices)
    return latent_goal_reaching(reaching, posterior), lgr_v


def distances_from_start(rollouts: Rollouts) -> np.ndarray:
    """The straight-line distance from each episode's first recorded position to its last (m of the torso, or
    maze units of the x-y position), ``(n,)`` over the episodes that have positions (empty without)."""
    return np.array([np.linalg.norm(p[-1] - p[0]) for p in rollouts.positions if p.size], dtype=np.float64)


def travel(rollouts: Rollouts) -> Optional[float]:
    """The mean of :func:`distances_from_start`; None without positions."""
    distances = distances_from_start(rollouts)
    return float(distances.mean()) if distances.size else None


def episode_metrics(episodes: Rollouts) -> Dict[str, Optional[float]]:
    """What an evaluation's own episodes give besides F: ``coverage`` (``coverage_fine`` too in a maze) and
    ``distance`` (:func:`travel`)."""
    result: Dict[str, Optional[float]] = {"coverage": coverage(episodes)}
    if episodes.maze is not None:
        result["coverage_fine"] = fine_coverage(episodes)
    result["distance"] = travel(episodes)
    return result


class RandomActions:
    """Uniformly random actions from ``action_space``, seeded; ``predict`` as SB3's. The reference that coverage,
    distance and goal reaching read against (:func:`random_action_metrics`)."""

    def __init__(self, action_space: Any, seed: int = 0):
        self.action_space = action_space
        self.action_space.seed(seed)

    def predict(self, obs: Dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> Tuple[np.ndarray, Any]:
        n = len(next(iter(obs.values())))
        return np.stack([self.action_space.sample() for _ in range(n)]), None


def random_action_metrics(make_env: Callable[[], LatentGoalWrapper], n_episodes: int, seed: int = 0,
                          max_steps: Optional[int] = None, position_keys: Sequence[str] = (),
                          goal_steps: Optional[int] = None) -> Dict[str, Optional[float]]:
    """:func:`episode_metrics` of ``n_episodes`` episodes of :class:`RandomActions` (``coverage_random``,
    ``distance_random``; ``coverage_fine_random`` in a maze) and, in a maze, where random actions leave the agent
    against every free cell's centre: the mean distance left at the end of one random episode per goal from the
    same start (``goal_distance_random``, maze units) and the share within half a cell (``goal_success_random``).

    :param max_steps: cap on the steps of the coverage episodes; ``goal_steps``: of the goal-reaching ones (as the
        policy's they read beside; the env's own episodes by default).

    The latents are the env's prior's (the wrapper needs one; random actions do not read it). Both rollouts are
    seeded ``seed``, env and actions alike, so the numbers are deterministic."""
    env = make_env()
    prior, action_space = env.prior, env.action_space
    env.close()
    rng = np.random.default_rng(seed)
    latents = np.stack([prior.sample_numpy(rng) for _ in range(n_episodes)])
    episodes = rollout(RandomActions(action_space, seed), make_env, latents, seed, max_steps,
                       position_keys=position_keys)
    result: Dict[str, Optional[float]] = {f"{key}_random": value for key, value in episode_metrics(episodes).items()}
    if episodes.maze is not None:
        goals = layouts.free_cell_centres(episodes.maze)
        wandering = rollout(RandomActions(action_space, seed), make_env, latents[:1].repeat(len(goals), 0), seed,
                            goal_steps, batch_envs=len(goals))
        final = np.linalg.norm(np.stack([g[-1][:2] for g in wandering.goals]) - goals, axis=1)
        result["goal_distance_random"] = float(final.mean())
        result["goal_success_random"] = float(reached_goal(final, episodes.maze).mean())
    return result
