"""LeanSAC's gradient step equals SB3 SAC.train's: same losses, same parameters after each step."""

import copy
import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.zoo.runs import load_run
from tests.helpers import TINY_SAC, pendulum

ROOT = pathlib.Path(__file__).resolve().parents[1]
LOSSES = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss")


def _train_alike(models, gradient_steps=3, calls=3):
    """The same train() calls on each model, each from the same numpy and torch random state;
    yields after each call."""
    for call in range(calls):
        for model in models:
            np.random.seed(call)
            th.manual_seed(call)
            model.train(gradient_steps=gradient_steps, batch_size=64)
        yield call


def _assert_same(reference, model, keys=LOSSES):
    ref_logs, logs = reference.logger.name_to_value, model.logger.name_to_value
    for key in keys:
        assert (key in ref_logs) == (key in logs), key
        if key in ref_logs:
            assert logs[key] == pytest.approx(ref_logs[key], rel=1e-5, abs=1e-5), key
    ref_params, params = reference.policy.state_dict(), model.policy.state_dict()
    assert ref_params.keys() == params.keys()
    for name, value in ref_params.items():
        th.testing.assert_close(params[name], value, rtol=1e-5, atol=1e-5, msg=name)
    if reference.log_ent_coef is not None:
        th.testing.assert_close(model.log_ent_coef, reference.log_ent_coef, rtol=1e-5, atol=1e-5)
        # Adam's step is blind to the gradient's scale: compare the last gradient itself
        th.testing.assert_close(model.log_ent_coef.grad, reference.log_ent_coef.grad, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("target_update_interval", [1, 2])
@pytest.mark.parametrize("ent_coef", ["auto", 0.1])
@pytest.mark.parametrize("n_critics", [2, 3])
def test_the_lean_step_equals_sb3_sac_train(target_update_interval, ent_coef, n_critics):
    models = []
    for algo in (SAC, LeanSAC):
        model = algo("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=200, batch_size=64, seed=0, device="cpu",
                     target_update_interval=target_update_interval, ent_coef=ent_coef,
                     policy_kwargs=dict(net_arch=[64, 64], n_critics=n_critics))
        model.learn(200)  # random actions only: both buffers hold the same transitions
        models.append(model)
    sac, lean = models
    assert lean.actor.optimizer.defaults["fused"] and not sac.actor.optimizer.defaults["fused"]
    for _ in _train_alike(models):
        _assert_same(sac, lean)
    th.testing.assert_close(lean.critic_target.state_dict(), sac.critic_target.state_dict(), rtol=1e-5, atol=1e-5)
    assert lean._policy_facts.features_shared, "MlpPolicy's FlattenExtractors: the actor's features serve the critics"


class _LearnedExtractor(BaseFeaturesExtractor):
    """A features extractor with parameters: its features must not be shared or reused across a step."""

    def __init__(self, observation_space, features_dim=8):
        super().__init__(observation_space, features_dim)
        self.linear = th.nn.Linear(observation_space.shape[0], features_dim)

    def forward(self, observations):
        return th.tanh(self.linear(observations))


@pytest.mark.parametrize("share_features_extractor", [False, True])
def test_the_lean_step_equals_sb3_with_a_learned_extractor(share_features_extractor):
    models = []
    for algo in (SAC, LeanSAC):
        model = algo("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=200, batch_size=64, seed=0, device="cpu",
                     policy_kwargs=dict(net_arch=[32], features_extractor_class=_LearnedExtractor,
                                        share_features_extractor=share_features_extractor))
        model.learn(200)
        models.append(model)
    sac, lean = models
    facts = lean._policy_facts
    assert not facts.features_shared and not facts.critic_features_fixed
    for _ in _train_alike(models):
        _assert_same(sac, lean)


@pytest.mark.parametrize("spectral_norm", [0.0, 2.0])
def test_vgcrl_sac_step_equals_sb3_sac_train_on_the_same_batch(spectral_norm):
    """VGCRLSAC.train against SB3's SAC.train run on a copy of the same model, q's steps riding on the
    batch both times: SAC's losses, the policy, q and its spectral-norm state stay equal."""
    model, reference = (VGCRLSAC("MultiInputPolicy", pendulum(), spectral_norm=spectral_norm, seed=0, device="cpu", **TINY_SAC)
                        for _ in range(2))
    for m in (model, reference):
        m.learn(TINY_SAC["learning_starts"])  # the same random actions, so the same buffer; no update yet
    th.testing.assert_close(model.posterior.state_dict(), reference.posterior.state_dict())

    class SteppingBuffer(type(reference.replay_buffer)):
        """SAC.train's every sample() is followed by q's step on its real pairs, as VGCRLSAC.train orders them."""

        def sample(self, batch_size, env=None):
            with reference.posterior_trainer.sac_batch():
                batch = super().sample(batch_size, env)
                reference.posterior_trainer.train_on(batch)
            return batch

    class SB3Update(VGCRLSAC):
        def train(self, gradient_steps, batch_size=64):
            SAC.train(self, gradient_steps, batch_size)

    reference.__class__ = SB3Update
    reference.replay_buffer.__class__ = SteppingBuffer
    reference.posterior_trainer.init_callback(reference)
    for _ in _train_alike([reference, model]):
        _assert_same(reference, model)
        th.testing.assert_close(model.posterior.state_dict(), reference.posterior.state_dict(), rtol=1e-5, atol=1e-5)
        assert model.posterior_n_updates == reference.posterior_n_updates
    assert model._policy_facts.features_shared, "MultiInputPolicy's CombinedExtractors: features once per batch"


def test_optimizers_are_fused_unless_the_user_chooses(tmp_path):
    lean = LeanSAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=50, batch_size=32, seed=0, device="cpu",
                   policy_kwargs=dict(net_arch=[16]))
    assert all(opt.defaults["fused"] for opt in (lean.actor.optimizer, lean.critic.optimizer, lean.ent_coef_optimizer))
    lean.learn(80)
    lean.save(tmp_path / "lean")
    loaded = LeanSAC.load(tmp_path / "lean", env=gym.make("Pendulum-v1"), device="cpu")
    assert loaded.critic.optimizer.defaults["fused"]
    assert "_policy_facts_cache" in vars(lean) and "_policy_facts_cache" not in vars(loaded), "the step's cached facts are not saved"
    relus = [m for m in loaded.policy.modules() if isinstance(m, th.nn.ReLU)]
    assert relus and all(m.inplace for m in relus), "ReLUs after linear layers work in place, after a load too"
    steps = [state["step"] for state in loaded.critic.optimizer.state.values()]
    assert steps and all(int(step) == 30 for step in steps)  # the saved Adam state, loaded into the fused one
    chosen = LeanSAC("MlpPolicy", gym.make("Pendulum-v1"), device="cpu",
                     policy_kwargs=dict(net_arch=[16], optimizer_kwargs=dict(foreach=True)))
    assert not chosen.actor.optimizer.defaults["fused"] and chosen.actor.optimizer.defaults["foreach"]


def test_a_model_saved_before_the_lean_step_loads_and_trains_on(tmp_path):
    """tests/data/logs_2cad57b was saved with SB3's loop Adam; its optimizer state loads into fused Adam."""
    trained = load_run(str(ROOT / "tests" / "data" / "logs_2cad57b"), "WindyPointMass2D-v0", device="cpu")
    model = VGCRLSAC.load(trained.model_path, env=trained.make_env(), device="cpu")
    before = {name: value.clone() for name, value in model.policy.state_dict().items()}
    saved_steps = {int(state["step"]) for state in model.critic.optimizer.state.values()}
    assert model.critic.optimizer.defaults["fused"] and len(saved_steps) == 1
    n_updates = model._n_updates
    model.learning_starts = 0
    model.learn(120, reset_num_timesteps=False)
    assert model.num_timesteps == 1200 + 120 and model._n_updates > n_updates
    # Adam's step count goes on from the saved one
    assert {int(state["step"]) for state in model.critic.optimizer.state.values()} == {saved_steps.pop() + model._n_updates - n_updates}
    assert any(not th.equal(before[name], value) for name, value in model.policy.state_dict().items())


def test_reused_spectral_norm_weights_equal_recomputed_ones():
    """q's two forwards of one batch share their weights: the values, gradients and power-iteration
    state equal those of two forwards that each compute their weights."""
    prior = make_prior("uniform", 2)
    th.manual_seed(0)
    q = FamilyPosterior(3, prior, PosteriorConfig(hidden_sizes=(32, 32)), spectral_norm=2.0)
    twin = copy.deepcopy(q)
    goals, hindsight, z = th.randn(64, 3), th.randn(40, 3), th.rand(64, 2) * 2 - 1
    with q.weights_reused():
        params = q.training_params(goals)
        with th.no_grad():
            hindsight_params = q.params(hindsight)
    twin_params = twin.training_params(goals)
    with th.no_grad():
        twin_hindsight_params = twin.params(hindsight)
    for ours, theirs in ((params, twin_params), (hindsight_params, twin_hindsight_params)):
        for key in ours:
            th.testing.assert_close(ours[key], theirs[key], rtol=1e-6, atol=1e-6)
    q.log_prob_from(params, z).mean().backward()
    twin.log_prob_from(twin_params, z).mean().backward()
    for (name, p), (_, p_twin) in zip(q.named_parameters(), twin.named_parameters()):
        th.testing.assert_close(p.grad, p_twin.grad, rtol=1e-6, atol=1e-6, msg=name)
    th.testing.assert_close(q.state_dict(), twin.state_dict())


@pytest.mark.parametrize("use_sde", [False, True])
def test_action_log_prob_equals_sb3s(use_sde):
    """LeanSAC's squashed-Gaussian sample and log-probability equal SB3's Actor.action_log_prob from the
    same random state: values and the actor's gradients (gSDE goes through SB3's method)."""
    from sb3_vgcrl.lean_sac import action_log_prob

    model = SAC("MlpPolicy", gym.make("Pendulum-v1"), use_sde=use_sde, device="cpu", seed=0, policy_kwargs=dict(net_arch=[32, 32]))
    actor = model.actor
    observations = th.randn(64, *model.observation_space.shape)
    results = []
    for method in (actor.action_log_prob, lambda obs: action_log_prob(actor, obs)[:2]):
        th.manual_seed(7)
        if use_sde:
            actor.reset_noise()
        actor.zero_grad(set_to_none=True)
        actions, log_prob = method(observations)
        (log_prob.sum() + actions.sum()).backward()
        results.append((actions, log_prob, [p.grad.clone() for p in actor.parameters() if p.grad is not None]))
    (actions, log_prob, grads), (lean_actions, lean_log_prob, lean_grads) = results
    assert lean_actions.shape == actions.shape == (64, 1) and lean_log_prob.shape == log_prob.shape == (64,)
    th.testing.assert_close(lean_actions, actions, rtol=0, atol=1e-6)
    th.testing.assert_close(lean_log_prob, log_prob, rtol=1e-6, atol=1e-5)
    assert len(lean_grads) == len(grads) > 0
    for lean_grad, grad in zip(lean_grads, grads):
        th.testing.assert_close(lean_grad, grad, rtol=1e-5, atol=1e-5)
