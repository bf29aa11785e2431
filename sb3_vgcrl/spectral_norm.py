"""The Lipschitz bound of q: a linear layer spectrally normalised to largest singular value c (Miyato et al. 2018;
Choi et al. 2021, section 4.3), torch's ``spectral_norm`` written out for the hot path and tested equal to it."""

from typing import Any, Dict, Optional

import torch as th
from torch import nn

from sb3_vgcrl.checks import check_number


class SpectralNormLinear(nn.Module):
    """A spectrally normalised linear layer scaled by ``c``: its weight has largest singular value c.

    The effective weight is ``c * W / sigma`` with ``sigma = u^T W v``, where u and v are
    estimated by power iteration: torch's ``spectral_norm`` algorithm (the same initialisation
    and random draws, 16 iterations at construction, then one per forward in training mode,
    u and v updated in place and without gradient, eps 1e-12), written out for this layer.
    torch's parametrization adds Python work per layer and forward on top of this math (measured in
    docs/development.md); tests/test_posterior.py checks values, gradients and u, v against it (1e-5).
    In eval mode a forward only divides by the current estimate of sigma_max. Inside
    :meth:`FamilyPosterior.weights_reused` the effective weight is computed once and reused.

    State: ``weight_orig`` W ``(out, in)``, ``bias`` ``(out,)``, and the buffers ``weight_u``
    ``(out,)`` and ``weight_v`` ``(in,)``. A state dict saved with torch's parametrization
    (releases before this layer) loads: its keys are renamed.

    :param in_features: input size.
    :param out_features: output size.
    :param spectral_norm: the scale c > 0.
    """

    #: torch's parametrization's state-dict keys (earlier releases) -> this layer's
    _TORCH_KEYS = {
        "linear.bias": "bias",
        "linear.parametrizations.weight.original": "weight_orig",
        "linear.parametrizations.weight.0._u": "weight_u",
        "linear.parametrizations.weight.0._v": "weight_v",
    }
    weight_u: th.Tensor
    weight_v: th.Tensor

    def __init__(self, in_features: int, out_features: int, spectral_norm: float, eps: float = 1e-12):
        super().__init__()
        linear = nn.Linear(in_features, out_features)
        # bias before weight: q.parameters() keeps the order of earlier releases, which a saved Adam state follows
        self.bias = linear.bias
        self.weight_orig = linear.weight
        self.spectral_norm = float(spectral_norm)
        self.eps = eps
        with th.no_grad():
            u = nn.functional.normalize(linear.weight.new_empty(out_features).normal_(0, 1), dim=0, eps=eps)
            v = nn.functional.normalize(linear.weight.new_empty(in_features).normal_(0, 1), dim=0, eps=eps)
        self.register_buffer("weight_u", u)
        self.register_buffer("weight_v", v)
        # torch runs 15 iterations and its registration one more (it evaluates the parametrization once)
        self._power_iteration(16)
        self._reuse = False
        self._reused: Optional[th.Tensor] = None

    @th.no_grad()
    def _power_iteration(self, n: int) -> None:
        weight = self.weight_orig
        for _ in range(n):
            nn.functional.normalize(th.mv(weight, self.weight_v), dim=0, eps=self.eps, out=self.weight_u)
            nn.functional.normalize(th.mv(weight.t(), self.weight_u), dim=0, eps=self.eps, out=self.weight_v)

    @property
    def weight(self) -> th.Tensor:
        """The effective weight ``c * W / sigma_max(W)``, shape ``(out, in)``; in training mode
        (outside a reuse) computing it first runs one power iteration."""
        if self._reused is not None:
            return self._reused
        if self.training:
            self._power_iteration(1)
        # clones: a later power iteration must not change what this weight's backward reads
        sigma = th.vdot(self.weight_u.clone(), th.mv(self.weight_orig, self.weight_v.clone()))
        weight = self.weight_orig * (self.spectral_norm / sigma)
        if self._reuse:
            self._reused = weight
        return weight

    def reuse_weight(self, on: bool) -> None:
        """Compute the effective weight once and reuse it (``on``), or compute it at every forward."""
        self._reuse, self._reused = on, None

    def forward(self, x: th.Tensor) -> th.Tensor:
        return nn.functional.linear(x, self.weight, self.bias)

    def _load_from_state_dict(self, state_dict: Dict[str, Any], prefix: str, *args: Any) -> None:
        for old, new in self._TORCH_KEYS.items():
            if prefix + old in state_dict:
                state_dict[prefix + new] = state_dict.pop(prefix + old)
        super()._load_from_state_dict(state_dict, prefix, *args)

    def extra_repr(self) -> str:
        out_features, in_features = self.weight_orig.shape
        return f"in_features={in_features}, out_features={out_features}, spectral_norm={self.spectral_norm}"


def check_spectral_norm(c: Any) -> float:
    """The Lipschitz scale c of ``spectral_norm`` (0 = off).

    :return: it as ``float``."""
    try:
        return check_number("spectral_norm", c, minimum=0.0)
    except ValueError:
        raise ValueError(f"spectral_norm: the Lipschitz scale c must be a finite number >= 0 (0 = off), got {c!r}") from None
