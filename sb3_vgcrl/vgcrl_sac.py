"""VGCRL-SAC: SAC on the intrinsic reward ``log q(z|s') - log p(z)`` with a co-trained q, or (``objective="metra"``)
on METRA's ``(phi(s') - phi(s))^T z`` with a co-trained phi (:mod:`sb3_vgcrl.metra`).

``VGCRLSAC.train`` holds one gradient step, in order: the P-HER sample (relabelled and scored with q, data
only), q's step (:class:`PosteriorTrainer`, the callback that owns q's loss, optimizer and logs), then
SB3's SAC step (entropy coefficient, critics, actor, target critics; lean, tested equal to ``SAC.train``).
With METRA's objective the sample is not relabelled and phi's step (:class:`RepresentationTrainer`) takes q's place.
Gradient steps start once ``num_timesteps > learning_starts`` (SAC's rule) and an episode has finished (P-HER
samples finished episodes only).
"""

import inspect
import io
import math
import pathlib
import warnings
from typing import Any, Dict, Iterable, List, Optional, Tuple, Type, Union

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import update_learning_rate
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, unwrap_vec_normalize

from sb3_vgcrl import lean_sac
from sb3_vgcrl.atomic import atomic_open, with_suffix
from sb3_vgcrl.buffer import PosteriorHerReplayBuffer
from sb3_vgcrl.checks import check_choice, check_int, check_number, load_class
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.metra import DistanceRepresentation, MetraConfig
from sb3_vgcrl.objective_trainer import ObjectiveTrainer
from sb3_vgcrl.posterior import Posterior, PosteriorConfig, check_spectral_norm, make_posterior
from sb3_vgcrl.posterior_trainer import PosteriorTrainer
from sb3_vgcrl.priors import Prior
from sb3_vgcrl.renames import RENAMED, RENAMED_HYPERPARAMETERS, renamed_hyperparameters
from sb3_vgcrl.representation_trainer import RepresentationTrainer

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
#: the intrinsic objectives: VGCRL's ``log q(z|g') - log p(z)`` (q co-trained), METRA's ``(phi(g') - phi(g))^T z``
#: (phi and lambda co-trained)
OBJECTIVES = ("vgcrl", "metra")
#: q's settings, which METRA's objective has no use for (given away from their defaults, they are refused)
POSTERIOR_SETTINGS = ("posterior", "spectral_norm", "posterior_learning_rate", "posterior_batch_size",
                      "posterior_gradient_steps")


class NonFiniteError(RuntimeError):
    """Training produced a non-finite value; the message names the quantity and the likely setting."""

    def __init__(self, quantity: str, value: float, hint: str):
        super().__init__(f"non-finite {quantity} ({value}); {hint}")
        self.quantity, self.value = quantity, value


#: (what, log key, likely setting) checked after every call of VGCRLSAC.train
_FINITE_CHECKS = (
    ("intrinsic reward", "train/F_batch",
     "q gives (almost) zero density to goals the agent reaches: raise the posterior's fixed_log_std or "
     "log_std_min, or lower posterior_learning_rate"),
    ("q loss", "train/posterior_loss", "lower posterior_learning_rate, or bound q with spectral_norm (e.g. 2.0)"),
    ("critic loss", "train/critic_loss", "lower learning_rate; rewards this large in magnitude also do it (see train/F_batch)"),
    ("actor loss", "train/actor_loss", "lower learning_rate, or set ent_coef to a fixed value"),
    ("entropy coefficient", "train/ent_coef", "set ent_coef to a fixed value, or lower learning_rate"),
    ("phi loss", "train/phi_loss", "lower metra.learning_rate"),
    ("lambda", "train/lambda", "lower metra.learning_rate or metra.initial_lambda"),
    ("intrinsic reward", "train/intrinsic_reward", "with objective 'metra' lower metra.learning_rate; with q, see "
     "train/F_batch's hint"),
)


def check_sac_options(n_steps: int = 1, optimize_memory_usage: bool = False) -> None:
    """SAC options that P-HER's dict-observation buffer cannot honour (SB3 would ignore or assert).

    :raises ValueError: naming the option, the value and what is allowed.
    """
    if n_steps != 1:
        raise ValueError(f"n_steps: n-step returns are not supported with P-HER's buffer (SB3 ignores them for a "
                         f"custom buffer); allowed: 1, got {n_steps!r}")
    if optimize_memory_usage:
        raise ValueError(f"optimize_memory_usage: SB3's dict-observation buffers do not support it; allowed: false, "
                         f"got {optimize_memory_usage!r}")


#: what builds the env when the constructor gets an env id or a plain Gymnasium env (``"module:function"``, called as
#: ``factory(env, seed)`` and returning the env and one line saying what it built): by default the preset layer's, so
#: that ``VGCRLSAC(policy, "Ant-v4")`` trains on what ``train --env Ant-v4`` does. Named, not imported: the algorithm
#: does not import the layer above it, and another factory can be set here.
ENV_FACTORY = "sb3_vgcrl.zoo.presets:latent_env_for"

class VGCRLSAC(LeanSAC):
    """Variational GCRL (Choi et al., 2021) with SAC.

    The env must be a :class:`~sb3_vgcrl.LatentGoalWrapper` (it holds the prior p(z)).
    The model builds q(z | g) (``model.posterior``) and its optimizer, attaches them to
    the env and the replay buffer, and trains q through a
    :class:`PosteriorTrainer` callback that ``learn()`` installs.
    ``seed`` seeds q's initial weights too. The eval env of every ``EvalCallback`` given to
    ``learn`` gets q attached; for other envs (e.g. ``evaluate_policy``) call :meth:`attach`.

    :param policy: as SAC (``"MultiInputPolicy"`` for the wrapper's dict observations).
    :param env: a LatentGoalWrapper env, or a VecEnv of them.
    :param posterior: q's parameterisation: a :class:`~sb3_vgcrl.posterior.PosteriorConfig`, a dict of
        its fields (e.g. ``dict(family="gaussian", std="learned", mapping="mlp")``) or a family name.
    :param spectral_norm: Lipschitz scale c of every layer of q (0 = no spectral normalisation).
    :param posterior_learning_rate: Adam learning rate of q: a number, or a schedule of the remaining progress
        (1 -> 0) as SB3's ``learning_rate`` takes (rl-zoo's ``lin_3e-4`` in the YAML), set before every ``train()``.
    :param posterior_batch_size: ``None`` (default): q trains on the real ``(z, g')`` pairs of the
        transitions each SAC gradient step samples (its batch is SAC's ``batch_size``). An integer: q
        samples batches of that many real pairs of its own (uniform over stored transitions).
    :param posterior_gradient_steps: steps of q per SAC gradient step (integer >= 0). With a shared
        batch the first rides on SAC's sample and any others sample their own ``batch_size`` pairs.
    :param objective: ``"vgcrl"`` (q and its reward, the default) or ``"metra"`` (METRA's distance objective: phi
        and lambda instead of q, ``model.representation``; ``model.posterior`` is None, nothing is relabelled, and
        q's settings above are refused). METRA's skills want ``prior="sphere"`` (continuous) or ``"categorical"``.
    :param metra: phi's settings, a :class:`~sb3_vgcrl.metra.MetraConfig` or a dict of its fields (METRA's
        defaults); only with ``objective="metra"``.
    :param replay_buffer_class: a :class:`~sb3_vgcrl.PosteriorHerReplayBuffer` (sub)class (default).
    :param replay_buffer_kwargs: P-HER options: ``n_sampled_goal`` (4), ``goal_selection_strategy``
        (``"future"``), ``relabel`` (True), ``relabel_latent`` (``"sample"`` or ``"mode"``).
    :param kwargs: every other argument is SAC's.
    """

    posterior: Optional[Posterior]
    posterior_optimizer: Optional[th.optim.Optimizer]
    representation: Optional[DistanceRepresentation]
    representation_optimizer: Optional[th.optim.Optimizer]
    replay_buffer: Optional[PosteriorHerReplayBuffer]

    def __init__(
        self,
        policy: Union[str, Type[Any]],
        env: Union[GymEnv, str, None],
        posterior: Union[None, str, Dict[str, Any], PosteriorConfig] = None,
        spectral_norm: float = 0.0,
        posterior_learning_rate: Union[float, Schedule] = 3e-4,
        posterior_batch_size: Optional[int] = None,
        posterior_gradient_steps: int = 1,
        objective: str = "vgcrl",
        metra: Union[None, Dict[str, Any], MetraConfig] = None,
        replay_buffer_class: Optional[Type[PosteriorHerReplayBuffer]] = None,
        replay_buffer_kwargs: Optional[Dict[str, Any]] = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ):
        # Checks that need no env come first, so bad input fails before anything is built.
        if any(old in kwargs for old in RENAMED_HYPERPARAMETERS):
            # the new names given away from their defaults count as given: an old name beside one is refused
            given = {"posterior_learning_rate": posterior_learning_rate, "posterior_batch_size": posterior_batch_size,
                     "posterior_gradient_steps": posterior_gradient_steps}
            named = _away_from_defaults(given)
            renamed = renamed_hyperparameters({**kwargs, **named}, "VGCRLSAC")
            kwargs = {key: value for key, value in renamed.items() if key not in RENAMED_HYPERPARAMETERS.values()}
            posterior_learning_rate = renamed.get("posterior_learning_rate", posterior_learning_rate)
            posterior_batch_size = renamed.get("posterior_batch_size", posterior_batch_size)
            posterior_gradient_steps = renamed.get("posterior_gradient_steps", posterior_gradient_steps)
        self.objective = check_choice("objective", objective, OBJECTIVES)
        replay_buffer_kwargs = _checked_objective(objective, metra, replay_buffer_kwargs, dict(
            posterior=posterior, spectral_norm=spectral_norm, posterior_learning_rate=posterior_learning_rate,
            posterior_batch_size=posterior_batch_size, posterior_gradient_steps=posterior_gradient_steps))
        self.metra_config = MetraConfig.from_any(metra)
        self.posterior_config = PosteriorConfig.from_any(posterior)
        self.spectral_norm = check_spectral_norm(spectral_norm)
        if callable(posterior_learning_rate):
            check_number("posterior_learning_rate (its value at the start)", float(posterior_learning_rate(1.0)), minimum=0.0,
                         strict_minimum=True)
            self.posterior_learning_rate: Union[float, Schedule] = posterior_learning_rate
        else:
            self.posterior_learning_rate = check_number("posterior_learning_rate", posterior_learning_rate, minimum=0.0, strict_minimum=True)
        self.posterior_batch_size = None if posterior_batch_size is None else check_int("posterior_batch_size", posterior_batch_size, minimum=1)
        self.posterior_gradient_steps = check_int("posterior_gradient_steps", posterior_gradient_steps, minimum=0)
        check_sac_options(kwargs.get("n_steps", 1), kwargs.get("optimize_memory_usage", False))
        replay_buffer_class = PosteriorHerReplayBuffer if replay_buffer_class is None else replay_buffer_class
        if not (isinstance(replay_buffer_class, type) and issubclass(replay_buffer_class, PosteriorHerReplayBuffer)):
            raise ValueError(
                f"replay_buffer_class: VGCRLSAC recomputes rewards in the buffer and needs a "
                f"PosteriorHerReplayBuffer (sub)class, got {replay_buffer_class!r}"
            )
        env = _latent_env(env, kwargs.get("seed"), kwargs.get("verbose", 0))
        self.posterior_n_updates = self.representation_n_updates = 0
        self.prior: Optional[Prior] = None
        self.posterior_trainer = PosteriorTrainer()
        self.representation_trainer = RepresentationTrainer()
        # Env step after which training may start (a run continued without its buffer).
        self._train_after_step = 0
        self._buffer_has_episode = False
        self._warned_no_episode = False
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
        self._rename_loaded_attributes()
        obs_space = self.observation_space
        if not isinstance(obs_space, spaces.Dict) or set(obs_space.spaces) != set(GOAL_KEYS):
            raise ValueError(
                f"env: VGCRLSAC needs the dict observation of a LatentGoalWrapper (keys {GOAL_KEYS}), got {obs_space!r}"
            )
        assert self.prior is not None, "the prior comes from the env (or from the saved model)"
        goal_dim = int(obs_space["achieved_goal"].shape[0])  # type: ignore[index]
        # q's checks (dims, families) must fail before the buffer is allocated.
        if self.objective == "vgcrl":
            self.posterior_config.validate(self.prior, goal_dim)
        if self.replay_buffer is None:
            self.replay_buffer = self._new_replay_buffer()
        super()._setup_model()
        fused = self.device.type in ("cpu", "cuda")
        if self.objective == "metra":
            self.posterior = self.posterior_optimizer = None
            self.representation = DistanceRepresentation(goal_dim, self.prior.dim, self.metra_config).to(self.device)
            self.representation_optimizer = th.optim.Adam(self.representation.parameters(),
                                                          lr=self.metra_config.learning_rate, fused=fused or None)
            self.replay_buffer.attach(None, self.prior, self.representation)
            self.attach(self.env)
            return
        self.representation = self.representation_optimizer = None
        # Built after SAC's setup, which seeds torch: q's weights follow ``seed`` and the
        # policy's are those plain SAC builds with the same seed.
        self.posterior = make_posterior(goal_dim, self.prior, self.posterior_config, self.spectral_norm).to(self.device)
        # Eval mode outside its own updates: spectral norm's power iteration runs only when q trains.
        self.posterior.eval()
        parameters = list(self.posterior.parameters())
        # fused Adam: one kernel for all of q's tensors instead of a Python loop over them (hot path).
        self.posterior_optimizer = th.optim.Adam(parameters, lr=self.current_posterior_learning_rate(), fused=fused or None) \
            if parameters else None
        self.replay_buffer.attach(self.posterior, self.prior)
        self.attach(self.env)

    def _rename_loaded_attributes(self) -> None:
        """A zip saved before q's rename (2026-12-22) loads its attributes under their old names (``load`` sets ``__dict__``
        before ``_setup_model``): its ``posterior`` entry is q's config, and ``disc_*`` are ``posterior_*``."""
        if isinstance(self.__dict__.get("posterior"), PosteriorConfig):
            self.posterior_config = self.__dict__.pop("posterior")
        for old, new in RENAMED.items():
            if old in self.__dict__:
                self.__dict__[new] = self.__dict__.pop(old)

    def __getattr__(self, name: str) -> Any:
        # only for names normal lookup does not find: the attribute names before q's rename
        new = RENAMED.get(name)
        if new is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        warnings.warn(f"VGCRLSAC.{name} is renamed VGCRLSAC.{new}", DeprecationWarning, stacklevel=2)
        return getattr(self, new)

    def latent_for(self, goal: Any) -> np.ndarray:
        """The skill that reaches a goal: ``z* = mode q(z | g*)`` (what LGR(z) and LGR_v(s) run).

        :param goal: goal features g* (what q reads: a maze's x-y, the velocity entries, ...), shape
            ``(goal_dim,)`` or a batch ``(n, goal_dim)``.
        :return: z*, float32, ``(G,)`` or ``(n, G)`` (one-hot for the categorical prior).
        :raises ValueError: a goal whose last dimension is not ``goal_dim``, or not finite; METRA's objective, whose
            skill toward a goal depends on where the agent is (``model.representation.latents_toward(g, g*)``).
        """
        if self.posterior is None:
            raise ValueError("latent_for: objective 'metra' has no q; its skill toward a goal g* from goal features g is "
                             "model.representation.latents_toward(g, g*), recomputed as the agent moves")
        g = np.asarray(goal, dtype=np.float32)
        if g.ndim not in (1, 2) or g.shape[-1] != self.posterior.goal_dim or not np.isfinite(g).all():
            raise ValueError(f"goal: expected finite goal features of shape ({self.posterior.goal_dim},) or "
                             f"(n, {self.posterior.goal_dim}), got shape {g.shape}")
        with th.no_grad():
            z = self.posterior.mode(th.as_tensor(g.reshape(-1, g.shape[-1]), device=self.device))
        z_numpy = z.cpu().numpy().astype(np.float32)
        return z_numpy[0] if g.ndim == 1 else z_numpy

    def attach(self, env: Optional[GymEnv]) -> None:
        """Give ``env`` (a LatentGoalWrapper env or a VecEnv of them) this model's q (or phi) for its
        step rewards, e.g. before ``evaluate_policy(model, env)``; the model's own env and
        the eval envs of ``learn``'s EvalCallbacks get it without this call.

        :raises ValueError: an env without a LatentGoalWrapper, or with another prior.
        """
        if env is None:
            return
        if not isinstance(env, VecEnv):
            env = DummyVecEnv([lambda: env])  # type: ignore[list-item, return-value]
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
        if self.representation is not None:
            env.env_method("attach_representation", self.representation)
        else:
            env.env_method("attach_posterior", self.posterior)

    def _new_replay_buffer(self) -> PosteriorHerReplayBuffer:
        # Our buffer needs no env, so (unlike SB3's HER) the model loads without one.
        return self.replay_buffer_class(  # type: ignore[misc,call-arg,return-value]
            self.buffer_size,
            self.observation_space,
            self.action_space,
            env=self.env,
            device=self.device,
            n_envs=self.n_envs,
            optimize_memory_usage=self.optimize_memory_usage,
            **self.replay_buffer_kwargs,
        )

    def empty_replay_buffer(self) -> None:
        """Replace the replay buffer by an empty one (a loaded buffer that does not belong to this model):
        a continued ``learn()`` then collects ``learning_starts`` transitions before training."""
        self.replay_buffer = self._new_replay_buffer()
        self._attach_buffer()

    def _attach_buffer(self) -> None:
        self.replay_buffer.attach(self.posterior, self.prior, self.representation)  # type: ignore[union-attr,arg-type]

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env`` (the new env must have the same spaces), then this model's q attached to it.

        :param env: a LatentGoalWrapper env or a VecEnv of them, with the model's prior.
        :param force_reset: reset the env before the next ``learn`` (SB3's meaning).
        """
        super().set_env(env, force_reset)
        self.attach(self.env)

    @property
    def shares_sac_batch(self) -> bool:
        """Whether q's first step per SAC gradient step trains on SAC's own sampled batch."""
        return self.posterior_batch_size is None and self.posterior_gradient_steps > 0

    @property
    def objective_trainer(self) -> ObjectiveTrainer:
        """The callback that trains what the reward reads: q's trainer, or phi's with METRA's objective."""
        return self.representation_trainer if self.objective == "metra" else self.posterior_trainer

    def current_posterior_learning_rate(self) -> float:
        """q's learning rate now: ``posterior_learning_rate``, or its schedule at the current remaining progress."""
        rate = self.posterior_learning_rate
        return float(rate(self._current_progress_remaining)) if callable(rate) else float(rate)

    def _set_posterior_learning_rate(self) -> None:
        if self.posterior_optimizer is not None:
            update_learning_rate(self.posterior_optimizer, self.current_posterior_learning_rate())

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` steps of SB3's ``SAC.train`` (the lean step of :mod:`sb3_vgcrl.lean_sac`), each on a
        P-HER batch scored with q, after q's step on that batch (phi's with METRA's objective)."""
        if not self._ready_to_train():
            return
        q_trainer = self.objective_trainer
        if getattr(q_trainer, "model", None) is not self:
            q_trainer.init_callback(self)  # train() called outside learn()
        if callable(self.posterior_learning_rate):
            self._set_posterior_learning_rate()
            self.logger.record("train/posterior_learning_rate", self.current_posterior_learning_rate())
        if self._uses_sb3_train():  # a customised actor or critic: SB3's own step, q's on batches of its own
            SAC.train(self, gradient_steps, batch_size)
            for _ in range(gradient_steps):
                q_trainer.train_on(None)
            self._check_finite()
            return
        logs, actor_parameters = self._begin_train()
        for gradient_step in range(gradient_steps):
            with q_trainer.sac_batch():  # q evaluates the batch's reached goals once: for the rewards and its loss
                # the sample: P-HER's batch, relabelled and scored with q as it is now (data: no graph, no state)
                replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
                # q's step(s): on the batch's real (z, g') pairs (and on pairs of its own)
                q_trainer.train_on(replay_data)
            # SAC's step, as SB3's SAC.train: the entropy coefficient, the critics, the actor, the target critics
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob, actor_features = lean_sac.action_log_prob(self.actor, replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_step(log_prob, logs)
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma
            critic_features = self._critic_step(replay_data, discounts, ent_coef, logs, actor_features)
            self._actor_step(replay_data.observations, critic_features, actions_pi, log_prob, ent_coef,
                             actor_parameters, logs)
            if gradient_step % self.target_update_interval == 0:
                self._update_targets()
        self._end_train(gradient_steps, logs)
        self._check_finite()

    def _check_finite(self) -> None:
        """:raises NonFiniteError: the last step's values of q (or phi), or SAC's losses, are NaN or infinite."""
        ours: Dict[str, Any] = self.objective_trainer.latest_values()
        logged = self.logger.name_to_value
        for what, key, hint in _FINITE_CHECKS:
            value = ours.get(key, logged.get(key))
            if value is not None and not math.isfinite(float(value)):
                raise NonFiniteError(f"{what} ({key})", float(value), hint)

    def _ready_to_train(self) -> bool:
        """SB3 calls train() once ``num_timesteps > learning_starts``; P-HER also needs a finished episode,
        and a run continued without its buffer needs ``learning_starts`` fresh transitions first."""
        if self.num_timesteps <= self._train_after_step:
            return False
        if not self._buffer_has_episode:
            self._buffer_has_episode = self.replay_buffer.has_finished_episode()  # type: ignore[union-attr]
            if not self._buffer_has_episode:
                if self.verbose >= 1 and not self._warned_no_episode:
                    print(f"VGCRLSAC: learning_starts={self.learning_starts} but no episode has finished yet; "
                          f"gradient steps wait for the first one (P-HER samples finished episodes only)")
                    self._warned_no_episode = True
                return False
        return True

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> Tuple[int, BaseCallback]:
        buffer_empty = self.replay_buffer is not None and self.replay_buffer.size() == 0
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        self._buffer_has_episode = False
        if buffer_empty and self.num_timesteps > 0:
            # Continued without its replay buffer (rl-zoo's habit): collect before training.
            self._train_after_step = self.num_timesteps + self.learning_starts
            if self.verbose >= 1:
                print(f"VGCRLSAC: continuing at step {self.num_timesteps} with an empty replay buffer; "
                      f"collecting {self.learning_starts} transitions (learning_starts) before training")
        return result

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        """SB3's callback set-up, with q's trainer first and q attached to every EvalCallback's env."""
        user_callback = super()._init_callback(callback, progress_bar)
        for eval_env in _eval_envs_of(user_callback):
            if eval_env.observation_space != self.observation_space:
                raise ValueError(f"eval_env: its observation space {eval_env.observation_space} is not the model's "
                                 f"{self.observation_space}; build it as the training env was built (same env id "
                                 f"and wrapper settings, e.g. sb3_vgcrl.make_env(env_id) for a preset's)")
            self.attach(eval_env)
        callbacks = CallbackList([self.objective_trainer])
        callbacks.init_callback(self)
        callbacks.callbacks.append(user_callback)  # already initialised by SB3 above
        return callbacks

    def predict(self, observation: Union[np.ndarray, Dict[str, np.ndarray]], state: Optional[Tuple[np.ndarray, ...]] = None,
                episode_start: Optional[np.ndarray] = None,
                deterministic: bool = False) -> Tuple[np.ndarray, Optional[Tuple[np.ndarray, ...]]]:
        """SB3's ``predict`` on the wrapper's dict observation; any other observation is refused in one line
        saying what to pass (SB3 fails with an IndexError or a shape error)."""
        if not isinstance(observation, dict) or not set(GOAL_KEYS) <= set(observation):
            got = (f"a dict with keys {sorted(observation)}" if isinstance(observation, dict)
                   else f"{type(observation).__name__} of shape {np.shape(observation)}")
            raise ValueError(f"observation: VGCRLSAC.predict needs the LatentGoalWrapper's dict {list(GOAL_KEYS)} (what "
                             f"the wrapped env returns), got {got}; for a plain observation add the goal features and "
                             f"a skill: dict(observation=obs, achieved_goal=g, desired_goal=z), z from "
                             f"model.prior.sample_numpy(rng) or model.latent_for(goal)")
        return super().predict(observation, state, episode_start, deterministic)

    def learn(self, total_timesteps: int, callback: MaybeCallback = None, log_interval: int = 4,
              tb_log_name: str = "VGCRLSAC", reset_num_timesteps: bool = True, progress_bar: bool = False) -> "VGCRLSAC":
        """SB3's ``learn``; a step count that is not an integer >= 0 is refused before anything runs."""
        check_int("total_timesteps", total_timesteps, minimum=0)
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)

    def save(self, path: Union[str, pathlib.Path, io.BufferedIOBase], exclude: Optional[Iterable[str]] = None,
             include: Optional[Iterable[str]] = None) -> None:
        """SB3's save, written atomically (temporary file, then rename) when ``path`` is a path."""
        if isinstance(path, io.BufferedIOBase):
            return super().save(path, exclude, include)
        with atomic_open(with_suffix(path, "zip")) as file:
            super().save(file, exclude, include)  # type: ignore[arg-type]

    def save_replay_buffer(self, path: Union[str, pathlib.Path, io.BufferedIOBase]) -> None:
        """SB3's save_replay_buffer, written atomically when ``path`` is a path; the buffer records
        ``num_timesteps`` (``saved_at_timestep``) so that a continued run can tell it belongs to its model."""
        if self.replay_buffer is not None:
            self.replay_buffer.saved_at_timestep = self.num_timesteps
        if isinstance(path, io.BufferedIOBase):
            return super().save_replay_buffer(path)
        with atomic_open(with_suffix(path, "pkl")) as file:
            super().save_replay_buffer(file)  # type: ignore[arg-type]

    def load_replay_buffer(self, path: Union[str, pathlib.Path, io.BufferedIOBase], truncate_last_traj: bool = True) -> None:
        super().load_replay_buffer(path, truncate_last_traj)
        self._attach_buffer()
        self._buffer_has_episode = False

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: Union[th.device, str] = "auto") -> None:
        """SB3's ``set_parameters``; q's optimizer then steps at ``posterior_learning_rate`` (the saved optimizer
        state would restore the saved rate, and ``load(..., custom_objects={"posterior_learning_rate": ...})``
        means an override, as ``learning_rate`` is for the policy)."""
        if not isinstance(load_path_or_dict, dict):
            _, load_path_or_dict, _ = load_from_zip_file(load_path_or_dict, device=device)
        # a zip saved before q's rename names q's state dicts as they were
        load_path_or_dict = {RENAMED.get(name, name): value for name, value in load_path_or_dict.items()}
        super().set_parameters(load_path_or_dict, exact_match, device)
        self._set_posterior_learning_rate()

    def _excluded_save_params(self) -> List[str]:
        return super()._excluded_save_params() + [
            "posterior", "posterior_optimizer", "posterior_trainer", "representation", "representation_optimizer",
            "representation_trainer", "_train_after_step",
            "_buffer_has_episode", "_warned_no_episode",
        ]

    def _get_torch_save_params(self) -> Tuple[List[str], List[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        if self.representation is not None:
            return state_dicts + ["representation", "representation_optimizer"], variables
        state_dicts = state_dicts + ["posterior"]
        if self.posterior_optimizer is not None:
            state_dicts.append("posterior_optimizer")
        return state_dicts, variables


def _away_from_defaults(values: Dict[str, Any]) -> Dict[str, Any]:
    """Those of ``values`` (constructor arguments by name) that differ from ``VGCRLSAC.__init__``'s defaults."""
    defaults = inspect.signature(VGCRLSAC.__init__).parameters
    return {key: value for key, value in values.items()
            if value is not defaults[key].default and value != defaults[key].default}


def _checked_objective(objective: str, metra: Any, replay_buffer_kwargs: Optional[Dict[str, Any]],
                       posterior_settings: Dict[str, Any]) -> Optional[Dict[str, Any]]:
    """The buffer's options for ``objective`` (METRA's: no relabelling by default).

    :raises ValueError: ``metra`` without METRA's objective; with it, q's settings away from their defaults or
        relabelling asked for (METRA trains on real transitions)."""
    if objective != "metra":
        if metra is not None:
            raise ValueError(f"metra: phi's settings are for objective 'metra', got objective {objective!r}")
        return replay_buffer_kwargs
    given = list(_away_from_defaults(posterior_settings))
    if given:
        raise ValueError(f"{', '.join(given)}: q's settings do not apply to objective 'metra' (it has no q); leave them "
                         f"at their defaults (posterior: null, spectral_norm: 0.0), or set objective 'vgcrl'")
    kwargs = dict(replay_buffer_kwargs or {})
    if kwargs.get("relabel", False) or kwargs.get("n_sampled_goal", 0):
        raise ValueError(f"replay_buffer_kwargs: objective 'metra' trains on real transitions and relabels none; "
                         f"allowed: n_sampled_goal 0 or relabel false, got {replay_buffer_kwargs}")
    return {**kwargs, "relabel": False, "n_sampled_goal": 0}


def _latent_env(env: Union[GymEnv, str, None], seed: Optional[int], verbose: int) -> Union[GymEnv, None]:
    """``env`` itself, or for an env id or a plain Gymnasium env what :data:`ENV_FACTORY` builds (SB3 takes both)."""
    if isinstance(env, gym.Env):
        try:
            env.get_wrapper_attr("prior")
            return env  # a LatentGoalWrapper is in it
        except AttributeError:
            pass
    elif not isinstance(env, str):
        return env
    built, what = load_class(ENV_FACTORY, "VGCRLSAC.ENV_FACTORY")(env, seed)
    if verbose >= 1:
        print(f"VGCRLSAC: {what}")
    return built


def _prior_of(env: VecEnv) -> Prior:
    try:
        return env.get_attr("prior", indices=[0])[0]
    except AttributeError:
        try:
            spec = env.get_attr("spec", indices=[0])[0]
        except AttributeError:
            spec = None
        env_id = getattr(spec, "id", None) or "ENV_ID"
        raise ValueError(f"env: VGCRLSAC needs an env wrapped in LatentGoalWrapper; give the env id, "
                         f"VGCRLSAC(policy, {env_id!r}), for the env train --env {env_id} trains on, or that env as a "
                         f"VecEnv: sb3_vgcrl.make_env({env_id!r})") from None


def _eval_envs_of(callback: BaseCallback) -> List[VecEnv]:
    """The eval envs of every EvalCallback in a (nested) callback list."""
    if isinstance(callback, CallbackList):
        return [env for child in callback.callbacks for env in _eval_envs_of(child)]
    return [callback.eval_env] if isinstance(callback, EvalCallback) else []
