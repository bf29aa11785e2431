"""LatentGoalWrapper: turns any Box-observation env into a GoalEnv over latent goals z."""

from typing import Any, Dict, List, Optional, Sequence, SupportsFloat, Tuple, Union

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces

from sb3_vgcrl.envs.layouts import RESET_INFO_FALLBACKS
from sb3_vgcrl.metra import DistanceRepresentation
from sb3_vgcrl.posterior import Posterior, intrinsic_reward
from sb3_vgcrl.priors import Prior, make_prior

STEP_REWARDS = ("episode", "step", "off")
GOAL_ENV_KEYS = ("observation", "achieved_goal", "desired_goal")


def is_goal_env_space(space: gym.Space) -> bool:
    """A GoalEnv's observation space: a Dict of exactly ``observation``, ``achieved_goal``, ``desired_goal``
    (1-D Boxes)."""
    return (isinstance(space, spaces.Dict) and set(space.spaces) == set(GOAL_ENV_KEYS)
            and all(isinstance(s, spaces.Box) and len(s.shape) == 1 for s in space.spaces.values()))


class LatentGoalWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Samples a latent goal z from the prior at every reset; rewards ``log q(z|g') - log p(z)``.

    Observations are dicts: ``observation`` (the env's own, shape ``(n_obs,)``),
    ``achieved_goal`` (the goal features g = phi(s), shape ``(dim_g,)``) and
    ``desired_goal`` (z, shape ``(G,)``; one-hot ``(K,)`` for the categorical prior).
    The env's own reward is kept in ``info["env_reward"]`` and its running episode sum in
    ``info["env_return"]`` (give ``Monitor`` ``info_keywords=("env_return",)`` to log it).

    With METRA's representation phi attached instead of q (:meth:`attach_representation`, the model's
    ``objective="metra"``), the reward of a step ``g -> g'`` is ``(phi(g') - phi(g))^T z``; :meth:`compute_reward`,
    which sees g' only, then raises.

    Until a posterior is attached (:class:`~sb3_vgcrl.VGCRLSAC` does it for its own env and the eval
    env of every EvalCallback; ``model.attach(env)`` for any other), a reward that is due (every step with
    ``step_reward="step"``, an episode's end with ``"episode"``) raises a ``RuntimeError`` that says so,
    and :meth:`compute_reward` raises. The reward ``step`` returns is for the monitor and the logs only:
    SAC's rewards are recomputed in the replay buffer.

    Env checkers: Gymnasium's ``check_env`` passes with the defaults; SB3's ``check_env`` also checks a
    GoalEnv's ``reward == compute_reward(...)`` at every step, which only ``step_reward="step"`` satisfies
    (``"episode"`` reports 0 until the episode ends, to spare a q forward per env step); both need q attached.

    :param env: an env with a 1-D ``Box`` observation space, or a GoalEnv (Gymnasium-Robotics' mazes,
        Fetch, ...: a ``Dict`` of ``observation``, ``achieved_goal``, ``desired_goal``). Of a GoalEnv the
        policy sees ``observation`` only (the env's own goal is dropped unless ``keep_env_goal``), and
        g is its ``achieved_goal`` (the maze's x-y) unless ``goal_indices`` or ``goal_info_keys`` say otherwise.
    :param prior: ``"uniform"`` (box ``[-1,1]^G``), ``"categorical"``, ``"normal"`` (standard normal on
        R^G), or a :class:`Prior`.
    :param latent_dim: G for the box prior, K for the categorical one.
    :param goal_indices: indices of the (policy's) observation that form g; default: all of it (a GoalEnv's
        ``achieved_goal``).
    :param goal_info_keys: names of scalar ``info`` entries that form g instead (e.g.
        ``["x_position", "y_position"]`` for Ant-v4's torso). With ``goal_indices`` too, g is both:
        the observation's entries, then the info's.
    :param step_reward: what ``step`` returns as reward (decision; default ``"episode"``):

        - ``"episode"``: 0 until the episode ends, then the episode's intrinsic return
          ``sum_t log q(z|g_t) - log p(z)``, from ONE batched q forward pass per episode; the
          per-step values come with it in ``info["intrinsic_rewards"]`` (shape ``(T,)``).
          Monitor returns, ``rollout/ep_rew_mean`` and evaluations are exact; a q forward
          of batch 1 at every step costs about 3 % of VGCRL-SAC's training time.
        - ``"step"``: the reward of each step (GoalEnv's ``reward == compute_reward(...)``).
        - ``"off"``: always 0.

        The episode's end must be seen here (a TimeLimit inside this wrapper, as
        ``gym.make`` builds it).

    :param keep_env_goal: a GoalEnv's own ``desired_goal`` is appended to the policy's observation.

    Like a GoalEnv, it offers vectorised :meth:`compute_reward`, :meth:`compute_terminated` and
    :meth:`compute_truncated` (latent goals never end an episode: both are False).
    """

    def __init__(
        self,
        env: gym.Env,
        prior: Union[str, Prior] = "uniform",
        latent_dim: int = 2,
        goal_indices: Optional[Sequence[int]] = None,
        goal_info_keys: Optional[Sequence[str]] = None,
        step_reward: str = "episode",
        keep_env_goal: bool = False,
    ):
        gym.utils.RecordConstructorArgs.__init__(self, prior=prior, latent_dim=latent_dim, goal_indices=goal_indices,
                                                 goal_info_keys=goal_info_keys, step_reward=step_reward,
                                                 keep_env_goal=keep_env_goal)
        gym.Wrapper.__init__(self, env)
        obs_space = env.observation_space
        #: the env is a GoalEnv: its dict is read by key (None: a Box env)
        self.env_goal_space: Optional[spaces.Box] = None
        self.keep_env_goal = bool(keep_env_goal)
        if is_goal_env_space(obs_space):
            assert isinstance(obs_space, spaces.Dict)
            self.env_goal_space = obs_space["achieved_goal"]  # type: ignore[assignment]
            obs_space = obs_space["observation"]
            if self.keep_env_goal:
                desired = env.observation_space["desired_goal"]  # type: ignore[index]
                obs_space = spaces.Box(np.concatenate([obs_space.low, desired.low]),  # type: ignore[attr-defined]
                                       np.concatenate([obs_space.high, desired.high]),  # type: ignore[attr-defined]
                                       dtype=obs_space.dtype)  # type: ignore[arg-type]
        elif keep_env_goal:
            raise ValueError(f"keep_env_goal: only for a GoalEnv (a Dict observation with {', '.join(GOAL_ENV_KEYS)})")
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(
                f"env: LatentGoalWrapper needs a 1-D Box observation space or a GoalEnv's Dict of "
                f"{', '.join(GOAL_ENV_KEYS)}, got {env.observation_space!r} for {env!r}"
            )
        self.prior = prior if isinstance(prior, Prior) else make_prior(prior, latent_dim)
        n_obs = obs_space.shape[0]
        self.goal_indices: Optional[np.ndarray] = None
        self.goal_info_keys: Optional[List[str]] = None
        if goal_indices is not None:
            indices = np.asarray(goal_indices)
            if indices.ndim != 1 or indices.size == 0 or not np.issubdtype(indices.dtype, np.integer):
                raise ValueError(f"goal_indices: need a non-empty list of integers, got {goal_indices!r}")
            bad = [int(i) for i in indices if not -n_obs <= i < n_obs]
            if bad:
                raise ValueError(f"goal_indices: {bad} out of range for an observation of size {n_obs}")
            self.goal_indices = indices % n_obs
        if goal_info_keys is not None:
            keys = [goal_info_keys] if isinstance(goal_info_keys, str) else list(goal_info_keys)
            if not keys or not all(isinstance(k, str) for k in keys):
                raise ValueError(f"goal_info_keys: need a non-empty list of info key names, got {goal_info_keys!r}")
            self.goal_info_keys = keys
        # g = (observation entries, info entries): either part, or both in that order
        goal_low: np.ndarray
        goal_high: np.ndarray
        if self.goal_indices is None and self.goal_info_keys is not None:
            goal_low = goal_high = np.empty(0, dtype=np.float32)
        else:
            source = self.env_goal_space if self.env_goal_space is not None and self.goal_indices is None else obs_space
            goal_low = source.low if self.goal_indices is None else source.low[self.goal_indices]
            goal_high = source.high if self.goal_indices is None else source.high[self.goal_indices]
        if self.goal_info_keys is not None:
            unbounded = np.full(len(self.goal_info_keys), np.inf, dtype=np.float32)
            goal_low, goal_high = np.concatenate([goal_low, -unbounded]), np.concatenate([goal_high, unbounded])
        z_space = spaces.Box(*self.prior.latent_bounds, (self.prior.dim,), dtype=np.float32)
        self._dict_space = spaces.Dict(
            {
                "observation": obs_space,
                "achieved_goal": spaces.Box(goal_low.astype(np.float32), goal_high.astype(np.float32), dtype=np.float32),
                "desired_goal": z_space,
            }
        )
        self.observation_space = self._dict_space
        if step_reward not in STEP_REWARDS:
            raise ValueError(f"step_reward: unknown value {step_reward!r}; allowed: {', '.join(STEP_REWARDS)}")
        self.step_reward = step_reward
        self._episode_goals: List[np.ndarray] = []
        self.posterior: Optional[Posterior] = None
        self.representation: Optional[DistanceRepresentation] = None
        #: g of the latest observation (a METRA step's reward reads the g before it)
        self._goal = np.zeros(self.goal_dim, dtype=np.float32)
        self._episode_start_goal = self._goal
        self.latent = np.zeros(self.prior.dim, dtype=np.float32)
        self._env_return = 0.0

    @property
    def goal_dim(self) -> int:
        return int(self._dict_space["achieved_goal"].shape[0])  # type: ignore[index]

    def attach_posterior(self, posterior: Optional[Posterior]) -> None:
        """Use ``posterior`` for rewards from now on (``None`` detaches)."""
        self.posterior = posterior
        if posterior is not None:
            self.representation = None

    def attach_representation(self, representation: Optional[DistanceRepresentation]) -> None:
        """Use METRA's ``representation`` phi for rewards from now on, instead of q (``None`` detaches)."""
        self.representation = representation
        if representation is not None:
            self.posterior = None

    def transition_rewards(self, goals: np.ndarray, next_goals: np.ndarray) -> np.ndarray:
        """The rewards of steps ``g -> g'`` ``(T, dim_g)`` on the episode's z, float32 ``(T,)``: q's
        ``log q(z | g') - log p(z)``, or phi's ``(phi(g') - phi(g))^T z``."""
        latents = np.repeat(self.latent[None], len(next_goals), axis=0)
        if self.representation is None:
            return np.asarray(self.compute_reward(next_goals, latents, None), dtype=np.float32).reshape(-1)
        device = self.representation.device
        g, g_next, z = (th.as_tensor(np.asarray(x, dtype=np.float32), device=device) for x in (goals, next_goals, latents))
        reward = self.representation.reward(g, g_next, z, self.prior.discrete)
        return reward.cpu().numpy().astype(np.float32)

    def goal_features(self, obs: Any, info: Dict[str, Any], at_reset: bool = False) -> np.ndarray:
        """g = phi(s), shape ``(dim_g,)``, float32.

        :param obs: the env's observation (a GoalEnv's dict)."""
        if self.goal_indices is None and self.goal_info_keys is not None:
            parts: List[np.ndarray] = []
        elif self.env_goal_space is not None and self.goal_indices is None:
            parts = [np.asarray(obs["achieved_goal"], dtype=np.float32)]
        else:
            own = self._policy_observation(obs)
            parts = [np.asarray(own if self.goal_indices is None else own[self.goal_indices], dtype=np.float32)]
        if self.goal_info_keys is None:
            return parts[0]
        values = []
        for key in self.goal_info_keys:
            if key in info:
                values.append(float(info[key]))
            elif at_reset and key in RESET_INFO_FALLBACKS:
                values.append(RESET_INFO_FALLBACKS[key](self.env))
            else:
                raise KeyError(
                    f"goal_info_keys: {key!r} is not in the env's {'reset ' if at_reset else ''}info "
                    f"(keys: {sorted(info)})"
                )
        info_part = np.asarray(values, dtype=np.float32)
        return np.concatenate(parts + [info_part]) if parts else info_part

    def _policy_observation(self, obs: Any) -> np.ndarray:
        """What the policy sees of the env's observation: all of a Box env's; a GoalEnv's ``observation``
        (with its ``desired_goal`` appended when ``keep_env_goal``)."""
        if self.env_goal_space is None:
            return obs
        if self.keep_env_goal:
            return np.concatenate([obs["observation"], obs["desired_goal"]])
        return obs["observation"]

    def _observation(self, obs: Any, g: np.ndarray) -> Dict[str, np.ndarray]:
        return {"observation": np.asarray(self._policy_observation(obs), dtype=self._dict_space["observation"].dtype),
                "achieved_goal": g, "desired_goal": self.latent.copy()}

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[Dict[str, np.ndarray], Dict[str, Any]]:
        """Draw z from the prior, or take ``options["latent"]`` (shape ``(G,)``) when given."""
        obs, info = self.env.reset(seed=seed, options=options)
        if options is not None and options.get("latent") is not None:
            latent = np.asarray(options["latent"], dtype=np.float32).reshape(-1)
            if latent.shape != (self.prior.dim,):
                raise ValueError(f"options['latent']: expected shape ({self.prior.dim},), got {latent.shape}")
            self.latent = latent
        else:
            self.latent = self.prior.sample_numpy(self.np_random)
        self._env_return = 0.0
        self._episode_goals = []
        self._goal = self._episode_start_goal = self.goal_features(obs, info, at_reset=True)
        return self._observation(obs, self._goal), info

    def step(self, action: Any) -> Tuple[Dict[str, np.ndarray], SupportsFloat, bool, bool, Dict[str, Any]]:
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info["env_reward"] = float(env_reward)
        self._env_return += float(env_reward)
        info["env_return"] = self._env_return
        g = self.goal_features(obs, info)
        previous_goal, self._goal = self._goal, g
        reward = 0.0
        if self.step_reward == "off":
            pass
        elif self.posterior is None and self.representation is None:
            if self.step_reward == "step" or terminated or truncated:  # the reward is due: never a silent 0
                raise RuntimeError(
                    "LatentGoalWrapper: no q is attached to this env, so it has no intrinsic reward to report. "
                    "VGCRLSAC attaches its q to its own env and to the eval env of every EvalCallback given to "
                    "learn(); call model.attach(env) before evaluate_policy(model, env) (or step_reward='off')."
                )
        elif self.step_reward == "step":
            reward = float(self.transition_rewards(previous_goal[None], g[None])[0])
        else:
            self._episode_goals.append(g)
            if terminated or truncated:
                goals = np.stack(self._episode_goals)
                rewards = self.transition_rewards(np.concatenate((self._episode_start_goal[None], goals[:-1])), goals)
                info["intrinsic_rewards"] = rewards
                reward = float(rewards.sum(dtype=np.float64))
                self._episode_goals = []
        return self._observation(obs, g), reward, terminated, truncated, info

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """GoalEnv's API, vectorised: a latent goal never ends an episode (False, shape of the batch)."""
        return np.zeros(np.broadcast_shapes(np.shape(achieved_goal)[:-1], np.shape(desired_goal)[:-1]), dtype=bool)

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """GoalEnv's API, vectorised: the time limit, not the latent goal, truncates (False)."""
        return self.compute_terminated(achieved_goal, desired_goal, info)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Vectorised ``log q(z | g) - log p(z)``, nats.

        :param achieved_goal: g, shape ``(dim_g,)`` or ``(batch, dim_g)``.
        :param desired_goal: z, shape ``(G,)`` or ``(batch, G)``; a single g or z is paired
            with every row of the other (NumPy broadcasting over the batch).
        :return: float32, shape ``()`` when both are single, else ``(batch,)``.
        """
        if self.representation is not None:
            raise RuntimeError("compute_reward: METRA's reward (phi(g') - phi(g))^T z needs the g before each step, "
                               "which GoalEnv's compute_reward(achieved_goal, desired_goal, info) does not get; "
                               "use transition_rewards(goals, next_goals)")
        if self.posterior is None:
            raise RuntimeError("compute_reward: no posterior attached; VGCRLSAC attaches one when it is built")
        g, z = np.asarray(achieved_goal, dtype=np.float32), np.asarray(desired_goal, dtype=np.float32)
        try:
            batch = np.broadcast_shapes(g.shape[:-1], z.shape[:-1])
        except ValueError:
            raise ValueError(f"compute_reward: batch shapes of achieved_goal {g.shape} and desired_goal {z.shape} "
                             f"do not broadcast") from None
        device = self.posterior.device
        g_t = th.as_tensor(np.broadcast_to(g, batch + g.shape[-1:]).reshape(-1, g.shape[-1]).copy(), device=device)
        z_t = th.as_tensor(np.broadcast_to(z, batch + z.shape[-1:]).reshape(-1, z.shape[-1]).copy(), device=device)
        reward = intrinsic_reward(self.posterior, self.prior, z_t, g_t).cpu().numpy().astype(np.float32)
        return reward[0] if batch == () else reward.reshape(batch)
