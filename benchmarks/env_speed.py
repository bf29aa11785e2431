"""Steps per second of the Windy PointMass envs on one core (target: 20,000 or more).

    python benchmarks/env_speed.py --steps 50000
"""

import argparse
import json
import pathlib
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402

import sb3_vgcrl  # noqa: E402,F401  (registers the envs)


def steps_per_second(env, steps: int) -> float:
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path(__file__).resolve().parent / "results" / "env_speed.json")
    args = parser.parse_args()
    rates = {}
    for env_id in ("WindyPointMass2D-v0", "WindyPointMass10D-v0"):
        env = gym.make(env_id)
        rates[env_id] = {"gym.make (with wrappers)": steps_per_second(env, args.steps),
                         "unwrapped": steps_per_second(env.unwrapped, args.steps)}
        print(env_id, {k: round(v) for k, v in rates[env_id].items()}, "steps/s")
    args.out.write_text(json.dumps({**run_metadata(), "steps": args.steps, "steps_per_second": rates,
                                    "target": 20000}, indent=2) + "\n")


if __name__ == "__main__":
    main()
