"""Numbers a user reads are what they claim: q as trained, seeds, evaluation, first-contact paths."""

import math
import pathlib
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior

TINY = dict(learning_starts=100, batch_size=64, buffer_size=5_000, policy_kwargs=dict(net_arch=[32, 32]))
ROOT = pathlib.Path(__file__).resolve().parents[1]


def pendulum(episode_steps=20, **wrapper_kwargs):
    wrapper_kwargs.setdefault("prior", "uniform")
    wrapper_kwargs.setdefault("latent_dim", 3)
    return LatentGoalWrapper(gym.make("Pendulum-v1", max_episode_steps=episode_steps), **wrapper_kwargs)


FAMILIES = [
    ("uniform", 3, dict(family="gaussian", std="fixed", mapping="identity")),
    ("uniform", 3, dict(family="gaussian", std="learned", mapping="mlp")),
    ("uniform", 3, dict(family="gaussian", std="full", mapping="linear")),
    ("uniform", 2, dict(family="gmm", n_components=3)),
    ("categorical", 4, dict(family="categorical")),
]


@pytest.mark.parametrize("spectral_norm", [0.0, 2.0])
@pytest.mark.parametrize("prior, latent_dim, posterior", FAMILIES)
def test_q_after_training_equals_a_fresh_q_of_its_state_dict(tmp_path, prior, latent_dim, posterior, spectral_norm):
    """Every no-grad use of q (rewards, evaluation, metrics) sees the weights its updates made,
    with the optimizer VGCRLSAC builds (fused Adam on CPU), and so does a saved-then-loaded q."""
    env = pendulum(prior=prior, latent_dim=latent_dim)
    model = VGCRLSAC("MultiInputPolicy", env, posterior=posterior, spectral_norm=spectral_norm, seed=0, **TINY)
    if model.posterior_optimizer is not None:
        assert model.posterior_optimizer.defaults["fused"], "the test must cover the optimizer VGCRLSAC really uses"
    model.learn(260)
    q = model.posterior
    g = th.randn(128, 3) * 3
    z = model.prior.sample(128)
    fresh = FamilyPosterior(3, model.prior, PosteriorConfig.from_any(posterior), spectral_norm).eval()
    fresh.load_state_dict(q.state_dict())
    with th.no_grad():
        no_grad = q.log_prob(z, g)
        th.testing.assert_close(no_grad, fresh.log_prob(z, g), atol=1e-5, rtol=1e-5)
    th.testing.assert_close(q.log_prob(z, g).detach(), no_grad, atol=1e-5, rtol=1e-5)
    model.save(tmp_path / "model")
    loaded = VGCRLSAC.load(tmp_path / "model")
    with th.no_grad():
        th.testing.assert_close(loaded.posterior.log_prob(z, g), no_grad, atol=1e-5, rtol=1e-5)
    # The env's step rewards use the same q.
    reward = env.compute_reward(g[:5].numpy(), z[:5].numpy(), {})
    np.testing.assert_allclose(reward, (no_grad[:5] - model.prior.log_prob(z[:5])).numpy(), atol=1e-5, rtol=1e-5)


def test_seed_fixes_q_whatever_the_global_torch_state():
    models = []
    for global_seed in (1, 2):
        th.manual_seed(global_seed)
        models.append(VGCRLSAC("MultiInputPolicy", pendulum(), seed=7, **TINY))
    first, second = models
    for key, value in first.posterior.state_dict().items():
        assert th.equal(value, second.posterior.state_dict()[key]), key
    for key, value in first.policy.state_dict().items():
        assert th.equal(value, second.policy.state_dict()[key]), key
    th.manual_seed(3)
    other = VGCRLSAC("MultiInputPolicy", pendulum(), seed=8, **TINY)
    assert not all(th.equal(v, other.posterior.state_dict()[k]) for k, v in first.posterior.state_dict().items())


def test_sb3_eval_callback_and_evaluate_policy_get_intrinsic_returns(tmp_path):
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, **TINY)
    eval_env = pendulum()
    callback = EvalCallback(eval_env, eval_freq=150, n_eval_episodes=2, log_path=str(tmp_path), verbose=0)
    model.learn(300, callback=callback)
    assert eval_env.posterior is model.posterior
    results = np.load(tmp_path / "evaluations.npz")["results"]
    assert results.shape == (2, 2) and np.all(results != 0), "returns are intrinsic returns, never silent zeros"

    unattached = pendulum()
    with pytest.raises(RuntimeError, match=r"no q is attached to this env.*model.attach\(env\) before evaluate_policy"):
        evaluate_policy(model, unattached, n_eval_episodes=1)
    model.attach(unattached)
    returns, _ = evaluate_policy(model, unattached, n_eval_episodes=2, return_episode_rewards=True)
    assert all(r != 0 for r in returns)


@pytest.mark.parametrize("step_reward, raises_at", [("step", 1), ("episode", 20), ("off", None)])
def test_an_env_without_q_never_reports_a_silent_zero(step_reward, raises_at):
    env = pendulum(step_reward=step_reward)  # 20-step episodes
    env.reset(seed=0)
    for step in range(1, 21):
        if step == raises_at:
            with pytest.raises(RuntimeError, match=r"model.attach\(env\)"):
                env.step(env.action_space.sample())
            return
        assert env.step(env.action_space.sample())[1] == 0.0
    assert raises_at is None


def test_the_env_checkers_on_the_wrapper():
    """Gymnasium's check_env passes with the defaults; SB3's also asks every step's reward to equal
    compute_reward, which step_reward="step" gives (wrapper docstring)."""
    from gymnasium.utils.env_checker import check_env as gymnasium_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    model = VGCRLSAC("MultiInputPolicy", LatentGoalWrapper(gym.make("PointMaze_UMaze-v3")), seed=0, **TINY)
    for step_reward in ("step", "episode"):
        env = LatentGoalWrapper(gym.make("PointMaze_UMaze-v3"), step_reward=step_reward)  # SB3 checks GoalEnvs' rewards
        model.attach(env)
        gymnasium_check_env(env, skip_render_check=True)
        if step_reward == "step":
            sb3_check_env(env, warn=False)
        else:
            with pytest.raises(AssertionError, match="compute_reward"):
                sb3_check_env(env, warn=False)


@pytest.mark.parametrize("page, heading", [("README.md", "## Quick start: Python"), ("docs/quickstart.md", "## Python")])
@pytest.mark.slow
def test_the_first_python_example_runs(tmp_path, monkeypatch, page, heading):
    """The front page's and the quick start's first example, as written but for the budget of ``learn`` (100k there)."""
    text = (ROOT / page).read_text()
    code = re.search(re.escape(heading) + r"\n\n```python\n(.*?)```", text, re.S).group(1)
    budget = re.search(r"model\.learn\(([\d_]+)\)", code)
    assert budget is not None and int(budget.group(1)) > 1100
    short = code.replace(budget.group(0), "model.learn(1_100)")
    assert short.count("\n") == code.count("\n") and short != code
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(short, page, "exec"), namespace)
    model = namespace["model"]
    assert (tmp_path / "cheetah_vgcrl.zip").is_file()
    assert model.num_timesteps == 1100 and model.posterior_n_updates > 0
    assert namespace["action"].shape[-1] == 6


@pytest.mark.slow
def test_the_own_q_example_runs():
    """The docs site's example of your own q and the normal prior, but for the budget."""
    text = (ROOT / "docs" / "own_q.md").read_text()
    code = re.search(r"# Your own q, the normal prior\n\n```python\n(.*?)```", text, re.S).group(1)
    short = code.replace("model.learn(100_000)", "model.learn(1_100)")
    assert short != code
    namespace: dict = {}
    exec(compile(short, "docs/own_q.md", "exec"), namespace)
    model = namespace["model"]
    assert isinstance(model.posterior, namespace["MyQ"]) and model.prior.name == "normal"
    assert model.num_timesteps == 1100 and model.posterior_n_updates > 0


def test_training_waits_for_a_finished_episode():
    """learning_starts shorter than an episode: the first gradient step waits for the episode's end."""
    model = VGCRLSAC("MultiInputPolicy", pendulum(episode_steps=150), seed=0, **TINY)
    model.learn(140)
    assert model._n_updates == 0
    model.learn(60, reset_num_timesteps=False)
    assert model._n_updates == 51, "one gradient step per env step from the episode's end (step 150) on"


def test_continuing_without_the_replay_buffer_collects_first(tmp_path):
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, **TINY)
    model.learn(200)
    model.save(tmp_path / "model")
    loaded = VGCRLSAC.load(tmp_path / "model", env=pendulum())
    assert loaded.replay_buffer.size() == 0
    updates = loaded._n_updates
    loaded.learn(200, reset_num_timesteps=False)
    assert loaded.num_timesteps == 400
    # learning_starts (100) fresh transitions first, then one gradient step per env step.
    assert loaded._n_updates - updates == 100


@pytest.mark.parametrize("posterior_gradient_steps, posterior_batch_size", [(0, None), (2, 32)])
def test_a_loaded_model_trains_q_as_it_was_saved(tmp_path, posterior_gradient_steps, posterior_batch_size):
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, posterior_gradient_steps=posterior_gradient_steps,
                     posterior_batch_size=posterior_batch_size, **TINY)
    model.save(tmp_path / "model")
    loaded = VGCRLSAC.load(tmp_path / "model", env=pendulum())
    loaded.learn(200)
    assert loaded.posterior_n_updates == posterior_gradient_steps * loaded._n_updates and loaded._n_updates > 0


def test_compute_reward_broadcasts_a_single_goal_or_latent():
    env = pendulum()
    VGCRLSAC("MultiInputPolicy", env, seed=0, **TINY)
    g = np.array([0.5, -0.5, 1.0], np.float32)
    z = np.random.default_rng(0).uniform(-1, 1, (4, 3)).astype(np.float32)
    rewards = env.compute_reward(g, z, {})
    assert rewards.shape == (4,)
    np.testing.assert_allclose(rewards, env.compute_reward(np.repeat(g[None], 4, 0), z, {}))
    assert env.compute_reward(np.repeat(g[None], 4, 0), z[0], {}).shape == (4,)
    assert np.shape(env.compute_reward(g, z[0], {})) == ()
    with pytest.raises(ValueError, match="do not broadcast"):
        env.compute_reward(np.zeros((3, 3)), z, {})


def test_a_wide_q_samples_z_where_its_density_is_scored():
    """|u| > 7.25 would make tanh(u) round to 1; the sample is clipped and scored where it lies."""
    q = FamilyPosterior(2, make_prior("uniform", 2), PosteriorConfig(std="learned", log_std_max=math.log(50.0)))
    with th.no_grad():
        q.head.bias[2:] = 10.0  # log std clipped at log 50
    params = q.params(th.zeros(4096, 2))
    z = q.sample_from(params)
    assert (z.abs() <= 1 - 1e-6).all() and (z.abs() > 0.999).any()
    unclipped = q.distribution_from(params).log_prob(z)
    th.testing.assert_close(q.log_prob_from(params, z), unclipped)
    assert th.isfinite(unclipped).all()
    mode = q.mode_from({k: v * 100 for k, v in params.items()})
    assert (mode.abs() <= 1 - 1e-6).all()


def test_mode_under_tanh_is_not_the_most_likely_z_for_a_wide_q():
    """What mode()'s docstring says: tanh of u's mode, which stops being z's mode once sigma_u > 0.71."""
    prior = make_prior("uniform", 1)
    q = FamilyPosterior(1, prior, PosteriorConfig(std="fixed", fixed_log_std=math.log(1.0), mapping="identity"))
    g = th.zeros(1, 1)
    grid = th.linspace(-0.999, 0.999, 2001)[:, None]
    density = q.log_prob(grid, g.expand(len(grid), 1))
    assert density.max() > q.log_prob(q.mode(g), g) + 0.5
    narrow = FamilyPosterior(1, prior, PosteriorConfig(std="fixed", fixed_log_std=math.log(0.5), mapping="identity"))
    assert abs(grid[narrow.log_prob(grid, g.expand(len(grid), 1)).argmax()].item() - narrow.mode(g).item()) < 1e-2
    assert "NOT the most likely z" in FamilyPosterior.mode_from.__doc__


def test_warnings_stay_quiet_for_a_model_built_env():
    env = pendulum()
    model = VGCRLSAC("MultiInputPolicy", env, seed=0, **TINY)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(120)
