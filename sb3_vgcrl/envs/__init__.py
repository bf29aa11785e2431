"""Environments of the package, registered with Gymnasium on ``import sb3_vgcrl`` (Gymnasium-Robotics' too)."""

import contextlib
import io

import gymnasium as gym

from sb3_vgcrl.envs.windy_point_mass import WindyPointMassEnv

with contextlib.redirect_stderr(io.StringIO()):  # its import prints a notice about Adroit envs we do not use
    import gymnasium_robotics  # noqa: E402, F401  (registers the mazes and the other GoalEnvs with Gymnasium)

#: id -> constructor kwargs. Episodes last 100 steps (decision).
WINDY_POINT_MASS_IDS = {
    "WindyPointMass2D-v0": dict(n_dims=2, wind=[0.0, 40.0]),
    "WindyPointMass10D-v0": dict(n_dims=10, wind=[11.0 * i for i in range(10)]),
}


def register_envs() -> None:
    for env_id, kwargs in WINDY_POINT_MASS_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point="sb3_vgcrl.envs.windy_point_mass:WindyPointMassEnv",
                         kwargs=kwargs, max_episode_steps=100)


__all__ = ["WINDY_POINT_MASS_IDS", "WindyPointMassEnv", "register_envs"]
