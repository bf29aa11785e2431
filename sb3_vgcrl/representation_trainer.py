"""phi's trainer: the SB3 callback that owns METRA's representation loss, its dual variable's, their optimizer step
and their logs (the distance objective's counterpart of :class:`~sb3_vgcrl.posterior_trainer.PosteriorTrainer`,
with the same interface, which ``VGCRLSAC.train`` calls at each gradient step)."""

import contextlib
from typing import Any, Dict, Iterator, Optional

import torch as th

from sb3_vgcrl import optimizers
from sb3_vgcrl.buffer import PosteriorReplayBufferSamples
from sb3_vgcrl.objective_trainer import ObjectiveTrainer


class RepresentationTrainer(ObjectiveTrainer):
    """Trains phi and log lambda (``model.representation``, :class:`~sb3_vgcrl.metra.DistanceRepresentation`) on the
    real transitions ``(g, g', z)`` of each SAC batch, one step per SAC gradient step, as METRA does (phi's and
    lambda's losses on the batch SAC then trains on; the batch's rewards were scored with phi before this step).

    Logs, recorded at every episode end from the latest step: ``train/phi_loss``, ``train/lambda``,
    ``train/constraint_penalty`` (the mean of ``min(1 - step, slack)``: negative while phi's steps exceed 1 on
    average), ``train/constraint_violation`` (the share of the batch's transitions whose step exceeds 1),
    ``train/intrinsic_reward`` (the SAC batch's mean reward, phi's units per env step) and
    ``train/representation_n_updates``.
    """

    model: Any  # a VGCRLSAC with objective="metra", set up

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        #: what the logs show of phi's last step (0-d tensors)
        self.last_step: Optional[Dict[str, th.Tensor]] = None

    @contextlib.contextmanager
    def sac_batch(self) -> Iterator[None]:
        """Around the sampling of one SAC batch and phi's step on it: phi keeps its forward of the batch's g and g'
        (:meth:`~sb3_vgcrl.metra.DistanceRepresentation.forward_kept`), so that one evaluation scores the rewards in
        the buffer and gives phi's loss here."""
        with self.model.representation.forward_kept():
            yield

    def train_on(self, batch: Optional[PosteriorReplayBufferSamples]) -> None:
        """phi's step for one SAC gradient step, on ``batch``'s real transitions, or on transitions sampled for it
        (``None``: SB3's ``SAC.train`` sampled the batch)."""
        model = self.model
        if batch is None:
            goals, next_goals, latents = model.replay_buffer.sample_transitions(model.batch_size)
        else:
            self.last_reward_mean = batch.rewards.mean()
            goals, next_goals, latents = batch.goals, batch.next_goals, batch.latents
        self.step(goals, next_goals, latents)

    def step(self, goals: th.Tensor, next_goals: th.Tensor, latents: th.Tensor) -> None:
        """One optimizer step of phi and log lambda on real transitions ``g -> g'`` ``(batch, dim_g)`` of skills z
        ``(batch, G)``: the two losses' gradients touch disjoint parameters, so one Adam steps both."""
        model, phi = self.model, self.model.representation
        losses = phi.losses(goals, next_goals, latents, discrete=model.prior.discrete)
        optimizer = model.representation_optimizer
        optimizers.zero_grad(optimizer)
        (losses["phi_loss"] + losses["dual_loss"]).backward()
        optimizers.step(optimizer)
        model.representation_n_updates += 1
        self.last_step = {key: value.detach() for key, value in losses.items() if key != "dual_loss"}

    def latest_values(self) -> Dict[str, th.Tensor]:
        """The latest step's values under their log keys, which ``VGCRLSAC`` checks are finite."""
        values: Dict[str, th.Tensor] = {}
        if self.last_step is not None:
            values["train/phi_loss"], values["train/lambda"] = self.last_step["phi_loss"], self.last_step["lambda"]
        if self.last_reward_mean is not None:
            values["train/intrinsic_reward"] = self.last_reward_mean
        return values

    def _record_step(self) -> None:
        """phi's latest loss, lambda, penalty, violation and update count."""
        if self.last_step is not None:
            step = self.last_step
            self.logger.record("train/phi_loss", step["phi_loss"].item())
            self.logger.record("train/lambda", step["lambda"].item())
            self.logger.record("train/constraint_penalty", step["penalty"].item())
            self.logger.record("train/constraint_violation", step["violation"].item())
            self.logger.record("train/representation_n_updates", self.model.representation_n_updates,
                               exclude="tensorboard")
