"""Compute F, LGR_v(s), LGR(z) and coverage of a trained agent; print a row in the paper's format.

    python -m sb3_vgcrl.evaluate --env Ant-v4 --json ant.json
    python -m sb3_vgcrl.evaluate --env HalfCheetah-v4 --exp-id 2 --target-states path/to/set.npz

Finds the run like ``sb3_vgcrl.enjoy`` (``--env``, ``-f``, ``--exp-id``, ``--load-best``,
``--load-checkpoint``). LGR uses ``--target-states`` (a shipped set's name or a ``.npz``);
by default the set shipped for ``--env`` when there is one, else LGR is not computed.
"""

import argparse
import json
import sys
from typing import List, Optional

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.cli import add_run_flags, exit_on_user_error, load_run_from_flags
from sb3_vgcrl.experts import target_states_for
from sb3_vgcrl.metrics import model_metrics


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_flags(parser)
    parser.add_argument("--target-states", default=None, help="target-state set: a name (e.g. Ant-v4) or a .npz path")
    parser.add_argument("--n-targets", type=int, default=None, help="use this many targets (evenly spaced; all by default)")
    parser.add_argument("--n-episodes", type=int, default=10, help="episodes with z ~ p(z) for F and coverage")
    parser.add_argument("--episode-steps", type=int, default=None, help="cap on steps per episode")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the metrics and settings here")
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(evaluate, argv)


def evaluate(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    trained = load_run_from_flags(args)
    target_states = target_states_for(args.env, args.target_states)
    name = args.target_states or (args.env if target_states is not None else None)
    model, model_path = trained.model, trained.model_path
    normalizer = trained.observation_normalizer()
    metrics = model_metrics(model, args.env, trained.config, target_states, n_episodes=args.n_episodes,
                            n_targets=args.n_targets, max_steps=args.episode_steps, seed=args.seed,
                            normalize_obs=normalizer.normalize_obs if normalizer is not None else None)

    def show(value, digits=3):
        return "-" if value is None else f"{value:.{digits}f}" if isinstance(value, float) else str(value)

    print(f"{'env':<24} {'F':>8} / {'LGR_v(s)':>8} / {'LGR(z)':>8}   coverage")
    print(f"{args.env:<24} {show(metrics['F']):>8} / {show(metrics['LGR_v']):>8} / {show(metrics['LGR_z']):>8}   "
          f"{show(metrics['coverage'])}")
    if args.json:
        settings = {"env": args.env, "model": str(model_path), "target_states": name, "n_targets": args.n_targets,
                    "n_episodes": args.n_episodes, "episode_steps": args.episode_steps, "seed": args.seed,
                    "num_timesteps": model.num_timesteps}
        with atomic_open(args.json, "w") as file:
            json.dump({**metrics, "settings": settings}, file, indent=2)
            file.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
