"""Matmul FLOPs per SAC gradient step of VGCRL-SAC against SB3 SAC+HER, and the throughput ratio they allow.

throughput.py's models (same env, settings and warm-up) each take gradient steps under torch's
``FlopCounterMode``, which counts the FLOPs of every matrix product (``mm``, ``addmm``, ``bmm``, forward
and backward); elementwise ops are not counted (they are memory-bound, and SB3's losses need them all).
VGCRL-SAC's step holds SAC's own products plus q's (its forwards on the reached and hindsight states,
its backward). The rate of this core's best matmul of the layers' shape (batch 256, 256x256, one torch
thread, the fastest of many) turns FLOPs into milliseconds, and with a committed throughput result
(``--throughput``: SB3's ms per env step, and VGCRL-SAC's ms per env step outside its update) gives the
highest ratio VGCRL-SAC / SB3 SAC+HER that any implementation of the same products could reach on
this core: one whose update ran every product at that best rate and did nothing else.

    python benchmarks/flops.py --max-episode-steps 100 --buffer-size 5000 \\
        --throughput benchmarks/results/throughput_short-episodes_default.json --out benchmarks/results/flops_short-episodes_default.json
"""

import argparse
import json
import pathlib
import sys
import time
import warnings
from typing import Dict

import numpy as np
import torch as th
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from throughput import add_model_arguments, build  # noqa: E402


def update_flops(kind: str, args: argparse.Namespace, steps: int = 5) -> float:
    """Mean matmul FLOPs per gradient step of ``kind``'s model over ``steps`` steps."""
    model = build(kind, args, seed=0)
    model.learn(args.warmup)  # random actions until learning_starts
    model.train(gradient_steps=1, batch_size=args.batch_size)  # first step: optimizer states made
    counter = FlopCounterMode(display=False)
    with counter:
        model.train(gradient_steps=steps, batch_size=args.batch_size)
    return counter.get_total_flops() / steps


def best_matmul_gflops(batch: int = 256, width: int = 256, repeats: int = 2000) -> float:
    """GFLOP/s of this core's fastest ``addmm`` of a hidden layer's shape (the fastest of ``repeats``)."""
    x, w, b = th.randn(batch, width), th.randn(width, width), th.randn(width)
    out = th.empty(batch, width)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        th.addmm(b, x, w, out=out)
        best = min(best, time.perf_counter() - start)
    return 2 * batch * width * width / best / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(parser)
    parser.add_argument("--throughput", type=pathlib.Path, default=None,
                        help="a throughput.py result of the same settings, for the ratio bound")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    th.set_num_threads(1)

    flops = {kind: update_flops(kind, args) for kind in ("sac", "vgcrl_sac")}
    gflops = best_matmul_gflops(args.batch_size)
    result: Dict[str, object] = {
        **run_metadata(), "torch_threads": 1, "settings": {k: str(v) if isinstance(v, pathlib.Path) else v
                                                                    for k, v in vars(args).items()},
        "mflop_per_gradient_step": {kind: round(value / 1e6, 2) for kind, value in flops.items()},
        "vgcrl_over_sac_flops": round(flops["vgcrl_sac"] / flops["sac"], 4),
        "best_matmul_gflops": round(gflops, 2),
        "ms_at_best_rate": {kind: round(value / gflops / 1e6, 3) for kind, value in flops.items()},
    }
    print(f"MFLOP per gradient step: SB3 SAC+HER {flops['sac'] / 1e6:.1f}, VGCRL-SAC {flops['vgcrl_sac'] / 1e6:.1f} "
          f"({flops['vgcrl_sac'] / flops['sac']:.3f}x); best matmul {gflops:.1f} GFLOP/s -> "
          f"{flops['sac'] / gflops / 1e6:.2f} and {flops['vgcrl_sac'] / gflops / 1e6:.2f} ms")
    if args.throughput is not None:
        measured = json.loads(args.throughput.read_text())
        parts = measured["ms_per_env_step_by_part"]
        sac_ms = float(np.median([1e3 / r for r in measured["env_steps_per_s"]["sac_her_fixed_reward"]]))
        vgcrl_ms = [1e3 / r for r in measured["env_steps_per_s"]["vgcrl_sac"]]
        outside = float(np.median([total - p["sac.train (incl. sample)"] for total, p in zip(vgcrl_ms, parts["vgcrl_sac"])]))
        floor = flops["vgcrl_sac"] / gflops / 1e6 + outside
        result["bound"] = {
            "throughput_result": str(args.throughput),
            "sac_her_ms_per_env_step": round(sac_ms, 3),
            "vgcrl_ms_per_env_step_outside_update": round(outside, 3),
            "vgcrl_ms_per_env_step_floor": round(floor, 3),
            "highest_ratio": round(sac_ms / floor, 4),
            "measured_ratio_median": float(np.median(measured["ratio_per_repeat"])),
        }
        print(f"with {args.throughput}: SB3 SAC+HER {sac_ms:.2f} ms per env step; VGCRL-SAC outside its update "
              f"{outside:.2f} ms, so at best {floor:.2f} ms: the highest ratio is {sac_ms / floor:.3f} "
              f"(measured {result['bound']['measured_ratio_median']:.3f})")  # type: ignore[index]
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
