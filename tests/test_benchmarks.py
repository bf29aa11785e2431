"""The throughput benchmarks run end to end on a tiny budget (they share throughput.build's settings)."""

import json
import os
import pathlib
import subprocess
import sys

BENCHMARKS = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"
TINY = ["--warmup", "150", "--batch-size", "16", "--buffer-size", "1000", "--max-episode-steps", "50"]


def _run(script: str, *args: str) -> str:
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *TINY, *args], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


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
