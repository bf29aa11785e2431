"""Metrics with known answers on Windy PointMass (hand-written policies, hand-set posteriors)."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_vgcrl import LatentGoalWrapper
from sb3_vgcrl.metrics import Rollouts, coverage, evaluate_metrics, intrinsic_objective, rollout
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior

CALM = dict(n_dims=2, wind=[0.0, 0.0])


def windy(prior="uniform", latent_dim=2, episode_steps=60):
    return lambda: LatentGoalWrapper(gym.make("WindyPointMass2D-v0", max_episode_steps=episode_steps, **CALM),
                                     prior=prior, latent_dim=latent_dim, goal_indices=[0, 1])


class ReachTheGoal:
    """A PD controller that drives each position to its latent goal z (identity posterior)."""

    def predict(self, obs, deterministic=True):
        position, velocity = obs["observation"][:, :2], obs["observation"][:, 2:]
        return np.clip(3.0 * (obs["desired_goal"] - position) - 0.6 * velocity, -1, 1), None


class IgnoreTheGoal:
    def predict(self, obs, deterministic=True):
        return np.zeros((len(obs["observation"]), 2), dtype=np.float32), None


def gcrl_posterior(prior):
    return FamilyPosterior(2, prior, PosteriorConfig(std="fixed", mapping="identity", tanh=False))


def test_a_policy_that_reaches_its_goal_has_lgr_near_zero():
    prior = make_prior("uniform", 2)
    q = gcrl_posterior(prior)
    targets = np.random.default_rng(0).uniform(-0.9, 0.9, (12, 2)).astype(np.float32)
    observations = np.concatenate([targets, np.zeros_like(targets)], axis=1)
    result = evaluate_metrics(ReachTheGoal(), q, prior, windy(), n_episodes=4, target_goals=targets,
                              target_observations=observations, velocity_indices=[2, 3])
    assert result["LGR_z"] < 0.02
    assert result["LGR_v"] < 0.05
    ignoring = evaluate_metrics(IgnoreTheGoal(), q, prior, windy(), n_episodes=4, target_goals=targets)
    assert ignoring["LGR_z"] > 10 * result["LGR_z"]
    assert result["coverage"] is None


def test_f_of_a_policy_that_ignores_z_is_at_its_floor():
    """A q that says nothing beyond the prior (uniform logits): F = 0 exactly."""
    prior = make_prior("categorical", 4)
    q = FamilyPosterior(2, prior, PosteriorConfig(family="categorical", mapping="linear"))
    with th.no_grad():
        q.linear_mean.weight.zero_()
        q.linear_mean.bias.zero_()
    result = evaluate_metrics(IgnoreTheGoal(), q, prior, windy("categorical", 4), n_episodes=8)
    assert result["F"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("K", [2, 5])
def test_an_always_right_categorical_posterior_gives_log_k(K):
    """Goal features that reveal z (a scaled one-hot) under an identity categorical q: F = log K."""
    prior = make_prior("categorical", K)
    q = FamilyPosterior(K, prior, PosteriorConfig(family="categorical", mapping="identity"))
    latents = np.eye(K, dtype=np.float32)[np.arange(3 * K) % K]
    goals = [np.repeat(50.0 * z[None], 20, axis=0) for z in latents]
    rollouts = Rollouts(latents, goals, [np.zeros((20, 1))] * len(latents), [np.zeros((20, 0))] * len(latents))
    assert intrinsic_objective(rollouts, q, prior) == pytest.approx(math.log(K), abs=1e-6)


def test_rollouts_are_deterministic_and_keep_one_episode_per_latent():
    latents = np.random.default_rng(0).uniform(-1, 1, (5, 2)).astype(np.float32)
    a = rollout(ReachTheGoal(), windy(episode_steps=30), latents, seed=3, batch_envs=2)
    b = rollout(ReachTheGoal(), windy(episode_steps=30), latents, seed=3, batch_envs=2)
    assert len(a.goals) == 5 and all(len(g) == 30 for g in a.goals)
    for x, y in zip(a.observations, b.observations):
        np.testing.assert_array_equal(x, y)


def test_coverage_counts_unit_cells_of_the_torso():
    rollouts = Rollouts(np.zeros((2, 2)), [], [], [np.array([[0.2, 0.3], [0.7, 0.9], [1.5, 0.1]]),
                                                  np.array([[-0.5, 0.0]])])
    assert coverage(rollouts) == 3


def test_spread_latents_cover_each_prior_evenly_and_reproducibly():
    from sb3_vgcrl.priors import make_prior, spread_latents

    box = spread_latents(make_prior("uniform", 2), 48, seed=0)
    assert box.shape == (48, 2) and box.dtype == np.float32 and np.all(np.abs(box) <= 1)
    np.testing.assert_array_equal(box, spread_latents(make_prior("uniform", 2), 48, seed=0))
    counts = np.histogram2d(box[:, 0], box[:, 1], bins=4, range=[[-1, 1], [-1, 1]])[0]
    assert counts.min() >= 2 and counts.max() <= 5, "every quarter-of-a-side cell of the box holds 2 to 5 of 48"
    normal = spread_latents(make_prior("normal", 3), 64)
    assert abs(normal.mean()) < 0.1 and 0.8 < normal.std() < 1.2
    skills = spread_latents(make_prior("categorical", 4), 6)
    np.testing.assert_array_equal(skills.argmax(1), [0, 1, 2, 3, 0, 1])
