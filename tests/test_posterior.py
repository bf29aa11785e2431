"""q(z | g): densities against independent formulas, supports, clips, GCRL equivalence, SN."""

import copy
import math

import pytest
import torch as th

from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.spectral_norm import SpectralNormLinear

G, DIM_G, BATCH = 3, 5, 64
LOG_2PI = math.log(2 * math.pi)


def make(family="gaussian", prior="uniform", latent_dim=G, goal_dim=DIM_G, spectral_norm=0.0, **config):
    return FamilyPosterior(goal_dim, make_prior(prior, latent_dim), PosteriorConfig(family=family, **config), spectral_norm)


def random_z(n=BATCH, dim=G):
    return th.rand(n, dim) * 1.98 - 0.99


def diag_normal_log_prob(u, mean, log_std):
    """Hand-written log N(u; mean, diag(exp(log_std))^2), summed over the last dim."""
    return (-0.5 * ((u - mean) / log_std.exp()) ** 2 - log_std - 0.5 * LOG_2PI).sum(-1)


def tanh_log_det(z):
    return th.log(1 - z**2).sum(-1)


@pytest.mark.parametrize("mapping", ["mlp", "linear"])
@pytest.mark.parametrize("std", ["fixed", "learned"])
def test_diagonal_gaussian_with_tanh(mapping, std):
    q = make(std=std, mapping=mapping, fixed_log_std=-0.5)
    g, z = th.randn(BATCH, DIM_G), random_z()
    params = q.params(g)
    log_std = params["log_std"] if std == "learned" else th.full((BATCH, G), -0.5)
    expected = diag_normal_log_prob(th.atanh(z), params["mean"], log_std) - tanh_log_det(z)
    th.testing.assert_close(q.log_prob(z, g), expected, atol=1e-5, rtol=1e-5)
    assert q.log_prob(z, g).shape == (BATCH,)


def test_identity_learned_std_is_adaptive_variance_gcrl():
    q = make(std="learned", mapping="identity", goal_dim=G, tanh=False)
    g, z = th.randn(BATCH, G), th.randn(BATCH, G)
    log_std = q.params(g)["log_std"]
    th.testing.assert_close(q.log_prob(z, g), diag_normal_log_prob(z, g, log_std), atol=1e-5, rtol=1e-5)


def test_full_covariance_against_hand_formula():
    q = make(std="full")
    g, z = th.randn(BATCH, DIM_G), random_z()
    params = q.params(g)
    u = th.atanh(z)
    scale_tril = q._scale_tril(params)
    assert th.equal(scale_tril, scale_tril.tril()), "L must be lower-triangular"
    diag = th.diagonal(scale_tril, dim1=-2, dim2=-1)
    assert (diag > 0).all()
    white = th.linalg.solve_triangular(scale_tril, (u - params["mean"]).unsqueeze(-1), upper=False).squeeze(-1)
    expected = -0.5 * (white**2).sum(-1) - diag.log().sum(-1) - 0.5 * G * LOG_2PI - tanh_log_det(z)
    th.testing.assert_close(q.log_prob(z, g), expected, atol=1e-5, rtol=1e-5)
    # The same density, from torch.distributions directly.
    reference = th.distributions.MultivariateNormal(params["mean"], covariance_matrix=scale_tril @ scale_tril.mT)
    th.testing.assert_close(q.log_prob(z, g), reference.log_prob(u) - tanh_log_det(z), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("mapping", ["mlp", "linear"])
def test_gmm_against_hand_formula(mapping):
    q = make(family="gmm", mapping=mapping)
    assert q.config.n_components == 8
    g, z = th.randn(BATCH, DIM_G), random_z()
    params = q.params(g)
    assert params["mean"].shape == (BATCH, 8, G)
    u = th.atanh(z).unsqueeze(1)
    log_weights = th.log_softmax(params["mix_logits"], dim=-1)
    per_component = diag_normal_log_prob(u, params["mean"], params["log_std"])
    expected = th.logsumexp(log_weights + per_component, dim=-1) - tanh_log_det(z)
    th.testing.assert_close(q.log_prob(z, g), expected, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("mapping", ["mlp", "linear"])
def test_categorical_against_log_softmax(mapping):
    K = 6
    q = make(family="categorical", prior="categorical", latent_dim=K, mapping=mapping)
    g = th.randn(BATCH, DIM_G)
    classes = th.randint(0, K, (BATCH,))
    z = th.nn.functional.one_hot(classes, K).float()
    expected = th.log_softmax(q.params(g)["mean"], -1).gather(1, classes[:, None]).squeeze(1)
    th.testing.assert_close(q.log_prob(z, g), expected, atol=1e-5, rtol=1e-5)
    for sample in (q.sample(g), q.mode(g)):
        assert sample.shape == (BATCH, K)
        assert th.equal(sample.sum(-1), th.ones(BATCH)) and set(sample.unique().tolist()) <= {0.0, 1.0}


def test_categorical_identity_mapping_uses_features_as_logits():
    q = make(family="categorical", prior="categorical", latent_dim=4, goal_dim=4, mapping="identity")
    g = th.randn(BATCH, 4)
    z = q.mode(g)
    assert th.equal(z.argmax(-1), g.argmax(-1))
    assert list(q.parameters()) == []


@pytest.mark.parametrize(
    "config",
    [dict(std="fixed"), dict(std="learned"), dict(std="full"), dict(family="gmm")],
)
def test_continuous_samples_and_modes_lie_in_the_box(config):
    q = make(**config)
    g = 10 * th.randn(1000, DIM_G)
    for z in (q.sample(g), q.mode(g)):
        assert z.shape == (1000, G)
        assert (z.abs() <= 1).all()
        assert th.isfinite(q.log_prob(z, g)).all(), "log q must stay finite on the edge of the box"


def head_bias(q, name):
    """The part of the head layer's bias that feeds head ``name``."""
    names = [n for n, _ in q.head_sizes]
    start = sum(size for _, size in q.head_sizes[: names.index(name)])
    return q.head.bias[start : start + dict(q.head_sizes)[name]]


@pytest.mark.parametrize("family", ["gaussian", "gmm"])
@pytest.mark.parametrize("bias, bound", [(100.0, math.log(10.0)), (-100.0, math.log(0.3))])
def test_log_std_clip(family, bias, bound):
    q = make(family=family, std="learned")
    with th.no_grad():
        head_bias(q, "log_std").fill_(bias)
    log_std = q.params(th.randn(BATCH, DIM_G))["log_std"]
    th.testing.assert_close(log_std, th.full_like(log_std, bound))


def test_full_covariance_diagonal_clip():
    q = make(std="full")
    with th.no_grad():
        head_bias(q, "log_std").fill_(100.0)
    std = th.diagonal(q._scale_tril(q.params(th.randn(BATCH, DIM_G))), dim1=-2, dim2=-1)
    th.testing.assert_close(std, th.full_like(std, 10.0))


def test_gcrl_equivalence():
    """Identity mapping, fixed std 1, no tanh: log q(z|g) = const - 0.5 ||z - g||^2 (appendix B)."""
    q = make(std="fixed", mapping="identity", goal_dim=G, tanh=False)
    g, z = th.randn(1000, G), th.randn(1000, G)
    shifted = q.log_prob(z, g) + 0.5 * ((z - g) ** 2).sum(-1)
    th.testing.assert_close(shifted, th.full_like(shifted, -0.5 * G * LOG_2PI), atol=1e-5, rtol=0)
    assert th.equal(q.mode(g), g)


@pytest.mark.parametrize("c", [0.5, 2.0, 7.0])
def test_spectral_norm_bounds_every_layer(c):
    q = make(std="full", spectral_norm=c)
    layers = [m for m in q.modules() if isinstance(m, SpectralNormLinear)]
    assert len(layers) == 2 + 1, "two hidden layers and the layer of the three heads"
    assert not any(type(m) is th.nn.Linear for m in q.modules())
    # Power iteration runs when q trains; a few steps converge the estimate.
    q.train()
    optimizer = th.optim.Adam(q.parameters(), lr=1e-2)
    for _ in range(30):
        loss = -q.log_prob(random_z(), th.randn(BATCH, DIM_G)).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    q.eval()
    for layer in layers:
        sigma = th.linalg.matrix_norm(layer.weight.detach(), ord=2).item()
        assert sigma <= c * 1.02, f"largest singular value {sigma} > c = {c}"
        assert sigma >= c * 0.9, "the scale c must be applied"


class TorchSpectralNormLinear(th.nn.Module):
    """The reference: torch's spectral_norm parametrization of nn.Linear, times c (the layer of earlier releases)."""

    def __init__(self, n_in, n_out, c):
        super().__init__()
        self.linear = th.nn.utils.parametrizations.spectral_norm(th.nn.Linear(n_in, n_out))
        self.c = c

    def forward(self, x):
        return th.nn.functional.linear(x, self.c * self.linear.weight, self.linear.bias)


def test_spectral_norm_equals_torchs_parametrization():
    """SpectralNormLinear against torch's spectral_norm: the same initial state from the same seed, then
    training steps (power iteration, backward, Adam) and eval forwards with equal values, gradients, u and v."""
    th.manual_seed(3)
    ours = th.nn.Sequential(SpectralNormLinear(5, 32, 2.0), th.nn.ReLU(), SpectralNormLinear(32, 4, 2.0))
    th.manual_seed(3)
    torchs = th.nn.Sequential(TorchSpectralNormLinear(5, 32, 2.0), th.nn.ReLU(), TorchSpectralNormLinear(32, 4, 2.0))
    th.testing.assert_close(list(ours.state_dict().values()), list(torchs.state_dict().values()))
    optimizers = [th.optim.Adam(net.parameters(), lr=1e-2) for net in (ours, torchs)]
    for step in range(5):
        x = th.randn(BATCH, 5)
        outputs = []
        for net, optimizer in zip((ours, torchs), optimizers):
            net.train()
            out = net(x)
            optimizer.zero_grad()
            (out ** 2).mean().backward()
            optimizer.step()
            net.eval()
            outputs.append((out, net(x), [p.grad for p in net.parameters()]))
        th.testing.assert_close(outputs[0], outputs[1], rtol=1e-5, atol=1e-5)
        th.testing.assert_close(list(ours.state_dict().values()), list(torchs.state_dict().values()), rtol=1e-5, atol=1e-5)


def test_a_state_dict_of_torchs_spectral_norm_loads():
    """Models saved before SpectralNormLinear held torch's parametrization keys; they load, to the same outputs."""
    torchs = TorchSpectralNormLinear(5, 7, 2.0)
    ours = SpectralNormLinear(5, 7, 2.0)
    assert set(torchs.state_dict()) != set(ours.state_dict())
    ours.load_state_dict(torchs.state_dict())
    x = th.randn(BATCH, 5)
    with th.no_grad():
        th.testing.assert_close(ours.eval()(x), torchs.eval()(x))
    assert [p.shape for p in ours.parameters()] == [p.shape for p in torchs.parameters()], "the order a saved Adam state follows"


def test_spectral_norm_off_uses_plain_linear_layers():
    q = make(spectral_norm=0.0)
    assert not any(isinstance(m, SpectralNormLinear) for m in q.modules())
    assert any(type(m) is th.nn.Linear for m in q.modules())


def test_stddev_reports_learned_std():
    q = make(std="learned")
    g = th.randn(BATCH, DIM_G)
    th.testing.assert_close(q.stddev(g), q.params(g)["log_std"].exp())
    fixed = make(std="fixed", fixed_log_std=math.log(0.5))
    th.testing.assert_close(fixed.stddev(g), th.full((BATCH, G), 0.5))
    assert q.has_stddev and fixed.has_stddev


def test_stddev_is_refused_where_q_has_no_one_std():
    gmm = make(family="gmm")
    assert not gmm.has_stddev
    with pytest.raises(ValueError, match="stddev: defined for the gaussian family, not 'gmm'"):
        gmm.stddev(th.randn(BATCH, DIM_G))


@pytest.mark.parametrize("fused", [False, True])  # VGCRLSAC builds the fused one on CPU and CUDA
def test_spectral_norm_weights_follow_updates_and_loads(fused):
    q = make(std="learned", spectral_norm=2.0)
    g, z = th.randn(BATCH, DIM_G), random_z()
    with th.no_grad():
        before = q.log_prob(z, g)
    optimizer = th.optim.Adam(q.parameters(), lr=1e-2, fused=fused)
    q.train()
    loss = -q.log_prob(z, g).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    q.eval()
    with th.no_grad():
        after = q.log_prob(z, g)
        assert not th.allclose(before, after), "an update must change the no-grad outputs"
        fresh = make(std="learned", spectral_norm=2.0).eval()
        fresh.log_prob(z, g)
        fresh.load_state_dict(q.state_dict())
        th.testing.assert_close(fresh.log_prob(z, g), after)
    th.testing.assert_close(q.log_prob(z, g).detach(), after, atol=1e-5, rtol=1e-5)


def test_training_params_runs_the_power_iteration_as_train_mode_does():
    q = make(std="learned", spectral_norm=2.0).eval()  # as VGCRLSAC keeps it
    twin = copy.deepcopy(q)
    g = th.randn(BATCH, DIM_G)
    u_before = {k: v.clone() for k, v in q.state_dict().items() if k.endswith("_u")}
    assert u_before, "spectral norm keeps its power-iteration vectors in the state dict"
    ours = q.training_params(g)
    twin.train()
    theirs = twin.params(g)
    twin.eval()
    for key in ours:
        th.testing.assert_close(ours[key], theirs[key])
    th.testing.assert_close(q.state_dict(), twin.state_dict())
    assert any(not th.equal(u_before[k], q.state_dict()[k]) for k in u_before), "the power iteration must advance"
    assert not any(m.training for m in q.modules()), "q is left in eval mode"
    after = {k: v.clone() for k, v in q.state_dict().items()}
    q.params(g)
    th.testing.assert_close(q.state_dict(), after)  # no iteration outside training_params


@pytest.mark.parametrize("std", ["fixed", "learned"])
@pytest.mark.parametrize("tanh", [None, False])
def test_written_out_diagonal_density_equals_torch_distributions(std, tanh):
    """log_prob_from's diagonal-Gaussian formulas against torch.distributions' objects (distribution_from):
    the same values and the same gradients of q's parameters, z near the box's edge included."""
    q = make(std=std, tanh=tanh, fixed_log_std=math.log(0.4))
    g, z = th.randn(BATCH, DIM_G), random_z()
    z[0] = 1.0  # on the edge: clipped inside the box under tanh
    results = []
    for log_prob in (lambda p: q.log_prob_from(p, z), lambda p: q.distribution_from(p).log_prob(q._inside_box(z))):
        q.zero_grad(set_to_none=True)
        values = log_prob(q.params(g))
        values.mean().backward()
        results.append((values, [p.grad.clone() for p in q.parameters()]))
    (ours, our_grads), (torchs, torch_grads) = results
    assert ours.shape == (BATCH,) and th.isfinite(ours).all()
    th.testing.assert_close(ours, torchs, rtol=1e-5, atol=1e-5)
    for ours_grad, torch_grad in zip(our_grads, torch_grads):
        th.testing.assert_close(ours_grad, torch_grad, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("tanh", [None, False])
def test_written_out_sample_equals_torch_distributions(tanh):
    """sample_from's learned-std Gaussian draw equals distribution_from(params).sample() from the same seed."""
    q = make(std="learned", tanh=tanh)
    params = q.params(th.randn(BATCH, DIM_G))
    th.manual_seed(11)
    ours = q.sample_from(params)
    th.manual_seed(11)
    torchs = q._inside_box(q.distribution_from(params).sample())
    assert ours.shape == (BATCH, G) and not ours.requires_grad
    th.testing.assert_close(ours, torchs, rtol=0, atol=1e-7)


@pytest.mark.parametrize("family, mapping", [("gaussian", "mlp"), ("gaussian", "identity"), ("gmm", "linear")])
def test_input_scale_is_q_of_the_scaled_features(family, mapping):
    prior = make_prior("uniform", 2)
    th.manual_seed(0)
    scaled = FamilyPosterior(2, prior, PosteriorConfig(family=family, mapping=mapping, input_scale=5.0), spectral_norm=2.0)
    scaled.eval()  # as q runs outside its own update: spectral norm's power iteration stands still
    plain = copy.deepcopy(scaled)
    plain.config.input_scale = 1.0
    g, z = th.randn(16, 2) * 0.3, th.rand(16, 2) * 1.8 - 0.9
    for name, value in scaled.params(g).items():
        th.testing.assert_close(value, plain.params(5.0 * g)[name])
    th.testing.assert_close(scaled.log_prob(z, g), plain.log_prob(z, 5.0 * g))
    assert not th.allclose(scaled.log_prob(z, g), plain.log_prob(z, g))


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "5"])
def test_input_scale_must_be_positive(bad):
    with pytest.raises(ValueError, match=r"posterior.input_scale: must be a finite number > 0.0, got"):
        FamilyPosterior(2, make_prior("uniform", 2), PosteriorConfig(input_scale=bad))
