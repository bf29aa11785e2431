"""LeanSAC never silently differs from SB3: customised policies take SB3's own update, every optimizer SB3
accepts trains, loaded models keep the fast path, and ``custom_objects`` override q's learning rate."""

import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.torch_layers import FlattenExtractor
from stable_baselines3.sac.policies import Actor, MultiInputPolicy, SACPolicy

from sb3_vgcrl import VGCRLSAC, optimizers
from sb3_vgcrl.lean_sac import LeanSAC
from sb3_vgcrl.zoo.runs import load_run
from tests.helpers import TINY_SAC, pendulum
from tests.test_lean_sac import _assert_same, _train_alike

ROOT = pathlib.Path(__file__).resolve().parents[1]


class ScaledMeanActor(Actor):
    def get_action_dist_params(self, obs):
        mean, log_std, kwargs = super().get_action_dist_params(obs)
        return 0.5 * mean, log_std - 0.3, kwargs


class ScaledCritic(ContinuousCritic):
    def forward(self, obs, actions):
        return tuple(0.9 * q for q in super().forward(obs, actions))


class ActorPolicy(SACPolicy):
    def make_actor(self, features_extractor=None):
        return ScaledMeanActor(**self._update_features_extractor(self.actor_kwargs, features_extractor)).to(self.device)


class CriticPolicy(SACPolicy):
    def make_critic(self, features_extractor=None):
        return ScaledCritic(**self._update_features_extractor(self.critic_kwargs, features_extractor)).to(self.device)


class NoisyFlatten(FlattenExtractor):
    """Input-noise augmentation: parameterless, yet a new draw at every call."""

    def forward(self, observations):
        return super().forward(observations) + 0.1 * th.randn_like(observations)


def _pair(policy="MlpPolicy", **kwargs):
    models = []
    for algo in (SAC, LeanSAC):
        model = algo(policy, gym.make("Pendulum-v1"), learning_starts=200, batch_size=64, seed=0, device="cpu", **kwargs)
        model.learn(200)  # random actions: both buffers hold the same transitions
        models.append(model)
    return models


@pytest.mark.parametrize("case", ["actor", "critic", "noisy shared", "noisy own"])
def test_a_customised_policy_trains_as_sb3s_sac(case, capsys):
    policy, policy_kwargs = {
        "actor": (ActorPolicy, dict(net_arch=[32])),
        "critic": (CriticPolicy, dict(net_arch=[32])),
        "noisy shared": (SACPolicy, dict(net_arch=[32], features_extractor_class=NoisyFlatten, share_features_extractor=True)),
        "noisy own": (SACPolicy, dict(net_arch=[32], features_extractor_class=NoisyFlatten)),
    }[case]
    sac, lean = _pair(policy, policy_kwargs=policy_kwargs)
    lean.verbose = 1
    for _ in _train_alike([sac, lean], gradient_steps=4, calls=3):
        _assert_same(sac, lean)
    facts = lean._policy_facts
    said = capsys.readouterr().out
    if case in ("actor", "critic"):
        name = {"actor": "ScaledMeanActor.get_action_dist_params", "critic": "ScaledCritic.forward"}[case]
        assert facts.not_lean is not None and name in facts.not_lean
        assert said.count("training with SB3's SAC.train") == 1, "said once, not at every call"
    else:
        assert facts.not_lean is None and "SAC.train" not in said, "SB3's own modules: the lean step, still equal"
        assert not facts.features_shared and not facts.critic_features_fixed, "a random extractor's features are not reused"


def test_sb3s_own_policies_take_the_lean_step():
    sac, lean = _pair(policy_kwargs=dict(net_arch=[32]))
    assert lean._policy_facts.not_lean is None and lean._policy_facts.features_shared
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu", **TINY_SAC)
    assert model._policy_facts.not_lean is None


@pytest.mark.parametrize("optimizer_class", [th.optim.Adam, th.optim.AdamW, th.optim.RMSprop, th.optim.SGD])
def test_every_optimizer_sb3_accepts_trains_as_in_sb3(optimizer_class):
    sac, lean = _pair(policy_kwargs=dict(net_arch=[32], optimizer_class=optimizer_class))
    assert type(lean.actor.optimizer) is optimizer_class
    for _ in _train_alike([sac, lean], calls=2):
        _assert_same(sac, lean)
    vgcrl = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu",
                     **{**TINY_SAC, "policy_kwargs": dict(net_arch=[16], optimizer_class=optimizer_class)})
    vgcrl.learn(160)
    assert vgcrl._n_updates > 0 and all(th.isfinite(p).all() for p in vgcrl.policy.parameters())


def _fast(optimizer):
    """Whether ``optimizers.step`` takes the functional fused call for ``optimizer`` (after one step made its state)."""
    return all(group["fused"] for group in optimizer.param_groups) and optimizers._functional_calls(optimizer) is not None


@pytest.mark.slow
def test_loaded_models_step_the_fast_path(tmp_path):
    # a model saved by SB3 (loop Adam, fused=None in its groups), loaded as LeanSAC
    sac = SAC("MlpPolicy", gym.make("Pendulum-v1"), learning_starts=50, batch_size=32, seed=0, device="cpu",
              policy_kwargs=dict(net_arch=[16]))
    sac.learn(80)
    sac.save(tmp_path / "sb3")
    assert sac.actor.optimizer.param_groups[0]["fused"] is None
    lean = LeanSAC.load(tmp_path / "sb3", env=gym.make("Pendulum-v1"), device="cpu")
    lean.learn(10, reset_num_timesteps=False)
    assert all(_fast(o) for o in (lean.actor.optimizer, lean.critic.optimizer, lean.ent_coef_optimizer))
    # a model of this package saved before fused Adam (q's optimizer too)
    trained = load_run(str(ROOT / "tests" / "data" / "logs_2cad57b"), "WindyPointMass2D-v0", device="cpu")
    model = VGCRLSAC.load(trained.model_path, env=trained.make_env(), device="cpu")
    groups = [g for o in (model.actor.optimizer, model.critic.optimizer, model.posterior_optimizer) for g in o.param_groups]
    assert all(g["fused"] is True and g["foreach"] is None for g in groups)
    model.learning_starts = 0
    model.learn(20, reset_num_timesteps=False)
    assert all(_fast(o) for o in (model.actor.optimizer, model.critic.optimizer, model.posterior_optimizer))
    # and a new model's optimizers step the same way
    new = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu", **TINY_SAC)
    new.learn(120)
    assert all(_fast(o) for o in (new.actor.optimizer, new.critic.optimizer, new.posterior_optimizer))


def test_custom_objects_set_qs_learning_rate(tmp_path):
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu", **TINY_SAC)
    model.learn(110)
    model.save(tmp_path / "m")
    loaded = VGCRLSAC.load(tmp_path / "m", env=pendulum(), device="cpu", custom_objects={"posterior_learning_rate": 1e-5})
    assert loaded.posterior_learning_rate == 1e-5
    assert [g["lr"] for g in loaded.posterior_optimizer.param_groups] == [1e-5]
    loaded.learn(30, reset_num_timesteps=False)
    assert [g["lr"] for g in loaded.posterior_optimizer.param_groups] == [1e-5]
    kept = VGCRLSAC.load(tmp_path / "m", env=pendulum(), device="cpu")
    assert [g["lr"] for g in kept.posterior_optimizer.param_groups] == [3e-4] and np.isclose(kept.posterior_learning_rate, 3e-4)


def test_torch_internals_that_moved_take_the_library_path(monkeypatch):
    assert optimizers._functional_adam_missing() is None, "this torch has what the functional step needs"
    monkeypatch.setattr(optimizers, "_MISSING", "adam(fused=...)")  # as a torch without it would say
    sac, lean = _pair(policy_kwargs=dict(net_arch=[32]))
    for _ in _train_alike([sac, lean], calls=2):
        _assert_same(sac, lean)
    assert optimizers._functional_calls(lean.critic.optimizer) is None, "Optimizer.step() instead"


def test_qs_learning_rate_takes_rl_zoos_linear_schedule(tmp_path):
    from sb3_vgcrl.zoo.hyperparams import RunConfig

    arguments = RunConfig.from_hyperparams({"posterior_learning_rate": "lin_1e-3", **TINY_SAC}).model_arguments()
    model = VGCRLSAC("MultiInputPolicy", pendulum(), seed=0, device="cpu", **arguments)
    assert model.posterior_optimizer.param_groups[0]["lr"] == pytest.approx(1e-3), "the schedule's start"
    model.learn(200)
    model._current_progress_remaining = 0.25  # as SB3 sets it before each train() call
    model.train(gradient_steps=1, batch_size=32)
    assert model.posterior_optimizer.param_groups[0]["lr"] == pytest.approx(2.5e-4)
    assert model.logger.name_to_value["train/posterior_learning_rate"] == pytest.approx(2.5e-4)
    model.save(tmp_path / "m")
    loaded = VGCRLSAC.load(tmp_path / "m", env=pendulum(), device="cpu")
    assert callable(loaded.posterior_learning_rate)
    assert loaded.posterior_optimizer.param_groups[0]["lr"] == pytest.approx(loaded.current_posterior_learning_rate())
    with pytest.raises(ValueError, match="posterior_learning_rate"):
        RunConfig.from_hyperparams({"posterior_learning_rate": "lin_x"})


class VGCRLActorPolicy(MultiInputPolicy):
    """A customised actor on VGCRLSAC's dict observations: SB3's own SAC.train runs."""

    make_actor = ActorPolicy.make_actor


@pytest.mark.parametrize("posterior_gradient_steps", [1, 2])
def test_a_customised_policy_trains_q_after_sb3s_train_on_batches_of_its_own(posterior_gradient_steps):
    model = VGCRLSAC(VGCRLActorPolicy, pendulum(), seed=0, device="cpu", posterior_gradient_steps=posterior_gradient_steps,
                     **{**TINY_SAC, "policy_kwargs": dict(net_arch=[16])})
    model.learn(TINY_SAC["learning_starts"])
    assert model._policy_facts.not_lean is not None
    q_before = {k: v.clone() for k, v in model.posterior.state_dict().items()}
    sampled = []
    buffer = model.replay_buffer
    original = buffer.sample_latent_pairs
    buffer.sample_latent_pairs = lambda n: sampled.append(n) or original(n)  # counts q's own batches
    model.train(gradient_steps=3, batch_size=32)
    assert model._n_updates == 3 and model.posterior_n_updates == 3 * posterior_gradient_steps
    assert sampled == [model.batch_size] * (3 * posterior_gradient_steps), "every q step on a batch of its own"
    assert any(not th.equal(v, model.posterior.state_dict()[k]) for k, v in q_before.items())
