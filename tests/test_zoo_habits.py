"""rl-zoo3's habits of the command line (issue 46, item 3)."""

import pathlib

from sb3_vgcrl.zoo import enjoy

LOGS = pathlib.Path(__file__).resolve().parent / "data" / "logs_2cad57b"


def test_enjoy_counts_n_in_env_steps_and_takes_no_render(capsys):
    """rl_zoo3's ``enjoy -n`` is the number of env steps in all; ``--no-render`` is taken (no window opens here)."""
    assert enjoy.main(["-f", str(LOGS), "--env", "WindyPointMass2D-v0", "-n", "150", "--no-render",
                       "--n-episodes", "3", "--device", "cpu"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.strip()[:1].isdigit()]
    assert [int(row[-1]) for row in rows] == [100, 50], "one whole 100-step episode, then 50 steps, then stop"
