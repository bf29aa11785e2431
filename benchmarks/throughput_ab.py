"""Env-steps/s of two versions of VGCRL-SAC and of SB3 SAC + HerReplayBuffer, all in one process.

``benchmarks/throughput.py`` measures one version against SB3; comparing two versions took two processes, run
one after the other, and on a shared machine their ratios differed by more than the change could explain.
Here the older version is a copy of its ``sb3_vgcrl`` under another name (``--before``: a checkout's
package folder, copied and renamed ``sb3_vgcrl_before``), so that the three models alternate chunks of env
steps in one process and every drift of the machine hits all three alike.

    python benchmarks/throughput_ab.py --before <worktree of 6272b04>/sb3_vgcrl --spectral-norm 2.0 \
        --max-episode-steps 100 --buffer-size 5000 --threads 1 --repeats 3 --out after_vs_before.json
"""

import argparse
import importlib
import json
import pathlib
import re
import shutil
import sys
import tempfile
import time
import warnings

import gymnasium as gym
import numpy as np
import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from throughput import add_model_arguments, build, settings  # noqa: E402

from sb3_vgcrl.atomic import atomic_open  # noqa: E402


def import_before(package: pathlib.Path) -> object:
    """``package`` (an ``sb3_vgcrl`` folder) copied to a temporary folder as ``sb3_vgcrl_before`` and imported."""
    root = pathlib.Path(tempfile.mkdtemp(prefix="ab_"))
    copy = root / "sb3_vgcrl_before"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    for path in copy.rglob("*.py"):
        path.write_text(re.sub(r"\bsb3_vgcrl\b", "sb3_vgcrl_before", path.read_text()))
    sys.path.insert(0, str(root))
    return importlib.import_module("sb3_vgcrl_before")


def build_before(before: object, args: argparse.Namespace, seed: int):
    """The older version's VGCRLSAC with :func:`throughput.build`'s settings (its q's names as they were then)."""
    common, her, wrapper, make = settings(args, seed)
    env = before.LatentGoalWrapper(gym.make(args.env, **make), step_reward=args.step_reward, **wrapper)
    return before.VGCRLSAC("MultiInputPolicy", env, posterior=dict(family="gaussian", std=args.std),
                           spectral_norm=args.spectral_norm, disc_gradient_steps=1, disc_batch_size=args.posterior_batch_size,
                           replay_buffer_kwargs=her, **common)


def measure(args: argparse.Namespace, before: object, seed: int) -> dict:
    """The three models, warmed up alike, then trained in turns of ``--chunk`` env steps; env-steps/s each."""
    models = {"sac": build("sac", args, seed), "before": build_before(before, args, seed),
              "after": build("vgcrl_sac", args, seed)}
    elapsed = dict.fromkeys(models, 0.0)
    for model in models.values():
        model.learn(args.warmup)  # random actions, no updates yet
    for _ in range(args.steps // args.chunk):
        for kind, model in models.items():
            start = time.perf_counter()
            model.learn(args.chunk, reset_num_timesteps=False)
            elapsed[kind] += time.perf_counter() - start
    steps = args.chunk * (args.steps // args.chunk)
    return {kind: steps / seconds for kind, seconds in elapsed.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(parser)
    parser.add_argument("--before", type=pathlib.Path, required=True, help="the older version's sb3_vgcrl folder")
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per model and repeat")
    parser.add_argument("--chunk", type=int, default=250, help="env steps per turn")
    parser.add_argument("--repeats", type=int, default=3, help="fresh triples of models (seeds 0, 1, ...)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="write the result as JSON here")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    if args.threads:
        th.set_num_threads(args.threads)
    before = import_before(args.before)
    rates = {"sac": [], "before": [], "after": []}
    for repeat in range(args.repeats):
        for kind, rate in measure(args, before, seed=repeat).items():
            rates[kind].append(rate)
        print(f"repeat {repeat}: " + ", ".join(f"{k} {v[-1]:.2f}" for k, v in rates.items()) + " env-steps/s", flush=True)
    ratio = {kind: [v / s for v, s in zip(rates[kind], rates["sac"])] for kind in ("before", "after")}
    after_over_before = [a / b for a, b in zip(rates["after"], rates["before"])]
    result = {
        **run_metadata(),
        "settings": {k: str(v) if isinstance(v, pathlib.Path) else v for k, v in vars(args).items() if k != "out"},
        "env_steps_per_s": rates,
        "ratio_to_sac_her_per_repeat": ratio,
        "median_ratio_to_sac_her": {kind: float(np.median(r)) for kind, r in ratio.items()},
        "after_over_before_per_repeat": after_over_before,
        "median_after_over_before": float(np.median(after_over_before)),
    }
    print(f"VGCRL-SAC / SAC+HER median: before {result['median_ratio_to_sac_her']['before']:.3f}, after "
          f"{result['median_ratio_to_sac_her']['after']:.3f}; after / before per repeat "
          f"{', '.join(f'{r:.3f}' for r in after_over_before)}, median {result['median_after_over_before']:.3f}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(args.out, "w") as file:
            file.write(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
