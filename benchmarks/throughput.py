"""Env-steps/s of VGCRL-SAC against plain SB3 SAC, same env and settings, in one process.

Plain SAC uses SB3's own HerReplayBuffer on the same LatentGoalWrapper with a fixed
reward (``compute_reward`` returns 0), so the ratio isolates what VGCRL adds on SAC's hot
path: the step reward, P-HER with recomputed rewards, and the posterior's updates.
A third model, SB3 SAC with its plain DictReplayBuffer (no relabelling) on the same env, is the
floor of what SB3 costs.
Both are timed after the same warm-up (random actions until ``learning_starts``) and
trained in alternating chunks, so drifts in machine speed hit both. SB3's HER relabels z with g, so
the goal features are ``--goal-indices`` (as many as ``--latent-dim``) for both.

    python benchmarks/throughput.py --env HalfCheetah-v4 --steps 2000 --repeats 3
    python benchmarks/throughput.py --spectral-norm 2.0                  # the paper's c
    python benchmarks/throughput.py --objective metra                    # METRA's phi instead of q

Defaults are VGCRLSAC's and LatentGoalWrapper's (learned diagonal std, no spectral norm,
q trained on SAC's batch, step rewards reported per episode); ``--step-reward step``
measures the per-step reward instead.
"""

import argparse
import collections
import json
import pathlib
import sys
import time
import warnings
from typing import Tuple

import gymnasium as gym
import numpy as np
import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from stable_baselines3 import SAC  # noqa: E402
from stable_baselines3.her import HerReplayBuffer  # noqa: E402

from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper  # noqa: E402
from sb3_vgcrl.atomic import atomic_open  # noqa: E402


class FixedRewardWrapper(LatentGoalWrapper):
    """The same wrapper with a constant reward and no step reward (``step_reward="off"``, so it needs
    no q): the plain-SAC baseline's env."""

    def __init__(self, env, **kwargs):
        super().__init__(env, step_reward="off", **kwargs)

    def compute_reward(self, achieved_goal, desired_goal, info):
        return np.zeros(np.asarray(achieved_goal).shape[:-1], dtype=np.float32)


KINDS = ("sac", "sac_dict", "vgcrl_sac")


def settings(args: argparse.Namespace, seed: int) -> Tuple[dict, dict, dict, dict]:
    """The settings every model of these benchmarks shares: SAC's, HER's, the wrapper's and ``gym.make``'s."""
    common = dict(batch_size=args.batch_size, buffer_size=args.buffer_size, learning_starts=args.warmup,
                  train_freq=1, gradient_steps=1, seed=seed, device="cpu")
    her = dict(n_sampled_goal=4, goal_selection_strategy="future")
    wrapper = dict(prior="uniform", latent_dim=len(args.goal_indices), goal_indices=args.goal_indices)
    make = dict(max_episode_steps=args.max_episode_steps) if args.max_episode_steps else {}
    return common, her, wrapper, make


def build(kind: str, args: argparse.Namespace, seed: int):
    common, her, wrapper, make = settings(args, seed)
    if kind == "sac":
        env = FixedRewardWrapper(gym.make(args.env, **make), **wrapper)
        return SAC("MultiInputPolicy", env, replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=her, **common)
    if kind == "sac_dict":
        return SAC("MultiInputPolicy", FixedRewardWrapper(gym.make(args.env, **make), **wrapper), **common)
    if getattr(args, "objective", "vgcrl") == "metra":  # METRA's phi instead of q; no relabelling (its floor: sac_dict)
        env = LatentGoalWrapper(gym.make(args.env, **make), step_reward=args.step_reward, **{**wrapper, "prior": "sphere"})
        return VGCRLSAC("MultiInputPolicy", env, objective="metra", metra=dict(hidden_sizes=tuple(args.metra_hidden)),
                        **common)
    env = LatentGoalWrapper(gym.make(args.env, **make), step_reward=args.step_reward, **wrapper)
    return VGCRLSAC("MultiInputPolicy", env, posterior=dict(family="gaussian", std=args.std), spectral_norm=args.spectral_norm,
                    posterior_gradient_steps=1, posterior_batch_size=args.posterior_batch_size, replay_buffer_kwargs=her, **common)


def timed(obj, name: str, label: str, totals: dict) -> None:
    """Wrap ``obj.name`` so that its wall time adds up in ``totals[label]`` (seconds)."""
    method = getattr(obj, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        result = method(*args, **kwargs)
        totals[label] += time.perf_counter() - start
        return result

    setattr(obj, name, wrapper)


def measure(args: argparse.Namespace, seed: int):
    """Both models, built and warmed up alike, then trained in alternating chunks of
    ``--chunk`` env steps, so that drifts in machine speed (seconds to minutes on a shared
    host) hit both alike.

    :return: per kind, env-steps/s and the ms per env step spent in each part of the loop.
    """
    models, totals, elapsed = {}, {}, {}
    for kind in KINDS:
        model = models[kind] = build(kind, args, seed)
        model.learn(args.warmup)  # random actions, no updates yet
        parts = totals[kind] = collections.defaultdict(float)
        timed(model.replay_buffer, "sample", "buffer.sample", parts)
        timed(model, "train", "sac.train (incl. sample)", parts)
        timed(model.env, "step_wait", "env.step (incl. step reward)", parts)
        if isinstance(model, VGCRLSAC):
            timed(model.posterior_trainer, "step", "q's update (backward, Adam)", parts)
        elapsed[kind] = 0.0
    for _ in range(args.steps // args.chunk):
        for kind, model in models.items():
            start = time.perf_counter()
            model.learn(args.chunk, reset_num_timesteps=False)
            elapsed[kind] += time.perf_counter() - start
    steps = args.chunk * (args.steps // args.chunk)
    return {kind: (steps / elapsed[kind], {k: 1e3 * v / steps for k, v in totals[kind].items()}) for kind in KINDS}


def add_model_arguments(parser: argparse.ArgumentParser) -> None:
    """The settings :func:`build` reads (env, warm-up, buffer, q), shared by the benchmarks built on it."""
    parser.add_argument("--env", default="HalfCheetah-v4")
    parser.add_argument("--warmup", type=int, default=1100, help="learning_starts: untimed random steps")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--goal-indices", type=int, nargs="+", default=[0, 8],
                        help="observation indices of g; G = their number (HalfCheetah: torso z, x velocity)")
    parser.add_argument("--std", default="learned", choices=["fixed", "learned", "full"], help="q's std (gaussian)")
    parser.add_argument("--spectral-norm", type=float, default=0.0, help="q's Lipschitz scale c (0 = off, VGCRLSAC's default)")
    parser.add_argument("--posterior-batch-size", type=int, default=None,
                        help="q's own batch per update (default: q trains on SAC's batch)")
    parser.add_argument("--step-reward", default="episode", choices=["episode", "step", "off"],
                        help="what VGCRL's env reports as reward (LatentGoalWrapper's step_reward)")
    parser.add_argument("--max-episode-steps", type=int, default=None, help="episode length (default: the env's, 1000)")
    parser.add_argument("--objective", default="vgcrl", choices=["vgcrl", "metra"],
                        help="the VGCRL-SAC model's objective (metra: phi of --metra-hidden, z on the circle, no relabelling)")
    parser.add_argument("--metra-hidden", type=int, nargs="+", default=[1024, 1024], help="phi's hidden sizes (METRA's)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_model_arguments(parser)
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per model and repeat (one SAC gradient step each)")
    parser.add_argument("--chunk", type=int, default=250, help="env steps per turn when the two models alternate")
    parser.add_argument("--repeats", type=int, default=3, help="fresh pairs of models (seeds 0, 1, ...)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's, one per core)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="write the result as JSON here")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    if args.threads:
        th.set_num_threads(args.threads)

    rates = {kind: [] for kind in KINDS}
    parts = {kind: [] for kind in KINDS}
    for repeat in range(args.repeats):
        for kind, (rate, breakdown) in measure(args, seed=repeat).items():
            rates[kind].append(rate)
            parts[kind].append(breakdown)
            detail = ", ".join(f"{k} {v:.2f}" for k, v in breakdown.items())
            print(f"repeat {repeat}: {kind:10s} {rate:7.2f} env-steps/s  (ms per env step: {detail})", flush=True)
    medians = {kind: float(np.median(rates[kind])) for kind in KINDS}
    ratios = {base: [v / s for s, v in zip(rates[base], rates["vgcrl_sac"])] for base in ("sac", "sac_dict")}
    result = {
        **run_metadata(),
        "settings": {k: v for k, v in vars(args).items() if k != "out"},
        "env_steps_per_s": {"sac_her_fixed_reward": rates["sac"], "sac_dict_buffer": rates["sac_dict"], "vgcrl_sac": rates["vgcrl_sac"]},
        "ms_per_env_step_by_part": parts,
        "median": medians,
        "ratio_per_repeat": ratios["sac"],
        "median_ratio": float(np.median(ratios["sac"])),
        "ratio_to_sac_dict_per_repeat": ratios["sac_dict"],
        "median_ratio_to_sac_dict": float(np.median(ratios["sac_dict"])),
        "target_ratio": 1.0 if args.spectral_norm > 0 else 1.1,
    }
    print(f"median env-steps/s: SAC+HER {medians['sac']:.2f}, SAC+DictReplayBuffer {medians['sac_dict']:.2f}, "
          f"VGCRL-SAC {medians['vgcrl_sac']:.2f}; VGCRL-SAC / SAC+HER per repeat "
          f"{', '.join(f'{r:.3f}' for r in ratios['sac'])}, median {result['median_ratio']:.3f} "
          f"(target >= {result['target_ratio']}); / SAC+DictReplayBuffer median {result['median_ratio_to_sac_dict']:.3f}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(args.out, "w") as file:
            file.write(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
