"""Ant-v4 (or ``--env Humanoid-v4``) x-y coverage as METRA and LSD count it (issue 22, item 4): the distinct 1 x 1 cells of the torso's
x-y visited by ``--trajectories`` deterministic trajectories of ``--steps`` steps (and ``distance``: the mean over
them of the torso's x-y displacement from the first step to the last, m; ``distance_max`` the largest), their latents spread over
the prior (``sb3_vgcrl.priors.spread_latents``), for trained runs, for uniformly random actions and for the
untrained policy of the shipped preset (a ``train -n 1`` run: no gradient step).

    python benchmarks/ant_coverage.py benchmarks/results/seeds_200k/Ant-v4_G2_learned+pher+sn_s*/vgcrl_sac/Ant-v4_1 \\
        --out benchmarks/results/seeds_200k/ant_coverage.json

What differs from METRA's Ant (so that no one compares unlike numbers): METRA's observation holds the torso's
x-y (its ``AntEnv`` keeps it) and its skills read x-y from it; Ant-v4's observation here excludes x-y (Gymnasium's
default ``exclude_current_positions_from_observation=True``), and q reads the x-y from ``info`` (the preset's
``goal_info_keys``). The preset also runs without early termination (``terminate_when_unhealthy: false``) and
with Ant-v4's default 1000-step episodes and contact forces off; METRA's trajectories are 200 steps of its
own Ant (gym's old mujoco-py Ant with its own reset noise), which is why 200 steps are counted here too.
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
from typing import Any, Dict, List

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402
from maze_coverage import load_run_folder  # noqa: E402

from sb3_vgcrl.atomic import atomic_open  # noqa: E402
from sb3_vgcrl.envs import layouts  # noqa: E402
from sb3_vgcrl.metrics import RandomActions, coverage, distances_from_start, rollout  # noqa: E402
from sb3_vgcrl.priors import spread_latents  # noqa: E402
from sb3_vgcrl.zoo.runs import RunNotFound, load_run  # noqa: E402


def count(trained: Any, policy: Any, trajectories: int, steps: int, seed: int, env_id: str) -> Dict[str, Any]:
    latents = spread_latents(trained.model.prior, trajectories, seed)
    reached = rollout(policy, trained.make_env, latents, seed=seed, max_steps=steps,
                      position_keys=layouts.position_keys(env_id))
    # how far each skill takes the torso: |p_T - p_1| in the x-y plane (p_1: after the first step), m
    distances = distances_from_start(reached)
    return {"cells": coverage(reached), "distance": round(float(distances.mean()), 3),
            "distance_max": round(float(distances.max()), 3), "trajectories": trajectories, "steps": steps}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="*", type=pathlib.Path, help="trained run folders (<...>/vgcrl_sac/Ant-v4_1)")
    parser.add_argument("--env", default="Ant-v4", help="the runs' env (its torso x-y from info: Ant-v4, Humanoid-v4)")
    parser.add_argument("--trajectories", type=int, default=48)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--checkpoints", type=int, nargs="*", default=[],
                        help="also count each run's checkpoints of these steps (those it has; the others are skipped)")
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--plot", type=pathlib.Path, default=None,
                        help="also draw cells and distance against env steps per run (PNG), random actions as a line")
    args = parser.parse_args()
    rows: List[Dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as logs:
        subprocess.run([sys.executable, "-m", "sb3_vgcrl.train", "--env", args.env, "-n", "1", "-f", logs, "--seed",
                        str(args.seed), "--eval-freq", "-1", "--verbose", "0"], check=True)
        untrained = load_run(logs, args.env, device="cpu")
        rows.append({"policy": "random actions", **count(untrained, RandomActions(untrained.make_env().action_space,
                                                                                   args.seed),
                                                           args.trajectories, args.steps, args.seed, args.env)})
        rows.append({"policy": "untrained preset policy", **count(untrained, untrained.policy(), args.trajectories,
                                                                    args.steps, args.seed, args.env)})
    for folder in args.runs:
        for checkpoint in [*args.checkpoints, None]:
            try:
                trained = load_run_folder(folder, checkpoint)
            except RunNotFound as error:  # a run that did not save this checkpoint (one continued from another)
                print(f"ant_coverage: {folder}: no checkpoint of {checkpoint} steps, skipped ({error})", file=sys.stderr)
                continue
            rows.append({"policy": str(folder), "num_timesteps": int(trained.model.num_timesteps),
                         **({} if checkpoint is None else {"checkpoint": checkpoint}),
                         **count(trained, trained.policy(), args.trajectories, args.steps, args.seed, args.env)})
    for row in rows:
        print(json.dumps(row), flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(args.out, "w") as file:
        file.write(json.dumps({"meta": run_metadata(), "settings": {k: str(v) for k, v in vars(args).items()},
                               "results": rows}, indent=1) + "\n")
    if args.plot is not None:
        plot(rows, args.plot)
    return 0


def plot(rows: List[Dict[str, Any]], out: pathlib.Path) -> None:
    """Cells and mean distance against env steps, one line per run (named by its trial folder, two levels above
    ``vgcrl_sac``); random actions and the untrained policy as horizontal lines. Written atomically."""
    from sb3_vgcrl.zoo.plots import _save, _steps_axis, plt  # the package's PNG writer and step axis, on Agg

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    runs: Dict[str, List[Dict[str, Any]]] = {}
    for row in rows:
        if "num_timesteps" in row:
            runs.setdefault(pathlib.Path(row["policy"]).parents[1].name, []).append(row)
    for ax, key, unit in zip(axes, ("cells", "distance"), ("distinct 1 x 1 m cells", "m in 200 steps")):
        for name, points in sorted(runs.items()):
            points = sorted(points, key=lambda r: r["num_timesteps"])
            ax.plot([r["num_timesteps"] for r in points], [r[key] for r in points], marker="o", label=name)
        for row, style in zip(rows[:2], (":", "--")):
            ax.axhline(row[key], color="0.4", linestyle=style, label=f"{row['policy']}: {row[key]:g}")
        ax.set(ylabel=unit, title=f"{key} of {rows[0]['trajectories']} skills")
        _steps_axis(ax)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    _save(fig, out)


if __name__ == "__main__":
    sys.exit(main())
