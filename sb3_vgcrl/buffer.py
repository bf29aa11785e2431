"""Posterior hindsight relabelling (P-HER) on top of SB3's HerReplayBuffer: a relabelled latent is drawn from
(or is the mode of) q(z | g_h) of an achieved goal g_h of the same episode, and every sampled reward is
recomputed with the current q. With METRA's representation phi attached instead of q, nothing is relabelled and
every reward is ``(phi(g') - phi(g))^T z`` under the current phi."""

from typing import Any, Dict, NamedTuple, Optional, Tuple, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.her.goal_selection_strategy import GoalSelectionStrategy
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_vgcrl.checks import check_choice, check_int
from sb3_vgcrl.metra import DistanceRepresentation
from sb3_vgcrl.posterior import Posterior, intrinsic_reward
from sb3_vgcrl.priors import Prior

RELABEL_LATENTS = ("sample", "mode")


class PosteriorReplayBufferSamples(NamedTuple):
    """A P-HER batch: SB3's ``DictReplayBufferSamples`` fields, and what q's step reads of the same rows."""

    observations: Dict[str, th.Tensor]
    actions: th.Tensor
    next_observations: Dict[str, th.Tensor]
    dones: th.Tensor
    #: ``log q(z | g') - log p(z)`` of every row's z (relabelled or real) under q as it was sampled, ``(batch, 1)``
    rewards: th.Tensor
    #: the stored z of every row, ``(batch, G)``: q trains on these, never on the relabelled ones
    latents: th.Tensor
    #: the goal features g' each row reached, raw (q's input, whatever VecNormalize does), ``(batch, goal_dim)``
    next_goals: th.Tensor
    #: SB3's n-step discounts (``n_steps`` is 1 here)
    discounts: Optional[th.Tensor] = None
    #: the goal features g before each row's step, raw, ``(batch, goal_dim)``: phi's input (METRA's batches only)
    goals: Optional[th.Tensor] = None


class PosteriorHerReplayBuffer(HerReplayBuffer):
    """HER over latent goals: a relabelled z is drawn from q(z | g_h) of a hindsight state.

    The hindsight state is chosen as in SB3's HER (``future``, ``final``, ``episode``)
    and ``n_sampled_goal`` sets the relabelled share (4 -> 80 %). The reward of EVERY
    sampled transition, real or relabelled, is recomputed in torch with the attached
    posterior: ``log q(z | g') - log p(z)``; the stored step reward is never used.
    The env is not needed for rewards, so ``env`` may be ``None``.

    :param relabel: ``False`` switches P-HER off (no relabelling; rewards still recomputed).
    :param relabel_latent: ``"sample"`` draws ``z' ~ q(. | g_h)``; ``"mode"`` takes its mode
        (with identity mapping and fixed std this is exactly HER).
    :param copy_info_dict: keep every transition's ``info`` (HER's meaning); rewards never read them, so the
        default drops HER's array of dicts.

    Other parameters are :class:`~stable_baselines3.HerReplayBuffer`'s.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        env: Optional[VecEnv] = None,
        device: Union[th.device, str] = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        n_sampled_goal: int = 4,
        goal_selection_strategy: Union[GoalSelectionStrategy, str] = "future",
        relabel: bool = True,
        relabel_latent: str = "sample",
        copy_info_dict: bool = False,
    ):
        if isinstance(goal_selection_strategy, str):
            check_choice("goal_selection_strategy", goal_selection_strategy.lower(), [s.name.lower() for s in GoalSelectionStrategy])
        check_choice("relabel_latent", relabel_latent, RELABEL_LATENTS)
        n_sampled_goal = check_int("n_sampled_goal", n_sampled_goal, minimum=0)
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            env,  # type: ignore[arg-type]
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=optimize_memory_usage,
            handle_timeout_termination=handle_timeout_termination,
            n_sampled_goal=n_sampled_goal,
            goal_selection_strategy=goal_selection_strategy,
            copy_info_dict=copy_info_dict,
        )
        if not copy_info_dict:
            # Rewards never read the infos: drop HER's buffer_size x n_envs array of dicts.
            self.infos = np.empty((0, self.n_envs), dtype=object)
        self.relabel = relabel
        self.relabel_latent = relabel_latent
        if not relabel:
            self.her_ratio = 0.0
        self.posterior: Optional[Posterior] = None
        self.representation: Optional[DistanceRepresentation] = None
        self.prior: Optional[Prior] = None
        #: the model's ``num_timesteps`` when this buffer was last saved (pairs a buffer with its checkpoint)
        self.saved_at_timestep: Optional[int] = None

    def __getstate__(self) -> Dict[str, Any]:
        state = super().__getstate__()
        # q and phi are saved with the model; the algorithm re-attaches them on load.
        state["posterior"] = state["representation"] = None
        if not self.full:
            # Only the filled rows: a checkpoint early in a long run is not the buffer's whole capacity.
            state["_stored_rows"] = self.pos
            for key, value in state.items():
                if self._is_storage(value):
                    state[key] = value[: self.pos].copy()
                elif isinstance(value, dict) and all(self._is_storage(v) for v in value.values()):
                    state[key] = {name: array[: self.pos].copy() for name, array in value.items()}
        return state

    def __setstate__(self, state: Dict[str, Any]) -> None:
        state.setdefault("posterior", state.pop("discriminator", None))  # a buffer saved before q's rename
        state.setdefault("representation", None)  # a buffer saved before METRA's objective
        stored_rows = state.pop("_stored_rows", None)
        super().__setstate__(state)
        if stored_rows is None:
            return
        for key, value in list(vars(self).items()):
            if isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[:2] == (stored_rows, self.n_envs):
                setattr(self, key, self._padded(value))
            elif isinstance(value, dict) and value and all(isinstance(v, np.ndarray) and v.shape[:2] == (stored_rows, self.n_envs)
                                                           for v in value.values()):
                setattr(self, key, {name: self._padded(array) for name, array in value.items()})

    def _is_storage(self, value: Any) -> bool:
        """An array of one row per (transition, env): ``(buffer_size, n_envs, ...)``."""
        return isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[:2] == (self.buffer_size, self.n_envs)

    def _padded(self, rows: np.ndarray) -> np.ndarray:
        full = np.zeros((self.buffer_size, *rows.shape[1:]), dtype=rows.dtype)  # lazily zeroed pages
        full[: len(rows)] = rows
        return full

    def to_torch(self, array: np.ndarray, copy: bool = False) -> th.Tensor:
        """SB3's ``to_torch`` without its copy by default: every array a sample converts is already a
        fresh one (fancy indexing or computed), so a second copy is work thrown away on the hot path."""
        return super().to_torch(array, copy=copy)

    def attach(self, posterior: Optional[Posterior], prior: Prior,
               representation: Optional[DistanceRepresentation] = None) -> None:
        """Use ``posterior`` and ``prior`` for relabelling and rewards, or (METRA's objective) ``representation``
        for rewards, with no relabelling."""
        if (posterior is None) == (representation is None):
            raise ValueError("attach: give q (posterior) or phi (representation), one of them")
        self.posterior, self.representation, self.prior = posterior, representation, prior

    def _sample_valid_indices(self, batch_size: int) -> Tuple[np.ndarray, np.ndarray]:
        """Uniform ``(buffer index, env index)`` pairs over transitions of finished episodes.

        Rejection sampling over the filled part of the buffer: unlike HER's scan of the whole
        capacity on every call, its cost does not grow with ``buffer_size``. Falls back to
        the scan when few transitions are valid (early in training).
        """
        upper = self.buffer_size if self.full else self.pos
        if upper > 0:
            candidates = 2 * batch_size
            buffer_idx = np.random.randint(0, upper, size=candidates)
            env_idx = np.random.randint(0, self.n_envs, size=candidates)
            valid = self.ep_length[buffer_idx, env_idx] > 0
            if np.count_nonzero(valid) >= batch_size:
                keep = np.flatnonzero(valid)[:batch_size]
                return buffer_idx[keep], env_idx[keep]
        is_valid = self.ep_length[: max(upper, 1)] > 0
        valid_indices = np.flatnonzero(is_valid)
        if valid_indices.size == 0:
            raise RuntimeError(
                "Unable to sample before the end of the first episode. We recommend choosing a value "
                "for learning_starts that is greater than the maximum number of timesteps in the environment."
            )
        sampled = np.random.choice(valid_indices, size=batch_size, replace=True)
        buffer_idx, env_idx = np.unravel_index(sampled, is_valid.shape)
        return buffer_idx, env_idx

    def has_finished_episode(self) -> bool:
        """Whether any stored episode has ended: P-HER samples transitions of finished episodes only."""
        return bool(np.any(self.ep_length[: self.size()] > 0))

    def relabel_latents(self, hindsight_params: Dict[str, th.Tensor]) -> th.Tensor:
        """z' from q's params for hindsight goal features: a sample or the mode, ``(n, G)``."""
        assert self.posterior is not None, "attach() a posterior before sampling"
        if self.relabel_latent == "mode":
            return self.posterior.mode_from(hindsight_params)
        return self.posterior.sample_from(hindsight_params)

    def sample(self, batch_size: int, env: Optional[VecNormalize] = None) -> PosteriorReplayBufferSamples:  # type: ignore[override]
        """A batch whose first ``int(her_ratio * batch_size)`` rows are relabelled, scored with q as it is now.

        Data only: q's forwards run without gradient, and nothing of the buffer or of q changes.

        :return: SB3's fields (``rewards`` ``(batch, 1)`` are ``log q(z | g') - log p(z)``), and each row's real
            z and g' for q's step (:class:`PosteriorReplayBufferSamples`).
        """
        if self.representation is not None:
            return self._sample_distance(batch_size, env)
        assert self.posterior is not None and self.prior is not None, "attach() a posterior before sampling"
        batch_idx, env_idx, obs, next_obs = self._gather(batch_size)
        real_latents = self.to_torch(obs["desired_goal"])
        next_goals = self.to_torch(next_obs["achieved_goal"])
        n_virtual = int(self.her_ratio * batch_size)
        latents, rewards = self._latents_and_rewards(real_latents, next_goals, batch_idx[:n_virtual],
                                                     env_idx[:n_virtual])
        return self._assemble(obs, next_obs, latents, rewards.reshape(-1, 1), batch_idx, env_idx, env, real_latents,
                              next_goals)

    def _sample_distance(self, batch_size: int, env: Optional[VecNormalize]) -> PosteriorReplayBufferSamples:
        """METRA's batch: real transitions (never relabelled), rewards ``(phi(g') - phi(g))^T z`` under phi as it is,
        and each row's g for phi's step."""
        assert self.representation is not None and self.prior is not None
        batch_idx, env_idx, obs, next_obs = self._gather(batch_size)
        latents = self.to_torch(obs["desired_goal"])
        goals, next_goals = self.to_torch(obs["achieved_goal"]), self.to_torch(next_obs["achieved_goal"])
        rewards = self.representation.reward(goals, next_goals, latents, self.prior.discrete)
        batch = self._assemble(obs, next_obs, latents, rewards.reshape(-1, 1), batch_idx, env_idx, env, latents,
                               next_goals)
        return batch._replace(goals=goals)

    def _gather(self, batch_size: int) -> Tuple[np.ndarray, np.ndarray, Dict[str, np.ndarray], Dict[str, np.ndarray]]:
        """``batch_size`` valid transitions, uniform: their buffer and env indices ``(batch,)``, obs and next obs
        (arrays ``(batch, ...)``). The next obs has no ``desired_goal``: z is constant within an episode, so the
        batch's next z is its obs's (relabelled or not)."""
        batch_idx, env_idx = self._sample_valid_indices(batch_size)
        obs = {key: values[batch_idx, env_idx] for key, values in self.observations.items()}
        next_obs = {key: values[batch_idx, env_idx] for key, values in self.next_observations.items()
                    if key != "desired_goal"}
        return batch_idx, env_idx, obs, next_obs

    def sample_transitions(self, batch_size: int) -> Tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Real transitions ``(g, g', z)`` for training phi, uniform over those of finished episodes:
        ``(batch, dim_g)``, ``(batch, dim_g)``, ``(batch, G)``."""
        batch_idx, env_idx = self._sample_valid_indices(batch_size)
        return (self.to_torch(self.observations["achieved_goal"][batch_idx, env_idx]),
                self.to_torch(self.next_observations["achieved_goal"][batch_idx, env_idx]),
                self.to_torch(self.observations["desired_goal"][batch_idx, env_idx]))

    def _latents_and_rewards(self, real_latents: th.Tensor, next_goals: th.Tensor, virtual_batch_idx: np.ndarray,
                             virtual_env_idx: np.ndarray) -> Tuple[th.Tensor, th.Tensor]:
        """Relabel the first ``n`` rows and score every row with one density evaluation (no gradient).

        :param real_latents: stored z, ``(batch, G)``.
        :param next_goals: g' ``(batch, dim_g)``.
        :param virtual_batch_idx: buffer indices of the ``n`` rows to relabel (and ``virtual_env_idx``).
        :return: the batch's latents (relabelled first) and their rewards ``(batch,)``.
        """
        q, n_virtual = self.posterior, len(virtual_batch_idx)
        assert q is not None and self.prior is not None
        # q's two forwards share its spectrally normalised weights (computed once)
        with q.weights_reused(), th.no_grad():
            next_params = q.params(next_goals)
            new_latents = real_latents[:0]
            if n_virtual > 0:
                hindsight_goals = self.to_torch(self._sample_goals(virtual_batch_idx, virtual_env_idx))
                new_latents = self.relabel_latents(q.params(hindsight_goals))
            # the relabelled rows' reached states score their new z: one evaluation for the whole batch
            latents = th.cat((new_latents, real_latents[n_virtual:]))
            log_q = q.log_prob_from(next_params, latents)
        return latents, intrinsic_reward(q, self.prior, latents, log_q=log_q)

    def _assemble(self, obs: Dict[str, np.ndarray], next_obs: Dict[str, np.ndarray], latents: th.Tensor,
                  rewards: th.Tensor, batch_idx: np.ndarray, env_idx: np.ndarray, env: Optional[VecNormalize],
                  real_latents: th.Tensor, next_goals: th.Tensor) -> PosteriorReplayBufferSamples:
        """SB3's sample assembly with ``latents`` as both observations' z; VecNormalize as SB3 applies it."""
        dones = self.dones[batch_idx, env_idx] * (1 - self.timeouts[batch_idx, env_idx])
        if env is None:
            observations = {key: self.to_torch(value) for key, value in obs.items() if key != "desired_goal"}
            next_observations = {key: self.to_torch(value) for key, value in next_obs.items()}
            observations["desired_goal"] = next_observations["desired_goal"] = latents
        else:
            # VecNormalize works on numpy; q always sees raw goal features.
            obs["desired_goal"] = next_obs["desired_goal"] = latents.cpu().numpy()
            normalized: Dict[str, np.ndarray] = self._normalize_obs(obs, env)  # type: ignore[assignment]  # dict in, dict out
            normalized_next: Dict[str, np.ndarray] = self._normalize_obs(next_obs, env)  # type: ignore[assignment]
            observations = {key: self.to_torch(value) for key, value in normalized.items()}
            next_observations = {key: self.to_torch(value) for key, value in normalized_next.items()}
            rewards = self.to_torch(self._normalize_reward(rewards.cpu().numpy(), env))
        return PosteriorReplayBufferSamples(
            observations=observations,
            actions=self.to_torch(self.actions[batch_idx, env_idx]),
            next_observations=next_observations,
            dones=self.to_torch(dones).reshape(-1, 1),
            rewards=rewards,
            latents=real_latents,
            next_goals=next_goals,
        )

    def sample_latent_pairs(self, batch_size: int) -> Tuple[th.Tensor, th.Tensor]:
        """Real ``(z, g')`` pairs for training q: the latent the behaviour policy was conditioned
        on and the goal features of the state it reached; never relabelled.

        :return: ``z`` ``(batch, G)`` and ``g'`` ``(batch, dim_g)``, uniform over stored transitions.
        """
        upper = self.buffer_size if self.full else self.pos
        batch_idx = np.random.randint(0, upper, size=batch_size)
        env_idx = np.random.randint(0, self.n_envs, size=batch_size)
        latents = self.to_torch(self.observations["desired_goal"][batch_idx, env_idx])
        next_goals = self.to_torch(self.next_observations["achieved_goal"][batch_idx, env_idx])
        return latents, next_goals

    def recent_goals(self, n: int) -> th.Tensor:
        """The goal features ``g'`` of the newest ``n`` stored transitions of every env (no draw from the
        RNG, so logging them leaves training as it was), ``(min(n, stored) * n_envs, dim_g)``."""
        stored = self.buffer_size if self.full else self.pos
        newest = (self.pos - 1 - np.arange(min(n, stored))) % self.buffer_size
        goals = self.next_observations["achieved_goal"][newest]
        return self.to_torch(goals.reshape(-1, goals.shape[-1]))
