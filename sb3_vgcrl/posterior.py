"""The variational posterior q(z | g), g = phi(s): the one place where its math lives.

The wrapper (step rewards), the replay buffer (relabelling and recomputed rewards),
the algorithm (training) and the metrics all call :class:`FamilyPosterior`; none of
them repeats a density. The families and mappings (Choi et al. 2021, section 3 and appendix A)
are in :class:`FamilyPosterior`'s docstring; :class:`Posterior` is the protocol of your own q.
"""

import contextlib
import dataclasses
import math
from typing import Any, Dict, Iterator, List, Optional, Tuple, Union

import torch as th
from torch import nn
from torch.distributions import (
    Categorical,
    Distribution,
    Independent,
    MixtureSameFamily,
    MultivariateNormal,
    Normal,
    OneHotCategorical,
    TanhTransform,
    TransformedDistribution,
)

from sb3_vgcrl.checks import check_choice, check_int, check_number, load_class
from sb3_vgcrl.priors import Prior
from sb3_vgcrl.spectral_norm import SpectralNormLinear, check_spectral_norm

FAMILIES = ("gaussian", "gmm", "categorical")
STD_MODES = ("fixed", "learned", "full")
MAPPINGS = ("mlp", "identity", "linear")
# Under tanh every z (sampled, mode, or given) lies this far inside (-1, 1): |u| <= atanh(1 - 1e-6)
# = 7.25, so log q stays finite and a sampled z is scored exactly where it lies.
TANH_EPS = 1e-6
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))  # as torch's Normal.log_prob computes it


@dataclasses.dataclass
class PosteriorConfig:
    """How q(z | g) is parameterised. Every field can be given in the ``posterior`` dict.

    :param family: ``"gaussian"``, ``"gmm"`` or ``"categorical"``; or your own q: a :class:`Posterior`
        subclass, or its name ``"package.module:Class"`` (YAML). Its other keys are then the class's
        keyword arguments (:attr:`kwargs`), and the fields below do not apply.
    :param std: Gaussian only: ``"fixed"`` (``fixed_log_std``), ``"learned"`` (diagonal
        head) or ``"full"`` (Cholesky factor). GMM components always learn a diagonal std.
    :param fixed_log_std: log sigma0 of the fixed-std Gaussian, nats (0 -> sigma0 = 1).
    :param mapping: mean (or logits) mapping ``mu(g)``: ``"mlp"``, ``"identity"``
        (needs ``G == dim g``), ``"linear"`` (``W g + b``).
    :param n_components: number of GMM components (K >= 2).
    :param hidden_sizes: hidden layers of the MLP torso (ReLU); heads are linear on top.
    :param log_std_min: lower clip of every learned log std (default log 0.3).
    :param log_std_max: upper clip of every learned log std (default log 10).
    :param tanh: squash continuous z with tanh into the box prior's support. ``None``
        (default) turns it on for continuous z; ``False`` gives the plain Gaussian of
        GCRL (appendix B).
    :param input_scale: q reads ``input_scale * g`` (decision; default 1). braxlines' VGCRL scales the
        Ant's torso velocity x5; under spectral norm it widens what q can resolve of a small feature.
    """

    family: Any = "gaussian"
    std: str = "learned"
    fixed_log_std: float = 0.0
    mapping: str = "mlp"
    n_components: int = 8
    hidden_sizes: Tuple[int, ...] = (256, 256)
    log_std_min: float = math.log(0.3)
    log_std_max: float = math.log(10.0)
    tanh: Optional[bool] = None
    input_scale: float = 1.0
    #: your own q's keyword arguments (a custom ``family`` only)
    kwargs: Dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_any(cls, value: Union[None, str, type, Dict[str, Any], "PosteriorConfig"]) -> "PosteriorConfig":
        """Accept a config, a dict of its fields, a family name or class, or None (defaults)."""
        if value is None:
            return cls()
        if isinstance(value, PosteriorConfig):
            return dataclasses.replace(value)
        if isinstance(value, (str, type)):
            value = {"family": value}
        if not isinstance(value, dict):
            raise ValueError(f"posterior: expected a dict of {cls.field_names()}, got {value!r}")
        if is_custom_family(value.get("family")):
            return cls(family=value["family"], kwargs={k: v for k, v in value.items() if k != "family"})
        unknown = sorted(set(value) - set(cls.field_names()))
        if unknown:
            raise ValueError(f"posterior: unknown key(s) {unknown}; allowed: {', '.join(cls.field_names())}")
        config = cls(**value)
        config.hidden_sizes = tuple(int(h) for h in config.hidden_sizes)
        return config

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "kwargs")

    def __setstate__(self, state: Dict[str, Any]) -> None:
        """Unpickling (a saved model's q config): a field added after the pickle was written gets its default."""
        for field in dataclasses.fields(self):
            if field.name not in state:
                state[field.name] = field.default_factory() if field.default_factory is not dataclasses.MISSING \
                    else field.default
        self.__dict__.update(state)

    @property
    def custom(self) -> bool:
        """Whether ``family`` names your own q (a class) rather than a built-in family."""
        return is_custom_family(self.family)

    def custom_class(self) -> type:
        """Your own q's class (imported when ``family`` is its name).

        :raises ValueError: it cannot be imported, or is not a :class:`Posterior` subclass."""
        family = load_class(self.family, "posterior.family") if isinstance(self.family, str) else self.family
        if not (isinstance(family, type) and issubclass(family, Posterior)):
            raise ValueError(f"posterior.family: {self.family!r} is not a subclass of sb3_vgcrl.Posterior; allowed: "
                             f"{', '.join(FAMILIES)}, or a Posterior subclass (or its 'package.module:Class' name)")
        return family

    def validate(self, prior: Prior, goal_dim: int) -> None:
        """All checks.

        :raises ValueError: naming the field, the value and what is allowed."""
        self.check_choices(prior)
        if self.custom:
            return
        if self.mapping == "identity" and goal_dim != prior.dim:
            raise ValueError(
                f"posterior.mapping: 'identity' needs the latent size to equal the goal-feature size, "
                f"got latent_dim={prior.dim} and dim g={goal_dim}"
            )

    def check_choices(self, prior: Prior) -> None:
        """The checks that need no goal-feature size (the train command runs them before any env exists)."""
        if self.custom:
            self.custom_class()
            return
        check_choice("posterior.family", self.family, FAMILIES)
        check_choice("posterior.mapping", self.mapping, MAPPINGS)
        if prior.on_surface:  # a surface density: log q(z|g) - log p(z) would mix measures
            raise ValueError("prior: 'sphere' (z on the unit sphere) is the distance objective's (sb3_vgcrl.metra); "
                             "q's densities are over R^G; allowed with q: uniform, normal, categorical")
        if self.family == "gaussian":
            check_choice("posterior.std", self.std, STD_MODES)
        if prior.discrete != (self.family == "categorical"):
            allowed = "categorical" if prior.discrete else "gaussian or gmm"
            raise ValueError(
                f"posterior.family: {self.family!r} does not fit the {prior.name!r} prior; allowed: {allowed}"
            )
        if self.family == "gmm":
            check_int("posterior.n_components", self.n_components, minimum=2, message="a GMM needs K >= 2 components")
            if self.mapping == "identity":
                raise ValueError("posterior.mapping: 'identity' is not defined for a GMM; allowed: mlp, linear")
        if not self.log_std_min < self.log_std_max:
            raise ValueError(
                f"posterior.log_std_min/log_std_max: need min < max, got {self.log_std_min} and {self.log_std_max}"
            )
        check_number("posterior.input_scale", self.input_scale, minimum=0.0, strict_minimum=True)
        if any(h < 1 for h in self.hidden_sizes) or not self.hidden_sizes:
            raise ValueError(f"posterior.hidden_sizes: need at least one positive size, got {self.hidden_sizes}")
        if self.tanh and prior.discrete:
            raise ValueError("posterior.tanh: a categorical posterior has no tanh; allowed: None or False")
        if self.tanh and not prior.bounded:
            raise ValueError(f"posterior.tanh: tanh maps z into (-1, 1), but the {prior.name!r} prior's support is "
                             f"{prior.support_text}; allowed: None or False")


def is_custom_family(family: Any) -> bool:
    """A class, or a ``"package.module:Class"`` / dotted name, rather than a built-in family's name."""
    return isinstance(family, type) or (isinstance(family, str) and family not in FAMILIES
                                        and (":" in family or "." in family))


class Posterior(nn.Module):
    """What every q(z | g) is to the rest of the package, and the base class of your own.

    Implement :meth:`log_prob`, :meth:`sample` and :meth:`mode` on batches (shapes below), and take
    ``(goal_dim, prior, spectral_norm, **kwargs)`` in ``__init__`` (the ``posterior`` dict's other keys
    are the kwargs)::

        class MyQ(Posterior):
            def __init__(self, goal_dim, prior, spectral_norm=0.0, hidden=64):
                super().__init__(goal_dim, prior, spectral_norm)
                self.net = nn.Sequential(nn.Linear(goal_dim, hidden), nn.ReLU(), nn.Linear(hidden, prior.dim))
            def log_prob(self, z, g): return Independent(Normal(self.net(g), 1.0), 1).log_prob(z)
            def sample(self, g): return Normal(self.net(g), 1.0).sample()
            def mode(self, g): return self.net(g)

        model = VGCRLSAC("MultiInputPolicy", env, posterior=dict(family=MyQ, hidden=32))
        # YAML: posterior: {family: "my_package.my_module:MyQ", hidden: 32}

    What each part needs of it:

    - the reward (wrapper, buffer) and q's update: ``log_prob(z, g)``, ``(batch,)`` in nats, with
      gradient to q's parameters (q is trained by Adam at ``posterior_learning_rate`` on ``-log_prob``);
      it must be finite for every z the prior draws (under the box prior, also on the box's edge);
    - P-HER's relabelling (``relabel_latent="sample"``) and ``relabel_latent="mode"``: ``sample(g)``
      and ``mode(g)``, ``(batch, G)``, values in the prior's support;
    - the metrics (LGR(z), LGR_v(s), ``latent_for``): ``mode(g)``;
    - spectral norm: ``spectral_norm`` is the hyperparameter's Lipschitz scale c (0: off); apply it to your layers (e.g.
      :class:`SpectralNormLinear`, or ``torch.nn.utils.parametrizations.spectral_norm``) or refuse c > 0;
    - save and load: the state dict (parameters and buffers) is saved in the model's zip and loaded
      into a q built again from the same ``posterior`` dict; a class given as an object must be
      importable by its module and name when the model is loaded.

    The built-in :class:`FamilyPosterior` overrides the ``*_from`` methods below to evaluate q's network
    once per batch for several uses; here they simply call the three above.
    """

    _device_anchor: th.Tensor

    def __init__(self, goal_dim: int, prior: Prior, spectral_norm: float = 0.0):
        super().__init__()
        self.goal_dim = int(goal_dim)
        self.latent_dim = prior.dim
        self.spectral_norm = float(spectral_norm)
        # Empty buffer that follows .to(device): a q may have no parameters (identity, fixed std).
        self.register_buffer("_device_anchor", th.zeros(0), persistent=False)

    @property
    def device(self) -> th.device:
        return self._device_anchor.device

    def log_prob(self, z: th.Tensor, g: th.Tensor) -> th.Tensor:
        """:param z: ``(batch, G)`` (one-hot for categorical).
        :param g: ``(batch, goal_dim)``.
        :return: ``log q(z | g)`` in nats, ``(batch,)``."""
        raise NotImplementedError

    def sample(self, g: th.Tensor) -> th.Tensor:
        """One z per row of ``g``, ``(batch, G)``, in the prior's support."""
        raise NotImplementedError

    def mode(self, g: th.Tensor) -> th.Tensor:
        """The deterministic latent of each row of ``g``, ``(batch, G)``."""
        raise NotImplementedError

    def params(self, g: th.Tensor) -> Dict[str, th.Tensor]:
        """What the ``*_from`` methods read for a batch ``g``; here ``{"g": g}``."""
        return {"g": g}

    def training_params(self, g: th.Tensor) -> Dict[str, th.Tensor]:
        """:meth:`params` for q's own update."""
        return self.params(g)

    def advance_spectral_norm(self) -> None:
        """One power iteration of spectral norm's estimates (what :meth:`training_params` runs first); here none."""

    @contextlib.contextmanager
    def forward_kept(self) -> Iterator[None]:
        """Inside, one forward may serve several callers (:meth:`FamilyPosterior.forward_kept`); here each
        call evaluates q again."""
        yield

    def log_prob_from(self, params: Dict[str, th.Tensor], z: th.Tensor) -> th.Tensor:
        return self.log_prob(z, params["g"])

    def sample_from(self, params: Dict[str, th.Tensor]) -> th.Tensor:
        with th.no_grad():
            return self.sample(params["g"])

    def mode_from(self, params: Dict[str, th.Tensor]) -> th.Tensor:
        return self.mode(params["g"])

    @contextlib.contextmanager
    def weights_reused(self) -> Iterator[None]:
        """A batch's evaluations may share computed weights inside this context (see :class:`FamilyPosterior`)."""
        yield


class FamilyPosterior(Posterior):
    """The built-in families of q(z | g) over batches (Choi et al. 2021, section 3 and appendix A):

    =================  ==========================================================================
    family             q over the unbounded ``u`` (z = tanh(u) under the box prior)
    =================  ==========================================================================
    gaussian, fixed    ``N(mu(g), exp(fixed_log_std)^2 I)``
    gaussian, learned  ``N(mu(g), diag(sigma(g))^2)``, log sigma clipped
    gaussian, full     ``N(mu(g), L(g) L(g)^T)``, L lower-triangular, diag clipped
    gmm                K diagonal Gaussians (means, stds, mixture logits)
    categorical        ``OneHotCategorical(logits(g))`` (DIAYN)
    your own           a :class:`Posterior` subclass (``family=MyQ`` or ``"package.module:MyQ"``)
    =================  ==========================================================================

    :param goal_dim: size of the goal features g.
    :param prior: the prior p(z); fixes the latent size and discreteness.
    :param config: the parameterisation (see :class:`PosteriorConfig`).
    :param spectral_norm: spectral-norm scale c of every linear layer; 0 turns SN off.
    """

    # registered buffers (not saved): the indices below L's diagonal
    _tril_rows: th.Tensor
    _tril_cols: th.Tensor

    def __init__(self, goal_dim: int, prior: Prior, config: PosteriorConfig, spectral_norm: float = 0.0):
        check_spectral_norm(spectral_norm)
        config.validate(prior, goal_dim)
        if config.custom:
            raise ValueError("posterior.family: your own q is built by make_posterior, not by FamilyPosterior")
        super().__init__(goal_dim, prior, spectral_norm)
        self.config = config
        self.use_tanh = (not prior.discrete and prior.bounded) if config.tanh is None else bool(config.tanh)

        family, mapping, G = config.family, config.mapping, prior.dim
        K = config.n_components
        # Number of mean (or logit) outputs, produced by the mapping.
        n_mean = K * G if family == "gmm" else G
        # Heads that read the MLP torso: everything but a non-mlp mean mapping.
        torso_heads: Dict[str, int] = {}
        if mapping == "mlp":
            torso_heads["mean"] = n_mean
        if family == "gaussian" and config.std in ("learned", "full"):
            torso_heads["log_std"] = G
        if family == "gaussian" and config.std == "full" and G > 1:
            torso_heads["off_diag"] = G * (G - 1) // 2
        if family == "gmm":
            torso_heads["log_std"] = K * G
            torso_heads["mix_logits"] = K

        self.torso: Optional[nn.Sequential] = None
        self.head: Optional[nn.Module] = None
        self.linear_mean: Optional[nn.Module] = None
        #: (name, size) of each head, in the order of the head layer's outputs
        self.head_sizes: Tuple[Tuple[str, int], ...] = tuple(torso_heads.items())
        if torso_heads:
            layers, width = [], self.goal_dim
            for hidden in config.hidden_sizes:
                # in place: a linear layer's backward does not read its output (one activation buffer fewer)
                layers += [self._linear(width, hidden), nn.ReLU(inplace=True)]
                width = hidden
            self.torso = nn.Sequential(*layers)
            # All heads in one linear layer: one matmul (and one spectral norm) instead of one per head.
            self.head = self._linear(width, sum(torso_heads.values()))
        if mapping == "linear":
            self.linear_mean = self._linear(self.goal_dim, n_mean)
        #: the spectrally normalised layers (what ``training_params`` switches to training mode)
        self._spectral_norm_layers: List[SpectralNormLinear] = [m for m in self.modules() if isinstance(m, SpectralNormLinear)]
        #: the forward kept inside :meth:`forward_kept` (``g`` and its ``params``), else None
        self._kept: Optional[Dict[str, Any]] = None
        if G > 1:
            self.register_buffer("_tril_rows", th.tril_indices(G, G, offset=-1)[0], persistent=False)
            self.register_buffer("_tril_cols", th.tril_indices(G, G, offset=-1)[1], persistent=False)

    def _linear(self, n_in: int, n_out: int) -> nn.Module:
        return SpectralNormLinear(n_in, n_out, self.spectral_norm) if self.spectral_norm > 0 else nn.Linear(n_in, n_out)

    def params(self, g: th.Tensor) -> Dict[str, th.Tensor]:
        """One forward pass (or the one kept inside :meth:`forward_kept`).

        :param g: shape ``(batch, goal_dim)``.

        :return: ``mean`` ``(batch, G)`` (GMM: ``(batch, K, G)``; categorical: logits
            ``(batch, K)``) and, where the family has them, ``log_std`` (same shape as
            ``mean``, clipped), ``off_diag`` ``(batch, G(G-1)/2)``, ``mix_logits`` ``(batch, K)``.
        """
        kept = self._kept
        if kept is None or (kept and kept["g"] is not g):
            return self._forward(g)
        if not kept:  # the context's first forward: with autograd, for a caller that trains q on it later
            with th.enable_grad():
                kept.update(g=g, params=self._forward(g))
        params = kept["params"]
        return params if th.is_grad_enabled() else {name: value.detach() for name, value in params.items()}

    @contextlib.contextmanager
    def forward_kept(self) -> Iterator[None]:
        """Inside, q's first forward (:meth:`params`) is taken with autograd and kept for later calls on that very
        tensor (detached when gradients are off): a SAC batch's reached goals are evaluated once for the rewards
        (the buffer) and for q's loss (its trainer). Close it before q's optimizer steps again."""
        self._kept = {}
        try:
            yield
        finally:
            self._kept = None

    def _forward(self, g: th.Tensor) -> Dict[str, th.Tensor]:
        cfg = self.config
        if cfg.input_scale != 1.0:
            g = g * cfg.input_scale
        out: Dict[str, th.Tensor] = {}
        if self.torso is not None and self.head is not None:
            outputs = self.head(self.torso(g)).split([size for _, size in self.head_sizes], dim=-1)
            out = {name: value for (name, _), value in zip(self.head_sizes, outputs)}
        if cfg.mapping == "identity":
            out["mean"] = g
        elif cfg.mapping == "linear" and self.linear_mean is not None:
            out["mean"] = self.linear_mean(g)
        if cfg.family == "gmm":
            shape = (g.shape[0], cfg.n_components, self.latent_dim)
            out["mean"] = out["mean"].reshape(shape)
            out["log_std"] = out["log_std"].reshape(shape)
        if "log_std" in out:
            out["log_std"] = out["log_std"].clamp(cfg.log_std_min, cfg.log_std_max)
        return out

    def distribution_from(self, params: Dict[str, th.Tensor]) -> Distribution:
        """The distribution over z (with the tanh bijection when on) for :meth:`params`' output."""
        cfg, mean = self.config, params["mean"]
        if cfg.family == "categorical":
            return OneHotCategorical(logits=mean, validate_args=False)
        if cfg.family == "gmm":
            components = Independent(Normal(mean, params["log_std"].exp(), validate_args=False), 1)
            base: Distribution = MixtureSameFamily(
                Categorical(logits=params["mix_logits"], validate_args=False), components, validate_args=False
            )
        elif cfg.std == "full":
            base = MultivariateNormal(mean, scale_tril=self._scale_tril(params), validate_args=False)
        else:
            std = params["log_std"].exp() if cfg.std == "learned" else th.full_like(mean, math.exp(cfg.fixed_log_std))
            base = Independent(Normal(mean, std, validate_args=False), 1)
        if self.use_tanh:
            return TransformedDistribution(base, [TanhTransform(cache_size=1)], validate_args=False)
        return base

    def _scale_tril(self, params: Dict[str, th.Tensor]) -> th.Tensor:
        """Cholesky factor ``L(g)``, shape ``(batch, G, G)``: exp(clipped log std) on the diagonal."""
        scale_tril = th.diag_embed(params["log_std"].exp())
        if self.latent_dim > 1:
            scale_tril = _fill_below_diagonal(scale_tril, self._tril_rows, self._tril_cols, params["off_diag"])
        return scale_tril

    def distribution(self, g: th.Tensor) -> Distribution:
        """q(. | g) for a batch ``g`` of shape ``(batch, goal_dim)``."""
        return self.distribution_from(self.params(g))

    def _inside_box(self, z: th.Tensor) -> th.Tensor:
        """Under tanh, z clipped to ``[-1 + TANH_EPS, 1 - TANH_EPS]``; otherwise z itself."""
        return z.clamp(-1.0 + TANH_EPS, 1.0 - TANH_EPS) if self.use_tanh else z

    def training_params(self, g: th.Tensor) -> Dict[str, th.Tensor]:
        """:meth:`params` for q's own update: with spectral norm's power iteration advancing (q is in
        eval mode otherwise: it runs only when q learns). The spectrally normalised layers are the
        only parts of q whose forward depends on the mode, so only they are switched: ``train()`` and
        ``eval()`` walk all of q's modules, work on the hot path for nothing."""
        for layer in self._spectral_norm_layers:
            layer.training = True
        try:
            return self.params(g)
        finally:
            for layer in self._spectral_norm_layers:
                layer.training = False

    def advance_spectral_norm(self) -> None:
        """One power iteration of every spectrally normalised layer, u and v updated in place (what
        :meth:`training_params` runs first): q's trainer runs it before a batch that q's loss and the rewards share."""
        for layer in self._spectral_norm_layers:
            layer._power_iteration(1)

    @contextlib.contextmanager
    def weights_reused(self) -> Iterator[None]:
        """Inside this context every spectrally normalised weight is computed once, at its first use
        (with its power iteration in training mode), and reused by later forwards. Close it before
        q's optimizer steps, or the weights go stale."""
        for layer in self._spectral_norm_layers:
            layer.reuse_weight(True)
        try:
            yield
        finally:
            for layer in self._spectral_norm_layers:
                layer.reuse_weight(False)

    def log_prob_from(self, params: Dict[str, th.Tensor], z: th.Tensor) -> th.Tensor:
        """``log q(z | g)`` in nats, shape ``(batch,)``, from :meth:`params`' output.

        Under tanh a z on the box's edge is scored at the clipped point (see ``TANH_EPS``).
        """
        if self.config.family == "gaussian" and self.config.std != "full":
            return self._diagonal_log_prob(params, self._inside_box(z))
        return self.distribution_from(params).log_prob(self._inside_box(z))

    def _diagonal_log_prob(self, params: Dict[str, th.Tensor], z: th.Tensor) -> th.Tensor:
        """:meth:`distribution_from`'s ``log_prob`` for the diagonal Gaussian (fixed or learned std, with or
        without tanh) written out with torch.distributions' formulas (``Normal.log_prob``,
        ``TanhTransform.log_abs_det_jacobian``): the same numbers without building four distribution objects
        per call on SAC's hot path (tests/test_posterior.py checks values and gradients against them).

        :param z: latents inside the support, ``(batch, G)``.
        :return: ``(batch,)``, nats.
        """
        cfg, mean = self.config, params["mean"]
        u = th.atanh(z) if self.use_tanh else z
        if cfg.std == "learned":
            scale = params["log_std"].exp()
            log_density = -((u - mean) ** 2) / (2 * scale**2) - scale.log()
        else:
            scale_ = math.exp(cfg.fixed_log_std)
            log_density = -((u - mean) ** 2) / (2 * scale_**2) - math.log(scale_)
        log_prob = (log_density - _LOG_SQRT_2PI).sum(-1)
        if self.use_tanh:
            log_prob = log_prob - (2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))).sum(-1)
        return log_prob

    def sample_from(self, params: Dict[str, th.Tensor]) -> th.Tensor:
        """One z per row of :meth:`params`' output, ``(batch, G)``, in the prior's support.

        Under tanh the sample is clipped to ``1 - TANH_EPS`` in absolute value (a wide q
        draws ``|u| > 7.25``, whose tanh rounds to 1), so the z a relabelled transition carries
        is the z its reward scores.
        """
        with th.no_grad():
            if self.config.family == "gaussian" and self.config.std == "learned":
                # distribution_from(params).sample() written out: the same torch.normal draw, then tanh
                u = th.normal(params["mean"], params["log_std"].exp())
                return self._inside_box(th.tanh(u) if self.use_tanh else u)
            return self._inside_box(self.distribution_from(params).sample())

    def mode_from(self, params: Dict[str, th.Tensor]) -> th.Tensor:
        """The deterministic latent of each row, ``(batch, G)``, from :meth:`params`' output.

        Decision: categorical: the most likely class; Gaussian without tanh: the mean (the
        mode); GMM: the mean of the component with the largest weight; under tanh:
        ``tanh`` of that point of u. Under tanh this is NOT the most likely z once the
        std of u exceeds about 0.71 (the density of z then peaks elsewhere, up to the box's
        edge); it is the usual deterministic choice and exact for identity GCRL.
        """
        cfg, mean = self.config, params["mean"]
        if cfg.family == "categorical":
            return nn.functional.one_hot(mean.argmax(dim=-1), self.latent_dim).to(mean.dtype)
        if cfg.family == "gmm":
            best = params["mix_logits"].argmax(dim=-1)
            mean = mean[th.arange(mean.shape[0], device=mean.device), best]
        return self._inside_box(th.tanh(mean)) if self.use_tanh else mean

    def log_prob(self, z: th.Tensor, g: th.Tensor) -> th.Tensor:
        """:param z: ``(batch, G)`` (one-hot for categorical).
        :param g: ``(batch, goal_dim)``.

        :return: ``log q(z | g)`` in nats, shape ``(batch,)``, tanh Jacobian included.
        """
        return self.log_prob_from(self.params(g), z)

    def sample(self, g: th.Tensor) -> th.Tensor:
        """One z per row of g, shape ``(batch, G)``, in the prior's support (no gradient)."""
        return self.sample_from(self.params(g))

    def mode(self, g: th.Tensor) -> th.Tensor:
        """The deterministic latent for each row of g, shape ``(batch, G)`` (see :meth:`mode_from`)."""
        return self.mode_from(self.params(g))

    @property
    def has_stddev(self) -> bool:
        """Whether :meth:`stddev` is defined: the Gaussian family (a GMM or a categorical q has no one std)."""
        return self.config.family == "gaussian"

    def stddev(self, g: th.Tensor) -> th.Tensor:
        """Per-dimension std of q over u (before tanh), shape ``(batch, G)``; Gaussian families only."""
        cfg = self.config
        if not self.has_stddev:
            raise ValueError(f"stddev: defined for the gaussian family, not {cfg.family!r}")
        params = self.params(g)
        if cfg.std == "fixed":
            return th.full_like(params["mean"], math.exp(cfg.fixed_log_std))
        if cfg.std == "learned":
            return params["log_std"].exp()
        return self._scale_tril(params).pow(2).sum(-1).sqrt()


def make_posterior(goal_dim: int, prior: Prior, config: PosteriorConfig, spectral_norm: float = 0.0) -> Posterior:
    """q for a goal-feature size, a prior and a config: the built-in :class:`FamilyPosterior`, or your own
    class (``config.family``) built as ``cls(goal_dim, prior, spectral_norm, **config.kwargs)``."""
    if not config.custom:
        return FamilyPosterior(goal_dim, prior, config, spectral_norm)
    check_spectral_norm(spectral_norm)
    q = config.custom_class()(goal_dim, prior, spectral_norm, **config.kwargs)
    if not isinstance(q, Posterior):
        raise ValueError(f"posterior.family: {config.family!r} built {type(q).__name__}, not a Posterior")
    return q


def _fill_below_diagonal(matrix: th.Tensor, rows: th.Tensor, cols: th.Tensor, values: th.Tensor) -> th.Tensor:
    """Return ``matrix`` with ``values`` ``(batch, n)`` written below the diagonal (differentiable)."""
    lower = th.zeros_like(matrix)
    lower[:, rows, cols] = values
    return matrix + lower


def intrinsic_reward(
    posterior: Posterior,
    prior: Prior,
    z: th.Tensor,
    g_next: Optional[th.Tensor] = None,
    log_q: Optional[th.Tensor] = None,
) -> th.Tensor:
    """The VGCRL reward ``log q(z | g') - log p(z)`` in nats, shape ``(batch,)`` (no gradient).

    :param z: latents, ``(batch, G)``.
    :param g_next: goal features of the reached state, ``(batch, goal_dim)``.
    :param log_q: ``log q(z | g')`` ``(batch,)`` when the caller has already evaluated it
        instead of ``g_next`` (then no forward pass runs).
    """
    with th.no_grad():
        if log_q is None:
            assert g_next is not None, "give g_next or log_q"
            log_q = posterior.log_prob(z, g_next)
        return log_q.detach() - prior.log_prob(z)
