"""Plots from log folders (PNG).

    python -m sb3_vgcrl.plot curves "logs/vgcrl_sac/Ant-v4_*" -o ant_F.png --metrics F LGR_z
    python -m sb3_vgcrl.plot curves "gcrl=logs/a/vgcrl_sac/Ant-v4_*" "vgcrl=logs/b/vgcrl_sac/Ant-v4_*" -o cmp.png
    python -m sb3_vgcrl.plot skills --env Ant-v4 -f logs --sweep 8 -o ant_skills.png
"""

import argparse
import glob
import pathlib
import sys
from typing import Dict, List, Optional

import numpy as np

from sb3_vgcrl.checks import MAX_SEED, check_int_flags
from sb3_vgcrl.envs import layouts
from sb3_vgcrl.metrics import EVALUATION_METRICS, rollout
from sb3_vgcrl.priors import sweep_latents
from sb3_vgcrl.zoo.cli import add_run_flags, check_run_flags, exit_on_user_error, load_run_from_flags
from sb3_vgcrl.zoo.plots import plot_metric_curves, plot_skills
from sb3_vgcrl.zoo.runs import evaluation_folders

#: the rest of ``--help`` below the module docstring
USAGE = """``curves``: each argument is a group of runs (a folder or a quoted glob, optionally
``label=``; a folder above run folders, such as a sweep's trial, stands for the runs below it);
a group's runs are seeds: the plot shows their mean and +- one std, or with ``--aggregate iqm`` their
interquartile mean and its 95 % stratified-bootstrap interval (rliable, :mod:`sb3_vgcrl.zoo.aggregate`).
``skills``: torso x-y trajectories (point-mass positions, or the first two goal features,
for other envs) of the deterministic policy, coloured by z, for a sweep of latents.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.plot", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    curves = sub.add_parser("curves", help="learning curves of F, LGR_z, LGR_v, coverage (and coverage_fine in mazes) from evaluations.npz")
    curves.add_argument("groups", nargs="+", help="[label=]run folder or glob, one group each")
    curves.add_argument("--metrics", nargs="+", default=["F"], choices=list(EVALUATION_METRICS))
    curves.add_argument("-o", "--out", required=True)
    curves.add_argument("--title", default="")
    curves.add_argument("--aggregate", choices=["mean", "iqm"], default="mean",
                        help="over a group's runs: mean and +- one std (default), or IQM and its 95%% bootstrap interval")
    skills = sub.add_parser("skills", help="trajectories coloured by z for a sweep of latents")
    add_run_flags(skills)
    skills.add_argument("--sweep", type=int, default=8, help="number of latents (all skills if categorical)")
    skills.add_argument("--episode-steps", type=int, default=None)
    skills.add_argument("--seed", type=int, default=0)
    skills.add_argument("-o", "--out", required=True)
    return parser


def parse_groups(specs: List[str]) -> Dict[str, List[pathlib.Path]]:
    groups: Dict[str, List[pathlib.Path]] = {}
    for spec in specs:
        label, sep, pattern = spec.partition("=")
        if not sep:
            label, pattern = pathlib.Path(spec).name.rstrip("*").rstrip("_") or spec, spec
        # a match may be a run folder, or a folder above runs (a sweep's trial or grid folder)
        runs = sorted({run for match in glob.glob(pattern) for run in evaluation_folders(pathlib.Path(match))})
        if not runs:
            raise ValueError(f"curves: no run folder with an evaluations.npz matches {pattern!r}")
        groups[label] = runs
    return groups


def skills(args: argparse.Namespace) -> pathlib.Path:
    trained = load_run_from_flags(args)
    model, folder = trained.model, trained.folder
    latents = np.stack(sweep_latents(model.prior, args.sweep))
    keys = layouts.position_keys(args.env)
    result = rollout(trained.policy(), trained.make_env, latents, seed=args.seed,
                     max_steps=args.episode_steps, position_keys=keys)
    if keys:
        trajectories, labels = result.positions, ("torso x", "torso y")
    else:  # point masses and other envs: the first two goal features
        trajectories, labels = [g[:, :2] for g in result.goals], ("g[0]", "g[1]")
    maze = layouts.maze_of(trained.make_env())
    if maze is not None:
        labels = ("x", "y")
    return plot_skills(trajectories, latents, args.out, model.prior.discrete,
                       title=f"{args.env}: {folder.name}", axis_labels=labels,
                       walls=layouts.maze_walls(maze) if maze is not None else ())


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(plot, argv)


def plot(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "skills":
        check_run_flags(args)
        check_int_flags(args, {"sweep": 1, "episode_steps": 1, "seed": 0}, {"seed": MAX_SEED})
    if args.command == "curves":
        out = plot_metric_curves(parse_groups(args.groups), args.out, args.metrics, args.title,
                                 aggregate=args.aggregate)
    else:
        out = skills(args)
    print(f"plot: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
