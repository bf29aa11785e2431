"""METRA's objective (sb3_vgcrl.metra) and the sphere prior: the reward, the penalty and both losses equal
METRA's code (iod/metra.py) on a batch; lambda holds phi's steps to 1 on a real env's stored transitions."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_vgcrl.envs  # noqa: F401  (registers WindyPointMass2D-v0)
from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.metra import DistanceRepresentation, MetraConfig, constraint_penalty, distance_reward, dual_loss, representation_loss, step_size
from sb3_vgcrl.posterior import PosteriorConfig
from sb3_vgcrl.priors import UnitSpherePrior, make_prior, spread_latents, sweep_latents
from tests.helpers import TINY_SAC, run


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


# --- the objective in the algorithm: VGCRLSAC(objective="metra") -------------------------------------------------


PHI = dict(hidden_sizes=(32, 32))


def _metra_model(step_reward="episode", prior="sphere", latent_dim=2, **kwargs):
    env = LatentGoalWrapper(gym.make("WindyPointMass2D-v0"), prior=prior, latent_dim=latent_dim, step_reward=step_reward)
    return VGCRLSAC("MultiInputPolicy", env, objective="metra", metra=kwargs.pop("metra", PHI), seed=0,
                    **{**TINY_SAC, **kwargs})


def test_the_buffers_batch_is_real_and_its_reward_is_phis_step_along_z():
    model = _metra_model(prior="categorical", latent_dim=4)
    model.learn(300)
    assert model.posterior is None and model.replay_buffer.her_ratio == 0.0
    batch = model.replay_buffer.sample(64)
    phi = model.representation
    with th.no_grad():
        step = phi(batch.next_goals) - phi(batch.goals)
    k = batch.latents.shape[1]
    centred = (batch.latents - 1.0 / k) * k / (k - 1)  # METRA's discrete skill
    th.testing.assert_close(batch.rewards.reshape(-1), (step * centred).sum(dim=1))
    # nothing relabelled: every row's z is the one its next observation was stored with
    th.testing.assert_close(batch.observations["desired_goal"], batch.latents)
    th.testing.assert_close(batch.next_observations["desired_goal"], batch.latents)
    # phi reads each row's own g and g' (raw: no VecNormalize here, so the observations' too)
    th.testing.assert_close(batch.goals, batch.observations["achieved_goal"])
    th.testing.assert_close(batch.next_goals, batch.next_observations["achieved_goal"])


def test_the_wrappers_step_reward_is_phis_and_compute_reward_refuses():
    model = _metra_model(step_reward="step")
    wrapper = model.env.envs[0].get_wrapper_attr("transition_rewards").__self__
    obs, _ = wrapper.reset(seed=3)
    next_obs, reward, *_ = wrapper.step(wrapper.action_space.sample())
    phi = model.representation
    with th.no_grad():
        expected = float(((phi(th.as_tensor(next_obs["achieved_goal"])) - phi(th.as_tensor(obs["achieved_goal"])))
                          * th.as_tensor(obs["desired_goal"])).sum())
    assert reward == pytest.approx(expected, rel=1e-5, abs=1e-7)
    with pytest.raises(RuntimeError, match="needs the g before each step"):
        wrapper.compute_reward(next_obs["achieved_goal"], next_obs["desired_goal"], {})
    # the per-episode report sums the same per-step rewards
    episodic = _metra_model(step_reward="episode").env.envs[0].get_wrapper_attr("transition_rewards").__self__
    episodic.attach_representation(phi)
    obs, _ = episodic.reset(seed=3)
    goals, total, done = [obs["achieved_goal"]], 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = episodic.step(episodic.action_space.sample())
        goals.append(obs["achieved_goal"])
        total, done = total + reward, terminated or truncated
    g = th.as_tensor(np.array(goals))
    with th.no_grad():
        per_step = ((phi(g[1:]) - phi(g[:-1])) * th.as_tensor(obs["desired_goal"])).sum(dim=1).numpy()
    np.testing.assert_allclose(info["intrinsic_rewards"], per_step, rtol=1e-5, atol=1e-6)
    assert total == pytest.approx(float(per_step.sum()), rel=1e-4, abs=1e-5)


def test_after_training_the_constraint_holds_on_the_stored_transitions():
    # a fast phi (lr 1e-3) that stretches to its bound within the run: the constraint binds and holds
    model = _metra_model(metra=dict(hidden_sizes=(64, 64), learning_rate=1e-3), learning_starts=200, buffer_size=4000)
    model.learn(4000)
    buffer = model.replay_buffer
    g, g_next, _ = buffer.sample_transitions(4000)
    with th.no_grad():
        steps = step_size(model.representation(g), model.representation(g_next), "mean")
    assert float(steps.mean()) <= 1.05, "the mean constraint holds on average, within 5 %"
    assert float(steps.quantile(0.99)) > 0.5, "and binds: phi's longest steps approach 1"
    assert model.representation_n_updates > 3000
    model.representation_trainer.record_logs()
    logged = model.logger.name_to_value
    assert {"train/phi_loss", "train/lambda", "train/constraint_violation", "train/intrinsic_reward"} <= set(logged)
    assert logged["train/lambda"] == pytest.approx(model.representation.log_lambda.exp().item(), rel=1e-2)  # before its last step


def test_save_and_load_keep_phi_lambda_and_the_objective(tmp_path):
    model = _metra_model()
    model.learn(400)
    model.save(tmp_path / "metra")
    loaded = VGCRLSAC.load(tmp_path / "metra.zip", env=model.env)
    assert loaded.objective == "metra" and loaded.metra_config == model.metra_config and loaded.posterior is None
    for (name, a), b in zip(model.representation.state_dict().items(), loaded.representation.state_dict().values()):
        assert th.equal(a, b), name
    assert loaded.representation.log_lambda.item() == model.representation.log_lambda.item()
    assert loaded.representation_optimizer.state_dict()["state"].keys() == \
        model.representation_optimizer.state_dict()["state"].keys()
    obs = model.env.reset()
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    assert loaded.replay_buffer.representation is loaded.representation
    loaded.learn(200, reset_num_timesteps=False)  # and it trains on
    assert loaded.representation_n_updates > model.representation_n_updates


def test_metras_bad_settings_are_refused_before_anything_is_built():
    env = LatentGoalWrapper(gym.make("WindyPointMass2D-v0"), prior="sphere", latent_dim=2)
    cases = [(dict(objective="lsd"), "objective"), (dict(metra=PHI), "metra: phi's settings are for objective 'metra'"),
             (dict(objective="metra", spectral_norm=2.0), "spectral_norm: q's settings do not apply"),
             (dict(objective="metra", posterior="gmm"), "posterior: q's settings"),
             (dict(objective="metra", replay_buffer_kwargs=dict(n_sampled_goal=4)), "relabels none"),
             (dict(objective="metra", metra=dict(slack=-1)), "metra.slack"),
             (dict(objective="metra", metra=dict(width=3)), r"unknown key\(s\) \['width'\]")]
    for kwargs, message in cases:
        with pytest.raises(ValueError, match=message):
            VGCRLSAC("MultiInputPolicy", env, **kwargs)
    model = _metra_model()
    with pytest.raises(ValueError, match="objective 'metra' has no q"):
        model.latent_for(np.zeros(2))
    goals = th.tensor([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    z = model.representation.latents_toward(th.zeros(3, 4), goals)
    th.testing.assert_close(z[:2].norm(dim=1), th.ones(2))
    assert th.equal(z[2], th.zeros(2))


def test_train_switches_a_vgcrl_preset_to_metra_and_says_what_it_leaves_out(tmp_path):
    result = run("sb3_vgcrl.train", "--env", "WindyPointMass2D-v0", "-n", "600", "-f", str(tmp_path), "--eval-freq", "300",
                 "--eval-episodes", "2", "-params", "learning_starts:150", "batch_size:32",
                 "policy_kwargs:dict(net_arch=[32, 32])", "objective:metra", "prior:sphere", "metra:dict(hidden_sizes=[16])")
    assert "objective metra: leaving out" in result.stderr and "posterior" in result.stderr
    run_folder = tmp_path / "vgcrl_sac" / "WindyPointMass2D-v0_1"
    model = VGCRLSAC.load(run_folder / "WindyPointMass2D-v0.zip")
    assert model.objective == "metra" and model.representation.config.hidden_sizes == (16,)
    with np.load(run_folder / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [300, 600] and np.isfinite(data["F"]).all()
    refused = run("sb3_vgcrl.train", "--env", "WindyPointMass2D-v0", "-n", "600", "-f", str(tmp_path), "-params",
                  "objective:metra", "spectral_norm:2.0", check=False)
    assert refused.returncode != 0 and "spectral_norm: q's settings do not apply" in refused.stderr


def test_zero_shot_goal_reaching_recomputes_metras_skill_toward_the_goal_at_every_step():
    from sb3_vgcrl.metrics import reach_goals

    model = _metra_model(step_reward="off")
    model.learn(300)
    goals = np.array([[1.0, 1.0, 0.0, 0.0], [-1.0, 0.5, 0.0, 0.0]], dtype=np.float32)
    seen = []

    class Recording:  # the policy TowardGoals acts through: what z did it get at each step?
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            seen.append((obs["achieved_goal"].copy(), obs["desired_goal"].copy()))
            return model.predict(obs, state, episode_start, deterministic)

    def make_env():
        return LatentGoalWrapper(gym.make("WindyPointMass2D-v0", max_episode_steps=5), prior="sphere", latent_dim=2)

    reached = reach_goals(model, make_env, goals, policy=Recording())
    assert len(seen) == 5 and reached.steps.tolist() == [5, 5]
    phi = model.representation
    for g, z in seen:
        expected = phi.latents_toward(th.as_tensor(g), th.as_tensor(goals)).numpy()
        np.testing.assert_allclose(z, expected, rtol=1e-5, atol=1e-6)
    # GoalReaching reports the skill of the first step, and a finite distance left to every goal
    np.testing.assert_allclose(reached.latents, seen[0][1], rtol=1e-5, atol=1e-6)
    assert reached.final_distance.shape == (2,) and np.isfinite(reached.final_distance).all()
    assert not np.allclose(seen[0][1], seen[-1][1]), "the skill follows the agent as it moves"


def test_metras_presets_ship_beside_vgcrls_and_a_bare_name_selects_them(tmp_path, monkeypatch):
    from sb3_vgcrl.envs.layouts import free_cell_centres, maze_of
    from sb3_vgcrl.zoo.conf_files import read_file
    from sb3_vgcrl.zoo.hyperparams import resolve

    monkeypatch.chdir(tmp_path)
    assert set(read_file("metra")) == set(read_file("metra.yml")) == {"PointMaze_Medium-v3", "Ant-v4"}
    maze = resolve("PointMaze_Medium-v3", "metra")
    assert maze.model["objective"] == "metra" and maze.wrapper["prior"] == "sphere"
    assert "posterior" not in maze.model and "spectral_norm" not in maze.model
    ant = resolve("Ant-v4", "metra")
    assert ant.wrapper["goal_info_keys"] == ["x_position", "y_position"] and ant.env_kwargs["max_episode_steps"] == 200
    (tmp_path / "metra").write_text("PointMaze_Medium-v3: {n_timesteps: 10}\n")  # a file here wins over the shipped name
    assert read_file("metra") == {"PointMaze_Medium-v3": {"n_timesteps": 10}}
    with pytest.raises(Exception, match="cannot read metraa"):
        read_file("metraa")
    centres = free_cell_centres(maze_of(gym.make("PointMaze_Medium-v3")))
    assert centres.shape == (26, 2) and len(np.unique(centres, axis=0)) == 26


def test_a_metra_run_resumes_from_its_checkpoint_and_counts_as_a_vgcrl_sac_run(tmp_path):
    from sb3_vgcrl.experiments.sweep import finished_steps
    from sb3_vgcrl.zoo.runs import model_data, newest_checkpoint

    run("sb3_vgcrl.train", "--env", "WindyPointMass2D-v0", "-n", "900", "-f", str(tmp_path), "--save-freq", "300",
        "--eval-freq", "-1", "-params", "learning_starts:150", "batch_size:32", "policy_kwargs:dict(net_arch=[32, 32])",
        "objective:metra", "prior:sphere", "metra:dict(hidden_sizes=[16])")
    folder = tmp_path / "vgcrl_sac" / "WindyPointMass2D-v0_1"
    assert model_data(folder / "WindyPointMass2D-v0.zip")["objective"] == "metra"
    assert finished_steps(folder, "WindyPointMass2D-v0") == 900, "a sweep sees the trial finished"
    for path in [folder / "WindyPointMass2D-v0.zip", *folder.glob("rl_model_[69]00_steps.zip")]:
        path.unlink()  # as if it had stopped after the checkpoint of step 300
    assert newest_checkpoint(folder, "WindyPointMass2D-v0").name == "rl_model_300_steps.zip"
    result = run("sb3_vgcrl.train", "--resume", str(folder), "--verbose", "1")
    assert "Resuming VGCRL-SAC on WindyPointMass2D-v0 at step 300" in result.stdout
    resumed = VGCRLSAC.load(folder / "WindyPointMass2D-v0.zip")
    assert resumed.num_timesteps == 900 and resumed.objective == "metra" and resumed.representation_n_updates > 0


def test_a_metra_run_on_an_env_with_target_states_evaluates_without_lgr(tmp_path):
    # HalfCheetah's preset evaluates LGR on its target states; LGR reads q, which METRA's objective has not
    run("sb3_vgcrl.train", "--env", "HalfCheetah-v4", "-n", "400", "-f", str(tmp_path), "--eval-freq", "400",
        "--eval-episodes", "2", "--eval-lgr-targets", "2", "-params", "learning_starts:200", "batch_size:32",
        "policy_kwargs:dict(net_arch=[32, 32])", "objective:metra", "prior:sphere", "metra:dict(hidden_sizes=[16])",
        "env_kwargs:dict(max_episode_steps=100)")
    with np.load(tmp_path / "vgcrl_sac" / "HalfCheetah-v4_1" / "evaluations.npz") as data:
        assert list(data["timesteps"]) == [400] and np.isfinite(data["F"]).all()
        assert np.isnan(data["LGR_z"]).all() and np.isnan(data["LGR_v"]).all()


def test_one_forward_of_phi_scores_the_batch_and_gives_phis_loss_and_training_is_unchanged_by_it(monkeypatch):
    import contextlib

    phi = DistanceRepresentation(4, 2, MetraConfig(hidden_sizes=(16,)))
    g, g_next, z = th.randn(32, 4), th.randn(32, 4), make_prior("sphere", 2).sample(32)
    calls = []
    phi.net.register_forward_hook(lambda module, inputs, output: calls.append(len(inputs[0])))
    expected_reward, expected = phi.reward(g, g_next, z), phi.losses(g, g_next, z)
    calls.clear()
    with phi.forward_kept():
        reward, losses = phi.reward(g, g_next, z), phi.losses(g, g_next, z)
        assert not reward.requires_grad and losses["phi_loss"].requires_grad
    assert calls == [64], "one forward of g and g' together"
    th.testing.assert_close(reward, expected_reward, rtol=0, atol=0)
    th.testing.assert_close(losses["phi_loss"], expected["phi_loss"], rtol=0, atol=0)
    phi.losses(g, g_next, z)
    assert calls == [64, 64], "outside the context each call evaluates phi"

    def trained():
        model = _metra_model()
        model.learn(500)
        return [p.detach().clone() for p in model.representation.parameters()], model.representation_n_updates

    shared, steps = trained()
    monkeypatch.setattr(DistanceRepresentation, "forward_kept", lambda self: contextlib.nullcontext())
    separate, separate_steps = trained()
    assert steps == separate_steps > 0
    for a, b in zip(shared, separate):
        th.testing.assert_close(a, b, rtol=0, atol=0)
