"""Expert target states for latent goal reaching (the paper's appendix D.2): the tools that make the shipped sets.

:mod:`~sb3_vgcrl.experts.training` trains one SAC expert conditioned on the target velocity (the task and the run),
:mod:`~sb3_vgcrl.experts.collection` rolls it out (kept states, reference episodes, probes), and
:mod:`~sb3_vgcrl.experts.cli` is ``python -m sb3_vgcrl.experts train|collect|probe``. Nothing on the training path
imports this package: runs read the sets through :mod:`sb3_vgcrl.target_states`.
"""

from sb3_vgcrl.experts.cli import build_parser, main
from sb3_vgcrl.experts.collection import collect_target_states, probe_expert, reference_rollouts
from sb3_vgcrl.experts.training import TargetVelocityWrapper, train_expert

__all__ = ["TargetVelocityWrapper", "build_parser", "collect_target_states", "main", "probe_expert", "reference_rollouts", "train_expert"]
