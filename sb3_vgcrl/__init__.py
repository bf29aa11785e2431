"""sb3-vgcrl: variational goal-conditioned RL (Choi et al., ICML 2021) for Stable-Baselines3.

The package is the SB3 extension (the latent-goal wrapper, priors, q, the P-HER buffer, the algorithm and its
callbacks); ``sb3_vgcrl.zoo`` is the rl-zoo layer above it (hyperparameter files and presets, run folders, the
commands), ``sb3_vgcrl.experiments`` the grids, searches and tables, ``sb3_vgcrl.experts`` the expert tooling.
``import sb3_vgcrl`` loads the extension only; the preset entry points load the zoo layer on first use.
"""

import importlib
import warnings
from typing import Any

from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
from sb3_vgcrl.callbacks import IntrinsicEvalCallback
from sb3_vgcrl.envs import register_envs
from sb3_vgcrl.posterior import Posterior
from sb3_vgcrl.priors import Prior, StandardNormalPrior, UniformBoxPrior, UniformCategoricalPrior
from sb3_vgcrl.vgcrl_sac import VGCRLSAC
from sb3_vgcrl.wrapper import LatentGoalWrapper

__version__ = "0.1.0"

register_envs()

__all__ = [
    "VGCRLSAC",
    "IntrinsicEvalCallback",
    "LatentGoalWrapper",
    "Posterior",
    "PosteriorHerReplayBuffer",
    "Prior",
    "StandardNormalPrior",
    "UniformBoxPrior",
    "UniformCategoricalPrior",
    "make_env",
    "preset_config",
    "preset_model",
]

#: the preset entry points: names of the zoo layer, imported when first read
_PRESETS = {"make_env", "preset_config", "preset_model"}

#: names this package exported before 2026-12-22 -> (module, name there): they still import, with a DeprecationWarning
_MOVED = {
    "Discriminator": ("sb3_vgcrl.posterior", "FamilyPosterior"),
    "DiscriminatorTrainer": ("sb3_vgcrl.posterior_trainer", "PosteriorTrainer"),
    "LeanSAC": ("sb3_vgcrl.lean_sac", "LeanSAC"),
    "LipschitzLinear": ("sb3_vgcrl.spectral_norm", "SpectralNormLinear"),
    "PosteriorConfig": ("sb3_vgcrl.posterior", "PosteriorConfig"),
    "SkillEnv": ("sb3_vgcrl.skills", "SkillEnv"),
    "WindyPointMassEnv": ("sb3_vgcrl.envs", "WindyPointMassEnv"),
    "intrinsic_reward": ("sb3_vgcrl.posterior", "intrinsic_reward"),
    "make_prior": ("sb3_vgcrl.priors", "make_prior"),
}


def __getattr__(name: str) -> Any:
    if name in _PRESETS:
        return getattr(importlib.import_module("sb3_vgcrl.zoo.presets"), name)
    if name in _MOVED:
        module, new = _MOVED[name]
        warnings.warn(f"sb3_vgcrl.{name} is deprecated: use {module}.{new}", DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(module), new)
    raise AttributeError(f"module 'sb3_vgcrl' has no attribute {name!r}")
