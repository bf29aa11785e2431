"""Maze-cell coverage of VGCRL against a uniformly random policy (Gymnasium-Robotics PointMaze).

For each maze: train VGCRL-SAC from the shipped entry (uniform box prior, learned std, P-HER, SN c=2)
for ``--steps`` env steps with ``python -m sb3_vgcrl.train`` (resumable: run the same command again),
then count the distinct maze cells (and quarter-cell x-y bins, ``coverage_fine``) that ``--episodes``
episodes visit, and their mean distance from start to end (``distance``, maze units), for the trained
policy with z ~ p(z) (deterministic actions) and for uniformly random actions, and draw the skills over
the maze. Zero-shot goal reaching: one episode toward the centre of every free cell (VGCRL's z* = mode q(z | g*);
METRA's skill toward g*, recomputed at every step), its final distance to the goal (``goal_distance``) and the
share that end within half a cell (``goal_success``), beside random actions' episodes from the same starts.
A finished run is not trained again: rerunning the command evaluates it again.

    python benchmarks/maze_coverage.py --mazes PointMaze_UMaze-v3 PointMaze_Medium-v3 --steps 100000 \\
        --out benchmarks/results/maze_coverage

``--runs RUN ...`` evaluates runs trained elsewhere (a sweep's, with their own env settings such as a fixed
start cell) instead of training, e.g. the fixed-start grid of issue 22::

    python benchmarks/maze_coverage.py --runs benchmarks/results/maze_fixed_start/*/vgcrl_sac/PointMaze_Medium-v3_1 \\
        --out benchmarks/results/maze_fixed_start
"""

import argparse
import json
import pathlib
import subprocess
import sys
import time
from typing import Any, Optional

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from _meta import run_metadata  # noqa: E402

from sb3_vgcrl.atomic import atomic_open  # noqa: E402
from sb3_vgcrl.envs import layouts  # noqa: E402
from sb3_vgcrl.metrics import coverage, fine_coverage, maze_goal_reaching, random_action_metrics, rollout, travel  # noqa: E402
from sb3_vgcrl.zoo.runs import load_run  # noqa: E402


def load_run_folder(run: pathlib.Path, checkpoint: Optional[int] = None) -> Any:
    """The trained run in ``run`` (``<log folder>/vgcrl_sac/<Env>_<N>``): its env id and N read off its name;
    its checkpoint of ``checkpoint`` steps instead of its final model when given."""
    env_id, exp_id = run.name.rsplit("_", 1)
    return load_run(str(run.parent.parent), env_id, exp_id=int(exp_id), load_checkpoint=checkpoint, device="cpu")


def train_maze(maze: str, steps: int, logs: pathlib.Path, seed: int) -> float:
    """Train (or resume) the maze's run. :return: wall seconds of this call."""
    run = logs / "vgcrl_sac" / f"{maze}_1"
    if (run / maze / "args.yml").is_file():
        command = ["--resume", str(run), "--verbose", "0"]
    else:
        command = ["--env", maze, "-n", str(steps), "-f", str(logs), "--seed", str(seed), "--eval-freq",
                   str(max(steps // 10, 1000)), "--save-freq", str(max(steps // 10, 1000)), "--save-replay-buffer",
                   "--verbose", "0"]
    start = time.time()
    subprocess.run([sys.executable, "-m", "sb3_vgcrl.train", *command], check=True)
    return time.time() - start


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mazes", nargs="+", default=["PointMaze_UMaze-v3", "PointMaze_Medium-v3"])
    parser.add_argument("--steps", type=int, default=100_000, help="VGCRL training steps per maze")
    parser.add_argument("--episodes", type=int, default=32, help="episodes per policy for coverage")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--logs", type=pathlib.Path, default=pathlib.Path("benchmarks/runs/maze_coverage"))
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("benchmarks/results/maze_coverage"))
    parser.add_argument("--runs", nargs="+", type=pathlib.Path, default=None,
                        help="evaluate these trained run folders (<...>/vgcrl_sac/<maze>_1, e.g. a sweep's) instead of "
                             "training --mazes; each with its own env settings (a fixed start, say)")
    args = parser.parse_args()
    results = []
    jobs = [(maze, None) for maze in args.mazes] if args.runs is None else [
        (run.name.rsplit("_", 1)[0], run) for run in args.runs]
    for maze, run in jobs:
        if run is None:
            seconds = train_maze(maze, args.steps, args.logs, args.seed)
            trained = load_run(str(args.logs), maze, device="cpu")
        else:
            seconds = 0.0
            trained = load_run_folder(run)
        env = trained.make_env()
        free_cells = sum(cell != 1 for row in layouts.maze_of(env).maze_map for cell in row)
        latents = np.stack([trained.model.prior.sample_numpy(np.random.default_rng(args.seed + i))
                            for i in range(args.episodes)])
        vgcrl = rollout(trained.policy(), trained.make_env, latents, seed=args.seed)
        random = random_action_metrics(trained.make_env, args.episodes, seed=args.seed)
        result = {"maze": maze, "run": str(trained.folder), "prior": trained.model.prior.name,
                  "latent_dim": trained.model.prior.dim, "steps": trained.model.num_timesteps, "train_seconds_this_call": round(seconds, 1),
                  "free_cells": int(free_cells), "episodes": args.episodes,
                  "coverage_vgcrl": coverage(vgcrl), "coverage_random": random["coverage_random"],
                  "coverage_fine_vgcrl": fine_coverage(vgcrl), "coverage_fine_random": random["coverage_fine_random"],
                  "distance_vgcrl": round(travel(vgcrl) or 0.0, 3),
                  "distance_random": round(random["distance_random"] or 0.0, 3)}
        maze_layout = layouts.maze_of(env)
        reached, success = maze_goal_reaching(trained.model, trained.make_env, maze_layout, seed=args.seed,
                                              policy=trained.policy())
        result.update({"goals": len(reached.goals), "goal_distance_vgcrl": round(float(reached.final_distance.mean()), 3),
                       "goal_distance_random": round(random["goal_distance_random"], 3),
                       "goal_success_vgcrl": round(float(success.mean()), 3),
                       "goal_success_random": round(random["goal_success_random"], 3),
                       "objective": getattr(trained.model, "objective", "vgcrl")})
        print(json.dumps(result), flush=True)
        results.append(result)
        args.out.mkdir(parents=True, exist_ok=True)
        tag = maze if run is None else run.parent.parent.name  # a sweep's trial name
        subprocess.run([sys.executable, "-m", "sb3_vgcrl.plot", "skills", "--env", maze, "-f",
                        str(args.logs if run is None else run.parent.parent), "--sweep", "8",
                        "-o", str(args.out / f"skills_{tag}.png")], check=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_open(args.out / "maze_coverage.json", "w") as file:
        file.write(json.dumps({"meta": run_metadata(), "settings": {k: str(v) for k, v in vars(args).items()},
                               "results": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
