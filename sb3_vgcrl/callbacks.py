"""SB3 callbacks of the method: the discriminator's training loop and intrinsic evaluation."""

from typing import TYPE_CHECKING, Any, Callable, Dict, List, Optional

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

if TYPE_CHECKING:
    from sb3_vgcrl.vgcrl_sac import VGCRLSAC


class DiscriminatorTrainer(BaseCallback):
    """Trains q(z | g) by maximum likelihood on real ``(z, g')`` pairs from the replay buffer.

    :meth:`VGCRLSAC.learn` adds it by itself, first in the callback list. q takes
    ``disc_gradient_steps`` steps per SAC gradient step, under SAC's own condition
    (``num_timesteps > learning_starts``). With a shared batch (``disc_batch_size=None``)
    the first of them happens inside SAC's update (see :meth:`VGCRLSAC.train`); this
    callback takes the others at the end of each rollout, just before SAC's update.
    Logs ``train/disc_loss`` (nats), ``train/F_batch`` (the batch estimate of F, nats),
    ``train/intrinsic_reward`` (mean recomputed reward of the last SAC batch) and
    ``train/disc_n_updates``, all from the latest step.
    """

    model: "VGCRLSAC"

    def __init__(self, verbose: int = 0):
        super().__init__(verbose)
        self._rollout_env_steps = 0

    def _on_rollout_start(self) -> None:
        self._rollout_env_steps = 0

    def _on_step(self) -> bool:
        self._rollout_env_steps += self.model.n_envs
        return True

    def _on_rollout_end(self) -> None:
        model = self.model
        if not model.num_timesteps > model.learning_starts:
            return
        sac_steps = model.gradient_steps if model.gradient_steps >= 0 else self._rollout_env_steps
        steps_per_sac_step = model.disc_gradient_steps - int(model.shares_sac_batch)
        for _ in range(sac_steps * steps_per_sac_step):
            model.train_discriminator_step()
        if model.disc_last_step is not None:
            loss, f_batch = model.disc_last_step
            self.logger.record("train/disc_loss", loss.item())
            self.logger.record("train/F_batch", f_batch.item())
            self.logger.record("train/disc_n_updates", model.disc_n_updates, exclude="tensorboard")
        last_reward = model.replay_buffer.last_reward_mean  # type: ignore[union-attr]
        if last_reward is not None:
            self.logger.record("train/intrinsic_reward", last_reward.item())


class IntrinsicEvalCallback(EvalCallback):
    """SB3's EvalCallback judged by the intrinsic objective.

    The eval env is a LatentGoalWrapper env (z from the prior at each reset); the callback
    attaches the model's q to it, so episode returns are intrinsic returns
    ``sum_t log q(z|s_t) - log p(z)``. It also logs ``eval/F`` (the per-step mean, nats)
    and stores it as ``F`` in ``evaluations.npz``; the best model is the one with the
    highest mean intrinsic return (the same ranking as F for fixed-length episodes).

    :param extra_metrics: called with the model at each evaluation; its values (e.g. LGR_z,
        LGR_v, coverage from :func:`sb3_vgcrl.metrics.model_metrics`) are logged as
        ``eval/<key>`` and stored under ``<key>`` in ``evaluations.npz`` (NaN for None).
    Other parameters are SB3's ``EvalCallback``'s.
    """

    def __init__(self, *args: Any, extra_metrics: Optional[Callable[[Any], Dict[str, Optional[float]]]] = None,
                 **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.extra_metrics = extra_metrics
        self.evaluations_f: List[float] = []
        self.evaluations_extra: Dict[str, List[float]] = {}

    def _init_callback(self) -> None:
        super()._init_callback()
        self.eval_env.env_method("attach_discriminator", self.model.discriminator)

    def _on_step(self) -> bool:
        n_before = len(self.evaluations_results)
        keep_going = super()._on_step()
        if len(self.evaluations_results) > n_before:
            returns = np.asarray(self.evaluations_results[-1], dtype=np.float64)
            lengths = np.asarray(self.evaluations_length[-1], dtype=np.float64)
            self.evaluations_f.append(float(np.sum(returns) / np.sum(lengths)))
            self.logger.record("eval/F", self.evaluations_f[-1])
            if self.extra_metrics is not None:
                for key, value in self.extra_metrics(self.model).items():
                    if key == "F":
                        continue  # F comes from the evaluation episodes above
                    value = np.nan if value is None else float(value)
                    self.evaluations_extra.setdefault(key, []).append(value)
                    self.logger.record(f"eval/{key}", value)
            if self.log_path is not None:
                np.savez(
                    self.log_path,
                    timesteps=self.evaluations_timesteps,
                    results=self.evaluations_results,
                    ep_lengths=self.evaluations_length,
                    F=self.evaluations_f,
                    **self.evaluations_extra,
                )
        return keep_going
