"""VGCRL-SAC: SAC on the intrinsic reward ``log q(z|s') - log p(z)`` with a co-trained q."""

import io
import pathlib
import warnings
from typing import Any, Dict, Iterable, List, Optional, Tuple, Type, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, ConvertCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, unwrap_vec_normalize

from sb3_vgcrl.atomic import atomic_open, with_suffix
from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
from sb3_vgcrl.callbacks import DiscriminatorTrainer
from sb3_vgcrl.discriminator import Discriminator, PosteriorConfig, intrinsic_reward
from sb3_vgcrl.priors import Prior

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class VGCRLSAC(SAC):
    """Variational GCRL (Choi et al., 2021) with SAC.

    The env must be a :class:`~sb3_vgcrl.LatentGoalWrapper` (it holds the prior p(z)).
    The model builds q(z | g) (``model.discriminator``) and its optimizer, attaches them to
    the env and the replay buffer, and trains q through a callback that ``learn()`` adds.

    :param policy: as SAC (``"MultiInputPolicy"`` for the wrapper's dict observations).
    :param env: a LatentGoalWrapper env, or a VecEnv of them.
    :param posterior: q's parameterisation: a :class:`~sb3_vgcrl.PosteriorConfig`, a dict of
        its fields (e.g. ``dict(family="gaussian", std="learned", mapping="mlp")``) or a family name.
    :param spectral_norm: Lipschitz scale c of every layer of q (0 = no spectral normalisation).
    :param disc_learning_rate: Adam learning rate of q.
    :param disc_batch_size: ``None`` (default): q trains on the real ``(z, g')`` pairs of the
        transitions each SAC gradient step samples (its batch is SAC's ``batch_size``), reusing
        the forward pass of q that computes their rewards. An integer: q samples batches of
        that many real pairs of its own (uniform over stored transitions), one forward more per step.
    :param disc_gradient_steps: steps of q per SAC gradient step (integer >= 0). With a shared
        batch the first rides on SAC's sample and any others sample their own ``batch_size`` pairs.
    :param replay_buffer_class: a :class:`~sb3_vgcrl.PosteriorHerReplayBuffer` (sub)class (default).
    :param replay_buffer_kwargs: P-HER options: ``n_sampled_goal`` (4), ``goal_selection_strategy``
        (``"future"``), ``relabel`` (True), ``relabel_latent`` (``"sample"`` or ``"mode"``).
    :param kwargs: every other argument is SAC's.
    """

    discriminator: Discriminator
    disc_optimizer: Optional[th.optim.Optimizer]
    replay_buffer: Optional[PosteriorHerReplayBuffer]

    def __init__(
        self,
        policy: Union[str, Type[Any]],
        env: Union[GymEnv, str, None],
        posterior: Union[None, str, Dict[str, Any], PosteriorConfig] = None,
        spectral_norm: float = 0.0,
        disc_learning_rate: float = 3e-4,
        disc_batch_size: Optional[int] = None,
        disc_gradient_steps: int = 1,
        replay_buffer_class: Optional[Type[PosteriorHerReplayBuffer]] = None,
        replay_buffer_kwargs: Optional[Dict[str, Any]] = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ):
        # Checks that need no env come first, so bad input fails before anything is built.
        self.posterior = PosteriorConfig.from_any(posterior)
        self.spectral_norm = spectral_norm  # checked by the Discriminator, built before the buffer
        self.disc_learning_rate = _check_number("disc_learning_rate", disc_learning_rate, minimum=0.0, strict=True)
        self.disc_batch_size = None if disc_batch_size is None else _check_int("disc_batch_size", disc_batch_size, minimum=1)
        self.disc_gradient_steps = _check_int("disc_gradient_steps", disc_gradient_steps, minimum=0)
        replay_buffer_class = PosteriorHerReplayBuffer if replay_buffer_class is None else replay_buffer_class
        if not (isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, PosteriorHerReplayBuffer)):
            raise ValueError(
                f"replay_buffer_class: VGCRLSAC recomputes rewards in the buffer and needs a "
                f"PosteriorHerReplayBuffer (sub)class, got {replay_buffer_class!r}"
            )
        self.disc_n_updates = 0
        self.disc_last_step: Optional[Tuple[th.Tensor, th.Tensor]] = None
        self.prior: Optional[Prior] = None
        super().__init__(
            policy,
            env,  # type: ignore[arg-type]
            replay_buffer_class=replay_buffer_class,
            replay_buffer_kwargs=replay_buffer_kwargs,
            _init_setup_model=False,
            **kwargs,
        )
        if self.env is not None:
            self.prior = _prior_of(self.env)
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        obs_space = self.observation_space
        if not isinstance(obs_space, spaces.Dict) or set(obs_space.spaces) != set(GOAL_KEYS):
            raise ValueError(
                f"env: VGCRLSAC needs the dict observation of a LatentGoalWrapper (keys {GOAL_KEYS}), got {obs_space!r}"
            )
        assert self.prior is not None, "the prior comes from the env (or from the saved model)"
        goal_dim = int(obs_space["achieved_goal"].shape[0])
        # Built first: its checks (dims, families) must fail before the buffer is allocated.
        self.discriminator = Discriminator(goal_dim, self.prior, self.posterior, self.spectral_norm).to(self.device)
        # Eval mode outside its own updates: spectral norm's power iteration runs only when q trains.
        self.discriminator.eval()
        parameters = list(self.discriminator.parameters())
        # fused Adam: one kernel for all of q's tensors instead of a Python loop over them (hot path).
        fused = {"fused": True} if self.device.type in ("cpu", "cuda") else {}
        self.disc_optimizer = th.optim.Adam(parameters, lr=self.disc_learning_rate, **fused) if parameters else None
        if self.replay_buffer is None:
            # Our buffer needs no env, so (unlike SB3's HER) the model loads without one.
            self.replay_buffer = self.replay_buffer_class(  # type: ignore[assignment]
                self.buffer_size,
                obs_space,
                self.action_space,
                env=self.env,
                device=self.device,
                n_envs=self.n_envs,
                optimize_memory_usage=self.optimize_memory_usage,
                **self.replay_buffer_kwargs,
            )
        super()._setup_model()
        self.replay_buffer.attach(self.discriminator, self.prior)  # type: ignore[union-attr]
        self._attach_to_env(self.env)

    def _attach_to_env(self, env: Optional[VecEnv]) -> None:
        if env is None:
            return
        if _prior_of(env) != self.prior:
            raise ValueError(f"env: its prior {_prior_of(env)!r} differs from the model's {self.prior!r}")
        if not isinstance(env.unwrapped, DummyVecEnv):
            warnings.warn(
                "VGCRLSAC: with a VecEnv other than DummyVecEnv the workers hold a copy of q, so the "
                "step rewards (monitor, rollout/ logs) use q as it was when attached. Training rewards "
                "are recomputed with the current q in the buffer and are not affected."
            )
        vec_normalize = unwrap_vec_normalize(env)
        if vec_normalize is not None and vec_normalize.norm_reward and set(env.get_attr("step_reward")) != {"step"}:
            warnings.warn(
                "VGCRLSAC: VecNormalize(norm_reward=True) learns its reward scale from the rewards the env "
                "reports, and LatentGoalWrapper(step_reward='episode') reports one per episode; give the "
                "wrapper step_reward='step' (or norm_reward=False) so that the recomputed rewards are scaled right."
            )
        env.env_method("attach_discriminator", self.discriminator)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        super().set_env(env, force_reset)
        self._attach_to_env(self.env)

    @property
    def shares_sac_batch(self) -> bool:
        """Whether q's first step per SAC gradient step trains on SAC's own sampled batch."""
        return self.disc_batch_size is None and self.disc_gradient_steps > 0

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SAC's update; with a shared batch each of its samples also takes one step of q."""
        if not self.shares_sac_batch:
            return super().train(gradient_steps, batch_size)
        with self.replay_buffer.training_discriminator(self.discriminator_step):  # type: ignore[union-attr]
            super().train(gradient_steps, batch_size)

    def discriminator_step(self, log_q: th.Tensor, latents: th.Tensor) -> None:
        """One Adam step of q on the loss ``-mean log q(z | g')`` of a batch of real pairs.

        :param log_q: ``log q(z | g')``, ``(batch,)``, with autograd.
        :param latents: the real z, ``(batch, G)`` (for the batch estimate of F).
        """
        loss = -log_q.mean()
        if self.disc_optimizer is not None:
            self.disc_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.disc_optimizer.step()
        self.disc_n_updates += 1
        f_batch = intrinsic_reward(self.discriminator, self.prior, latents, log_q=log_q).mean()  # type: ignore[arg-type]
        #: loss and batch estimate of F (nats, 0-d tensors) of q's last step
        self.disc_last_step = (loss.detach(), f_batch)

    def train_discriminator_step(self) -> None:
        """One step of q on a batch of real pairs sampled for it alone (``disc_batch_size`` or ``batch_size``)."""
        assert self.replay_buffer is not None
        latents, next_goals = self.replay_buffer.sample_latent_pairs(self.disc_batch_size or self.batch_size)
        self.discriminator.train()
        log_q = self.discriminator.log_prob(latents, next_goals)
        self.discriminator.eval()
        self.discriminator_step(log_q, latents)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> Tuple[int, BaseCallback]:
        trainer = DiscriminatorTrainer()
        if callback is None:
            callbacks: List[BaseCallback] = [trainer]
        elif isinstance(callback, list):
            callbacks = [trainer, *callback]
        elif isinstance(callback, BaseCallback):
            callbacks = [trainer, callback]
        else:
            callbacks = [trainer, ConvertCallback(callback)]
        return super()._setup_learn(total_timesteps, callbacks, reset_num_timesteps, tb_log_name, progress_bar)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str = "VGCRLSAC", reset_num_timesteps: bool = True, progress_bar: bool = False) -> "VGCRLSAC":
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def save(self, path: Union[str, pathlib.Path, io.BufferedIOBase], exclude: Optional[Iterable[str]] = None,
             include: Optional[Iterable[str]] = None) -> None:
        """SB3's save, written atomically (temporary file, then rename) when ``path`` is a path."""
        if isinstance(path, io.BufferedIOBase):
            return super().save(path, exclude, include)
        with atomic_open(with_suffix(path, "zip")) as file:
            super().save(file, exclude, include)  # type: ignore[arg-type]

    def save_replay_buffer(self, path: Union[str, pathlib.Path, io.BufferedIOBase]) -> None:
        """SB3's save_replay_buffer, written atomically when ``path`` is a path."""
        if isinstance(path, io.BufferedIOBase):
            return super().save_replay_buffer(path)
        with atomic_open(with_suffix(path, "pkl")) as file:
            super().save_replay_buffer(file)  # type: ignore[arg-type]

    def load_replay_buffer(self, path: Union[str, pathlib.Path, io.BufferedIOBase], truncate_last_traj: bool = True) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        self.replay_buffer.attach(self.discriminator, self.prior)  # type: ignore[union-attr]

    def _excluded_save_params(self) -> List[str]:
        return super()._excluded_save_params() + ["discriminator", "disc_optimizer", "disc_last_step"]

    def _get_torch_save_params(self) -> Tuple[List[str], List[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        state_dicts = state_dicts + ["discriminator"]
        if self.disc_optimizer is not None:
            state_dicts.append("disc_optimizer")
        return state_dicts, variables


def _prior_of(env: VecEnv) -> Prior:
    try:
        return env.get_attr("prior", indices=[0])[0]
    except AttributeError:
        raise ValueError(f"env: VGCRLSAC needs an env wrapped in LatentGoalWrapper, got {env!r}") from None


def _check_number(name: str, value: Any, minimum: float, strict: bool = False) -> float:
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.floating)) and np.isfinite(value)
    if not ok or value < minimum or (strict and value == minimum):
        bound = f"> {minimum}" if strict else f">= {minimum}"
        raise ValueError(f"{name}: must be a finite number {bound}, got {value!r}")
    return float(value)


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: must be an integer >= {minimum}, got {value!r}")
    return int(value)
