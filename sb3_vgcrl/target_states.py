"""Target-state sets for LGR (the paper's appendix D.2), as training, evaluation and the results table read
them: the versioned ``.npz`` format, the shipped sets, and the reference scores beside LGR. Making a set is
:mod:`sb3_vgcrl.experts`' job, which nothing on the training path imports."""

import dataclasses
import importlib.resources
import json
import pathlib
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from sb3_vgcrl import metrics
from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.envs.layouts import velocity_layout

FORMAT_VERSION = 2
#: formats ``load_target_states`` reads (1: no reference rollouts)
READABLE_FORMATS = (1, 2)


def save_target_states(path: pathlib.Path, env_id: str, data: Dict[str, Any], metadata: Dict[str, Any]) -> None:
    """Write a versioned set (compressed): arrays plus ``metadata`` (JSON) with env id, layout, budget, errors."""
    layout = velocity_layout(env_id)
    meta = {
        "format_version": FORMAT_VERSION,
        "env_id": env_id,
        "velocity_obs_indices": list(layout.obs_indices),
        "velocity_info_keys": list(layout.info_keys),
        "position_info_keys": list(layout.position_keys),
        "observation_layout": f"{env_id} default observation ({data['observations'].shape[1]} values)",
        "mean_tracking_error": float(np.mean(data["tracking_error"])) if len(data["tracking_error"]) else None,
        **metadata,
    }
    with atomic_open(path) as file:
        np.savez_compressed(file, metadata=np.array(json.dumps(meta)), **data)


#: The reference scores next to LGR: a zero-action policy's and the expert's, on the same targets.
REFERENCE_KEYS = ("LGR_v_zero", "LGR_v_expert", "LGR_z_zero", "LGR_z_expert")


@dataclasses.dataclass
class TargetStates:
    """A loaded set. Shapes: ``observations`` ``(n, obs_dim)``, ``target_velocity`` and ``positions``
    ``(n, axes)``, ``tracking_error`` ``(targets, axes)``; ``metadata`` as saved; ``reference``: the
    arrays of :func:`reference_rollouts` (empty for a set without them)."""

    observations: np.ndarray
    target_velocity: np.ndarray
    positions: np.ndarray
    tracking_error: np.ndarray
    metadata: Dict[str, Any]
    reference: Dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def velocity_obs_indices(self) -> List[int]:
        return list(self.metadata["velocity_obs_indices"])

    def goal_features(self, goal_indices: Optional[Sequence[int]] = None,
                      goal_info_keys: Optional[Sequence[str]] = None, observations: Optional[np.ndarray] = None,
                      positions: Optional[np.ndarray] = None) -> np.ndarray:
        """g(s) as a LatentGoalWrapper with these settings computes it, for each target state (or for the
        given ``observations`` / ``positions`` of other states of this env)."""
        observations = self.observations if observations is None else observations
        positions = self.positions if positions is None else positions
        parts = [] if goal_indices is None and goal_info_keys is not None else \
            [observations if goal_indices is None else observations[:, list(goal_indices)]]
        if goal_info_keys is not None:
            keys = list(self.metadata["position_info_keys"])
            missing = [k for k in goal_info_keys if k not in keys]
            if missing:
                raise ValueError(f"goal_info_keys: {missing} are not stored in the target states (stored: {keys})")
            parts.append(positions[:, [keys.index(k) for k in goal_info_keys]])
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=1)

    def reference_scores(self, chosen: Optional[np.ndarray] = None, posterior: Any = None,
                         goal_indices: Optional[Sequence[int]] = None,
                         goal_info_keys: Optional[Sequence[str]] = None) -> Dict[str, Optional[float]]:
        """LGR_v(s) and LGR(z) of the zero-action policy and of the expert on the target states ``chosen``
        (indices, all by default), with the definitions of :mod:`sb3_vgcrl.metrics` applied to the stored
        last steps of their episodes. LGR(z) needs the model's q (``posterior``: z* = mode q(z | g(s*))
        against mode q(z | g(s_t))); without it, or for a set without reference rollouts, those are None.
        """
        scores: Dict[str, Optional[float]] = dict.fromkeys(REFERENCE_KEYS)
        if not self.reference:
            return scores
        chosen = np.arange(len(self.observations)) if chosen is None else np.asarray(chosen)
        targets = np.unique(self.target_velocity, axis=0)
        ends = np.cumsum(self.reference["reference_expert_lengths"])
        segments: Dict[str, List[Tuple[np.ndarray, np.ndarray]]] = {"zero": [], "expert": []}
        for i in chosen:
            k = int(np.flatnonzero((targets == self.target_velocity[i]).all(axis=1))[0])
            start = ends[k] - self.reference["reference_expert_lengths"][k]
            segments["expert"].append((self.reference["reference_expert_observations"][start:ends[k]],
                                       self.reference["reference_expert_positions"][start:ends[k]]))
            segments["zero"].append((self.reference["reference_zero_observations"], self.reference["reference_zero_positions"]))
        z_star = None if posterior is None else \
            metrics.target_latents(posterior, self.goal_features(goal_indices, goal_info_keys)[chosen])
        for name, parts in segments.items():
            goals = [self.goal_features(goal_indices, goal_info_keys, o, p) for o, p in parts]
            episodes = metrics.Rollouts(np.zeros((len(parts), 0)) if z_star is None else z_star, goals,
                                        [o for o, _ in parts], [p for _, p in parts])
            scores[f"LGR_v_{name}"] = metrics.velocity_goal_reaching(episodes, self.observations[chosen],
                                                                     self.velocity_obs_indices, last_fraction=1.0)
            if posterior is not None:
                scores[f"LGR_z_{name}"] = metrics.latent_goal_reaching(episodes, posterior, last_fraction=1.0)
        return scores


def available_target_states() -> List[str]:
    folder = importlib.resources.files("sb3_vgcrl.data")
    return sorted(p.name[len("target_states_"):-len(".npz")] for p in folder.iterdir()
                  if p.name.startswith("target_states_") and p.name.endswith(".npz"))


def load_target_states(name_or_path: str) -> TargetStates:
    """A shipped set by env id (``"HalfCheetah-v4"``), or a ``.npz`` file by path."""
    path = pathlib.Path(name_or_path)
    if not (path.suffix == ".npz" and path.is_file()):
        if name_or_path not in available_target_states():
            raise ValueError(f"target states: no set named {name_or_path!r}; available: "
                             f"{', '.join(available_target_states()) or 'none'} (or give a .npz path)")
        path = pathlib.Path(str(importlib.resources.files("sb3_vgcrl.data").joinpath(f"target_states_{name_or_path}.npz")))
    with np.load(path) as data:
        metadata = json.loads(str(data["metadata"]))
        if metadata.get("format_version") not in READABLE_FORMATS:
            raise ValueError(f"target states: {path} has format {metadata.get('format_version')}, "
                             f"expected one of {READABLE_FORMATS}")
        reference = {key: data[key] for key in data.files if key.startswith("reference_")}
        return TargetStates(data["observations"], data["target_velocity"], data["positions"], data["tracking_error"],
                            metadata, reference)


def target_states_for(env_id: str, name: Optional[str] = None) -> Optional[TargetStates]:
    """The set to judge ``env_id`` on: ``name`` (a shipped set or a ``.npz`` path), or by default
    the set shipped for ``env_id`` (None when there is none).

    :raises ValueError: an unknown set, or an env without a velocity layout (LGR_v needs one).
    """
    if name is None:
        if env_id not in available_target_states():
            return None
        name = env_id
    states = load_target_states(name)
    velocity_layout(env_id)
    return states
