"""sb3-vgcrl: variational goal-conditioned RL (Choi et al., ICML 2021) for Stable-Baselines3."""

from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
from sb3_vgcrl.callbacks import IntrinsicEvalCallback
from sb3_vgcrl.discriminator import Discriminator, LipschitzLinear, Posterior, PosteriorConfig, intrinsic_reward
from sb3_vgcrl.envs import WindyPointMassEnv, register_envs
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.presets import make_env, preset_config
from sb3_vgcrl.priors import Prior, StandardNormalPrior, UniformBoxPrior, UniformCategoricalPrior, make_prior
from sb3_vgcrl.skills import SkillEnv
from sb3_vgcrl.vgcrl_sac import VGCRLSAC, DiscriminatorTrainer
from sb3_vgcrl.wrapper import LatentGoalWrapper

__version__ = "0.1.0"

register_envs()

__all__ = [
    "VGCRLSAC",
    "Discriminator",
    "DiscriminatorTrainer",
    "IntrinsicEvalCallback",
    "LatentGoalWrapper",
    "LeanSAC",
    "LipschitzLinear",
    "Posterior",
    "PosteriorConfig",
    "PosteriorHerReplayBuffer",
    "Prior",
    "SkillEnv",
    "StandardNormalPrior",
    "UniformBoxPrior",
    "UniformCategoricalPrior",
    "WindyPointMassEnv",
    "intrinsic_reward",
    "make_env",
    "make_prior",
    "preset_config",
]
