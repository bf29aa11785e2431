"""A run's metrics: the evaluation's own episodes (:func:`~sb3_vgcrl.metrics.episode_metrics`) and LGR on the
run's target states, its env built as its :class:`~sb3_vgcrl.zoo.hyperparams.RunConfig` says (what ``train``'s
evaluations, ``evaluate`` and the benchmarks' re-evaluations score)."""

from typing import Any, Callable, Dict, Optional

import numpy as np

from sb3_vgcrl.envs import layouts
from sb3_vgcrl.metrics import Rollouts, episode_metrics, goal_reaching, maze_goal_reaching, random_action_metrics
from sb3_vgcrl.zoo.hyperparams import RunConfig
from sb3_vgcrl.zoo.runs import NormalizedPolicy, make_latent_env


def lgr_metrics(model: Any, env_id: str, config: RunConfig, target_states: Any = None,
                n_targets: Optional[int] = None, max_steps: Optional[int] = None, seed: int = 0,
                normalize_obs: Optional[Callable[[Any], Any]] = None) -> Dict[str, Optional[float]]:
    """LGR(z) and LGR_v(s) of a trained VGCRL-SAC model on ``env_id`` built as ``config`` says: one episode per
    target state, on its own (:func:`goal_reaching`).

    :param target_states: a :class:`~sb3_vgcrl.target_states.TargetStates`, or None (then both are None). A set
        with reference rollouts adds ``LGR_v_zero``, ``LGR_v_expert``, ``LGR_z_zero`` and ``LGR_z_expert``: the
        same metrics for a zero-action policy and for the set's expert on the same targets (LGR(z) through
        this model's q), so that a score can be read against standing still and against the expert.
    :param n_targets: use this many targets, evenly spaced through the set (all by default).
    :param normalize_obs: the run's ``VecNormalize.normalize_obs`` when it was trained with ``normalize``.
    :raises ValueError: target states for an env without a velocity layout.
    """
    result: Dict[str, Optional[float]] = {"LGR_z": None, "LGR_v": None}
    if target_states is None or model.posterior is None:  # no targets, or METRA's objective (LGR reads q)
        return result
    layouts.velocity_layout(env_id)  # a clear error for an env without one
    wrapper = config.wrapper
    chosen = np.arange(len(target_states.observations))
    if n_targets is not None and n_targets < len(chosen):
        chosen = np.linspace(0, len(chosen) - 1, n_targets).round().astype(int)
    goals = target_states.goal_features(wrapper.get("goal_indices"), wrapper.get("goal_info_keys"))
    policy = model if normalize_obs is None else NormalizedPolicy(model, normalize_obs)
    result["LGR_z"], result["LGR_v"] = goal_reaching(policy, model.posterior, lambda: make_latent_env(env_id, config),
                                                     goals[chosen], target_states.observations[chosen],
                                                     target_states.velocity_obs_indices, max_steps, seed)
    if target_states.reference:
        result.update(target_states.reference_scores(chosen, model.posterior, wrapper.get("goal_indices"),
                                                     wrapper.get("goal_info_keys")))
    return result


def maze_goal_metrics(model: Any, maze: Any, env_id: str, config: RunConfig, max_steps: Optional[int] = None,
                      seed: int = 0, normalize_obs: Optional[Callable[[Any], Any]] = None) -> Dict[str, Optional[float]]:
    """Zero-shot goal reaching in a maze: one episode toward the centre of every free cell
    (:func:`~sb3_vgcrl.metrics.reach_goals`: VGCRL's z* = mode q(z | g*), METRA's skill toward g* recomputed at every
    step), seeded ``seed + 200_000``. ``goal_distance``: the mean distance left to the goal at the end (maze units);
    ``goal_success``: the share of episodes that end within half a cell of it.

    :param maze: the env's Gymnasium-Robotics ``Maze`` (an evaluation's ``Rollouts.maze``)."""
    policy = model if normalize_obs is None else NormalizedPolicy(model, normalize_obs)
    reached, success = maze_goal_reaching(model, lambda: make_latent_env(env_id, config), maze, seed=seed + 200_000,
                                          max_steps=max_steps, policy=policy)
    return {"goal_distance": float(reached.final_distance.mean()), "goal_success": float(success.mean())}


def model_metrics(model: Any, episodes: Rollouts, env_id: str, config: RunConfig, target_states: Any = None,
                  n_targets: Optional[int] = None, max_steps: Optional[int] = None, seed: int = 0,
                  normalize_obs: Optional[Callable[[Any], Any]] = None) -> Dict[str, Optional[float]]:
    """An evaluation's metrics besides F: coverage of its own ``episodes`` (:func:`episode_metrics`), LGR on
    target rollouts (:func:`lgr_metrics`, whose parameters the others are) and, in a maze, zero-shot goal
    reaching (:func:`maze_goal_metrics`)."""
    result = {**episode_metrics(episodes),
              **lgr_metrics(model, env_id, config, target_states, n_targets, max_steps, seed, normalize_obs)}
    if episodes.maze is not None:
        result.update(maze_goal_metrics(model, episodes.maze, env_id, config, max_steps, seed, normalize_obs))
    return result


def training_metrics(model: Any, episodes: Rollouts, env_id: str, config: RunConfig, target_states: Any = None,
                     **kwargs: Any) -> Dict[str, Optional[float]]:
    """:func:`model_metrics` for ``train``'s evaluations, ``{}`` where neither applies (no ``target_states``, and
    episodes without positions: no maze, no torso-position keys), so that such a run's ``evaluations.npz``
    holds F alone."""
    if target_states is None and episodes.maze is None and not any(p.size for p in episodes.positions):
        return {}
    return model_metrics(model, episodes, env_id, config, target_states, **kwargs)


def random_metrics(env_id: str, config: RunConfig, n_episodes: int, seed: int = 0,
                   goal_steps: Optional[int] = None) -> Dict[str, Optional[float]]:
    """Random actions' coverage, distance and (in a maze) goal reaching on ``env_id`` built as ``config`` says
    (:func:`~sb3_vgcrl.metrics.random_action_metrics`; ``goal_steps`` caps the goal-reaching episodes), beside
    which a run's own metrics read."""
    return random_action_metrics(lambda: make_latent_env(env_id, config), n_episodes, seed,
                                 position_keys=layouts.position_keys(env_id), goal_steps=goal_steps)
