"""The package functions one gradient step of ``VGCRLSAC.train`` runs, in order of first call (``sys.setprofile``):
how many calls, distinct functions (comprehensions included), modules and changes of module.

    OMP_NUM_THREADS=1 python benchmarks/step_trace.py [--spectral-norm 2.0] [--out trace.txt]
"""

import argparse
import pathlib
import sys

import gymnasium as gym
import torch as th

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper
from sb3_vgcrl.atomic import atomic_open


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spectral-norm", type=float, default=0.0)
    parser.add_argument("--out", type=pathlib.Path, default=None, help="also write the trace here")
    args = parser.parse_args()
    th.set_num_threads(1)
    env = LatentGoalWrapper(gym.make("HalfCheetah-v4", max_episode_steps=50), prior="uniform", latent_dim=2)
    model = VGCRLSAC("MultiInputPolicy", env, seed=0, device="cpu", learning_starts=100, buffer_size=2000,
                     batch_size=64, spectral_norm=args.spectral_norm)
    model.learn(150)  # buffer filled, optimisers warm: the traced step is a steady one
    calls = []

    def profile(frame, event, _arg):
        module = frame.f_globals.get("__name__", "")
        if event == "call" and module.startswith("sb3_vgcrl"):
            calls.append((module, frame.f_code.co_qualname))

    sys.setprofile(profile)
    model.train(1, 64)
    sys.setprofile(None)
    functions = list(dict.fromkeys(calls))
    modules = list(dict.fromkeys(module for module, _ in calls))
    changes = sum(a[0] != b[0] for a, b in zip(calls, calls[1:]))
    lines = [f"spectral_norm {args.spectral_norm}: {len(calls)} calls, {len(functions)} distinct functions, "
             f"{len(modules)} modules, {changes} changes of module",
             "modules, in order of first call: " + ", ".join(modules),
             *(f"  {module}.{name}" for module, name in functions)]
    print("\n".join(lines))
    if args.out is not None:
        with atomic_open(args.out, "w") as file:
            file.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
