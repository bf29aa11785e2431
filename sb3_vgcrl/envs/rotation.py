"""Turning a free-root MuJoCo robot about the vertical axis (Ant, Humanoid).

On a flat floor under vertical gravity the dynamics do not change when the whole robot is turned
about the world's z axis: a state of a gait along +x, turned by an angle theta, is a state of the same
gait along ``(cos theta, sin theta)``. The expert target states of Ant and Humanoid use this (an expert
trained on speeds along +x serves every direction of the paper's grid; :mod:`sb3_vgcrl.experts`).

How MuJoCo's free joint is turned, and how exactly each env's step follows: :class:`TurnedStepper`.
"""

from typing import Any, Dict, Optional, Tuple

import gymnasium as gym
import mujoco
import numpy as np


def has_free_root(env: gym.Env) -> bool:
    """Whether the env's first joint is a free joint (the robot's root) at the start of qpos and qvel."""
    model = env.unwrapped.model  # type: ignore[attr-defined]
    return bool(model.njnt > 0 and model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
                and model.jnt_qposadr[0] == 0 and model.jnt_dofadr[0] == 0)


def tilt_degrees(quat: np.ndarray) -> np.ndarray:
    """The angle between a root's z axis and the world's z axis, degrees in [0, 180], from its orientation
    quaternion(s) ``(..., 4)`` as MuJoCo stores them (w, x, y, z): 0 upright, 90 on its side, 180 upside down."""
    quat = np.asarray(quat, dtype=np.float64)
    norm2 = np.sum(quat**2, axis=-1)
    up_z = 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2) / norm2
    return np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))


def _turn_xy(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def turn_velocity(qvel: np.ndarray, angle: float) -> np.ndarray:
    """A free-root velocity (or acceleration) ``(nv,)`` turned by ``angle`` about the world's z axis: the
    root's linear part (world frame) turns, its angular part (body frame) and the joints stay. A new array."""
    qvel = np.array(qvel, dtype=np.float64)
    qvel[0:2] = _turn_xy(angle) @ qvel[0:2]
    return qvel


def turn_state(qpos: np.ndarray, qvel: np.ndarray, angle: float) -> Tuple[np.ndarray, np.ndarray]:
    """A free-root state turned by ``angle`` (radians, counter-clockwise) about the world's z axis
    through the origin. ``qpos`` ``(nq,)``, ``qvel`` ``(nv,)``; returns new arrays."""
    qpos = np.array(qpos, dtype=np.float64)
    qpos[0:2] = _turn_xy(angle) @ qpos[0:2]
    quat = np.empty(4)
    mujoco.mju_mulQuat(quat, np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)]), qpos[3:7])
    qpos[3:7] = quat
    return qpos, turn_velocity(qvel, angle)


class TurnedStepper:
    """Steps a private copy of ``env_id``'s env from turned states, for the observation and ``info`` of
    the turned counterpart of a recorded step.

    MuJoCo's free joint keeps its position and linear velocity in the world frame and its angular velocity
    in the body frame, so turning rotates ``qpos[0:2]``, the orientation ``qpos[3:7]`` and ``qvel[0:2]``;
    the vertical components, the angular velocity and every hinge joint stay as they are. The turned
    observation is the env's own: the turned state before a step is set in the simulator and stepped with
    the same action, so every observation term (contact forces, inertias, ...) is computed as the env
    computes it. For Ant (Newton solver) the turned step equals the recorded one turned to 1e-13; for
    Humanoid, whose PGS solver with pyramidal friction cones is not exactly rotation invariant, the x-y
    velocity after one step differs by up to 1e-2 m/s and joint speeds by up to 0.1 rad/s from the recorded
    step turned (the turned observation is still one the env produces, from a turned state).

    :param env_id: a MuJoCo env whose robot has a free root (:func:`has_free_root`).
    """

    def __init__(self, env_id: str, **kwargs: Any):
        self.env = gym.make(env_id, **kwargs).unwrapped
        if not has_free_root(self.env):
            raise ValueError(f"rotation: {env_id}'s robot has no free root joint to turn")
        self.env.reset(seed=0)

    def step(self, qpos: np.ndarray, qvel: np.ndarray, action: np.ndarray, angle: float,
             qacc_warmstart: Optional[np.ndarray] = None) -> Tuple[np.ndarray, Dict[str, Any]]:
        """The observation and ``info`` after ``action`` from the state ``(qpos, qvel)`` (before the
        step) turned by ``angle``. ``qacc_warmstart`` ``(nv,)``, the constraint solver's start at that
        step, makes an unconverged solver (Humanoid's PGS) find what the recorded step found."""
        turned_qpos, turned_qvel = turn_state(qpos, qvel, angle)
        self.env.set_state(turned_qpos, turned_qvel)  # type: ignore[attr-defined]
        if qacc_warmstart is not None:
            self.env.data.qacc_warmstart[:] = turn_velocity(qacc_warmstart, angle)  # type: ignore[attr-defined]
        obs, _, _, _, info = self.env.step(np.asarray(action))
        return np.asarray(obs), info

    def close(self) -> None:
        self.env.close()
