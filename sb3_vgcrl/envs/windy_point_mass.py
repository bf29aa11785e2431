"""Windy PointMass (appendix D.1): N independent point masses, the wind grows with the index.

The physics, the observation and the action: :class:`WindyPointMassEnv`.
"""

from typing import Any, Dict, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

WALL = 1.5


class WindyPointMassEnv(gym.Env):
    """Dimension i is a point mass on the segment ``[-1.5, 1.5]`` (inelastic walls); the action
    is its commanded acceleration and a fresh wind force ``U(-R_i, R_i)`` pushes it at every
    step. Physics constants (decisions, all keyword arguments):

    - ``dt = 0.05`` s per step, unit mass;
    - control authority ``max_acceleration = 10``: a calm mass crosses the segment in about
      12 steps (terminal speed ``max_acceleration / damping = 5``);
    - ``damping = 2`` per second (velocity shrinks by ``1 - damping * dt`` each step);
    - wind: per-step velocity kick ``dt * U(-R, R)``; for R = 99 its spread (std 2.9) dwarfs
      the control's 0.5, so that dimension is nearly uncontrollable; R = 11 is a nuisance.

    Observation ``(2N,)``: positions then velocities. Action ``(N,)`` in ``[-1, 1]``. The env's
    own reward is 0: it exists for intrinsic rewards (goal features = the positions).
    Initial positions are ``U(-1, 1)``, velocities 0.

    :param n_dims: N >= 1.
    :param wind: R_i >= 0 per dimension (length N); default ``11 i``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        n_dims: int = 2,
        wind: Optional[Sequence[float]] = None,
        dt: float = 0.05,
        max_acceleration: float = 10.0,
        damping: float = 2.0,
        render_mode: Optional[str] = None,
    ):
        if isinstance(n_dims, bool) or not isinstance(n_dims, (int, np.integer)) or n_dims < 1:
            raise ValueError(f"n_dims: must be an integer >= 1, got {n_dims!r}")
        wind_arr = 11.0 * np.arange(n_dims) if wind is None else np.asarray(wind, dtype=np.float64).reshape(-1)
        if wind_arr.shape != (n_dims,):
            raise ValueError(f"wind: needs one range per dimension ({n_dims}), got {len(wind_arr)}: {wind_arr.tolist()}")
        if not np.all(np.isfinite(wind_arr)) or np.any(wind_arr < 0):
            raise ValueError(f"wind: ranges must be finite and >= 0, got {wind_arr.tolist()}")
        for name, value in (("dt", dt), ("max_acceleration", max_acceleration)):
            if not value > 0:
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if not 0 <= damping * dt < 1:
            raise ValueError(f"damping: need 0 <= damping * dt < 1, got damping={damping!r}, dt={dt!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: unknown {render_mode!r}; allowed: {self.metadata['render_modes']}")
        self.n_dims = int(n_dims)
        self.wind = wind_arr
        self.dt, self.max_acceleration, self.damping = float(dt), float(max_acceleration), float(damping)
        self.render_mode = render_mode
        high = np.concatenate([np.full(n_dims, WALL), np.full(n_dims, np.inf)]).astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n_dims,), dtype=np.float32)
        self.position = np.zeros(n_dims)
        self.velocity = np.zeros(n_dims)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.position, self.velocity]).astype(np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-1.0, 1.0, self.n_dims)
        self.velocity = np.zeros(self.n_dims)
        return self._obs(), {}

    def step(self, action: np.ndarray) -> Tuple[np.ndarray, float, bool, bool, Dict[str, Any]]:
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        wind = self.np_random.uniform(-self.wind, self.wind)
        acceleration = self.max_acceleration * action + wind
        self.velocity = (1.0 - self.damping * self.dt) * self.velocity + self.dt * acceleration
        position = self.position + self.dt * self.velocity
        hit = np.abs(position) >= WALL
        self.position = np.clip(position, -WALL, WALL)
        self.velocity[hit] = 0.0
        return self._obs(), 0.0, False, False, {"wind": wind}

    def render(self) -> Optional[np.ndarray]:
        """``rgb_array``: the plane for N = 2, one horizontal bar per dimension otherwise."""
        if self.render_mode != "rgb_array":
            return None
        size = 256
        frame = np.full((size, size, 3), 255, dtype=np.uint8)
        to_pixel = lambda x: int(round((x + WALL) / (2 * WALL) * (size - 1)))  # noqa: E731
        if self.n_dims == 2:
            col, row = to_pixel(self.position[0]), size - 1 - to_pixel(self.position[1])
            frame[max(row - 4, 0): row + 5, max(col - 4, 0): col + 5] = (200, 30, 30)
            return frame
        lane = size / self.n_dims
        for i, x in enumerate(self.position):
            top, bottom = int(i * lane + lane * 0.3), int(i * lane + lane * 0.7) + 1
            frame[top:bottom, :] = (220, 220, 220)
            col = to_pixel(x)
            frame[top:bottom, max(col - 3, 0): col + 4] = (200, 30, 30)
        return frame
