"""Compute F, LGR_v(s), LGR(z) and coverage of a trained agent; print a row in the paper's format.

    python -m sb3_vgcrl.evaluate --env Ant-v4 --json ant.json
    python -m sb3_vgcrl.evaluate --env HalfCheetah-v4 --exp-id 2 --target-states path/to/set.npz
"""

import argparse
import json
import pathlib
import sys
from typing import Any, List, Optional

import numpy as np

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import MAX_SEED, UserError, check_int, check_int_flags
from sb3_vgcrl.envs import layouts
from sb3_vgcrl.metrics import evaluate_intrinsic, reach_goals
from sb3_vgcrl.target_states import target_states_for
from sb3_vgcrl.zoo.cli import add_run_flags, check_run_flags, exit_on_user_error, load_run_from_flags
from sb3_vgcrl.zoo.run_metrics import model_metrics, random_metrics

#: the rest of ``--help`` below the module docstring
USAGE = """Finds the run like ``sb3_vgcrl.enjoy`` (``--env``, ``-f``, ``--exp-id``, ``--load-best``,
``--load-checkpoint``). F (and its standard error) comes from the same episodes as the run's own
evaluations: SB3's ``evaluate_policy`` on the run's eval env, seeded as in training, for as many episodes
(``--eval-seed``, ``--n-episodes`` change them), so a run's last evaluation and ``evaluate`` on its final
model agree. Coverage and distance come from the same episodes; LGR and a maze's goal reaching (one
episode toward every free cell) from rollouts seeded with ``--seed``. LGR uses ``--target-states`` (a shipped set's name or a ``.npz``);
by default the set shipped for ``--env`` when there is one, else LGR is not computed. Below the
row, the set's reference scores on the same targets: a zero-action policy's and the expert's (LGR(z)
through this model's q), so that a number reads against standing still and against the expert.
Where the episodes have positions (coverage), a ``random actions`` row gives the coverage, distance and (in
a maze) goal reaching of uniformly random actions on as many episodes of the same env, seeded with ``--seed``
(``coverage_random`` and the like in ``--json``).

``--goals FILE`` instead reaches goals you give: one row of goal features g* per goal (``.npy``, or a
text file of comma- or space-separated rows; the units q reads: a maze's x-y, velocity entries, ...),
one deterministic episode each on z* = mode q(z | g*) (``model.latent_for``); it prints z*, the distance
``|g - g*|`` at the end and its mean over the last 10 % of steps, per goal and on average.
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.evaluate", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(parser)
    parser.add_argument("--target-states", default=None, help="target-state set: a name (e.g. Ant-v4) or a .npz path")
    parser.add_argument("--n-targets", type=int, default=None, help="use this many targets (evenly spaced; all by default)")
    parser.add_argument("--n-episodes", type=int, default=None,
                        help="episodes with z ~ p(z) for F and coverage (default: the run's --eval-episodes, else 10)")
    parser.add_argument("--eval-seed", type=int, default=None,
                        help="seed of F's eval env (default: the one the run's evaluations used)")
    parser.add_argument("--episode-steps", type=int, default=None,
                        help="cap on steps per episode of the LGR rollouts and of --goals (F and coverage run the env's own episodes)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the LGR rollouts and of --goals")
    parser.add_argument("--json", default=None, help="write the metrics and settings here")
    parser.add_argument("--goals", default=None, metavar="FILE", help="reach these goals instead (see above)")
    return parser


def read_goals(path: str, goal_dim: int) -> np.ndarray:
    """``--goals``: ``(n, goal_dim)`` finite goal features.

    :raises UserError: naming the file and the shape."""
    try:
        goals = np.load(path) if path.endswith(".npy") else np.loadtxt(path, delimiter="," if path.endswith(".csv") else None,
                                                                        ndmin=2)
    except (OSError, ValueError) as error:
        raise UserError(f"--goals: cannot read {path}: {error}") from None
    goals = np.asarray(goals, dtype=np.float32).reshape(-1, goals.shape[-1]) if np.ndim(goals) else goals
    if np.ndim(goals) != 2 or goals.shape[1] != goal_dim or len(goals) == 0 or not np.isfinite(goals).all():
        raise UserError(f"--goals: {path} must hold rows of {goal_dim} finite goal features, got shape {np.shape(goals)}")
    return goals


def evaluate_goals(args: argparse.Namespace, trained: Any) -> int:
    model = trained.model
    goals = read_goals(args.goals, (model.posterior or model.representation).goal_dim)
    reached = reach_goals(model, trained.make_env, goals, seed=args.seed, max_steps=args.episode_steps,
                          policy=trained.policy())
    print(f"{'goal g*':<24} {'z*':<24} {'|g - g*| end':>13} {'last 10 %':>10} {'steps':>6}")
    for row in range(len(goals)):
        print(f"{np.array2string(goals[row], precision=3, separator=','):<24} "
              f"{np.array2string(reached.latents[row], precision=3, separator=','):<24} "
              f"{reached.final_distance[row]:>13.3f} {reached.last_distance[row]:>10.3f} {reached.steps[row]:>6}")
    print(f"{'mean over ' + str(len(goals)) + ' goals':<49} {reached.final_distance.mean():>13.3f} "
          f"{reached.last_distance.mean():>10.3f}")
    if args.json:
        rows = [{"goal": goals[i].tolist(), "latent": reached.latents[i].tolist(),
                 "final_distance": float(reached.final_distance[i]), "last_distance": float(reached.last_distance[i]),
                 "steps": int(reached.steps[i])} for i in range(len(goals))]
        with atomic_open(args.json, "w") as file:
            json.dump({"goals": rows, "mean_final_distance": float(reached.final_distance.mean()),
                       "mean_last_distance": float(reached.last_distance.mean()),
                       "settings": {"env": args.env, "model": str(trained.model_path), "goals_file": args.goals,
                                    "episode_steps": args.episode_steps, "seed": args.seed}}, file, indent=2)
            file.write("\n")
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(evaluate, argv)


def evaluate(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    check_run_flags(args)
    check_int_flags(args, {"n_targets": 1, "n_episodes": 1, "eval_seed": 0, "episode_steps": 1, "seed": 0},
                    {"eval_seed": MAX_SEED, "seed": MAX_SEED})
    if args.json is not None and pathlib.Path(args.json).is_dir():
        raise UserError(f"--json: {args.json} is a folder; give the path of a file to write (e.g. {args.json}/metrics.json)")
    trained = load_run_from_flags(args)
    if args.goals is not None:
        return evaluate_goals(args, trained)
    target_states = target_states_for(args.env, args.target_states)
    name = args.target_states or (args.env if target_states is not None else None)
    model, model_path = trained.model, trained.model_path
    normalizer = trained.observation_normalizer()
    eval_seed, n_episodes, n_envs = trained.training_eval()
    eval_seed = eval_seed if args.eval_seed is None else args.eval_seed
    n_episodes = n_episodes if args.n_episodes is None else check_int("--n-episodes", args.n_episodes, minimum=1)
    f, f_sem, episodes = evaluate_intrinsic(model, trained.eval_env(n_envs, eval_seed), n_episodes, eval_seed,
                                            layouts.position_keys(args.env))
    metrics = model_metrics(model, episodes, args.env, trained.config, target_states, n_targets=args.n_targets,
                            max_steps=args.episode_steps, seed=args.seed,
                            normalize_obs=normalizer.normalize_obs if normalizer is not None else None)
    metrics.update(F=f, F_sem=f_sem)
    if metrics.get("coverage") is not None:  # random actions beside, on as many episodes of the same env
        metrics.update(random_metrics(args.env, trained.config, n_episodes, seed=args.seed, goal_steps=args.episode_steps))

    def show(value, digits=3):
        return "-" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)

    def columns(suffix: str = "") -> str:  # coverage, a maze's fine coverage and goal reaching, distance
        text = f"{show(metrics.get('coverage' + suffix)):>8}"
        if "coverage_fine" in metrics:  # in a maze, coverage counts maze cells and coverage_fine quarter-cell x-y bins
            text += f"   {show(metrics.get('coverage_fine' + suffix)):>13}"
        if "goal_distance" in metrics:  # a maze: zero-shot goal reaching toward every free cell
            text += f"   {show(metrics.get('goal_distance' + suffix)):>13} / {show(metrics.get('goal_success' + suffix)):>7}"
        return text + f"   {show(metrics.get('distance' + suffix)):>8}"

    heads = ("   coverage_fine" if "coverage_fine" in metrics else "") + (
        "   goal distance / success" if "goal_distance" in metrics else "")
    print(f"{'env':<24} {'F':>8} / {'LGR_v(s)':>8} / {'LGR(z)':>8}   coverage{heads}   distance   (F: +- {show(f_sem)} "
          f"s.e., {n_episodes} episodes, seed {eval_seed})")
    print(f"{args.env:<24} {show(metrics['F']):>8} / {show(metrics['LGR_v']):>8} / {show(metrics['LGR_z']):>8}   "
          f"{columns()}")
    if "coverage_random" in metrics:
        print(f"{'  random actions':<24} {'':>8}   {'':>8}   {'':>8}   {columns('_random')}")
    if metrics.get("LGR_v_zero") is not None:  # the set's reference scores, on the same targets
        print(f"{'  zero-action policy':<24} {'':>8} / {show(metrics['LGR_v_zero']):>8} / {show(metrics['LGR_z_zero']):>8}")
        print(f"{'  expert':<24} {'':>8} / {show(metrics['LGR_v_expert']):>8} / {show(metrics['LGR_z_expert']):>8}")
    if args.json:
        settings = {"env": args.env, "model": str(model_path), "target_states": name, "n_targets": args.n_targets,
                    "n_episodes": n_episodes, "eval_seed": eval_seed, "episode_steps": args.episode_steps, "seed": args.seed,
                    "num_timesteps": model.num_timesteps}
        with atomic_open(args.json, "w") as file:
            json.dump({**metrics, "settings": settings}, file, indent=2)
            file.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
