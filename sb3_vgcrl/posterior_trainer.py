"""q's trainer: the SB3 callback that owns q's loss, optimizer steps and logs, which ``VGCRLSAC.train`` calls at
each gradient step (q is co-trained through a callback, as the package's design has it)."""

import contextlib
from typing import Any, Dict, Iterator, Optional

import torch as th

from sb3_vgcrl import optimizers
from sb3_vgcrl.buffer import PosteriorReplayBufferSamples
from sb3_vgcrl.objective_trainer import ObjectiveTrainer
from sb3_vgcrl.posterior import FamilyPosterior, intrinsic_reward

#: newest transitions whose goals ``train/posterior_std`` averages q's std over
POSTERIOR_STD_GOALS = 256


class PosteriorTrainer(ObjectiveTrainer):
    """Trains q(z | g) by maximum likelihood on real ``(z, g')`` pairs: the one owner of q's loss, steps and logs.

    :class:`VGCRLSAC` builds it and installs it first in the callback list of every ``learn()``; nothing else
    steps q's optimizer (``model.posterior_optimizer``). ``VGCRLSAC.train`` samples each SAC batch inside :meth:`sac_batch`
    and calls :meth:`train_on` with that batch: q takes ``posterior_gradient_steps`` steps there. With
    ``posterior_batch_size=None`` the first trains on the batch's real pairs; the others (all of them with an integer
    ``posterior_batch_size``) on batches of real pairs sampled for q alone.

    Logs, recorded at every episode end (before SB3 dumps its rollout logs) from the latest
    step: ``train/posterior_loss`` (nats), ``train/F_batch`` (batch estimate of F, nats),
    ``train/intrinsic_reward`` (mean reward of the last SAC batch, nats),
    ``train/posterior_n_updates`` and, for a Gaussian q, ``train/posterior_std`` (q's std in u space, the mean over
    dimensions and the goals of the newest :data:`POSTERIOR_STD_GOALS` transitions: a collapse or a std at its
    clip shows here).

    Its settings are the model's (``posterior_gradient_steps``, ``posterior_batch_size``), read at
    each step, so a loaded model trains q as it was saved.
    """

    model: Any  # a VGCRLSAC, set up (its buffer and prior are there when a step runs)

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        #: loss and batch estimate of F (nats, 0-d tensors) of q's last step
        self.last_step: Optional[tuple] = None

    @contextlib.contextmanager
    def sac_batch(self) -> Iterator[None]:
        """Around the sampling of one SAC batch and q's steps on it. When q's first step trains on that batch,
        spectral norm's power iteration runs first (the batch's rewards and q's loss read the same weights) and q
        keeps its forward on the batch's reached goals (:meth:`~sb3_vgcrl.posterior.FamilyPosterior.forward_kept`):
        one evaluation scores the rewards in the buffer and gives q's loss here."""
        if not self.model.shares_sac_batch:
            yield
            return
        q = self.model.posterior
        q.advance_spectral_norm()
        with q.forward_kept():
            yield

    def train_on(self, batch: Optional[PosteriorReplayBufferSamples]) -> None:
        """q's steps for one SAC gradient step.

        :param batch: the SAC batch just sampled (its real ``latents`` and ``next_goals``), or ``None``: every step
            samples pairs of its own (SB3's ``SAC.train`` sampled the batch).
        """
        model, own_steps = self.model, self.model.posterior_gradient_steps
        if batch is not None:
            self.last_reward_mean = batch.rewards.mean()
            if model.shares_sac_batch:
                q = model.posterior
                self.step(q.log_prob_from(q.params(batch.next_goals), batch.latents), batch.latents)
                own_steps -= 1
        for _ in range(own_steps):
            self.step_on_own_batch()

    def step(self, log_q: th.Tensor, latents: th.Tensor) -> None:
        """One optimizer step of q on the loss ``-mean log q(z | g')`` of a batch of real pairs.

        :param log_q: ``log q(z | g')``, ``(batch,)``, with autograd.
        :param latents: the real z, ``(batch, G)`` (for the batch estimate of F).
        """
        model = self.model
        loss = -log_q.mean()
        if model.posterior_optimizer is not None:
            optimizers.zero_grad(model.posterior_optimizer)
            loss.backward()
            optimizers.step(model.posterior_optimizer)
        model.posterior_n_updates += 1
        f_batch = intrinsic_reward(model.posterior, model.prior, latents, log_q=log_q).mean()
        self.last_step = (loss.detach(), f_batch)

    def step_on_own_batch(self) -> None:
        """One step on real pairs sampled for q alone (``posterior_batch_size``, or SAC's ``batch_size``)."""
        model, q = self.model, self.model.posterior
        latents, next_goals = model.replay_buffer.sample_latent_pairs(model.posterior_batch_size or model.batch_size)
        log_q = q.log_prob_from(q.training_params(next_goals), latents)
        self.step(log_q, latents)

    def latest_values(self) -> Dict[str, th.Tensor]:
        """The latest step's values under their log keys, which ``VGCRLSAC`` checks are finite: q's loss and the batch
        estimate of F, or (before q's first step, or with SB3's own step) the SAC batch's mean reward as F."""
        values: Dict[str, th.Tensor] = {}
        if self.last_step is not None:
            values["train/posterior_loss"], values["train/F_batch"] = self.last_step
        elif self.last_reward_mean is not None:
            values["train/F_batch"] = self.last_reward_mean
        return values

    def _record_step(self) -> None:
        """q's latest loss, batch estimate of F, update count and (a Gaussian q) std."""
        if self.last_step is not None:
            loss, f_batch = self.last_step
            self.logger.record("train/posterior_loss", loss.item())
            self.logger.record("train/F_batch", f_batch.item())
            self.logger.record("train/posterior_n_updates", self.model.posterior_n_updates, exclude="tensorboard")
        q = self.model.posterior
        if isinstance(q, FamilyPosterior) and q.has_stddev:
            goals = self.model.replay_buffer.recent_goals(POSTERIOR_STD_GOALS)
            if len(goals):
                with th.no_grad():
                    self.logger.record("train/posterior_std", q.stddev(goals).mean().item())
