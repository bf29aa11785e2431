"""Priors p(z) over the latent goal: uniform on the box ``[-1, 1]^G``, categorical over K skills, the
standard normal on R^G (LSD's prior), or uniform on the unit sphere (METRA's continuous skills).

A prior is a small, picklable object: it is saved inside the model's zip and
rebuilt without an env. ``sample`` and ``log_prob`` work on torch tensors;
``sample_numpy`` serves the env wrapper, which draws with its own seeded RNG.
"""

import math
from typing import List, Tuple, Union

import numpy as np
import torch as th
from torch.distributions import Independent, Normal, OneHotCategorical, Uniform

PRIOR_NAMES = ("uniform", "categorical", "normal", "sphere")


class Prior:
    """Base class. ``dim`` is the size of a latent vector z (G, or K for one-hot)."""

    name: str = ""
    discrete: bool = False
    #: the support is bounded (the box: q squashes with tanh by default)
    bounded: bool = True
    #: the bounds of every coordinate of z (the wrapper's ``desired_goal`` space)
    latent_bounds: Tuple[float, float] = (-1.0, 1.0)
    #: z lies on a surface (the sphere): ``log p(z)`` is a surface density, which q's densities over R^G cannot
    #: be set against (q refuses such a prior)
    on_surface: bool = False
    #: the radius of :func:`sweep_latents`' circle of continuous latents
    sweep_radius: float = 1.0

    def __init__(self, dim: int):
        self.dim = int(dim)

    def distribution(self, device: Union[th.device, str] = "cpu") -> th.distributions.Distribution:
        raise NotImplementedError

    def sample(self, n: int, device: Union[th.device, str] = "cpu") -> th.Tensor:
        """:return: ``n`` latents, shape ``(n, dim)``, float32."""
        return self.distribution(device).sample((n,)).float()

    def log_prob(self, z: th.Tensor) -> th.Tensor:
        """:param z: shape ``(batch, dim)``.
        :return: ``log p(z)`` in nats, shape ``(batch,)``.

        The uniform priors give the constant ``log_prob_constant`` (the support is not checked:
        relabelled or clamped z sit on its edge); the normal prior overrides this.
        """
        return th.full(z.shape[:-1], self.log_prob_constant, dtype=z.dtype, device=z.device)

    @property
    def log_prob_constant(self) -> float:
        raise NotImplementedError

    def sample_numpy(self, rng: np.random.Generator) -> np.ndarray:
        """One latent, shape ``(dim,)``, float32, drawn with ``rng``."""
        raise NotImplementedError

    def contains(self, z: np.ndarray) -> bool:
        """Whether the latent ``z`` ``(dim,)`` is finite and lies in the prior's support (torch.distributions'
        check, whose ``real`` lets infinities pass)."""
        value = th.as_tensor(np.asarray(z, dtype=np.float32))
        support = self.distribution().support
        return (value.shape == (self.dim,) and bool(th.isfinite(value).all()) and support is not None
                and bool(support.check(value).all()))

    @property
    def support_text(self) -> str:
        """The support in words, for error messages."""
        raise NotImplementedError

    def from_unit_cube(self, points: np.ndarray) -> np.ndarray:
        """Points of ``[0, 1]^dim`` ``(n, dim)`` mapped onto the prior through its quantiles (evenly spread points
        stay evenly spread: :func:`spread_latents`), ``(n, dim)`` float32. Continuous priors only."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(dim={self.dim})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Prior) and type(self) is type(other) and self.dim == other.dim


class UniformBoxPrior(Prior):
    """Uniform on the box ``[-1, 1]^G``: ``log p(z) = -G log 2``."""

    name = "uniform"
    sweep_radius = 0.8

    def distribution(self, device: Union[th.device, str] = "cpu") -> th.distributions.Distribution:
        low = -th.ones(self.dim, device=device)
        return Independent(Uniform(low, -low), 1)

    @property
    def log_prob_constant(self) -> float:
        return -self.dim * math.log(2.0)

    def sample_numpy(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, size=self.dim).astype(np.float32)

    def from_unit_cube(self, points: np.ndarray) -> np.ndarray:
        return (2.0 * points - 1.0).astype(np.float32)

    @property
    def support_text(self) -> str:
        return f"the box [-1, 1]^{self.dim}"


class UniformCategoricalPrior(Prior):
    """Uniform over K classes, z one-hot of shape ``(K,)``: ``log p(z) = -log K``."""

    name = "categorical"
    discrete = True
    latent_bounds = (0.0, 1.0)

    def distribution(self, device: Union[th.device, str] = "cpu") -> th.distributions.Distribution:
        return OneHotCategorical(logits=th.zeros(self.dim, device=device))

    @property
    def log_prob_constant(self) -> float:
        return -math.log(self.dim)

    def sample_numpy(self, rng: np.random.Generator) -> np.ndarray:
        z = np.zeros(self.dim, dtype=np.float32)
        z[rng.integers(self.dim)] = 1.0
        return z

    @property
    def support_text(self) -> str:
        return f"one-hot vectors of {self.dim} classes"


class StandardNormalPrior(Prior):
    """The standard normal ``N(0, I)`` on R^G: ``log p(z) = -|z|^2 / 2 - G log sqrt(2 pi)``, exact per z.
    q's default is then the plain (untanhed) Gaussian, whose support is R^G too."""

    name = "normal"
    bounded = False
    latent_bounds = (-math.inf, math.inf)

    def distribution(self, device: Union[th.device, str] = "cpu") -> th.distributions.Distribution:
        zeros = th.zeros(self.dim, device=device)
        return Independent(Normal(zeros, th.ones_like(zeros)), 1)

    def log_prob(self, z: th.Tensor) -> th.Tensor:
        return -0.5 * (z**2).sum(-1) - self.dim * math.log(math.sqrt(2 * math.pi))

    @property
    def log_prob_constant(self) -> float:
        raise ValueError("the normal prior's log p(z) depends on z; call log_prob(z)")

    def sample_numpy(self, rng: np.random.Generator) -> np.ndarray:
        return rng.standard_normal(self.dim).astype(np.float32)

    def from_unit_cube(self, points: np.ndarray) -> np.ndarray:
        return _normal_quantiles(points).astype(np.float32)

    @property
    def support_text(self) -> str:
        return f"R^{self.dim} (any finite vector)"


def _normal_quantiles(points: np.ndarray) -> np.ndarray:
    """The standard normal's inverse CDF of ``points`` in ``[0, 1]``, clipped off 0 and 1 (no infinities)."""
    from scipy.stats import norm  # on use: scipy.stats takes about a second to import

    return norm.ppf(np.clip(points, 1e-6, 1 - 1e-6))


class UnitSpherePrior(Prior):
    """Uniform on the unit sphere S^(G-1) of R^G (METRA's continuous skills, its ``unit_length``), G >= 2:
    ``log p(z) = -log |S^(G-1)| = lgamma(G / 2) - log 2 - (G / 2) log pi`` (``-log 2 pi`` on the circle), a density
    on the sphere's surface. Drawn as a normalised standard normal."""

    name = "sphere"
    on_surface = True

    def distribution(self, device: Union[th.device, str] = "cpu") -> th.distributions.Distribution:
        raise NotImplementedError("the sphere prior has no torch distribution; use sample() and log_prob()")

    def sample(self, n: int, device: Union[th.device, str] = "cpu") -> th.Tensor:
        z = th.randn(n, self.dim, device=device)
        return z / z.norm(dim=-1, keepdim=True)

    @property
    def log_prob_constant(self) -> float:
        return math.lgamma(self.dim / 2) - math.log(2.0) - self.dim / 2 * math.log(math.pi)

    def sample_numpy(self, rng: np.random.Generator) -> np.ndarray:
        z = rng.standard_normal(self.dim)
        return (z / np.linalg.norm(z)).astype(np.float32)

    def from_unit_cube(self, points: np.ndarray) -> np.ndarray:
        directions = _normal_quantiles(points)  # a normalised standard normal is uniform on the sphere
        return (directions / np.linalg.norm(directions, axis=-1, keepdims=True)).astype(np.float32)

    def contains(self, z: np.ndarray) -> bool:
        value = np.asarray(z, dtype=np.float64)
        return value.shape == (self.dim,) and bool(np.isfinite(value).all()) and abs(np.linalg.norm(value) - 1) < 1e-4

    @property
    def support_text(self) -> str:
        return f"the unit sphere of R^{self.dim} (vectors of norm 1)"


def make_prior(name: str, dim: int) -> Prior:
    """Build a prior by name: ``"uniform"`` (box ``[-1,1]^dim``), ``"categorical"`` (K = dim),
    ``"normal"`` (standard normal on R^dim) or ``"sphere"`` (uniform on the unit sphere of R^dim).

    :raises ValueError: unknown name, ``dim < 1`` for the box, ``K < 2`` for the categorical, ``G < 2`` for the sphere.
    """
    if not isinstance(name, str) or name.lower() not in PRIOR_NAMES:
        raise ValueError(f"prior: unknown prior {name!r}; allowed: {', '.join(PRIOR_NAMES)}")
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)):
        raise ValueError(f"latent_dim: must be an integer, got {dim!r}")
    name = name.lower()
    if name in ("uniform", "normal"):
        if dim < 1:
            raise ValueError(f"latent_dim: the {name} prior needs G >= 1, got {dim}")
        return UniformBoxPrior(int(dim)) if name == "uniform" else StandardNormalPrior(int(dim))
    if name == "sphere":
        if dim < 2:
            raise ValueError(f"latent_dim: the sphere prior needs G >= 2 (a circle or more), got {dim}")
        return UnitSpherePrior(int(dim))
    if dim < 2:
        raise ValueError(f"latent_dim: the categorical prior needs K >= 2 classes, got {dim}")
    return UniformCategoricalPrior(int(dim))


def sweep_latents(prior: Prior, n: int) -> List[np.ndarray]:
    """A grid of latents: every skill (categorical), or n latents spread over the box (radius 0.8) or, for
    the normal and sphere priors, over the unit circle (radius 1: one standard deviation, or the sphere itself)."""
    if prior.discrete:
        return list(np.eye(prior.dim, dtype=np.float32))
    if n < 1:
        raise ValueError(f"--sweep: need N >= 1, got {n}")
    latents = np.zeros((n, prior.dim), dtype=np.float32)
    radius = prior.sweep_radius
    if prior.dim == 1:
        latents[:, 0] = np.linspace(-radius, radius, n)
    else:
        angles = 2 * np.pi * np.arange(n) / n
        latents[:, 0], latents[:, 1] = radius * np.cos(angles), radius * np.sin(angles)
    return list(latents.round(6))  # no 1e-17 crumbs in labels


def spread_latents(prior: Prior, n: int, seed: int = 0) -> np.ndarray:
    """``n`` latents spread evenly over the prior (not drawn from it), ``(n, dim)`` float32: a scrambled
    Halton sequence (``scipy.stats.qmc``, seeded) mapped through the prior's quantiles: onto the box, or
    through the normal's inverse CDF (normalised for the sphere); for the categorical prior, the skills in turn. Coverage counts of
    METRA and LSD use latents spread so."""
    if n < 1:
        raise ValueError(f"n: need n >= 1 latents, got {n}")
    if prior.discrete:
        return np.eye(prior.dim, dtype=np.float32)[np.arange(n) % prior.dim]
    from scipy.stats import qmc  # on use: scipy.stats takes about a second to import

    return prior.from_unit_cube(qmc.Halton(d=prior.dim, scramble=True, seed=seed).random(n))
