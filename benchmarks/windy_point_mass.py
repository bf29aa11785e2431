"""Windy PointMass: fixed-variance GCRL against adaptive-variance GCRL (appendix D.1).

Both use q = N(g, sigma^2) with the identity mapping (g = the N positions, no tanh); the
fixed variant keeps sigma = 1, the adaptive one learns sigma(g) per dimension. After
training, the deterministic policy runs on latents from the prior; per dimension we report
the wind range R_i, q's std averaged over the visited states, and how close the policy
brings that dimension to its goal (mean |x_i - z_i| over the last 10 % of each episode),
plus F. Results: ``benchmarks/results/windy_point_mass.json`` and ``.png``.

    python benchmarks/windy_point_mass.py --steps-2d 12000 --steps-10d 25000
"""

import argparse
import json
import pathlib
import sys
import time
import warnings

import gymnasium as gym
import numpy as np
import torch as th

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402

import sb3_vgcrl  # noqa: E402,F401  (registers the envs)
from sb3_vgcrl import VGCRLSAC, LatentGoalWrapper  # noqa: E402
from sb3_vgcrl.metrics import intrinsic_objective, rollout  # noqa: E402

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
VARIANTS = {
    "fixed-variance GCRL": dict(family="gaussian", std="fixed", mapping="identity", tanh=False),
    "adaptive-variance GCRL": dict(family="gaussian", std="learned", mapping="identity", tanh=False),
}


def make_env(env_id: str, n_dims: int):
    return lambda: LatentGoalWrapper(gym.make(env_id), latent_dim=n_dims, goal_indices=list(range(n_dims)))


def run_variant(env_id: str, n_dims: int, posterior: dict, steps: int, seed: int, n_eval: int) -> dict:
    start = time.time()
    model = VGCRLSAC("MultiInputPolicy", make_env(env_id, n_dims)(), posterior=posterior, learning_starts=1000,
                     seed=seed, replay_buffer_kwargs=dict(relabel_latent="mode"), device="cpu")
    model.learn(steps)
    train_seconds = time.time() - start
    latents = np.stack([model.prior.sample_numpy(np.random.default_rng(seed + i)) for i in range(n_eval)])
    episodes = rollout(model, make_env(env_id, n_dims), latents, seed=seed + 1000)
    goals = np.concatenate(episodes.goals)
    with th.no_grad():
        std = model.posterior.stddev(th.as_tensor(goals)).mean(0).numpy()
    tail = [g[-max(1, len(g) // 10):] for g in episodes.goals]
    error = np.mean([np.abs(t - z).mean(0) for t, z in zip(tail, latents)], axis=0)
    return {
        "F": intrinsic_objective(episodes, model.posterior, model.prior),
        "q_std_per_dim": std.tolist(),
        "goal_error_per_dim": error.tolist(),
        "train_seconds": round(train_seconds, 1),
        "timesteps": steps,
    }


def plot(results: dict, out: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(results), figsize=(6 * len(results), 7), squeeze=False)
    for col, (env_id, entry) in enumerate(results.items()):
        wind = np.array(entry["wind"])
        dims = np.arange(len(wind))
        for row, (key, label) in enumerate([("q_std_per_dim", "std of q (mean over visited states)"),
                                            ("goal_error_per_dim", "|x_i - z_i| (last 10 % of steps)")]):
            ax = axes[row, col]
            for k, (variant, values) in enumerate(entry["variants"].items()):
                ax.bar(dims + (k - 0.5) * 0.4, values[key], width=0.4, label=f"{variant} (F = {values['F']:.2f})")
            ax.set_xticks(dims, [f"{i}\nR={r:g}" for i, r in zip(dims, wind)], fontsize=7)
            ax.set(title=f"{env_id}: {label}", xlabel="dimension and wind range")
            ax.grid(alpha=0.3, axis="y")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps-2d", type=int, default=12000)
    parser.add_argument("--steps-10d", type=int, default=25000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-eval", type=int, default=20, help="evaluation episodes (latents from the prior)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS / "windy_point_mass.json")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    if args.threads > 0:
        th.set_num_threads(args.threads)
    start = time.time()
    results = {}
    for env_id, n_dims, steps in [("WindyPointMass2D-v0", 2, args.steps_2d), ("WindyPointMass10D-v0", 10, args.steps_10d)]:
        wind = gym.make(env_id).unwrapped.wind.tolist()
        results[env_id] = {"wind": wind, "variants": {}}
        for variant, posterior in VARIANTS.items():
            entry = run_variant(env_id, n_dims, posterior, steps, args.seed, args.n_eval)
            results[env_id]["variants"][variant] = entry
            print(f"{env_id} {variant}: F = {entry['F']:.3f}, {entry['train_seconds']:.0f} s", flush=True)
            print("  dim  R_i   q std   |x_i - z_i|")
            for i, r in enumerate(wind):
                print(f"  {i:>3} {r:>5g} {entry['q_std_per_dim'][i]:>7.3f} {entry['goal_error_per_dim'][i]:>9.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    payload = {**run_metadata(), "wall_seconds": round(time.time() - start, 1), "results": results}
    args.out.write_text(json.dumps(payload, indent=2) + "\n")
    plot(results, args.out.with_suffix(".png"))
    print(f"results: {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
