"""Small real envs and SAC settings shared by the tests (imported as ``tests.helpers``)."""

import gymnasium as gym

from sb3_vgcrl import LatentGoalWrapper


def cheetah(episode_steps: int = 50, **wrapper_kwargs) -> LatentGoalWrapper:
    """HalfCheetah-v4 with short episodes, wrapped."""
    wrapper_kwargs.setdefault("prior", "uniform")
    wrapper_kwargs.setdefault("latent_dim", 2)
    return LatentGoalWrapper(gym.make("HalfCheetah-v4", max_episode_steps=episode_steps), **wrapper_kwargs)


def pendulum(episode_steps: int = 20, **wrapper_kwargs) -> LatentGoalWrapper:
    """Pendulum-v1 (observation of size 3) with short episodes, wrapped: the cheap real env."""
    wrapper_kwargs.setdefault("prior", "uniform")
    wrapper_kwargs.setdefault("latent_dim", 3)
    return LatentGoalWrapper(gym.make("Pendulum-v1", max_episode_steps=episode_steps), **wrapper_kwargs)


# Small SAC settings for tests that assert behaviour, not learning.
TINY_SAC = dict(
    learning_starts=100,
    batch_size=64,
    buffer_size=5_000,
    policy_kwargs=dict(net_arch=[32, 32]),
)
