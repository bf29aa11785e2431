"""Compute F, LGR_v(s), LGR(z) and coverage of a trained agent; print a row in the paper's format.

    python -m sb3_vgcrl.evaluate --env Ant-v4 --json ant.json
    python -m sb3_vgcrl.evaluate --env HalfCheetah-v4 --exp-id 2 --target-states path/to/set.npz

Finds the run like ``sb3_vgcrl.enjoy`` (``--env``, ``-f``, ``--exp-id``, ``--load-best``,
``--load-checkpoint``). F (and its standard error) comes from the same episodes as the run's own
evaluations: SB3's ``evaluate_policy`` on the run's eval env, seeded as in training, for as many episodes
(``--eval-seed``, ``--n-episodes`` change them), so a run's last evaluation and ``evaluate`` on its final
model agree. Coverage and LGR come from rollouts seeded with ``--seed``. LGR uses ``--target-states`` (a shipped set's name or a ``.npz``);
by default the set shipped for ``--env`` when there is one, else LGR is not computed. Below the
row, the set's reference scores on the same targets: a zero-action policy's and the expert's (LGR(z)
through this model's q), so that a number reads against standing still and against the expert.
"""

import argparse
import json
import pathlib
import sys
from typing import List, Optional

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import UserError, check_int
from sb3_vgcrl.cli import add_run_flags, exit_on_user_error, load_run_from_flags
from sb3_vgcrl.experts import target_states_for
from sb3_vgcrl.metrics import evaluate_intrinsic, model_metrics


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(parser)
    parser.add_argument("--target-states", default=None, help="target-state set: a name (e.g. Ant-v4) or a .npz path")
    parser.add_argument("--n-targets", type=int, default=None, help="use this many targets (evenly spaced; all by default)")
    parser.add_argument("--n-episodes", type=int, default=None,
                        help="episodes with z ~ p(z) for F and coverage (default: the run's --eval-episodes, else 10)")
    parser.add_argument("--eval-seed", type=int, default=None,
                        help="seed of F's eval env (default: the one the run's evaluations used)")
    parser.add_argument("--episode-steps", type=int, default=None, help="cap on steps per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the metrics and settings here")
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(evaluate, argv)


def evaluate(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.json is not None and pathlib.Path(args.json).is_dir():
        raise UserError(f"--json: {args.json} is a folder; give the path of a file to write (e.g. {args.json}/metrics.json)")
    trained = load_run_from_flags(args)
    target_states = target_states_for(args.env, args.target_states)
    name = args.target_states or (args.env if target_states is not None else None)
    model, model_path = trained.model, trained.model_path
    normalizer = trained.observation_normalizer()
    eval_seed, n_episodes, n_envs = trained.training_eval()
    eval_seed = eval_seed if args.eval_seed is None else args.eval_seed
    n_episodes = n_episodes if args.n_episodes is None else check_int("--n-episodes", args.n_episodes, minimum=1)
    f, f_sem = evaluate_intrinsic(model, trained.eval_env(n_envs, eval_seed), n_episodes, eval_seed)
    metrics = model_metrics(model, args.env, trained.config, target_states, n_episodes=n_episodes,
                            n_targets=args.n_targets, max_steps=args.episode_steps, seed=args.seed,
                            normalize_obs=normalizer.normalize_obs if normalizer is not None else None)
    metrics.update(F=f, F_sem=f_sem)

    def show(value, digits=3):
        return "-" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)

    # in a maze, coverage counts maze cells and coverage_fine quarter-cell x-y bins
    fine_head, fine_value = ("   coverage_fine", f"   {show(metrics['coverage_fine']):>13}") if "coverage_fine" in metrics else ("", "")
    print(f"{'env':<24} {'F':>8} / {'LGR_v(s)':>8} / {'LGR(z)':>8}   coverage{fine_head}   (F: +- {show(f_sem)} s.e., "
          f"{n_episodes} episodes, seed {eval_seed})")
    print(f"{args.env:<24} {show(metrics['F']):>8} / {show(metrics['LGR_v']):>8} / {show(metrics['LGR_z']):>8}   "
          f"{show(metrics['coverage']):>8}{fine_value}")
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
