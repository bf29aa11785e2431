"""METRA's distance-aware objective (Park, Rybkin and Levine, "METRA: Scalable Unsupervised RL with Metric-Aware
Abstraction", ICLR 2024), the second objective beside VGCRL's q: a representation phi of the goal features, the
reward ``r = (phi(g') - phi(g))^T z`` and a dual variable lambda that holds phi's steps to at most 1, so that a
skill earns by going far along z. The math is written from the paper (its eq. 8-10) and checked against its code
(seohongpark/METRA, ``iod/metra.py``: ``_update_rewards``, ``_update_loss_te``, ``_update_loss_dual_lam``; the
defaults are ``tests/main.py``'s), here with phi over the wrapper's goal features g rather than the whole state."""

import contextlib
import dataclasses
import math
from typing import Any, Dict, Iterator, Optional, Tuple, Union

import torch as th
from torch import nn

from sb3_vgcrl.checks import check_choice, check_number

#: how phi's step is measured against 1: ``"mean"`` over phi's dimensions of ``(phi(g') - phi(g))^2`` (METRA's
#: code, its ``dual_dist='one'``; so ``||phi(g') - phi(g)||^2 <= G``), or ``"norm"``: ``||phi(g') - phi(g)||^2``
#: (the paper's ``||phi(s') - phi(s)|| <= 1``)
CONSTRAINTS = ("mean", "norm")


@dataclasses.dataclass(frozen=True)
class MetraConfig:
    """phi's network and the constraint's settings; the defaults are METRA's (``tests/main.py``).

    :param hidden_sizes: phi's hidden layers (ReLU), METRA's ``model_master_dim`` x ``model_master_num_layers``.
    :param constraint: see :data:`CONSTRAINTS`.
    :param slack: the penalty ``1 - step`` is clipped at ``slack`` from above (``dual_slack``): a step shorter
        than ``1 - slack`` earns lambda nothing more.
    :param initial_lambda: lambda at the start (``dual_lam``; trained as log lambda).
    :param learning_rate: Adam's learning rate of phi and of log lambda (METRA's ``lr`` and ``dual_lr``, 1e-4).
    """

    hidden_sizes: Tuple[int, ...] = (1024, 1024)
    constraint: str = "mean"
    slack: float = 1e-3
    initial_lambda: float = 30.0
    learning_rate: float = 1e-4

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden_sizes", tuple(int(h) for h in self.hidden_sizes))
        if not self.hidden_sizes or any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"metra.hidden_sizes: need at least one positive size, got {self.hidden_sizes}")
        check_choice("metra.constraint", self.constraint, CONSTRAINTS)
        check_number("metra.slack", self.slack, minimum=0.0)
        check_number("metra.initial_lambda", self.initial_lambda, minimum=0.0, strict_minimum=True)
        check_number("metra.learning_rate", self.learning_rate, minimum=0.0, strict_minimum=True)

    @classmethod
    def from_any(cls, value: Union[None, Dict[str, Any], "MetraConfig"]) -> "MetraConfig":
        """A config, a dict of its fields (a hyperparameter file's ``metra:`` entry), or None (the defaults).

        :raises ValueError: an unknown key (naming the allowed ones) or a value out of range."""
        if value is None:
            return cls()
        if isinstance(value, MetraConfig):
            return value
        names = [field.name for field in dataclasses.fields(cls)]
        if not isinstance(value, dict):
            raise ValueError(f"metra: expected a dict of {names}, got {value!r}")
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"metra: unknown key(s) {unknown}; allowed: {', '.join(names)}")
        return cls(**value)


def distance_reward(phi_g: th.Tensor, phi_next: th.Tensor, z: th.Tensor, discrete: bool = False) -> th.Tensor:
    """``(phi(g') - phi(g))^T z``, shape ``(batch,)``; for one-hot z (K skills) METRA's centred skill
    ``(z - mean z) K / (K - 1)``, which rewards phi's step along skill k against the others' mean.

    :param phi_g: phi of the goal features before the step, ``(batch, G)``; ``phi_next`` after it.
    :param z: the skill, ``(batch, G)``.
    """
    if discrete:
        k = z.shape[-1]
        z = (z - z.mean(dim=-1, keepdim=True)) * k / (k - 1 if k != 1 else 1)
    return ((phi_next - phi_g) * z).sum(dim=-1)


def step_size(phi_g: th.Tensor, phi_next: th.Tensor, constraint: str = "mean") -> th.Tensor:
    """phi's squared step, as the constraint measures it against 1 (:data:`CONSTRAINTS`), shape ``(batch,)``."""
    squared = (phi_next - phi_g).square()
    return squared.mean(dim=-1) if constraint == "mean" else squared.sum(dim=-1)


def constraint_penalty(phi_g: th.Tensor, phi_next: th.Tensor, constraint: str = "mean",
                       slack: float = 1e-3) -> th.Tensor:
    """``min(1 - step, slack)`` per transition, ``(batch,)``: negative where phi steps further than 1."""
    return th.clamp(1.0 - step_size(phi_g, phi_next, constraint), max=slack)


def representation_loss(phi_g: th.Tensor, phi_next: th.Tensor, z: th.Tensor, log_lambda: th.Tensor,
                        config: MetraConfig, discrete: bool = False) -> Tuple[th.Tensor, th.Tensor]:
    """phi's loss ``-mean(r + lambda * penalty)`` (lambda held fixed) and the penalty (for lambda's loss).

    :return: the loss (0-d, with autograd through phi) and the penalty ``(batch,)``.
    """
    penalty = constraint_penalty(phi_g, phi_next, config.constraint, config.slack)
    objective = distance_reward(phi_g, phi_next, z, discrete) + log_lambda.detach().exp() * penalty
    return -objective.mean(), penalty


def dual_loss(log_lambda: th.Tensor, penalty: th.Tensor) -> th.Tensor:
    """lambda's loss ``log lambda * mean(penalty)`` (penalty held fixed): lambda grows while phi's steps
    exceed 1 on average and shrinks while they keep inside it."""
    return log_lambda * penalty.detach().mean()


class DistanceRepresentation(nn.Module):
    """phi: goal features g ``(batch, dim_g)`` -> ``(batch, G)``, an MLP, with METRA's dual variable
    (``log_lambda``, a 0-d parameter) beside it so that both are saved, loaded and moved together.

    :param goal_dim: the size of g.
    :param latent_dim: G, the size of z.
    """

    def __init__(self, goal_dim: int, latent_dim: int, config: MetraConfig = MetraConfig()):
        super().__init__()
        self.config = config
        self.goal_dim, self.latent_dim = int(goal_dim), int(latent_dim)
        layers = []
        n_in = goal_dim
        for size in config.hidden_sizes:
            layers += [nn.Linear(n_in, size), nn.ReLU()]
            n_in = size
        layers.append(nn.Linear(n_in, latent_dim))
        for layer in layers:
            if isinstance(layer, nn.Linear):  # METRA's w_init for phi
                nn.init.xavier_uniform_(layer.weight)
                nn.init.zeros_(layer.bias)
        self.net = nn.Sequential(*layers)
        self.log_lambda = nn.Parameter(th.tensor(math.log(config.initial_lambda)))
        #: inside :meth:`forward_kept`: the inputs and phi of the first :meth:`reward` call, with autograd
        self._kept: Optional[Tuple[th.Tensor, th.Tensor, th.Tensor]] = None
        self._keeping = False

    @property
    def device(self) -> th.device:
        return self.log_lambda.device

    def forward(self, g: th.Tensor) -> th.Tensor:
        return self.net(g)

    @contextlib.contextmanager
    def forward_kept(self) -> Iterator[None]:
        """Inside, the first :meth:`reward` takes phi's forward with autograd and keeps it for :meth:`losses` on those
        very tensors: a SAC batch's g and g' go through phi once, for the rewards (the buffer) and phi's loss (its
        trainer), as METRA computes both from one forward. Close it before phi's optimizer steps again."""
        self._keeping, self._kept = True, None
        try:
            yield
        finally:
            self._keeping, self._kept = False, None

    def _phi_pair(self, g: th.Tensor, g_next: th.Tensor) -> Tuple[th.Tensor, th.Tensor]:
        """phi of g and of g_next, with autograd: the kept forward when it is of these tensors."""
        kept = self._kept
        if kept is not None and kept[0] is g and kept[1] is g_next:
            phi = kept[2]
        else:
            phi = self.net(th.cat((g, g_next)))
        return phi[: len(g)], phi[len(g):]

    def reward(self, g: th.Tensor, g_next: th.Tensor, z: th.Tensor, discrete: bool = False) -> th.Tensor:
        """:func:`distance_reward` of transitions ``g -> g_next`` ``(batch, dim_g)`` under phi as it is, without
        gradient, ``(batch,)``: what the policy is trained on."""
        if self._keeping and self._kept is None:
            self._kept = (g, g_next, self.net(th.cat((g, g_next))))
            phi = self._kept[2].detach()
        else:
            with th.no_grad():
                phi = self.net(th.cat((g, g_next)))
        return distance_reward(phi[: len(g)], phi[len(g):], z, discrete)

    def latents_toward(self, g: th.Tensor, g_star: th.Tensor, eps: float = 1e-8) -> th.Tensor:
        """METRA's zero-shot goal reaching: the skill ``(phi(g*) - phi(g)) / ||phi(g*) - phi(g)||`` that heads from
        g to the goal g*, ``(batch, G)``, without gradient (METRA's ``goal_reaching``; a zero step gives 0)."""
        with th.no_grad():
            direction = self.net(g_star) - self.net(g)
        return direction / direction.norm(dim=-1, keepdim=True).clamp(min=eps)

    def losses(self, g: th.Tensor, g_next: th.Tensor, z: th.Tensor, discrete: bool = False) -> Dict[str, th.Tensor]:
        """phi's and lambda's losses on a batch of real transitions, and what the logs show.

        :return: ``phi_loss`` and ``dual_loss`` (0-d, with autograd), ``penalty`` (its mean), ``violation``
            (the share of transitions whose step exceeds 1) and ``lambda``, all 0-d.
        """
        phi_g, phi_next = self._phi_pair(g, g_next)
        phi_loss, penalty = representation_loss(phi_g, phi_next, z, self.log_lambda, self.config, discrete)
        with th.no_grad():
            violation = (step_size(phi_g, phi_next, self.config.constraint) > 1.0).float().mean()
        return {"phi_loss": phi_loss, "dual_loss": dual_loss(self.log_lambda, penalty),
                "penalty": penalty.detach().mean(), "violation": violation,
                "lambda": self.log_lambda.detach().exp()}
