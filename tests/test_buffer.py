"""PosteriorHerReplayBuffer: recomputed rewards, relabelled share, hindsight latents."""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.her import HerReplayBuffer

from sb3_vgcrl import VGCRLSAC, PosteriorHerReplayBuffer
from tests.helpers import TINY_SAC, pendulum

GCRL = dict(family="gaussian", std="fixed", mapping="identity", tanh=False)


def filled_model(n_envs=1, steps=400, posterior=None, **buffer_kwargs):
    """A model whose buffer holds ``steps`` random-action transitions (no training yet)."""
    env = make_vec_env(pendulum, n_envs=n_envs, seed=0) if n_envs > 1 else pendulum()
    kwargs = dict(TINY_SAC, learning_starts=10**6)
    model = VGCRLSAC("MultiInputPolicy", env, posterior=posterior, replay_buffer_kwargs=buffer_kwargs, seed=0, **kwargs)
    model.learn(steps)
    assert isinstance(model.replay_buffer, PosteriorHerReplayBuffer)
    assert isinstance(model.replay_buffer, HerReplayBuffer)
    return model


def locate(buffer, observations):
    """(buffer index, env index) of each sampled row, found by its exact observation."""
    stored = buffer.observations["observation"]
    rows = []
    for row in observations:
        idx, env = np.nonzero((stored == row).all(-1))
        assert len(idx) == 1
        rows.append((idx[0], env[0]))
    return rows


def expected_rewards(model, batch):
    z = batch.observations["desired_goal"]
    return model.posterior.log_prob(z, batch.next_observations["achieved_goal"]) - model.prior.log_prob(z)


@pytest.mark.parametrize("relabel", [True, False])
def test_rewards_are_recomputed_with_the_current_posterior(relabel):
    model = filled_model(relabel=relabel)
    buffer = model.replay_buffer
    np.random.seed(1)
    th.manual_seed(1)
    batch = buffer.sample(128)
    assert batch.rewards.shape == (128, 1)
    th.testing.assert_close(batch.rewards.squeeze(1), expected_rewards(model, batch).detach(), atol=1e-5, rtol=1e-5)

    with th.no_grad():
        for parameter in model.posterior.parameters():
            parameter.add_(0.1 * th.randn_like(parameter))
    np.random.seed(1)
    th.manual_seed(1)
    changed = buffer.sample(128)
    assert th.equal(changed.observations["observation"], batch.observations["observation"])
    th.testing.assert_close(changed.rewards.squeeze(1), expected_rewards(model, changed).detach(), atol=1e-5, rtol=1e-5)
    assert (changed.rewards - batch.rewards).abs().min() > 0


@pytest.mark.parametrize("n_sampled_goal, share", [(4, 0.8), (1, 0.5), (0, 0.0)])
@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_relabelled_share_and_hindsight_latents(n_sampled_goal, share, strategy):
    """With identity mapping, fixed std and the mode, z' = g_h: a relabelled z is the achieved
    goal of a state of the same episode (after the transition for 'future', the last for 'final')."""
    model = filled_model(n_envs=2, posterior=GCRL, n_sampled_goal=n_sampled_goal,
                         goal_selection_strategy=strategy, relabel_latent="mode")
    buffer = model.replay_buffer
    batch = buffer.sample(200)
    observations = batch.observations["observation"].numpy()
    latents = batch.observations["desired_goal"].numpy()
    np.testing.assert_array_equal(latents, batch.next_observations["desired_goal"].numpy())
    n_relabelled = 0
    for row, (idx, env) in enumerate(locate(buffer, observations)):
        if np.array_equal(latents[row], buffer.observations["desired_goal"][idx, env]):
            continue
        n_relabelled += 1
        start, length = buffer.ep_start[idx, env], buffer.ep_length[idx, env]
        assert length > 0, "only finished episodes are sampled"
        episode = (start + np.arange(length)) % buffer.buffer_size
        goals = buffer.next_observations["achieved_goal"][episode, env]
        matches = np.flatnonzero((goals == latents[row]).all(-1))
        assert len(matches) >= 1, "a relabelled z must come from a state of the same episode"
        position = (idx - start) % buffer.buffer_size
        if strategy == "future":
            assert matches.max() >= position
        if strategy == "final":
            assert matches.max() == length - 1
    assert n_relabelled == int(share * 200)


def test_sampled_latents_of_posterior_samples_lie_in_the_box():
    model = filled_model(posterior=dict(family="gaussian", std="learned"), relabel_latent="sample")
    batch = model.replay_buffer.sample(256)
    assert (batch.observations["desired_goal"].abs() <= 1).all()


def test_real_pairs_for_the_posterior_are_never_relabelled():
    model = filled_model(n_envs=2)
    buffer = model.replay_buffer
    latents, next_goals = buffer.sample_latent_pairs(100)
    assert latents.shape == (100, 3) and next_goals.shape == (100, 3)
    stored = {tuple(z) for z in buffer.observations["desired_goal"][: buffer.pos].reshape(-1, 3)}
    assert all(tuple(z) in stored for z in latents.numpy())


@pytest.mark.parametrize("spectral_norm", [0.0, 2.0])
def test_the_batch_is_data_with_its_real_pairs_for_qs_step(spectral_norm):
    """sample() returns plain tensors: each row's REAL z and g' for q's step beside the relabelled z the rewards
    use; no autograd graph, and nothing of q changes (spectral norm's u and v included)."""
    model = filled_model(n_envs=2, posterior=dict(family="gaussian", std="learned"))
    if spectral_norm:
        model = VGCRLSAC("MultiInputPolicy", pendulum(), spectral_norm=spectral_norm, seed=0,
                         posterior=dict(family="gaussian", std="learned", mapping="mlp"),
                         **dict(TINY_SAC, learning_starts=10**6))
        model.learn(400)
    buffer, q = model.replay_buffer, model.posterior
    before = {k: v.clone() for k, v in q.state_dict().items()}
    batch = buffer.sample(100)
    assert all(th.equal(v, q.state_dict()[k]) for k, v in before.items()), "sampling changes nothing of q"
    assert not q.training and not any(t.requires_grad for t in (batch.rewards, batch.latents, batch.next_goals))
    assert batch.latents.shape == (100, 3) and batch.next_goals.shape == (100, q.goal_dim)
    real = [buffer.observations["desired_goal"][idx, env] for idx, env in locate(buffer, batch.observations["observation"].numpy())]
    np.testing.assert_array_equal(batch.latents.numpy(), np.stack(real))
    th.testing.assert_close(batch.next_goals, batch.next_observations["achieved_goal"])
    used = batch.observations["desired_goal"]
    assert not th.equal(used[:80], batch.latents[:80]) and th.equal(used[80:], batch.latents[80:])
    th.testing.assert_close(batch.rewards.squeeze(1), expected_rewards(model, batch).detach(), atol=1e-5, rtol=1e-5)


def test_only_finished_episodes_are_sampled():
    model = filled_model(steps=50)  # two finished episodes of 20 and one running
    buffer = model.replay_buffer
    batch_idx, env_idx = buffer._sample_valid_indices(1000)
    assert (buffer.ep_length[batch_idx, env_idx] > 0).all()
    assert batch_idx.max() < 40


def test_bad_buffer_options():
    with pytest.raises(ValueError, match="goal_selection_strategy.*'later'"):
        filled_model(goal_selection_strategy="later")
    with pytest.raises(ValueError, match="relabel_latent.*'mean'"):
        filled_model(relabel_latent="mean")


def test_every_her_replay_buffer_argument_is_taken_copy_info_dict_included():
    """issue 46, item 6: PosteriorHerReplayBuffer takes HerReplayBuffer's arguments; with copy_info_dict the infos
    are kept as HER keeps them, and training reads none of them."""
    import inspect

    ours, hers = inspect.signature(PosteriorHerReplayBuffer).parameters, inspect.signature(HerReplayBuffer).parameters
    assert set(hers) <= set(ours), set(hers) - set(ours)
    model = filled_model(steps=60, copy_info_dict=True)
    buffer = model.replay_buffer
    assert buffer.copy_info_dict and buffer.infos.shape == (buffer.buffer_size, 1)
    assert isinstance(buffer.infos[0, 0], dict) and "env_reward" in buffer.infos[0, 0]
    assert filled_model(steps=30).replay_buffer.infos.shape == (0, 1), "dropped by default"
    model.learning_starts = 40
    model.learn(20, reset_num_timesteps=False)
    assert model._n_updates > 0
