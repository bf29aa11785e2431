"""The throughput benchmarks run end to end on a tiny budget (they share throughput.build's settings), and
``reevaluate_lgr.py`` and ``q_diagnostics.py`` on a tiny run."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

BENCHMARKS = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"
TINY = ["--warmup", "150", "--batch-size", "16", "--buffer-size", "1000", "--max-episode-steps", "50"]


def _run(script: str, *args: str) -> str:
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *TINY, *args], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.slow
def test_throughput_update_parts_and_flops_run_on_a_tiny_budget(tmp_path):
    _run("throughput.py", "--steps", "4", "--chunk", "2", "--repeats", "1", "--threads", "1", "--out", str(tmp_path / "t.json"))
    throughput = json.loads((tmp_path / "t.json").read_text())
    assert set(throughput["env_steps_per_s"]) == {"sac_her_fixed_reward", "sac_dict_buffer", "vgcrl_sac"}
    assert "total" in _run("update_parts.py", "--steps", "4", "--chunk", "2", "--repeats", "1")
    _run("flops.py", "--throughput", str(tmp_path / "t.json"), "--out", str(tmp_path / "f.json"))
    flops = json.loads((tmp_path / "f.json").read_text())
    # q's forwards and backward on top of SAC's products, less the critics' weight gradients SB3's actor step
    # computes and drops: 1.084x at batch 256 (benchmarks/results/flops_*.json), 1.082x at 16 (every product
    # is linear in the batch)
    assert flops["mflop_per_gradient_step"]["sac"] > 0 and 1.0 < flops["vgcrl_over_sac_flops"] < 1.2
    assert flops["bound"]["highest_ratio"] > 0 and flops["best_matmul_gflops"] > 0


@pytest.mark.slow
def test_reevaluate_lgr_reproduces_a_runs_evaluations_and_leaves_nan_without_a_checkpoint(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    trained = subprocess.run([sys.executable, "-m", "sb3_vgcrl.train", "--env", "HalfCheetah-v4", "-n", "300", "-f", str(tmp_path),
                              "--eval-freq", "150", "--eval-episodes", "2", "--save-freq", "150", "--verbose", "0",
                              "--env-kwargs", "max_episode_steps:50", "-params", "learning_starts:100", "batch_size:16",
                              "policy_kwargs:dict(net_arch=[32, 32])"], env=env, timeout=300, capture_output=True, text=True)
    assert trained.returncode == 0, trained.stderr[-2000:]
    run = tmp_path / "vgcrl_sac" / "HalfCheetah-v4_1"

    def reevaluate(*args: str) -> None:
        done = subprocess.run([sys.executable, str(BENCHMARKS / "reevaluate_lgr.py"), str(run / "evaluations.npz"),
                               "--models", str(tmp_path), "--env", "HalfCheetah-v4", "--target-states", "HalfCheetah-v4",
                               "-o", str(tmp_path / "out.npz"), *args], capture_output=True, text=True, env=env, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]

    # on the set the run was evaluated on, every evaluation comes back as recorded (asserted inside with --check)
    reevaluate("--check")
    recorded, redone = np.load(run / "evaluations.npz"), np.load(tmp_path / "out.npz")
    for key in ("LGR_v", "LGR_z", "LGR_v_zero", "LGR_v_expert", "LGR_z_zero", "LGR_z_expert"):
        np.testing.assert_allclose(redone[key], recorded[key], rtol=1e-5, err_msg=key)
    np.testing.assert_array_equal(redone["F"], recorded["F"])
    np.testing.assert_array_equal(redone["LGR_reevaluated"], [1, 1])
    assert str(redone["LGR_target_states"]) == "HalfCheetah-v4"
    # without the checkpoints: NaN where none is left, the final model for the last evaluation
    for step in (150, 300):
        (run / f"rl_model_{step}_steps.zip").unlink()
    reevaluate()
    redone = np.load(tmp_path / "out.npz")
    assert np.isnan(redone["LGR_v"][0]) and np.isfinite(redone["LGR_v"][1])
    np.testing.assert_array_equal(redone["LGR_reevaluated"], [0, 2])
    # q_diagnostics.py on the same run (its final model)
    done = subprocess.run([sys.executable, str(BENCHMARKS / "q_diagnostics.py"), str(run), "--latents", "4",
                           "--steps", "20", "--out", str(tmp_path / "q.json")], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    (row,) = json.loads((tmp_path / "q.json").read_text())["results"]
    assert row["env"] == "HalfCheetah-v4" and row["num_timesteps"] == 300 and row["episodes"] == 4
    assert row["steps"] == 4 * 20  # max_episode_steps 50: every episode runs its 20 steps
    assert len(row["q_std"]) == len(row["q_mean_spread"]) == len(row["z_vs_mode_corr"]) == 2
    assert all(0.3 - 1e-4 <= s <= 10 + 1e-4 for s in row["q_std"])  # SPEC's clip of the learned std
    assert all(-1 <= c <= 1 for c in row["z_vs_mode_corr"]) and row["displacement"] >= 0
    assert np.isfinite(row["F"])


@pytest.mark.slow
def test_ant_coverage_counts_cells_of_random_untrained_and_given_runs(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    trained = subprocess.run([sys.executable, "-m", "sb3_vgcrl.train", "--env", "Ant-v4", "-n", "40", "-f", str(tmp_path),
                              "--eval-freq", "-1", "--save-freq", "20", "--verbose", "0"], env=env, timeout=300,
                             capture_output=True, text=True)
    assert trained.returncode == 0, trained.stderr[-2000:]
    out = tmp_path / "results" / "coverage.json"
    done = subprocess.run([sys.executable, str(BENCHMARKS / "ant_coverage.py"), str(tmp_path / "vgcrl_sac" / "Ant-v4_1"),
                           "--trajectories", "3", "--steps", "20", "--checkpoints", "20", "--out", str(out),
                           "--plot", str(tmp_path / "coverage.png")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    written = json.loads(out.read_text())
    assert [row["policy"] for row in written["results"][:2]] == ["random actions", "untrained preset policy"]
    checkpoint, final = written["results"][2:]
    assert checkpoint["policy"] == final["policy"] and final["policy"].endswith("Ant-v4_1")
    assert (checkpoint["checkpoint"], checkpoint["num_timesteps"], final["num_timesteps"]) == (20, 20, 40)
    assert "checkpoint" not in final
    assert (tmp_path / "coverage.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for row in written["results"]:
        # 20 steps from a reset near the origin move the torso well under a metre: only the 4 unit cells about it
        assert (row["trajectories"], row["steps"]) == (3, 20) and 1 <= row["cells"] <= 4
        assert 0 <= row["distance"] <= row["distance_max"] < 1.5
    assert written["meta"]["commit"] and not list(out.parent.glob("*.tmp*"))  # written whole, by rename


def test_step_trace_names_the_modules_one_gradient_step_runs(tmp_path):
    out = tmp_path / "trace.txt"
    done = subprocess.run([sys.executable, str(BENCHMARKS / "step_trace.py"), "--spectral-norm", "2.0", "--out", str(out)],
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"})
    assert done.returncode == 0, done.stderr[-2000:]
    lines = out.read_text().splitlines()
    assert lines == done.stdout.splitlines()
    modules = lines[1].split(": ", 1)[1].split(", ")
    assert modules[0] == "sb3_vgcrl.vgcrl_sac" and {"sb3_vgcrl.buffer", "sb3_vgcrl.spectral_norm"} <= set(modules)
    assert lines[2] == "  sb3_vgcrl.vgcrl_sac.VGCRLSAC.train" and len(lines) - 2 == int(lines[0].split(", ")[1].split()[0])
