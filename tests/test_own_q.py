"""Your own q and the standard normal prior (issue 23, item 4): a user-defined Posterior trains, saves, loads
and evaluates end to end, through the API and through the command line's YAML."""

import json
import math

import numpy as np
import pytest
import torch as th
import yaml
from torch.distributions import Independent, Normal

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.experiments.sweep import check_trials, trials_of
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior
from tests.custom_q import LinearGaussianQ
from tests.helpers import ENV, TINY_SAC, pendulum, run


def standard_normal_log_prob(z):
    return Independent(Normal(th.zeros_like(z), th.ones_like(z)), 1).log_prob(z)


def test_the_normal_prior_is_exact_and_unbounded():
    prior = make_prior("normal", 3)
    z = th.randn(5, 3) * 3
    th.testing.assert_close(prior.log_prob(z), standard_normal_log_prob(z))
    assert prior.contains(np.array([40.0, -7.0, 0.0])) and not prior.contains(np.array([np.inf, 0.0, 0.0]))
    env = pendulum(prior="normal")
    assert env.observation_space["desired_goal"].is_bounded() is False
    q = FamilyPosterior(3, prior, PosteriorConfig())
    assert q.use_tanh is False, "under the normal prior q's default is the plain Gaussian"
    with pytest.raises(ValueError, match="posterior.tanh: tanh maps z into .* the 'normal' prior's support is R"):
        FamilyPosterior(3, prior, PosteriorConfig(tanh=True))


def test_your_own_q_with_the_normal_prior_trains_saves_loads(tmp_path):
    env = pendulum(prior="normal")
    model = VGCRLSAC("MultiInputPolicy", env, posterior=dict(family=LinearGaussianQ, init_log_std=-0.5), seed=0,
                     spectral_norm=2.0, **TINY_SAC)
    q = model.posterior
    assert isinstance(q, LinearGaussianQ) and q.log_std.detach().tolist() == [-0.5] * 3
    assert abs(th.linalg.matrix_norm(q.mean.weight, ord=2).item() - 2.0) < 1e-3, "spectral norm's c reaches it"
    before = [p.detach().clone() for p in q.parameters()]
    model.learn(300)
    assert all(not th.equal(a, b) for a, b in zip(before, q.parameters())), "q trained"

    batch = model.replay_buffer.sample(64)
    z, g_next = batch.observations["desired_goal"], batch.next_observations["achieved_goal"]
    expected = q._distribution(g_next).log_prob(z) - standard_normal_log_prob(z)
    th.testing.assert_close(batch.rewards.squeeze(1), expected.detach(), atol=1e-5, rtol=1e-5)

    model.save(tmp_path / "own.zip")
    loaded = VGCRLSAC.load(tmp_path / "own.zip", env=pendulum(prior="normal"))
    assert isinstance(loaded.posterior, LinearGaussianQ)
    g = th.randn(7, 3)
    th.testing.assert_close(loaded.posterior.log_prob(z[:7], g), q.log_prob(z[:7], g))
    assert loaded.prior.name == "normal"


@pytest.mark.slow
def test_your_own_q_from_yaml_trains_and_evaluates_through_the_cli(tmp_path):
    conf = tmp_path / "own.yml"
    entry = {"n_timesteps": 400, "policy": "MultiInputPolicy", "learning_starts": 150, "batch_size": 32,
             "policy_kwargs": "dict(net_arch=[32, 32])", "prior": "normal", "latent_dim": 2,
             "posterior": {"family": "tests.custom_q:LinearGaussianQ", "init_log_std": -1.0}}
    conf.write_text(yaml.safe_dump({ENV: entry}))
    run("sb3_vgcrl.train", "--env", ENV, "-conf", str(conf), "-f", str(tmp_path), "--eval-freq", "200",
        "--eval-episodes", "2", "--verbose", "0")
    folder = tmp_path / "vgcrl_sac" / f"{ENV}_1"
    assert np.isfinite(np.load(folder / "evaluations.npz")["F"]).all()
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(tmp_path), "--n-episodes", "2", "--json", str(out))
    assert math.isfinite(json.loads(out.read_text())["F"])

    bad = conf.with_name("bad.yml")
    bad.write_text(yaml.safe_dump({ENV: {**entry, "posterior": {"family": "tests.custom_q:NoSuchQ"}}}))
    result = run("sb3_vgcrl.train", "--env", ENV, "-conf", str(bad), "-f", str(tmp_path / "b"), check=False)
    assert result.returncode == 2 and "posterior.family: cannot load 'tests.custom_q:NoSuchQ'" in result.stderr
    assert not (tmp_path / "b").exists()


def test_a_family_that_is_not_a_posterior_is_refused():
    with pytest.raises(ValueError, match="posterior.family: .*dict.* is not a subclass of sb3_vgcrl.Posterior"):
        PosteriorConfig.from_any({"family": dict}).check_choices(make_prior("uniform", 2))
    config = PosteriorConfig.from_any({"family": "tests.custom_q:LinearGaussianQ", "init_log_std": 0.3})
    assert config.custom and config.kwargs == {"init_log_std": 0.3}


def test_a_grid_with_the_normal_prior_and_your_own_q_checks():
    grid = {"name": "g", "envs": [ENV], "latent_dims": [2], "seeds": [0], "n_timesteps": 1000,
            "variants": {"normal": {"prior": "normal"},
                         "own": {"prior": "normal", "posterior": {"family": "tests.custom_q:LinearGaussianQ"}}}}
    trials = trials_of(grid)
    assert [t["name"] for t in trials] == [f"{ENV}_G2_normal_s0", f"{ENV}_G2_own_s0"]
    check_trials(trials)
