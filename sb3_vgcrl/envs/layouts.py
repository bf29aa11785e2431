"""Per-env facts the package needs beyond the env's own spaces: where the torso velocity and
position live (LGR_v, coverage, the velocity experts), how to read a position at reset, and the
geometry of Gymnasium-Robotics mazes (coverage in maze cells, walls for plots).

One home for them, so that adding an env (a MuJoCo v5 id, a maze) is one entry here.
"""

import dataclasses
from typing import Any, Callable, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np


@dataclasses.dataclass(frozen=True)
class VelocityLayout:
    """Where an env's torso velocity lives: ``info`` keys (for the task reward) and the matching
    observation indices (instantaneous root velocity: the "velocity subspace" of LGR_v), and the
    ``info`` keys of the torso position (coverage)."""

    info_keys: Tuple[str, ...]
    obs_indices: Tuple[int, ...]
    position_keys: Tuple[str, ...]


# v5 keeps v4's layout of qpos (without the x-y root) then qvel at the start of the observation.
VELOCITY_LAYOUTS: Dict[str, VelocityLayout] = {
    f"{name}-{version}": layout
    for name, layout in {
        "HalfCheetah": VelocityLayout(("x_velocity",), (8,), ("x_position",)),
        "Ant": VelocityLayout(("x_velocity", "y_velocity"), (13, 14), ("x_position", "y_position")),
        "Humanoid": VelocityLayout(("x_velocity", "y_velocity"), (22, 23), ("x_position", "y_position")),
    }.items()
    for version in ("v4", "v5")
}
VELOCITY_LAYOUTS.update({
    "Hopper-v5": VelocityLayout(("x_velocity",), (5,), ("x_position",)),
    "Walker2d-v5": VelocityLayout(("x_velocity",), (8,), ("x_position",)),
})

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


def maze_of(env: gym.Env) -> Optional[Any]:
    """The Gymnasium-Robotics ``Maze`` of a maze env (PointMaze, AntMaze), else None."""
    maze = getattr(env.unwrapped, "maze", None)
    return maze if maze is not None and hasattr(maze, "cell_xy_to_rowcol") else None


def maze_cells(maze: Any, xy: np.ndarray) -> np.ndarray:
    """The maze cells ``(row, col)`` of x-y positions ``(T, 2)``, as ``Maze.cell_xy_to_rowcol`` maps them."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return np.array([maze.cell_xy_to_rowcol(point) for point in xy], dtype=np.int64).reshape(-1, 2)


def maze_walls(maze: Any) -> List[Tuple[float, float, float]]:
    """The wall cells of a maze as (x, y, side) squares in the env's x-y coordinates (for plots)."""
    walls = []
    for row, cells in enumerate(maze.maze_map):
        for col, cell in enumerate(cells):
            if cell == 1:
                x, y = maze.cell_rowcol_to_xy(np.array([row, col]))
                walls.append((float(x), float(y), float(maze.maze_size_scaling)))
    return walls


def free_cell_centres(maze: Any) -> np.ndarray:
    """The x-y centres of a maze's free cells (every cell but walls), row by row, ``(n_free, 2)``: the goals of
    zero-shot goal reaching in a maze."""
    return np.array([maze.cell_rowcol_to_xy(np.array([row, col])) for row, cells in enumerate(maze.maze_map)
                     for col, cell in enumerate(cells) if cell != 1], dtype=np.float32).reshape(-1, 2)


def position_keys(env_id: str) -> Tuple[str, ...]:
    """The ``info`` keys of the torso position, empty for an env without a layout."""
    layout = VELOCITY_LAYOUTS.get(env_id)
    return layout.position_keys if layout is not None else ()
