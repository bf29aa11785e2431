"""Small real envs and SAC settings shared by the tests (imported as ``tests.helpers``)."""

import os
import subprocess
import sys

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


# The cheap env of the command-line tests (sb3_vgcrl registers it).
ENV = "WindyPointMass2D-v0"
# posterior_batch_size:None (the default, spelled as rl-zoo users write it): q trains on SAC's batch.
TINY = ["-params", "learning_starts:150", "batch_size:32", "posterior_batch_size:None", "policy_kwargs:dict(net_arch=[32, 32])"]


def run(*args, timeout=300, check=True):
    """``python -m <args>`` in a subprocess; unless ``check`` is false, an AssertionError with the output's tail
    when it does not exit 0."""
    result = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=timeout,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    if check and result.returncode != 0:
        raise AssertionError(f"exit {result.returncode}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result
