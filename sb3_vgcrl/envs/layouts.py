"""Per-env facts the package needs beyond the env's own spaces: where the torso velocity and
position live (LGR_v, coverage, the velocity experts) and how to read a position at reset.

One home for them, so that adding an env (a MuJoCo v5 id, a maze) is one entry here.
"""

import dataclasses
from typing import Callable, Dict, Tuple

import gymnasium as gym


@dataclasses.dataclass(frozen=True)
class VelocityLayout:
    """Where an env's torso velocity lives: ``info`` keys (for the task reward) and the matching
    observation indices (instantaneous root velocity: the "velocity subspace" of LGR_v), and the
    ``info`` keys of the torso position (coverage)."""

    info_keys: Tuple[str, ...]
    obs_indices: Tuple[int, ...]
    position_keys: Tuple[str, ...]


VELOCITY_LAYOUTS: Dict[str, VelocityLayout] = {
    "HalfCheetah-v4": VelocityLayout(("x_velocity",), (8,), ("x_position",)),
    "Ant-v4": VelocityLayout(("x_velocity", "y_velocity"), (13, 14), ("x_position", "y_position")),
    "Humanoid-v4": VelocityLayout(("x_velocity", "y_velocity"), (22, 23), ("x_position", "y_position")),
}

#: Reset infos of MuJoCo locomotion envs are empty; these read the same quantity from the sim.
RESET_INFO_FALLBACKS: Dict[str, Callable[[gym.Env], float]] = {
    "x_position": lambda env: float(env.unwrapped.data.qpos[0]),  # type: ignore[attr-defined]
    "y_position": lambda env: float(env.unwrapped.data.qpos[1]),  # type: ignore[attr-defined]
}


def velocity_layout(env_id: str) -> VelocityLayout:
    """:raises ValueError: an env without a layout, naming the known ones."""
    if env_id not in VELOCITY_LAYOUTS:
        raise ValueError(f"env: no velocity layout for {env_id!r}; known: {', '.join(VELOCITY_LAYOUTS)}")
    return VELOCITY_LAYOUTS[env_id]


def position_keys(env_id: str) -> Tuple[str, ...]:
    """The ``info`` keys of the torso position, empty for an env without a layout."""
    layout = VELOCITY_LAYOUTS.get(env_id)
    return layout.position_keys if layout is not None else ()
