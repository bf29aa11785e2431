"""Trained skills as the actions of a higher-level policy.

    env = SkillEnv.from_run(load_run("logs/vgcrl_sac/PointMaze_Medium-v3_1", "PointMaze_Medium-v3"), skill_steps=10)
    SAC("MlpPolicy", env).learn(50_000)                       # any SB3 algorithm, on the env's own reward

:class:`SkillEnv`'s action is a latent z (a Box: the prior's box ``[-1, 1]^G``; for the categorical prior
K scores whose argmax is the skill; for the normal prior ``[-skill_bound, skill_bound]^G``); one step
runs the frozen skill policy pi(a | s, z) for ``skill_steps`` env steps (deterministic actions) and
returns the env's own observation and the sum of its own rewards over them (the task's reward, not the
intrinsic one: q is not evaluated). An episode ends when the env's does.
"""

from typing import Any, Dict, Optional, SupportsFloat, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sb3_vgcrl.checks import check_int, check_number
from sb3_vgcrl.wrapper import LatentGoalWrapper


class SkillEnv(gym.Env):
    """A LatentGoalWrapper env whose actions are skills of a trained VGCRL-SAC model.

    :param env: the env, wrapped as the model was trained (its ``prior`` is the model's).
    :param model: the trained :class:`~sb3_vgcrl.VGCRLSAC` (not trained further here).
    :param skill_steps: env steps per skill step (k >= 1).
    :param policy: what acts on the env's raw observations: the model (default), or a run's
        :meth:`~sb3_vgcrl.zoo.runs.TrainedRun.policy` (which normalises them when the run was trained with ``normalize``).
    :param skill_bound: the action box's half-width under the (unbounded) normal prior.
    """

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(self, env: LatentGoalWrapper, model: Any, skill_steps: int = 10,
                 policy: Optional[Any] = None, skill_bound: float = 3.0) -> None:
        super().__init__()
        if not isinstance(env, LatentGoalWrapper):
            raise ValueError(f"env: SkillEnv needs the LatentGoalWrapper env the model was trained on, got {env!r}")
        if env.prior != model.prior:
            raise ValueError(f"env: its prior {env.prior!r} is not the model's {model.prior!r}")
        self.env, self.model = env, model
        self.skill_steps = check_int("skill_steps", skill_steps, minimum=1)
        self.policy = model if policy is None else policy
        self.env.step_reward = "off"  # the task's reward is the env's own; q is not needed
        prior = model.prior
        if prior.bounded:
            low, high = prior.latent_bounds
        else:
            high = check_number("skill_bound", skill_bound, minimum=0.0, strict_minimum=True)
            low = -high
        self.action_space: spaces.Box = spaces.Box(low, high, (prior.dim,), dtype=np.float32)
        self.observation_space = env.observation_space["observation"]  # type: ignore[index]
        self._obs: Optional[Dict[str, np.ndarray]] = None

    @classmethod
    def from_run(cls, trained: Any, skill_steps: int = 10, **kwargs: Any) -> "SkillEnv":
        """The skills of a run written by ``train`` (a :class:`~sb3_vgcrl.zoo.runs.TrainedRun`), its env built
        as the run's hyperparameters say."""
        return cls(trained.make_env(), trained.model, skill_steps, policy=trained.policy(), **kwargs)

    def latent_of(self, action: np.ndarray) -> np.ndarray:
        """The skill an action selects: z itself (clipped to the action box), or for the categorical
        prior the one-hot of its largest score."""
        action = np.asarray(action, dtype=np.float32).reshape(self.action_space.shape)
        if self.model.prior.discrete:
            return np.eye(self.model.prior.dim, dtype=np.float32)[int(np.argmax(action))]
        return np.clip(action, self.action_space.low, self.action_space.high)

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Reset the env.

        :return: its own observation and info (the skill is set by the first step)."""
        super().reset(seed=seed)
        # a fixed latent until the first skill step sets one: drawing it would use the env's random numbers
        placeholder = self.latent_of(np.zeros(self.model.prior.dim, dtype=np.float32))
        self._obs, info = self.env.reset(seed=seed, options={**(options or {}), "latent": placeholder})
        return self._obs["observation"], info

    def step(self, action: np.ndarray) -> Tuple[np.ndarray, SupportsFloat, bool, bool, Dict[str, Any]]:
        """Run the skill ``action`` selects (see :meth:`latent_of`) for ``skill_steps`` env steps.

        :return: the env's own observation after them, the sum of its own rewards over them, whether
            it terminated or was truncated, and the last step's info with ``latent`` (z) added.
        """
        assert self._obs is not None, "reset() before step()"
        z = self.latent_of(action)
        self.env.latent = z.copy()  # the skill for the next k steps (the wrapper puts it in every observation)
        obs = {**self._obs, "desired_goal": z}
        total, terminated, truncated = 0.0, False, False
        info: Dict[str, Any] = {}
        for _ in range(self.skill_steps):
            action_low, _ = self.policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = self.env.step(action_low)
            total += info["env_reward"]
            if terminated or truncated:
                break
        self._obs = obs
        return obs["observation"], total, terminated, truncated, {**info, "latent": z}

    def close(self) -> None:
        self.env.close()
