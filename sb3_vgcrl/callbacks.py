"""SB3 callbacks of training runs: intrinsic evaluation, and checkpoints that survive a kill (q's own
trainer, a callback too, is the algorithm's: :class:`sb3_vgcrl.posterior_trainer.PosteriorTrainer`)."""

import os
import pathlib
import re
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback

from sb3_vgcrl.atomic import atomic_open, atomic_path
from sb3_vgcrl.checks import check_int
from sb3_vgcrl.envs import layouts
from sb3_vgcrl.metrics import EvaluationEpisodes, Rollouts, intrinsic_objective_of, maze_of_vec_env


class IntrinsicEvalCallback(EvalCallback):
    """SB3's EvalCallback judged by the intrinsic objective.

    The eval env is a LatentGoalWrapper env (z from the prior at each reset); the model
    attaches its q to it (VGCRLSAC does so for the eval env of every EvalCallback given to
    ``learn``), so episode returns are intrinsic returns ``sum_t log q(z|s_t) - log p(z)``.
    It also logs ``eval/F`` (the per-step mean, nats) and ``eval/F_sem`` (its standard error over the
    episodes) and stores them as ``F`` and ``F_sem`` in ``evaluations.npz``; the best model is the one with
    the highest mean intrinsic return (the same ranking as F for fixed-length episodes). Each episode is
    rolled out once: SB3's ``evaluate_policy`` runs them, and its per-step callback records them
    (:class:`~sb3_vgcrl.metrics.EvaluationEpisodes`); when the last one ends, F and ``extra_metrics`` are
    computed from them and recorded, so every ``eval/*`` value is in the logger's dump of its own
    evaluation (SB3's, right after ``evaluate_policy``), at that evaluation's step.

    :param extra_metrics: called with the model and the evaluation's episodes
        (:class:`~sb3_vgcrl.metrics.Rollouts`) at each evaluation; its values (e.g. coverage of those
        episodes and LGR on target rollouts, :func:`sb3_vgcrl.zoo.run_metrics.model_metrics`) are logged as
        ``eval/<key>`` and stored under ``<key>`` in ``evaluations.npz`` (NaN for None).
    :param position_keys: ``info`` entries of the torso position the episodes record (for coverage); None: the
        eval env's own (:func:`sb3_vgcrl.envs.layouts.position_keys` of its id, none for an env without a layout).
    :param eval_seed: reseed the eval env with it before every evaluation, so that each one runs the
        same latents and initial states (differences between evaluations are the policy's, which
        makes picking the best model less noisy) and ``evaluate`` on a saved model reproduces its F.
    :param final_evaluation: also evaluate the final model when ``learn`` reaches its step count and the last
        evaluation was earlier (a run shorter than ``eval_freq`` still gets ``evaluations.npz`` and a best model);
        a run stopped early (a callback returned False) is not evaluated again. The train command turns it on.

    Other parameters are SB3's ``EvalCallback``'s.
    """

    def __init__(self, *args: Any, extra_metrics: Optional[Callable[[Any, Rollouts], Dict[str, Optional[float]]]] = None,
                 eval_seed: Optional[int] = None, position_keys: Optional[Sequence[str]] = None,
                 final_evaluation: bool = False,
                 **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.final_evaluation = final_evaluation
        self.extra_metrics = extra_metrics
        self.eval_seed = eval_seed
        self.position_keys = None if position_keys is None else tuple(position_keys)
        self.evaluations_f: List[float] = []
        self.evaluations_f_sem: List[float] = []
        self.evaluations_extra: Dict[str, List[float]] = {}
        #: the episodes of the evaluation under way (None between evaluations)
        self.episodes: Optional[EvaluationEpisodes] = None
        #: where evaluations.npz goes (atomically); SB3's own in-place write goes to a hidden scratch file
        self.evaluations_path: Optional[pathlib.Path] = None
        if self.log_path is not None:
            self.evaluations_path = pathlib.Path(f"{self.log_path}.npz")
            self.log_path = str(self.evaluations_path.with_name(f".{self.evaluations_path.stem}.tmp-{os.getpid()}"))

    def restore(self, until_step: int) -> None:
        """Continue the evaluations in ``evaluations.npz`` (a resumed run): those at or before
        ``until_step`` are kept, and the best mean return among them is the one to beat. Set ``n_calls``
        to the resumed step's first: an evaluation due at ``until_step`` that is missing (the run stopped
        between that step's checkpoint and its evaluation) runs when training starts, on the model the
        checkpoint holds, which is what the uninterrupted run evaluated."""
        self._evaluate_at_start = False
        if self.evaluations_path is None or not self.evaluations_path.is_file():
            self._evaluate_at_start = self._due(until_step)
            return
        with np.load(self.evaluations_path) as data:
            keep = np.asarray(data["timesteps"]) <= until_step
            self.evaluations_timesteps = [int(t) for t in data["timesteps"][keep]]
            self.evaluations_results = [list(r) for r in data["results"][keep]]
            self.evaluations_length = [list(n) for n in data["ep_lengths"][keep]]
            self.evaluations_f = [float(f) for f in data["F"][keep]]
            self.evaluations_f_sem = [float(f) for f in data["F_sem"][keep]] if "F_sem" in data.files else \
                [float("nan")] * len(self.evaluations_f)
            base = {"timesteps", "results", "ep_lengths", "F", "F_sem"}
            self.evaluations_extra = {key: [float(v) for v in data[key][keep]] for key in data.files if key not in base}
        if self.evaluations_results:
            self.best_mean_reward = float(max(np.mean(r) for r in self.evaluations_results))
        self._evaluate_at_start = self._due(until_step) and (not self.evaluations_timesteps
                                                             or self.evaluations_timesteps[-1] < until_step)

    def _due(self, step: int) -> bool:
        """Whether an evaluation falls on ``step`` (``n_calls`` set to it, as a resumed run does)."""
        return step > 0 and self.eval_freq > 0 and self.n_calls > 0 and self.n_calls % self.eval_freq == 0

    def _init_callback(self) -> None:
        super()._init_callback()
        if self.position_keys is None:
            spec = self.eval_env.get_attr("spec", indices=[0])[0]
            self.position_keys = layouts.position_keys(spec.id) if spec is not None else ()

    def _on_training_start(self) -> None:
        super()._on_training_start()
        if getattr(self, "_evaluate_at_start", False):
            self._evaluate_at_start = False
            self._on_step()  # n_calls is a multiple of eval_freq: the missing evaluation, at this step

    def _on_training_end(self) -> None:
        super()._on_training_end()
        finished = self.num_timesteps >= getattr(self.model, "_total_timesteps", float("inf"))
        evaluated = bool(self.evaluations_timesteps) and self.evaluations_timesteps[-1] >= self.num_timesteps
        if self.final_evaluation and self.eval_freq > 0 and finished and not evaluated:
            eval_freq, self.eval_freq = self.eval_freq, 1  # SB3's _on_step evaluates when n_calls % eval_freq == 0
            try:
                self._on_step()
            finally:
                self.eval_freq = eval_freq

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return super()._on_step()
        if self.eval_seed is not None:
            self.eval_env.seed(self.eval_seed)  # the same latents and starts at every evaluation
        self.episodes = EvaluationEpisodes(self.eval_env.num_envs, self.position_keys or (), maze_of_vec_env(self.eval_env))
        try:
            keep_going = super()._on_step()  # evaluate_policy calls _log_success_callback at every step
        finally:
            self.episodes = None
        if self.evaluations_path is not None and self.log_path is not None:
            pathlib.Path(f"{self.log_path}.npz").unlink(missing_ok=True)
            with atomic_open(self.evaluations_path) as file:
                arrays: Dict[str, Any] = dict(timesteps=self.evaluations_timesteps, results=self.evaluations_results,
                                              ep_lengths=self.evaluations_length, F=self.evaluations_f,
                                              F_sem=self.evaluations_f_sem, **self.evaluations_extra)
                np.savez(file, **arrays)
        return keep_going

    def _log_success_callback(self, locals_: Dict[str, Any], globals_: Dict[str, Any]) -> None:
        """SB3's success-rate record, and the step of the evaluation's episodes; after the last one, its metrics."""
        super()._log_success_callback(locals_, globals_)
        episodes = self.episodes
        if episodes is None:
            return
        episodes.record(locals_)
        if locals_["done"] and len(episodes.returns) == self.n_eval_episodes:
            self._record_intrinsic_metrics(episodes)

    def _record_intrinsic_metrics(self, episodes: EvaluationEpisodes) -> None:
        f, f_sem = intrinsic_objective_of(episodes.returns, episodes.lengths)
        self.evaluations_f.append(f)
        self.evaluations_f_sem.append(f_sem)
        self.logger.record("eval/F", f)
        self.logger.record("eval/F_sem", f_sem)
        if self.extra_metrics is not None:
            for key, value in self.extra_metrics(self.model, episodes.rollouts()).items():
                if key == "F":
                    continue  # F comes from the evaluation episodes above
                value = np.nan if value is None else float(value)
                self.evaluations_extra.setdefault(key, []).append(value)
                self.logger.record(f"eval/{key}", value)


class SafeCheckpointCallback(CheckpointCallback):
    """SB3's CheckpointCallback, safe to kill at any moment: every file is written atomically and the
    model's zip last, so a checkpoint whose zip exists is complete (its replay buffer and VecNormalize
    beside it); only the newest ``keep_replay_buffers`` buffers are kept (0: all), since each is as
    large as the filled part of the buffer.

    Files: ``<prefix>_<T>_steps.zip``, ``<prefix>_replay_buffer_<T>_steps.pkl``,
    ``<prefix>_vecnormalize_<T>_steps.pkl`` (T = env steps), as SB3 names them.
    """

    def __init__(self, *args: Any, keep_replay_buffers: int = 1, **kwargs: Any):
        super().__init__(*args, **kwargs)
        self.keep_replay_buffers = check_int("keep_replay_buffers", keep_replay_buffers, minimum=0)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save_checkpoint()
        return True

    def save_checkpoint(self) -> pathlib.Path:
        """Write the checkpoint of the current step.

        :return: the model's zip."""
        vec_normalize = self.model.get_vec_normalize_env()
        if self.save_vecnormalize and vec_normalize is not None:
            with atomic_path(self._checkpoint_path("vecnormalize_", extension="pkl")) as tmp:
                vec_normalize.save(str(tmp))
        if self.save_replay_buffer and getattr(self.model, "replay_buffer", None) is not None:
            self.model.save_replay_buffer(self._checkpoint_path("replay_buffer_", extension="pkl"))  # type: ignore[attr-defined]
        model_path = pathlib.Path(self._checkpoint_path(extension="zip"))
        self.model.save(model_path)
        self._prune_replay_buffers()
        if self.verbose >= 2:
            print(f"Saving model checkpoint to {model_path}")
        return model_path

    def _prune_replay_buffers(self) -> None:
        if self.keep_replay_buffers == 0:
            return
        pattern = re.compile(rf"{re.escape(self.name_prefix)}_replay_buffer_(\d+)_steps\.pkl")
        found = []
        for path in pathlib.Path(self.save_path).glob(f"{self.name_prefix}_replay_buffer_*_steps.pkl"):
            match = pattern.fullmatch(path.name)
            if match:
                found.append((int(match.group(1)), path))
        for _, path in sorted(found)[:-self.keep_replay_buffers]:
            path.unlink(missing_ok=True)
