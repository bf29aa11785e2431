"""METRA's objective (sb3_vgcrl.metra) and the sphere prior: the reward, the penalty and both losses equal
METRA's code (iod/metra.py) on a batch; lambda holds phi's steps to 1 on a real env's stored transitions."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_vgcrl.envs  # noqa: F401  (registers WindyPointMass2D-v0)
from sb3_vgcrl.metra import DistanceRepresentation, MetraConfig, constraint_penalty, distance_reward, dual_loss, representation_loss, step_size
from sb3_vgcrl.posterior import PosteriorConfig
from sb3_vgcrl.priors import UnitSpherePrior, make_prior, spread_latents, sweep_latents


def _batch(n=64, dim=3, seed=0):
    gen = th.Generator().manual_seed(seed)
    return th.randn(n, dim, generator=gen), th.randn(n, dim, generator=gen), th.randn(n, dim, generator=gen)


def test_the_reward_is_phis_step_along_z_and_metras_centred_skill_for_one_hot_z():
    phi_g, phi_next, z = _batch()
    expected = th.stack([th.dot(b - a, c) for a, b, c in zip(phi_g, phi_next, z)])
    th.testing.assert_close(distance_reward(phi_g, phi_next, z), expected)
    one_hot = th.eye(3)[th.tensor([0, 2, 1, 1])]
    masks = (one_hot - one_hot.mean(dim=1, keepdim=True)) * 3 / (3 - 1)  # METRA's _update_rewards, discrete
    th.testing.assert_close(distance_reward(phi_g[:4], phi_next[:4], one_hot, discrete=True),
                            ((phi_next[:4] - phi_g[:4]) * masks).sum(dim=1))


def test_penalty_and_losses_equal_metras_code():
    phi_g, phi_next, z = _batch()
    config = MetraConfig(hidden_sizes=(8,), slack=1e-3, initial_lambda=30.0)
    log_lambda = th.tensor(math.log(30.0), requires_grad=True)
    # iod/metra.py, dual_dist='one': cst_penalty = 1 - mean((phi_y - phi_x)^2), clamped at the slack from above
    cst_penalty = th.clamp(th.ones(len(phi_g)) - th.square(phi_next - phi_g).mean(dim=1), max=1e-3)
    th.testing.assert_close(constraint_penalty(phi_g, phi_next, "mean", 1e-3), cst_penalty)
    th.testing.assert_close(step_size(phi_g, phi_next, "norm"), th.square(phi_next - phi_g).sum(dim=1))
    loss, penalty = representation_loss(phi_g, phi_next, z, log_lambda, config)
    te_obj = ((phi_next - phi_g) * z).sum(dim=1) + log_lambda.detach().exp() * cst_penalty
    th.testing.assert_close(loss, -te_obj.mean())
    th.testing.assert_close(penalty, cst_penalty)
    lam_loss = dual_loss(log_lambda, penalty)
    th.testing.assert_close(lam_loss, log_lambda.detach() * cst_penalty.mean())
    lam_loss.backward()
    th.testing.assert_close(log_lambda.grad, cst_penalty.mean()), "lambda's gradient is the mean penalty"


def test_bad_settings_name_the_field():
    for kwargs, message in [(dict(constraint="l2"), "metra.constraint"), (dict(slack=-1.0), "metra.slack"),
                            (dict(initial_lambda=0.0), "metra.initial_lambda"), (dict(hidden_sizes=()), "hidden_sizes")]:
        with pytest.raises(ValueError, match=message):
            MetraConfig(**kwargs)


def test_the_sphere_prior_draws_unit_vectors_with_the_surface_density():
    prior = make_prior("sphere", 3)
    assert isinstance(prior, UnitSpherePrior) and prior == UnitSpherePrior(3)
    z = prior.sample(500)
    th.testing.assert_close(z.norm(dim=-1), th.ones(500))
    assert abs(float(z.mean(0).norm())) < 0.15, "no preferred direction"
    assert prior.log_prob(z)[0].item() == pytest.approx(-math.log(4 * math.pi))
    assert make_prior("sphere", 2).log_prob_constant == pytest.approx(-math.log(2 * math.pi))
    drawn = prior.sample_numpy(np.random.default_rng(0))
    assert drawn.dtype == np.float32 and prior.contains(drawn) and not prior.contains(2 * drawn)
    assert all(prior.contains(v) for v in spread_latents(prior, 8)) and all(prior.contains(v) for v in sweep_latents(prior, 6))
    with pytest.raises(ValueError, match="the sphere prior needs G >= 2"):
        make_prior("sphere", 1)
    with pytest.raises(ValueError, match="'sphere' .* is the distance objective's"):
        PosteriorConfig().validate(prior, 3)


def test_lambda_holds_phis_steps_to_one_on_a_real_envs_transitions():
    th.manual_seed(0)
    env = gym.make("WindyPointMass2D-v0")
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    goals, next_goals = [], []
    for _ in range(2000):
        next_obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        goals.append(obs)
        next_goals.append(next_obs)
        obs = env.reset()[0] if terminated or truncated else next_obs
    g, g_next = th.as_tensor(np.array(goals), dtype=th.float32), th.as_tensor(np.array(next_goals), dtype=th.float32)
    # each transition's skill is the direction it went (a skill that travels): phi gains by stepping along it,
    # as far as the constraint lets it
    moved = g_next[:, :2] - g[:, :2]
    z = moved / moved.norm(dim=-1, keepdim=True).clamp_min(1e-6)

    def trained(initial_lambda, dual=True):
        th.manual_seed(1)
        phi = DistanceRepresentation(g.shape[1], 2, MetraConfig(hidden_sizes=(64, 64), initial_lambda=initial_lambda))
        optimizer = th.optim.Adam(phi.parameters(), lr=3e-3)
        for _ in range(2000):
            rows = th.randint(0, len(g), (256,))
            losses = phi.losses(g[rows], g_next[rows], z[rows])
            optimizer.zero_grad()
            (losses["phi_loss"] + (losses["dual_loss"] if dual else 0.0)).backward()
            optimizer.step()
        with th.no_grad():
            return phi, step_size(phi(g), phi(g_next), "mean"), losses

    phi, steps, losses = trained(30.0)
    assert float(steps.mean()) <= 1.05, "the constraint holds on the stored transitions, on average"
    assert float(steps.quantile(0.99)) >= 0.8, "and binds: phi's longest steps reach about 1"
    assert float(phi.reward(g, g_next, z).mean()) > 0.5, "phi's steps follow z: the reward grew"
    _, free_steps, _ = trained(1e-6, dual=False)
    assert float(free_steps.mean()) > 2.0, "without lambda nothing holds phi's steps"
    assert set(losses) == {"phi_loss", "dual_loss", "penalty", "violation", "lambda"}
