"""rl-zoo3's habits of the command line (issue 46, items 3 and 4)."""

import os
import pathlib
import subprocess
import sys

from sb3_vgcrl.zoo import enjoy

LOGS = pathlib.Path(__file__).resolve().parent / "data" / "logs_2cad57b"


def test_enjoy_counts_n_in_env_steps_and_takes_no_render(capsys):
    """rl_zoo3's ``enjoy -n`` is the number of env steps in all; ``--no-render`` is taken (no window opens here)."""
    assert enjoy.main(["-f", str(LOGS), "--env", "WindyPointMass2D-v0", "-n", "150", "--no-render",
                       "--n-episodes", "3", "--device", "cpu"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(row[-1]) for row in rows] == [100, 50], "one whole 100-step episode, then 50 steps, then stop"


def test_upstream_warnings_come_once_per_process():
    """MuJoCo's settotalmass warning (every v4 XML compiled) once, Gymnasium's v4 deprecation replaced by one
    note of ours per env id: a short HalfCheetah run printed them 35 and 2 times."""
    code = ("from sb3_vgcrl import make_env\n"
            "make_env('HalfCheetah-v4', n_envs=3); make_env('HalfCheetah-v4'); make_env('Ant-v4')\n")
    result = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert result.returncode == 0, result.stderr
    assert result.stderr.count("settotalmass") == 1, result.stderr
    assert "out of date" not in result.stderr, result.stderr
    assert result.stderr.count("note: HalfCheetah-v4 is an older version of HalfCheetah") == 1
    assert result.stderr.count("note: Ant-v4 is an older version of Ant") == 1


def test_sb3s_constructor_forms_build_the_presets_env(capsys):
    """SB3 takes an env id or a plain Gymnasium env; VGCRLSAC builds from them what train --env trains on, and
    says so in one line. An EvalCallback on the preset's env (what the error suggests) fits the model."""
    import gymnasium as gym
    from stable_baselines3.common.callbacks import EvalCallback

    from sb3_vgcrl import VGCRLSAC, make_env

    env_id = "WindyPointMass2D-v0"
    preset = make_env(env_id).observation_space
    small = dict(learning_starts=100, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[16]))
    by_id = VGCRLSAC("MultiInputPolicy", env_id, verbose=1, seed=0, **small)
    assert by_id.observation_space == preset
    assert f"VGCRLSAC: built the preset's env for '{env_id}', as sb3_vgcrl.make_env('{env_id}') does" \
        in capsys.readouterr().out
    by_env = VGCRLSAC("MultiInputPolicy", gym.make(env_id), verbose=1, **small)
    assert by_env.observation_space == preset
    assert f"VGCRLSAC: wrapped {env_id} as its preset does: LatentGoalWrapper(" in capsys.readouterr().out
    by_id.learn(220, callback=EvalCallback(make_env(env_id), eval_freq=200, n_eval_episodes=1, verbose=0))
    assert by_id.num_timesteps == 220


def test_the_fix_the_unwrapped_env_error_suggests_works():
    import re

    import pytest
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_vgcrl import VGCRLSAC

    with pytest.raises(ValueError, match=r"give the env id, VGCRLSAC\(policy, 'Pendulum-v1'\)") as error:
        VGCRLSAC("MultiInputPolicy", make_vec_env("Pendulum-v1"))
    suggested = re.search(r"VGCRLSAC\(policy, ('[^']+')\)", str(error.value)).group(1)
    model = VGCRLSAC("MultiInputPolicy", eval(suggested), learning_starts=300, buffer_size=1000)  # noqa: S307
    assert model.env.num_envs == 1 and model.prior is not None
