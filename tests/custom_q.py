"""A user's own q for the tests (importable as ``tests.custom_q:LinearGaussianQ``): a linear mean with a
learned global log std, written only with torch.distributions and the three methods of the protocol."""

import torch as th
from torch import nn
from torch.distributions import Independent, Normal

from sb3_vgcrl import Posterior
from sb3_vgcrl.spectral_norm import SpectralNormLinear


class LinearGaussianQ(Posterior):
    """``N(W g + b, diag(exp(log_std))^2)`` over z (no tanh: for the normal prior, or unsquashed GCRL)."""

    def __init__(self, goal_dim, prior, spectral_norm=0.0, init_log_std=0.0):
        super().__init__(goal_dim, prior, spectral_norm)
        self.mean = SpectralNormLinear(goal_dim, prior.dim, spectral_norm) if spectral_norm > 0 else nn.Linear(goal_dim, prior.dim)
        self.log_std = nn.Parameter(th.full((prior.dim,), float(init_log_std)))

    def _distribution(self, g):
        return Independent(Normal(self.mean(g), self.log_std.exp().expand(g.shape[0], -1)), 1)

    def log_prob(self, z, g):
        return self._distribution(g).log_prob(z)

    def sample(self, g):
        return self._distribution(g).sample()

    def mode(self, g):
        return self.mean(g)
