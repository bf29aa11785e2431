"""VGCRLSAC end to end on HalfCheetah-v4: training, callbacks, logs, save/load."""

import csv
import warnings

import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import configure

from sb3_vgcrl import VGCRLSAC, PosteriorHerReplayBuffer
from sb3_vgcrl.posterior import FamilyPosterior
from tests.helpers import TINY_SAC, cheetah

# A few thousand env steps with few gradient steps: behaviour, not learning.
FAST = dict(TINY_SAC, learning_starts=500, train_freq=10, gradient_steps=2)


class CountSteps(BaseCallback):
    def __init__(self):
        super().__init__()
        self.calls = 0

    def _on_step(self) -> bool:
        self.calls += 1
        return True


def make_model(n_envs=1, **kwargs):
    env = make_vec_env(cheetah, n_envs=n_envs, seed=0) if n_envs > 1 else cheetah()
    options = dict(FAST, posterior=dict(family="gaussian", std="full"), spectral_norm=2.0, seed=0)
    options.update(kwargs)
    return VGCRLSAC("MultiInputPolicy", env, **options)


@pytest.mark.parametrize("n_envs", [1, 2])
@pytest.mark.slow
def test_trains_with_user_callbacks_and_logs(tmp_path, n_envs):
    model = make_model(n_envs=n_envs, posterior_gradient_steps=2)
    assert isinstance(model, SAC)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    before = [p.detach().clone() for p in model.posterior.parameters()]
    counter = CountSteps()
    checkpoints = CheckpointCallback(save_freq=1000 // n_envs, save_path=str(tmp_path / "ckpt"), name_prefix="vgcrl")
    model.learn(2000, callback=[counter, checkpoints], log_interval=1)
    assert model.num_timesteps == 2000
    assert counter.calls == 2000 // n_envs
    assert model.posterior_n_updates == 2 * model._n_updates > 0
    after = list(model.posterior.parameters())
    assert any(not th.equal(a, b) for a, b in zip(before, after)), "q must be trained"
    assert not model.posterior.training, "q stays in eval mode outside its updates"
    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    for key in ("train/posterior_loss", "train/F_batch", "train/intrinsic_reward", "train/posterior_std", "rollout/ep_rew_mean"):
        values = [float(r[key]) for r in rows if r.get(key)]
        assert values and np.isfinite(values).all(), key
    # train/posterior_std: q's mean std over the goals of the newest transitions (no RNG draw)
    buffer = model.replay_buffer
    newest = buffer.next_observations["achieved_goal"][(buffer.pos - 1 - np.arange(256)) % buffer.buffer_size]
    np.testing.assert_array_equal(buffer.recent_goals(256).numpy(), newest.reshape(256 * n_envs, -1))
    model.posterior_trainer.record_logs()
    with th.no_grad():
        expected = model.posterior.stddev(buffer.recent_goals(256)).mean().item()
    assert model.logger.name_to_value["train/posterior_std"] == pytest.approx(expected, rel=1e-6)
    saved = sorted(p.name for p in (tmp_path / "ckpt").iterdir())
    assert saved == ["vgcrl_1000_steps.zip", "vgcrl_2000_steps.zip"]
    VGCRLSAC.load(tmp_path / "ckpt" / "vgcrl_2000_steps.zip")


def test_a_function_callback_is_called():
    model = make_model()
    calls = []
    model.learn(600, callback=lambda local_vars, global_vars: calls.append(1) or True)
    assert len(calls) == 600 and model.posterior_n_updates > 0


def test_save_load_without_env_gives_identical_outputs(tmp_path):
    model = make_model()
    model.learn(1000)
    model.save(tmp_path / "model")
    loaded = VGCRLSAC.load(tmp_path / "model")
    assert loaded.env is None
    assert isinstance(loaded.posterior, FamilyPosterior)
    assert loaded.prior == model.prior and loaded.posterior_config == model.posterior_config

    env = cheetah()
    observations = []
    obs, _ = env.reset(seed=3)
    for _ in range(20):
        observations.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    batch = {key: np.stack([o[key] for o in observations]) for key in obs}
    np.testing.assert_array_equal(model.predict(batch, deterministic=True)[0], loaded.predict(batch, deterministic=True)[0])

    g = th.as_tensor(batch["achieved_goal"])
    z = th.rand(20, 2) * 2 - 1
    th.testing.assert_close(loaded.posterior.log_prob(z, g), model.posterior.log_prob(z, g), rtol=0, atol=0)
    th.testing.assert_close(loaded.posterior.mode(g), model.posterior.mode(g), rtol=0, atol=0)
    for key, value in model.posterior_optimizer.state_dict()["state"].items():
        th.testing.assert_close(loaded.posterior_optimizer.state_dict()["state"][key]["exp_avg"], value["exp_avg"])


def test_load_with_env_and_replay_buffer_continues_training(tmp_path):
    model = make_model()
    model.learn(1000)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    saved = {k: v.clone() for k, v in model.posterior.state_dict().items()}

    env = cheetah()
    loaded = VGCRLSAC.load(tmp_path / "model", env=env)
    for key, value in loaded.posterior.state_dict().items():
        assert th.equal(value, saved[key]), key
    loaded.load_replay_buffer(tmp_path / "buffer")
    buffer = loaded.replay_buffer
    assert isinstance(buffer, PosteriorHerReplayBuffer)
    assert buffer.posterior is loaded.posterior and buffer.pos == 1000
    assert env.posterior is loaded.posterior, "the env's step reward uses the loaded q"
    updates = loaded.posterior_n_updates
    loaded.learn(500, reset_num_timesteps=False)
    assert loaded.num_timesteps == 1500
    assert loaded.posterior_n_updates > updates
    assert any(not th.equal(v, saved[k]) for k, v in loaded.posterior.state_dict().items())


@pytest.mark.parametrize(
    "posterior, prior, latent_dim, kwargs",
    [
        (dict(family="gaussian", std="fixed", mapping="identity", tanh=False), "uniform", 17, {}),
        (dict(family="gmm", n_components=3), "uniform", 2, dict(spectral_norm=0.95)),
        # q on batches of its own (not SAC's), here with P-HER off
        (dict(family="categorical"), "categorical", 4, dict(replay_buffer_kwargs=dict(relabel=False), posterior_batch_size=32)),
    ],
)
def test_families_train(posterior, prior, latent_dim, kwargs):
    env = cheetah(prior=prior, latent_dim=latent_dim)
    model = VGCRLSAC("MultiInputPolicy", env, posterior=posterior, **dict(FAST, **kwargs))
    model.learn(700)
    assert model.posterior_n_updates == model._n_updates > 0
    assert np.isfinite(model.posterior_trainer.last_reward_mean.item())


def test_trains_under_vecnormalize_with_raw_goal_features_for_q():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env = VecNormalize(DummyVecEnv([cheetah]), norm_obs=True, norm_reward=False, norm_obs_keys=["observation"])
    model = VGCRLSAC("MultiInputPolicy", env, **FAST)
    model.learn(700)
    buffer = model.replay_buffer
    batch = buffer.sample(32, env=env)
    # The policy sees normalised observations; q's rewards use the raw goal features.
    raw = th.as_tensor(buffer.observations["observation"][: buffer.pos, 0])
    assert not th.isin(batch.observations["observation"], raw).all()
    z = batch.observations["desired_goal"]
    expected = model.posterior.log_prob(z, batch.next_observations["achieved_goal"]) - model.prior.log_prob(z)
    th.testing.assert_close(batch.rewards.squeeze(1), expected.detach())


def test_reward_normalisation_needs_per_step_rewards():
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    env = VecNormalize(DummyVecEnv([cheetah]), norm_obs=False, norm_reward=True)
    with pytest.warns(UserWarning, match="step_reward='step'"):
        VGCRLSAC("MultiInputPolicy", env, **FAST)
    env = VecNormalize(DummyVecEnv([lambda: cheetah(step_reward="step")]), norm_obs=False, norm_reward=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        VGCRLSAC("MultiInputPolicy", env, **FAST)


def test_zero_posterior_steps_leave_q_as_it_is():
    model = make_model(posterior_gradient_steps=0)
    before = {k: v.clone() for k, v in model.posterior.state_dict().items()}
    model.learn(600)
    assert model._n_updates > 0 and model.posterior_n_updates == 0 and not model.shares_sac_batch
    for key, value in model.posterior.state_dict().items():
        assert th.equal(value, before[key]), key


@pytest.mark.parametrize("spectral_norm", [0.0, 2.0])
def test_one_gradient_step_evaluates_q_once_on_the_batch_and_once_on_the_hindsight_goals(spectral_norm):
    """The buffer scores the batch's reached goals and q's loss is taken on them: one forward serves both
    (the forward kept inside PosteriorTrainer.sac_batch), as the step before the buffer became data only did.
    The pin test (tests/test_gradient_step_pin.py) holds that the numbers are the same."""
    from tests.helpers import pendulum

    model = VGCRLSAC("MultiInputPolicy", pendulum(), spectral_norm=spectral_norm, seed=0, device="cpu", **TINY_SAC)
    model.learn(TINY_SAC["learning_starts"] + 20)
    rows, forward = [], model.posterior._forward
    model.posterior._forward = lambda g: (rows.append(len(g)), forward(g))[1]
    model.train(1, batch_size=64)
    assert rows == [64, int(0.8 * 64)], "reached goals once (rewards and q's loss), hindsight goals once"
    assert model.posterior._kept is None, "nothing kept after the step"
    model.posterior_batch_size = 32  # q samples pairs of its own: nothing to share
    rows.clear()
    model.train(1, batch_size=64)
    assert rows == [64, int(0.8 * 64), 32]
