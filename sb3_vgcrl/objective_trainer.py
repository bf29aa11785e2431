"""What the trainers of the two objectives share (q's :class:`~sb3_vgcrl.posterior_trainer.PosteriorTrainer`, phi's
:class:`~sb3_vgcrl.representation_trainer.RepresentationTrainer`): the SB3 callback that ``VGCRLSAC.train`` calls
at each gradient step, keeps the SAC batch's mean reward, and records its logs at every episode end."""

import contextlib
from typing import Any, ContextManager, Dict, Optional

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_vgcrl.buffer import PosteriorReplayBufferSamples


class ObjectiveTrainer(BaseCallback):
    """The interface ``VGCRLSAC.train`` calls: ``sac_batch()`` around each sampled batch, ``train_on(batch)`` after
    it, :meth:`latest_values` for the finiteness check and :meth:`record_logs` (``train/intrinsic_reward`` here, the
    objective's own keys in :meth:`_record_step`)."""

    model: Any  # a VGCRLSAC, set up

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        #: mean reward of the last SAC batch (a 0-d tensor), or None
        self.last_reward_mean: Optional[th.Tensor] = None

    def sac_batch(self) -> ContextManager[None]:
        """Around the sampling of one SAC batch and the objective's step on it (what the two may share)."""
        return contextlib.nullcontext()

    def train_on(self, batch: Optional[PosteriorReplayBufferSamples]) -> None:
        """The objective's step(s) for one SAC gradient step, on ``batch`` (None: SB3's ``SAC.train`` sampled it)."""
        raise NotImplementedError

    def latest_values(self) -> Dict[str, th.Tensor]:
        """The latest step's values under their log keys, which ``VGCRLSAC`` checks are finite."""
        raise NotImplementedError

    def _on_step(self) -> bool:
        if np.any(self.locals.get("dones", False)):
            self.record_logs()
        return True

    def record_logs(self) -> None:
        """Record the objective's latest step and the latest batch's mean reward in the logger."""
        self._record_step()
        if self.last_reward_mean is not None:
            self.logger.record("train/intrinsic_reward", self.last_reward_mean.item())

    def _record_step(self) -> None:
        """Record the objective's own values of its latest step."""
        raise NotImplementedError
