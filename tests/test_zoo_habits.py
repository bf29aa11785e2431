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
