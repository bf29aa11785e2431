"""Bad input: a clear error naming the field and the value, raised at construction (before training)."""

import gymnasium as gym
import pytest

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.posterior import FamilyPosterior, PosteriorConfig
from sb3_vgcrl.priors import make_prior
from sb3_vgcrl.zoo.cli import COMMAND_MODULES
from tests.helpers import TINY_SAC, pendulum


def build(posterior=None, env=None, **kwargs):
    return VGCRLSAC("MultiInputPolicy", env or pendulum(), posterior=posterior, **dict(TINY_SAC, **kwargs))


@pytest.mark.parametrize(
    "posterior, message",
    [
        (dict(family="flow"), r"posterior.family: unknown value 'flow'; allowed: gaussian, gmm, categorical"),
        (dict(family="gaussian", std="wide"), r"posterior.std: unknown value 'wide'"),
        (dict(mapping="conv"), r"posterior.mapping: unknown value 'conv'; allowed: mlp, identity, linear"),
        (dict(learn_std=True), r"posterior: unknown key\(s\) \['learn_std'\]"),
        (dict(family="gmm", n_components=1), r"posterior.n_components: a GMM needs K >= 2 components, got 1"),
        (dict(family="categorical"), r"posterior.family: 'categorical' does not fit the 'uniform' prior"),
        (dict(family="gmm", mapping="identity"), r"'identity' is not defined for a GMM"),
    ],
)
def test_bad_posterior(posterior, message):
    with pytest.raises(ValueError, match=message):
        build(posterior)


def test_identity_mapping_with_mismatched_dims():
    env = pendulum(latent_dim=2)  # g has 3 dims
    with pytest.raises(ValueError, match=r"'identity' needs .* latent_dim=2 and dim g=3"):
        build(dict(mapping="identity"), env=env)


@pytest.mark.parametrize("value", [-1.0, float("nan"), "2"])
def test_bad_spectral_norm_scale(value):
    with pytest.raises(ValueError, match=r"spectral_norm: .* got"):
        build(spectral_norm=value)
    with pytest.raises(ValueError, match=r"spectral_norm: .* got"):
        FamilyPosterior(3, make_prior("uniform", 3), PosteriorConfig(), spectral_norm=value)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(posterior_batch_size=0), r"posterior_batch_size: must be an integer >= 1, got 0"),
        (dict(posterior_gradient_steps=1.5), r"posterior_gradient_steps: must be an integer >= 0, got 1.5"),
        (dict(posterior_learning_rate=0.0), r"posterior_learning_rate: must be a finite number > 0.0, got 0.0"),
    ],
)
def test_bad_posterior_training_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        build(**kwargs)


@pytest.mark.parametrize(
    "prior, latent_dim, message",
    [
        ("gaussian", 2, r"prior: unknown prior 'gaussian'; allowed: uniform, categorical"),
        ("categorical", 1, r"latent_dim: the categorical prior needs K >= 2 classes, got 1"),
        ("uniform", 0, r"latent_dim: the uniform prior needs G >= 1, got 0"),
    ],
)
def test_bad_prior(prior, latent_dim, message):
    with pytest.raises(ValueError, match=message):
        pendulum(prior=prior, latent_dim=latent_dim)


def test_goal_indices_out_of_range():
    with pytest.raises(ValueError, match=r"goal_indices: \[3, -4\] out of range for an observation of size 3"):
        pendulum(goal_indices=[0, 3, -4])


def test_env_whose_observation_is_not_a_box():
    with pytest.raises(ValueError, match=r"env: LatentGoalWrapper needs a 1-D Box observation space or a GoalEnv's Dict of observation, "
                                         r"achieved_goal, desired_goal, got Discrete"):
        LatentGoalWrapper(gym.make("FrozenLake-v1"))


def test_model_on_an_unwrapped_env():
    """A VecEnv without the wrapper is refused (an env id or a plain env is built as its preset: test_zoo_habits)."""
    from stable_baselines3.common.env_util import make_vec_env

    with pytest.raises(ValueError, match=r"env: VGCRLSAC needs an env wrapped in LatentGoalWrapper; give the env id, "
                                         r"VGCRLSAC\(policy, 'Pendulum-v1'\).*sb3_vgcrl.make_env\('Pendulum-v1'\)"):
        VGCRLSAC("MultiInputPolicy", make_vec_env("Pendulum-v1"))


def test_replay_buffer_class_must_recompute_rewards():
    from stable_baselines3.her import HerReplayBuffer

    with pytest.raises(ValueError, match="replay_buffer_class: .* PosteriorHerReplayBuffer"):
        build(replay_buffer_class=HerReplayBuffer)


@pytest.mark.parametrize("module, argv, message", [
    ("train", ["--seed", "-5"], "--seed: must be an integer in 0..2147483647 (or -1: drawn at random), got -5"),
    ("train", ["--seed", str(2**31)], "--seed: must be an integer in 0..2147483647"),
    ("evaluate", ["--n-targets", "-3"], "--n-targets: must be an integer >= 1, got -3"),
    ("evaluate", ["--n-targets", "0"], "--n-targets: must be an integer >= 1, got 0"),
    ("evaluate", ["--episode-steps", "0"], "--episode-steps: must be an integer >= 1, got 0"),
    ("evaluate", ["--eval-seed", "-2"], "--eval-seed: must be an integer in 0..2147483647, got -2"),
    ("evaluate", ["--seed", "-1"], "--seed: must be an integer in 0..2147483647, got -1"),
    ("evaluate", ["--exp-id", "-1"], "--exp-id: must be an integer >= 0, got -1"),
    ("evaluate", ["--load-checkpoint", "0"], "--load-checkpoint: must be an integer >= 1, got 0"),
    ("enjoy", ["--sweep", "0"], "--sweep: must be an integer >= 1, got 0"),
    ("enjoy", ["--skill", "-1"], "--skill: must be an integer >= 0, got -1"),
    ("enjoy", ["-n", "0"], "--n-timesteps: must be an integer >= 1, got 0"),
    ("enjoy", ["--seed", "-3"], "--seed: must be an integer in 0..2147483647, got -3"),
])
def test_bad_numbers_on_the_command_line_exit_2_with_one_line_before_any_work(tmp_path, capsys, module, argv, message):
    import importlib

    main = importlib.import_module(COMMAND_MODULES[module]).main
    folder = tmp_path / "logs"
    assert main(["--env", "WindyPointMass2D-v0", "-f", str(folder), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {message}"] or (len(err) == 1 and message in err[0]), err
    assert not folder.exists(), "refused before any folder was made or looked for"


@pytest.mark.parametrize("argv, message", [
    (["skills", "--env", "WindyPointMass2D-v0", "-o", "s.png", "--sweep", "0"], "--sweep: must be an integer >= 1, got 0"),
    (["skills", "--env", "WindyPointMass2D-v0", "-o", "s.png", "--episode-steps", "-4"], "--episode-steps: must be an integer >= 1"),
])
def test_bad_numbers_to_plot_skills(capsys, argv, message):
    from sb3_vgcrl.zoo.plot import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


@pytest.mark.parametrize("flag, value, message", [
    ("--num-cpus", "0", "--num-cpus: must be an integer >= 1, got 0"),
    ("--max-concurrent", "-1", "--max-concurrent: must be an integer >= 1, got -1"),
    ("--poll", "0", "--poll"),
])
def test_bad_ray_flags_of_sweep_and_tune(tmp_path, capsys, flag, value, message):
    from sb3_vgcrl.experiments import sweep, tune

    grid = tmp_path / "grid.yml"
    grid.write_text("envs: [WindyPointMass2D-v0]\nseeds: [0]\nn_timesteps: 300\n")
    for main in (sweep.main, tune.main):
        assert main([str(grid), "-f", str(tmp_path / "logs"), flag, value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("module", ["train", "evaluate", "enjoy"])
def test_algo_vgcrl_sac_is_accepted_and_any_other_refused(tmp_path, capsys, module):
    import importlib

    command = importlib.import_module(COMMAND_MODULES[module])
    assert command.build_parser().parse_args(["--env", "WindyPointMass2D-v0", "--algo", "vgcrl_sac"]).algo == "vgcrl_sac"
    assert command.main(["--env", "WindyPointMass2D-v0", "-f", str(tmp_path / "logs"), "--algo", "sac"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--algo: this package" in err[0] and "'sac'" in err[0], err
    assert not (tmp_path / "logs").exists()


def test_log_interval_says_what_minus_one_means(tmp_path, capsys):
    from sb3_vgcrl.zoo.train import main

    assert main(["--env", "WindyPointMass2D-v0", "-f", str(tmp_path), "--log-interval", "-2"]) == 2
    assert "--log-interval: must be an integer >= 1 (or -1: SB3's default), got -2" in capsys.readouterr().err


def test_predict_on_an_observation_without_z_says_what_to_pass():
    """SB3 answers a plain observation with an IndexError, and after learn() with a shape error."""
    model = build()
    obs, _ = gym.make("Pendulum-v1").reset(seed=0)
    for bad in (obs, {"observation": obs}):
        with pytest.raises(ValueError, match=r"VGCRLSAC.predict needs the LatentGoalWrapper's dict \['observation', "
                                             r"'achieved_goal', 'desired_goal'\] .*dict\(observation=obs, achieved_goal=g, "
                                             r"desired_goal=z\)"):
            model.predict(bad)
    wrapped, _ = pendulum().reset(seed=0)
    action, _ = model.predict(wrapped, deterministic=True)
    assert action.shape == (1,)


def test_an_eval_env_that_does_not_match_the_model_is_refused_when_learning_starts():
    """An EvalCallback on an env with other goal features crashed at its first evaluation, inside SB3."""
    from stable_baselines3.common.callbacks import EvalCallback

    model = build()
    other = pendulum(goal_indices=[0, 1], latent_dim=2)  # achieved_goal of 2 features, z of 2 where the model has 3
    with pytest.raises(ValueError, match=r"eval_env: its observation space Dict\(.*\) is not the model's Dict\(.*\); "
                                         r"build it as the training env was built"):
        model.learn(10, callback=EvalCallback(other, eval_freq=5, n_eval_episodes=1))
    assert model.num_timesteps == 0, "refused before any step"
    model.learn(10, callback=EvalCallback(pendulum(), eval_freq=5, n_eval_episodes=1))  # a matching one runs
    assert model.num_timesteps == 10


@pytest.mark.parametrize("overrides, message", [
    (dict(gama=0.9), r"overrides: unknown hyperparameter 'gama' \(did you mean gamma\?\)"),
    (dict(batch_size="big"), r"overrides: 'batch_size' must be int, got str 'big'"),
    (dict(latent_dim=0), r"latent_dim"),
])
def test_preset_config_checks_keys_types_and_values_as_the_command_line_does(overrides, message):
    from sb3_vgcrl import preset_config

    with pytest.raises(ValueError, match=message):
        preset_config("WindyPointMass2D-v0", **overrides)
