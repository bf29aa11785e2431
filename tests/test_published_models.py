"""The published models still load and score as they did (issue 44, item 7): every model under
``benchmarks/results`` loads, and ``evaluate`` on three of them gives the numbers the code before the restructuring
gave (main at 76e03b5, the same commands, 2026-12-22), to float rounding."""

import json
import pathlib

import pytest

from sb3_vgcrl import VGCRLSAC
from sb3_vgcrl.zoo import evaluate

pytestmark = pytest.mark.slow

RESULTS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "results"
#: run folder, env and evaluate's flags; what ``evaluate --json`` wrote at 76e03b5 (less its settings) is in EXPECTED
CASES = {
    "maze": ("maze_fixed_start/PointMaze_Medium-v3_preset_s0", "PointMaze_Medium-v3", ["--n-episodes", "8"]),
    "cheetah": ("seeds_200k/HalfCheetah-v4_G2_learned+pher+sn_s0", "HalfCheetah-v4", ["--n-episodes", "3", "--n-targets", "3"]),
    "ant": ("ant/Ant-v4_G2_obs_s0", "Ant-v4", ["--n-episodes", "2", "--n-targets", "2"]),
}
EXPECTED = json.loads((pathlib.Path(__file__).resolve().parent / "data" / "published_evaluations.json").read_text())


def test_every_published_model_loads():
    models = sorted(p for p in RESULTS.rglob("*.zip") if p.parent.parent.name == "vgcrl_sac")
    assert len(models) >= 30
    for path in models:
        model = VGCRLSAC.load(path, device="cpu")
        assert model.num_timesteps > 0 and (model.posterior or model.representation).goal_dim > 0, path


@pytest.mark.parametrize("case", list(CASES))
def test_evaluate_gives_the_numbers_it_gave_before_the_restructuring(case, tmp_path):
    (folder, env_id, flags), expected = CASES[case], EXPECTED[case]
    out = tmp_path / "metrics.json"
    assert evaluate.main(["-f", str(RESULTS / folder), "--env", env_id, *flags, "--device", "cpu", "--json", str(out)]) == 0
    metrics = json.loads(out.read_text())
    metrics.pop("settings")
    # metrics added since (each run is one more number of the same episodes, or of episodes of its own): distance, and
    # in the maze zero-shot goal reaching (issue 47); random actions' beside coverage
    added = {"distance"} | ({"goal_distance", "goal_success"} if case == "maze" else set())
    if expected["coverage"] is not None:
        added |= {"coverage_random", "distance_random"}
        added |= {"coverage_fine_random", "goal_distance_random", "goal_success_random"} if case == "maze" else set()
    assert set(metrics) == set(expected) | added
    assert all(metrics[key] is not None and metrics[key] >= 0 for key in added if key.endswith("_random"))
    assert metrics["distance"] is None or metrics["distance"] >= 0.0
    if case == "maze":
        assert 0.0 <= metrics["goal_distance"] < 10.0 and 0.0 <= metrics["goal_success"] <= 1.0
    for key, value in expected.items():
        assert metrics[key] == (value if value is None or isinstance(value, int) else pytest.approx(value, rel=1e-6)), key
