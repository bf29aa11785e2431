"""The train, enjoy, evaluate and plot commands on one shared tiny run, through the real command line
(subprocess), and train's refusals of bad input. Tests that train runs of their own: ``test_cli_runs.py``."""

import json

import numpy as np
import pytest
import yaml

from sb3_vgcrl import VGCRLSAC
from tests.helpers import ENV, TINY, pendulum, run

#: every test here runs the commands in subprocesses: the full suite only (pytest -m "not slow" leaves them out)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny run with evaluation, checkpoints and the replay buffer."""
    logs = tmp_path_factory.mktemp("logs")
    run("sb3_vgcrl.train", "--env", ENV, "-n", "400", "-f", str(logs), "--seed", "3", "--eval-freq", "200",
        "--eval-episodes", "2", "--save-freq", "200", "--save-replay-buffer", "--verbose", "0", "--num-threads", "1", *TINY)
    return logs


def test_train_writes_the_rl_zoo_layout(trained):
    folder = trained / "vgcrl_sac" / f"{ENV}_1"
    for name in (f"{ENV}.zip", "best_model.zip", "evaluations.npz", "0.monitor.csv", "replay_buffer.pkl",
                 "rl_model_200_steps.zip", "rl_model_400_steps.zip", "learning_curve.png",
                 f"{ENV}/config.yml", f"{ENV}/args.yml", f"{ENV}/command.txt"):
        assert (folder / name).is_file(), name
    config = yaml.safe_load((folder / ENV / "config.yml").read_text())
    assert config["n_timesteps"] == 400 and config["learning_starts"] == 150 and config["latent_dim"] == 2
    assert config["policy_kwargs"] == {"net_arch": [32, 32]}
    assert "posterior_batch_size" in config and config["posterior_batch_size"] is None
    assert "python -m sb3_vgcrl.train" in (folder / ENV / "command.txt").read_text(), "the command users type"
    assert yaml.safe_load((folder / ENV / "args.yml").read_text())["num_threads"] == 1
    evaluations = np.load(folder / "evaluations.npz")
    np.testing.assert_array_equal(evaluations["timesteps"], [200, 400])
    assert evaluations["results"].shape == (2, 2) and evaluations["F"].shape == (2,)
    np.testing.assert_allclose(evaluations["F"], evaluations["results"].sum(1) / evaluations["ep_lengths"].sum(1))
    monitor = (folder / "0.monitor.csv").read_text().splitlines()
    assert monitor[1] == "r,l,t,env_return" and len(monitor) == 2 + 4  # four 100-step episodes
    assert (folder / "learning_curve.png").stat().st_size > 1000

    model = VGCRLSAC.load(folder / f"{ENV}.zip")
    assert model.num_timesteps == 400 and model.posterior_batch_size is None and model.shares_sac_batch
    obs = {"observation": np.zeros(4, np.float32), "achieved_goal": np.zeros(2, np.float32),
           "desired_goal": np.full(2, 0.5, np.float32)}
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (2,)


def test_continue_training_with_i(trained):
    saved = trained / "vgcrl_sac" / f"{ENV}_1" / f"{ENV}.zip"
    before = VGCRLSAC.load(saved)
    run("sb3_vgcrl.train", "--env", ENV, "-n", "100", "-f", str(trained), "-i", str(saved), "--eval-freq", "-1",
        "--verbose", "0")
    after = VGCRLSAC.load(trained / "vgcrl_sac" / f"{ENV}_2" / f"{ENV}.zip")
    assert after.num_timesteps == 500, "timesteps continue from the saved count"
    assert after.posterior_n_updates == before.posterior_n_updates + 100
    fresh = VGCRLSAC("MultiInputPolicy", pendulum(latent_dim=2, goal_indices=[0, 1]))
    # An Adam step moves a weight by at most about lr (1 - beta1) / sqrt(1 - beta2) = 3.16 lr.
    bound = 100 * 3.2 * before.posterior_learning_rate
    for key, value in before.posterior.state_dict().items():
        moved = (after.posterior.state_dict()[key] - value).abs().max().item()
        assert moved < bound, f"{key} must start from the saved weights"
    assert any((fresh.posterior.state_dict()[k] - v).abs().max() > 2 * bound
               for k, v in before.posterior.state_dict().items())


@pytest.mark.parametrize(
    "args, message",
    [
        (["--env", "Antt-v4"], "--env: unknown environment id 'Antt-v4' (did you mean Ant-v4"),
        (["--env", "CartPole-v1"], "--env: CartPole-v1 has a Discrete action space; SAC needs a continuous (Box) one"),
        (["--env", ENV, "-params", "lerning_rate:0.1"], "unknown hyperparameter 'lerning_rate' (did you mean learning_rate"),
        (["--env", ENV, "-params", "learning_starts:abc"], "'learning_starts' must be int, got str 'abc'"),
        (["--env", ENV, "-params", "posterior:{family: flow}"], "posterior.family: unknown value 'flow'"),
        (["--env", ENV, "-params", "spectral_norm:-1.0"], "spectral_norm: the Lipschitz scale c must be a finite number >= 0 (0 = off), got -1.0"),
        (["--env", ENV, "-i", "missing.zip"], "-i: 'missing.zip' is not an existing .zip file"),
        (["--env", ENV, "-params", "prior:gauss"], "prior: unknown prior 'gauss'; allowed: uniform, categorical"),
        (["--env", ENV, "-params", "n_envs:2", "learning_starts:150"], "learning_starts: must be at least 200"),
        (["--env", ENV, "--num-threads", "0"], "--num-threads: must be an integer >= 1 (or -1: torch's default), got 0"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, message):
    result = run("sb3_vgcrl.train", *args, "-f", str(tmp_path), check=False, timeout=120)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.glob("vgcrl_sac/*")), "a refused run leaves no folder"


def test_unknown_key_in_a_conf_file(tmp_path):
    conf = tmp_path / "my.yml"
    conf.write_text(yaml.safe_dump({ENV: {"n_timesteps": 100, "latnet_dim": 2}}))
    result = run("sb3_vgcrl.train", "--env", ENV, "-conf", str(conf), "-f", str(tmp_path), check=False)
    assert result.returncode == 2
    assert f"{conf} [{ENV}]: unknown hyperparameter 'latnet_dim' (did you mean latent_dim?)" in result.stderr


def test_i_on_a_file_that_is_not_a_vgcrl_model(tmp_path):
    fake = tmp_path / "model.zip"
    fake.write_bytes(b"not a zip")
    result = run("sb3_vgcrl.train", "--env", ENV, "-i", str(fake), "-f", str(tmp_path), check=False)
    assert result.returncode == 2
    assert "is not a VGCRL-SAC model" in result.stderr and "Traceback" not in result.stderr


def test_enjoy_for_a_latent_and_a_video(trained):
    result = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--z", "0.5,-0.2",
                 "--n-episodes", "2", "--video")
    lines = [line for line in result.stdout.splitlines() if line.strip().startswith(("0", "1"))]
    assert len(lines) == 2 and "[ 0.5,-0.2]" in lines[0]
    assert all(np.isfinite(float(line.split()[-4])) for line in lines)  # intrinsic return
    video = trained / "vgcrl_sac" / f"{ENV}_1" / "videos" / f"{ENV}-z0.5,-0.2.mp4"
    assert video.stat().st_size > 1000


def test_evaluate_writes_json(trained, tmp_path):
    out = tmp_path / "metrics.json"
    result = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--n-episodes", "3",
                 "--json", str(out))
    assert "F / LGR_v(s) /   LGR(z)" in result.stdout
    metrics = json.loads(out.read_text())
    assert set(metrics) == {"F", "F_sem", "LGR_z", "LGR_v", "coverage", "distance", "settings"}
    assert np.isfinite(metrics["F"]) and metrics["LGR_z"] is None and metrics["coverage"] is None
    assert metrics["settings"]["n_episodes"] == 3


@pytest.fixture(scope="module")
def cheetah_states(tmp_path_factory):
    """A HalfCheetah target-state set from an expert of a tiny budget."""
    from sb3_vgcrl.experts import collect_target_states, reference_rollouts, train_expert
    from sb3_vgcrl.target_states import save_target_states

    folder = tmp_path_factory.mktemp("states")
    expert, _ = train_expert("HalfCheetah-v4", 110, folder / "expert.zip", learning_starts=100, batch_size=16)
    states = folder / "states.npz"
    data, _ = collect_target_states("HalfCheetah-v4", expert, episode_steps=10, tolerance=float("inf"))
    data.update(reference_rollouts("HalfCheetah-v4", expert, np.unique(data["target_velocity"], axis=0), episode_steps=20))
    save_target_states(states, "HalfCheetah-v4", data, {})
    return states


def test_evaluate_reproduces_the_runs_last_evaluation(trained, tmp_path):
    """The same model, the same episodes: the same F. The evaluation at step 400 sees the model before
    SB3's gradient step of that step, which is what the checkpoint of step 400 holds."""
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--load-checkpoint", "400",
        "--json", str(out))
    metrics = json.loads(out.read_text())
    evaluations = np.load(trained / "vgcrl_sac" / f"{ENV}_1" / "evaluations.npz")
    assert evaluations["timesteps"][-1] == 400
    assert metrics["settings"]["n_episodes"] == 2 and metrics["settings"]["eval_seed"] == 3 + 10_000
    assert metrics["F"] == pytest.approx(float(evaluations["F"][-1]), rel=1e-6)
    assert metrics["F_sem"] == pytest.approx(float(evaluations["F_sem"][-1]), rel=1e-6) and metrics["F_sem"] > 0


def test_evaluate_bad_target_states(trained, cheetah_states):
    for args, message in [
        (["--target-states", "Nope-v0"], "no set named 'Nope-v0'"),
        (["--target-states", str(cheetah_states)], "env: no velocity layout for 'WindyPointMass2D-v0'"),
    ]:
        result = run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), *args, check=False)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


def test_evaluate_lgr_on_halfcheetah(tmp_path, cheetah_states):
    states = cheetah_states
    run("sb3_vgcrl.train", "--env", "HalfCheetah-v4", "-n", "300", "-f", str(tmp_path), "--eval-freq", "300",
        "--eval-episodes", "2", "--verbose", "0", "--env-kwargs", "max_episode_steps:50", *TINY)
    # During training, the evaluation used the shipped HalfCheetah set by default.
    evaluations = np.load(tmp_path / "vgcrl_sac" / "HalfCheetah-v4_1" / "evaluations.npz")
    assert {"F", "LGR_z", "LGR_v", "coverage"} <= set(evaluations.files)
    assert np.isfinite(evaluations["LGR_z"]).all() and evaluations["coverage"][0] >= 1
    out = tmp_path / "m.json"
    printed = run("sb3_vgcrl.evaluate", "--env", "HalfCheetah-v4", "-f", str(tmp_path), "--target-states", str(states),
                  "--n-targets", "3", "--n-episodes", "2", "--episode-steps", "20", "--json", str(out))
    metrics = json.loads(out.read_text())
    assert all(np.isfinite(metrics[k]) and metrics[k] >= 0 for k in ("LGR_z", "LGR_v"))
    assert isinstance(metrics["coverage"], int) and metrics["coverage"] >= 1
    # the set's reference scores sit beside the metrics, in the JSON, the printed rows and the eval logs
    assert all(np.isfinite(metrics[k]) and metrics[k] >= 0 for k in ("LGR_v_zero", "LGR_v_expert", "LGR_z_zero", "LGR_z_expert"))
    assert np.isfinite(evaluations["LGR_v_zero"]).all() and np.isfinite(evaluations["LGR_z_expert"]).all()
    assert "zero-action policy" in printed.stdout and "expert" in printed.stdout
    # An mp4 of a MuJoCo env, rendered offscreen.
    video = tmp_path / "cheetah.mp4"
    run("sb3_vgcrl.enjoy", "--env", "HalfCheetah-v4", "-f", str(tmp_path), "--sweep", "2", "-n", "5",
        "--video", str(video))
    assert video.stat().st_size > 1000


def test_plot_curves_and_skills(trained, tmp_path):
    runs = trained / "vgcrl_sac"
    curves = tmp_path / "curves.png"
    # c: a folder above the run folders (as a sweep's trial folder) stands for the runs below it
    run("sb3_vgcrl.plot", "curves", f"a={runs}/{ENV}_1", f"b={runs}/{ENV}_*", f"c={trained}", "-o", str(curves))
    assert curves.stat().st_size > 5000
    iqm = tmp_path / "iqm.png"
    run("sb3_vgcrl.plot", "curves", f"b={runs}/{ENV}_*", "-o", str(iqm), "--aggregate", "iqm", "--metrics", "F", "LGR_z")
    assert iqm.stat().st_size > 5000
    skills = tmp_path / "skills.png"
    run("sb3_vgcrl.plot", "skills", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--sweep", "4",
        "--episode-steps", "30", "-o", str(skills))
    assert skills.stat().st_size > 5000
    bad = run("sb3_vgcrl.plot", "curves", str(tmp_path / "none_*"), "-o", str(curves), check=False)
    assert bad.returncode == 2 and "no run folder with an evaluations.npz matches" in bad.stderr


@pytest.mark.parametrize("command, args, message", [
    ("sb3_vgcrl.enjoy", ["--z", "5,-7", "-n", "3"], "--z: 5,-7 is outside the prior's support, the box [-1, 1]^2"),
    ("sb3_vgcrl.enjoy", ["--n-episodes", "-1"], "--n-episodes: must be"),
    ("sb3_vgcrl.evaluate", ["--json", "{folder}"], "is a folder; give the path of a file to write"),
])
def test_bad_inputs_to_a_trained_run_get_one_line_and_exit_2(trained, tmp_path, command, args, message):
    args = [a.replace("{folder}", str(tmp_path)) for a in args]
    before = sorted(p.name for p in trained.rglob("*"))
    result = run(command, "--env", ENV, "-f", str(trained), *args, check=False)
    assert result.returncode == 2 and message in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in trained.rglob("*")) == before, "nothing written"


def test_rl_zoo_flags_load_last_checkpoint_gym_packages_and_P(trained, tmp_path):
    out = tmp_path / "m.json"
    run("sb3_vgcrl.evaluate", "--env", ENV, "-f", str(trained), "--exp-id", "1", "--load-last-checkpoint", "--gym-packages", "json",
        "--n-episodes", "2", "--json", str(out))
    assert json.loads(out.read_text())["settings"]["model"].endswith("rl_model_400_steps.zip")
    bad = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--gym-packages", "no_such_module_xyz", check=False)
    assert bad.returncode == 2 and "--gym-packages: cannot import 'no_such_module_xyz'" in bad.stderr
    both = run("sb3_vgcrl.enjoy", "--env", ENV, "-f", str(trained), "--load-best", "--load-last-checkpoint", check=False)
    assert both.returncode == 2 and "give one of --load-best, --load-checkpoint, --load-last-checkpoint" in both.stderr
    from sb3_vgcrl.zoo.train import build_parser

    assert build_parser().parse_args(["--env", ENV, "-P"]).progress
