"""LeanSAC: SB3's SAC gradient step, the same losses and updates without the work SB3 throws away.

The step's pieces (:func:`action_log_prob`, the entropy, critic and actor steps, the Polyak update) are
SB3's ``SAC.train`` written for the hot path: autograd differentiates only what each loss updates, a batch's
features are computed once, Adam is torch's fused kernel, scalars stay tensors until the logs. Given the same
parameters, batch and random state the losses and parameters after each step equal ``SAC.train``'s
(tests/test_lean_sac.py, to 1e-5); a policy whose actor or critic is not SB3's trains with ``SAC.train``.
What each piece saves, and how it was measured: docs/development.md, "The lean SAC step".
"""

import math
from typing import Any, Dict, List, NamedTuple, Optional, Protocol, Tuple, Union

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import CombinedExtractor, FlattenExtractor
from stable_baselines3.common.utils import polyak_update
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor

from sb3_vgcrl import optimizers

TensorObs = Union[th.Tensor, Dict[str, th.Tensor]]


class Samples(Protocol):
    """What a SAC step reads of a batch: SB3's ``ReplayBufferSamples`` and ``DictReplayBufferSamples``, and
    P-HER's batches (:class:`~sb3_vgcrl.buffer.PosteriorReplayBufferSamples`)."""

    @property
    def observations(self) -> Any: ...
    @property
    def actions(self) -> th.Tensor: ...
    @property
    def next_observations(self) -> Any: ...
    @property
    def dones(self) -> th.Tensor: ...
    @property
    def rewards(self) -> th.Tensor: ...

_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # torch's Normal.log_prob constant, computed as it does


class LeanSAC(SAC):
    """SB3's SAC with a leaner gradient step (see the module docstring); every argument is SAC's."""

    def _setup_model(self) -> None:
        super()._setup_model()
        _relus_in_place(self.policy)
        chosen = self.policy_kwargs.get("optimizer_kwargs") or {}
        if "fused" not in chosen and "foreach" not in chosen:
            self.actor.optimizer = optimizers.fused_adam(self.actor.optimizer)
            self.critic.optimizer = optimizers.fused_adam(self.critic.optimizer)
            if self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer = optimizers.fused_adam(self.ent_coef_optimizer)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """SB3's ``SAC.train``: the lean step where it provably equals SB3's (the actor and critics run SB3's
        own methods), else SB3's own body, said once at ``verbose >= 1``."""
        if self._uses_sb3_train():
            return SAC.train(self, gradient_steps, batch_size)
        logs, actor_parameters = self._begin_train()
        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            if self.use_sde:
                self.actor.reset_noise()
            actions_pi, log_prob, actor_features = action_log_prob(self.actor, replay_data.observations)
            log_prob = log_prob.reshape(-1, 1)
            ent_coef = self._entropy_step(log_prob, logs)
            discounts = getattr(replay_data, "discounts", None)  # SB3 >= 2.7's n-step discounts
            discounts = discounts if discounts is not None else self.gamma
            critic_features = self._critic_step(replay_data, discounts, ent_coef, logs, actor_features)
            self._actor_step(replay_data.observations, critic_features, actions_pi, log_prob, ent_coef,
                             actor_parameters, logs)
            if gradient_step % self.target_update_interval == 0:
                self._update_targets()
        self._end_train(gradient_steps, logs)

    def _uses_sb3_train(self) -> bool:
        """Whether this policy needs SB3's own ``SAC.train`` (see ``_policy_facts.not_lean``); said once at ``verbose >= 1``."""
        reason = self._policy_facts.not_lean
        if reason is None:
            return False
        if self.verbose >= 1 and not self.__dict__.get("_told_not_lean"):
            print(f"LeanSAC: {reason}; training with SB3's SAC.train (the same update, without the lean step)")
        self.__dict__["_told_not_lean"] = True
        return True

    def _begin_train(self) -> Tuple[Dict[str, List[th.Tensor]], List[th.Tensor]]:
        """What one ``train()`` call's steps share: training mode and learning rates set, empty logs, and the
        actor's trainable parameters (the only inputs the actor loss is differentiated for)."""
        self.policy.set_training_mode(True)
        scheduled = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            scheduled += [self.ent_coef_optimizer]
        self._update_learning_rate(scheduled)
        logs: Dict[str, List[th.Tensor]] = {"ent_coef": [], "actor_loss": [], "critic_loss": [], "ent_coef_loss": []}
        actor_parameters = [p for group in self.actor.optimizer.param_groups for p in group["params"] if p.requires_grad]
        return logs, actor_parameters

    def _end_train(self, gradient_steps: int, logs: Dict[str, List[th.Tensor]]) -> None:
        """Count the steps and log SAC's ``train/*`` means (one device-to-host copy)."""
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in gathered(logs).items():
            self.logger.record(f"train/{key}", float(np.mean(values)))

    def _entropy_step(self, log_prob: th.Tensor, logs: Dict[str, List[th.Tensor]]) -> th.Tensor:
        """The entropy coefficient for this step (before its update), and its update when it is learned.

        :param log_prob: log pi(a|s) of the actor's actions, ``(batch, 1)``.
        :return: the coefficient alpha, a 1-element tensor without gradient.
        """
        if self.ent_coef_optimizer is None or self.log_ent_coef is None:
            ent_coef = self.ent_coef_tensor
        else:
            ent_coef = th.exp(self.log_ent_coef.detach())
            assert isinstance(self.target_entropy, float)
            with th.no_grad():
                entropy_gap = log_prob + self.target_entropy
                logs["ent_coef_loss"].append(-(self.log_ent_coef * entropy_gap).mean())
                # d loss / d log alpha of SB3's loss -mean(log alpha * gap), without autograd's graph
                self.log_ent_coef.grad = -entropy_gap.mean().reshape(self.log_ent_coef.shape)
            optimizers.step(self.ent_coef_optimizer)
        logs["ent_coef"].append(ent_coef)
        return ent_coef

    def _critic_step(self, replay_data: Samples, discounts: Union[th.Tensor, float], ent_coef: th.Tensor,
                     logs: Dict[str, List[th.Tensor]], actor_features: Optional[th.Tensor] = None) -> Optional[th.Tensor]:
        """One step of the critics on the TD targets of ``replay_data``.

        :param actor_features: the actor's features of the observations, or ``None``; used as the
            critic's when the policy's extractors are interchangeable (see ``_policy_facts``).
        :return: the critic's features of the observations ``(batch, features_dim)`` when the actor
            step may reuse them, else ``None``.
        """
        facts = self._policy_facts
        with th.no_grad():
            next_actions, next_log_prob, next_features = action_log_prob(self.actor, replay_data.next_observations)
            if next_features is None or not facts.features_shared:
                next_features = _critic_features(self.critic_target, replay_data.next_observations)
            next_q_values = th.cat(_q_values(self.critic_target, next_features, next_actions), dim=1)
            next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
            next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
            target_q_values = replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values

        critic = self.critic
        if actor_features is not None and facts.features_shared:
            features = actor_features
        else:
            features = _critic_features(critic, replay_data.observations)
        current_q_values = _q_values(critic, features, replay_data.actions)
        critic_loss = 0.5 * sum(F.mse_loss(current_q, target_q_values) for current_q in current_q_values)
        assert isinstance(critic_loss, th.Tensor)
        logs["critic_loss"].append(critic_loss.detach())
        optimizers.zero_grad(critic.optimizer)
        critic_loss.backward()
        optimizers.step(critic.optimizer)
        return features.detach() if facts.critic_features_fixed else None

    def _actor_step(self, observations: TensorObs, features: Optional[th.Tensor], actions_pi: th.Tensor,
                    log_prob: th.Tensor, ent_coef: th.Tensor, actor_parameters: List[th.Tensor],
                    logs: Dict[str, List[th.Tensor]]) -> None:
        """One step of the actor on ``mean(alpha log pi - min_i Q_i(s, a_pi))``, differentiating the actor only.

        :param features: the critic's features of ``observations`` from the critic step, or ``None``
            to compute them again.
        """
        critic = self.critic
        if features is None:
            features = _critic_features(critic, observations)
        q_values_pi = th.cat(_q_values(critic, features, actions_pi), dim=1)
        min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
        actor_loss = (ent_coef * log_prob - min_qf_pi).mean()
        logs["actor_loss"].append(actor_loss.detach())
        optimizers.zero_grad(self.actor.optimizer)
        actor_loss.backward(inputs=actor_parameters)
        optimizers.step(self.actor.optimizer)

    def _update_targets(self) -> None:
        """Polyak update of the target critics, two fused ops for all their tensors."""
        facts = self._policy_facts
        targets, sources = facts.targets, facts.sources
        with th.no_grad():
            th._foreach_mul_(targets, 1 - self.tau)
            th._foreach_add_(targets, sources, alpha=self.tau)
        if self.batch_norm_stats:
            polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

    @property
    def _policy_facts(self) -> "_PolicyFacts":
        """What the step needs to know of the actor, critic and target critic, found once per set of
        modules (walking them at every step is work on the hot path); a load copies into the same tensors."""
        modules = (self.actor, self.critic, self.critic_target)
        cache = self.__dict__.get("_policy_facts_cache")
        if cache is None or cache[0] != modules:  # modules compare by identity
            cache = self.__dict__["_policy_facts_cache"] = (modules, _PolicyFacts.of(*modules))
        return cache[1]

    def _excluded_save_params(self) -> List[str]:
        return super()._excluded_save_params() + ["_policy_facts_cache", "_told_not_lean"]

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: Union[th.device, str] = "auto") -> None:
        """SB3's ``set_parameters``; the optimizers this model made fused stay fused, whatever the saved
        parameter groups said (a zip of SB3 or of an earlier release holds ``fused=None``)."""
        super().set_parameters(load_path_or_dict, exact_match, device)
        for name in self._get_torch_save_params()[0]:
            optimizer = _attribute(self, name)
            if isinstance(optimizer, th.optim.Optimizer):
                optimizers.keep_fused(optimizer)


class _PolicyFacts(NamedTuple):
    """Facts of one SAC policy's modules that hold until the modules are replaced."""

    #: the target critics' parameters and the critics', in the same order (the Polyak update's lists)
    targets: List[th.Tensor]
    sources: List[th.Tensor]
    #: the critic's extractor is a parameterless SB3 extractor (Flatten or Combined): its features of a
    #: batch do not change with a step (a user's parameterless extractor may be random: input noise)
    critic_features_fixed: bool
    #: the actor's, critic's and target's extractors are the same parameterless SB3 extractor (Flatten or
    #: Combined, same image normalisation), so the actor's features of a batch are the critics' too
    features_shared: bool
    #: why the lean step would not be SB3's (a module or method that is not SB3's own), or None
    not_lean: Optional[str]

    @classmethod
    def of(cls, actor: Any, critic: Any, critic_target: Any) -> "_PolicyFacts":
        extractors = [module.features_extractor for module in (actor, critic, critic_target)]
        shared = (_fixed(extractors[0]) and all(type(e) is type(extractors[0]) and _fixed(e) for e in extractors)
                  and len({module.normalize_images for module in (actor, critic, critic_target)}) == 1)
        return cls(list(critic_target.parameters()), list(critic.parameters()), _fixed(critic.features_extractor), shared,
                   _not_sb3(actor, critic, critic_target))


#: the methods of SB3's modules that SAC.train reaches and the lean step writes out
_SB3_METHODS = ((Actor, ("forward", "get_action_dist_params", "action_log_prob", "extract_features")),
                (ContinuousCritic, ("forward", "extract_features")))


def _not_sb3(actor: Any, critic: Any, critic_target: Any) -> Optional[str]:
    """Why the lean step would differ from SB3's for these modules, or None: each must be an SB3 ``Actor``
    / ``ContinuousCritic`` whose methods that ``SAC.train`` reaches are SB3's own."""
    for module, (base, names) in zip((actor, critic, critic_target), (_SB3_METHODS[0], _SB3_METHODS[1], _SB3_METHODS[1])):
        if not isinstance(module, base):
            return f"the policy's {type(module).__name__} is not an SB3 {base.__name__}"
        for name in names:
            if getattr(type(module), name) is not getattr(base, name):
                return f"{type(module).__qualname__}.{name} is not SB3's {base.__name__}.{name}"
    # the internals the lean step reads, as this SB3 and torch have them
    missing = [f"Actor.{a}" for a in ("latent_pi", "mu", "log_std", "action_dist", "use_sde") if not hasattr(actor, a)]
    missing += [f"ContinuousCritic.{a}" for a in ("q_networks", "share_features_extractor") if not hasattr(critic, a)]
    missing += [f"torch.{f}" for f in ("_foreach_mul_", "_foreach_add_") if not hasattr(th, f)]
    if missing:
        return f"this SB3/torch has no {', '.join(missing)}"
    return None


def _attribute(model: Any, name: str) -> Any:
    """``model.<name>`` for SB3's dotted save names (``"actor.optimizer"``)."""
    for part in name.split("."):
        model = getattr(model, part, None)
    return model


def _relus_in_place(module: th.nn.Module) -> None:
    """Make every ``nn.ReLU`` that directly follows an ``nn.Linear`` in an ``nn.Sequential`` compute in place.

    A linear layer's backward reads its input and weight, not its output, so overwriting that output
    changes no value or gradient; it saves one activation-sized buffer per layer and forward (on this
    CPU the elementwise ops after a matmul are memory-bound). The modules' state dicts are unchanged.
    """
    for sequential in module.modules():
        if isinstance(sequential, th.nn.Sequential):
            layers = list(sequential)
            for previous, layer in zip(layers, layers[1:]):
                if type(layer) is th.nn.ReLU and isinstance(previous, th.nn.Linear):
                    layer.inplace = True


def gathered(logs: Dict[str, List[th.Tensor]]) -> Dict[str, List[float]]:
    """The logged 0-d or 1-element tensors as floats, with one device-to-host copy for all of them."""
    keys = [key for key, values in logs.items() if values]
    if not keys:
        return {}
    flat = th.cat([th.stack([v.reshape(()) for v in logs[key]]) for key in keys]).tolist()
    out, start = {}, 0
    for key in keys:
        out[key] = flat[start:start + len(logs[key])]
        start += len(logs[key])
    return out


def action_log_prob(actor: Any, observations: TensorObs) -> Tuple[th.Tensor, th.Tensor, Optional[th.Tensor]]:
    """SB3's ``Actor.action_log_prob`` for its squashed diagonal Gaussian: the same random draw and formulas
    (torch's ``Normal.rsample`` and ``log_prob``, SB3's tanh correction with its epsilon), without building
    the distribution objects or validating their arguments.
    Other actors (gSDE, other distributions) go through SB3's method.

    :return: the squashed actions ``(batch, action_dim)``, their log-probabilities ``(batch,)``, and the
        actor's features of ``observations`` ``(batch, features_dim)`` (``None`` through SB3's method).
    """
    dist = actor.action_dist
    if actor.use_sde or type(dist) is not SquashedDiagGaussianDistribution:
        actions, log_prob = actor.action_log_prob(observations)
        return actions, log_prob, None
    # SB3's Actor.get_action_dist_params without gSDE, keeping the features
    features = actor.extract_features(observations, actor.features_extractor)
    latent_pi = actor.latent_pi(features)
    mean_actions = actor.mu(latent_pi)
    log_std = th.clamp(actor.log_std(latent_pi), LOG_STD_MIN, LOG_STD_MAX)
    std = log_std.exp()
    gaussian_actions = mean_actions + th.empty_like(mean_actions).normal_() * std
    actions = th.tanh(gaussian_actions)
    log_prob = -((gaussian_actions - mean_actions) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI
    log_prob = log_prob.sum(dim=1) - th.log(1 - actions**2 + dist.epsilon).sum(dim=1)
    return actions, log_prob, features


def _critic_features(critic: Any, observations: TensorObs) -> th.Tensor:
    """The critic's features of ``observations``, ``(batch, features_dim)``, with gradient unless the
    extractor is the actor's (SB3's ContinuousCritic.forward)."""
    with th.set_grad_enabled(not critic.share_features_extractor):
        return critic.extract_features(observations, critic.features_extractor)


def _q_values(critic: Any, features: th.Tensor, actions: th.Tensor) -> Tuple[th.Tensor, ...]:
    """Each critic's Q(s, a), ``(batch, 1)``, from the critic's features of s (SB3's ContinuousCritic.forward)."""
    qvalue_input = th.cat([features, actions], dim=1)
    return tuple(q_net(qvalue_input) for q_net in critic.q_networks)


def _fixed(extractor: th.nn.Module) -> bool:
    """An SB3 Flatten or Combined extractor (its exact type) without parameters or buffers: the same
    features for the same batch, before and after a step."""
    return type(extractor) in (FlattenExtractor, CombinedExtractor) and _stateless(extractor)


def _stateless(module: th.nn.Module) -> bool:
    """Whether ``module`` has no parameters or buffers (so its output does not change with a step)."""
    return next(module.parameters(), None) is None and next(module.buffers(), None) is None
