"""From Python, what ``train --env ENV`` builds: ``sb3_vgcrl.preset_model`` and ``sb3_vgcrl.make_env`` (issue 39, item 2)."""

import pytest
import torch as th
import yaml

from sb3_vgcrl import VGCRLSAC, make_env, preset_config, preset_model
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.zoo import train


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["WindyPointMass2D-v0", "Ant-v4"])
def test_from_preset_and_make_env_build_what_train_builds(tmp_path, env_id):
    assert train.main(["--env", env_id, "-n", "1", "-f", str(tmp_path), "--eval-freq", "-1", "--verbose", "0",
                       "--seed", "3"]) == 0
    run = tmp_path / "vgcrl_sac" / f"{env_id}_1"
    written = yaml.safe_load((run / env_id / "config.yml").read_text())
    assert preset_config(env_id, n_timesteps=1).hyperparams() == written
    assert preset_config(env_id).n_timesteps == 1_000_000 if env_id == "Ant-v4" else 15_000

    model, trained = preset_model(env_id, seed=3, device="cpu"), VGCRLSAC.load(run / f"{env_id}.zip", device="cpu")
    for key in ("posterior_config", "spectral_norm", "learning_starts", "batch_size", "gamma", "tau", "buffer_size",
                "posterior_learning_rate", "posterior_batch_size", "posterior_gradient_steps", "replay_buffer_kwargs", "prior"):
        assert getattr(model, key) == getattr(trained, key), key
    # -n 1 takes no gradient step: the saved weights are the ones the same seed gives a new model
    for ours, theirs in ((model.policy, trained.policy), (model.posterior, trained.posterior)):
        for (name, value), other in zip(ours.state_dict().items(), theirs.state_dict().values()):
            assert th.equal(value, other), name
    for env in (model.get_env(), make_env(env_id, seed=3)):
        assert env.num_envs == written["n_envs"]
        for key in ("goal_indices", "goal_info_keys"):
            value = env.get_attr(key)[0]
            assert (value.tolist() if hasattr(value, "tolist") else value) == written.get(key), key
        assert env.get_attr("prior")[0] == trained.prior and trained.prior.dim == written["latent_dim"]
        assert env.get_attr("spec")[0].kwargs.items() >= written["env_kwargs"].items()


def test_overrides_are_hyperparameter_keys_and_bad_ones_name_themselves():
    config = preset_config("Ant-v4", latent_dim=3, env_kwargs={"max_episode_steps": 200}, n_timesteps=5000)
    assert config.wrapper["latent_dim"] == 3 and config.n_timesteps == 5000
    assert config.env_kwargs == {"terminate_when_unhealthy": False, "max_episode_steps": 200}, "merged, as --env-kwargs"
    assert make_env("WindyPointMass2D-v0", n_envs=2, seed=0).num_envs == 2
    with pytest.raises(UserError, match="overrides: unknown hyperparameter 'lerning_rate'"):
        preset_config("Ant-v4", lerning_rate=1e-3)
    with pytest.raises(UserError, match="env_id: unknown environment id 'Antt-v4'"):
        preset_model("Antt-v4")


def test_the_preset_entries_check_counts_and_seeds_before_building_an_env():
    """issue 46, item 2: as the command line checks -n-envs and --seed."""
    for call, message in ((lambda: make_env("WindyPointMass2D-v0", n_envs=0), "n_envs: must be an integer >= 1, got 0"),
                          (lambda: make_env("WindyPointMass2D-v0", seed=-3), "seed: must be an integer in 0..2147483647, got -3"),
                          (lambda: preset_model("WindyPointMass2D-v0", seed=1.5), "seed: must be an integer in 0..2147483647, got 1.5"),
                          (lambda: preset_model("WindyPointMass2D-v0", n_envs=True), "n_envs: must be an integer >= 1, got True")):
        with pytest.raises(UserError) as error:
            call()
        assert str(error.value) == message


def test_learn_refuses_a_negative_step_count():
    model = preset_model("WindyPointMass2D-v0", seed=0, device="cpu")
    with pytest.raises(ValueError, match=r"^total_timesteps: must be an integer >= 0, got -5$"):
        model.learn(-5)
    assert model.num_timesteps == 0
