"""The Ant tables of issue 37: one row per published trial of a grid (``sweep --publish DIR``), with what its
evaluations say at the last one (F, LGR(z), LGR_v(s) against their zero-action scores), what
``ant_coverage.py`` counts (cells and distance per skill), its settings (what q reads, episode length, updates per
env step, q's std and mean mapping) and its cost (env steps, wall time on one core, cells per core-hour).

    python benchmarks/ant_table.py benchmarks/results/ant_pilot --coverage benchmarks/results/ant_pilot/ant_coverage.json

Writes ``DIR/table.md`` and ``DIR/table.csv`` (atomically; ``-o OUT``: ``OUT.md``, ``OUT.csv``). Wall time is the monitor file's clock at the last
episode (``t``: training and evaluations, as the trial ran, beside whatever else the machine ran).
"""

import argparse
import csv
import io
import json
import pathlib
import sys
from typing import Any, Dict, List, Optional

import numpy as np
import pandas as pd
import yaml
from stable_baselines3.common.monitor import load_results

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.experiments.table import goal_of

COLUMNS = ("trial", "q reads", "episode steps", "updates per env step", "q std", "q mean", "F", "LGR(z)", "LGR(z) zero-action",
           "LGR_v(s)", "LGR_v(s) zero-action", "cells", "distance (m)", "env steps", "wall (h)", "cells per core-hour")


#: Ant-v4's goal features in words
ANT_GOALS = {"observation[13, 14]": "torso x-y velocity", "info[x_position, y_position]": "torso x-y position"}


def q_reads(config: Dict[str, Any]) -> str:
    """What q's goal g is, in words, from a run's config.yml."""
    goal = goal_of(config)
    for text, words in ANT_GOALS.items():
        goal = goal.replace(text, words)
    return goal


def updates_per_step(config: Dict[str, Any]) -> str:
    train_freq, gradient_steps = config.get("train_freq", 1), config.get("gradient_steps", 1)
    every = train_freq[0] if isinstance(train_freq, (list, tuple)) else train_freq
    return f"{gradient_steps}/{every}"


def row_of(evaluations: pathlib.Path, root: pathlib.Path, coverage: Dict[str, Dict[str, Any]]) -> Dict[str, Any]:
    trial = evaluations.stem[len("evaluations_"):]
    run = next((root / trial / "vgcrl_sac").glob("*_1"))
    config = yaml.safe_load((run / run.name[:-2] / "config.yml").read_text())
    data = np.load(evaluations)
    last = {key: float(data[key][-1]) for key in ("F", "LGR_z", "LGR_z_zero", "LGR_v", "LGR_v_zero") if key in data.files}
    wall_h = float(load_results(str(run))["t"].max()) / 3600
    counted = next((row for policy, row in coverage.items() if pathlib.Path(policy).resolve() == run.resolve()), {})
    cells: Optional[int] = counted.get("cells")
    posterior = config.get("posterior", {})
    std = posterior.get("std", "learned") if isinstance(posterior, dict) else "learned"
    if std == "fixed":
        std = f"fixed (log {posterior.get('fixed_log_std', 0.0)})"
    return {"trial": trial, "q reads": q_reads(config),
            "episode steps": config.get("env_kwargs", {}).get("max_episode_steps", 1000),
            "updates per env step": updates_per_step(config), "q std": std,
            "q mean": posterior.get("mapping", "mlp") if isinstance(posterior, dict) else "mlp",
            "F": last.get("F"), "LGR(z)": last.get("LGR_z"), "LGR(z) zero-action": last.get("LGR_z_zero"),
            "LGR_v(s)": last.get("LGR_v"), "LGR_v(s) zero-action": last.get("LGR_v_zero"),
            "cells": cells, "distance (m)": counted.get("distance"), "env steps": int(data["timesteps"][-1]),
            "wall (h)": round(wall_h, 2), "cells per core-hour": None if cells is None else round(cells / wall_h, 1)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=pathlib.Path, help="a grid's --publish folder")
    parser.add_argument("--coverage", type=pathlib.Path, default=None, help="ant_coverage.py's JSON over its runs")
    parser.add_argument("-o", "--out", type=pathlib.Path, default=None,
                        help="write OUT.md and OUT.csv (default: DIR/table, beside the grid's trials)")
    args = parser.parse_args()
    out = args.root / "table" if args.out is None else args.out
    coverage: Dict[str, Dict[str, Any]] = {}
    references: List[Dict[str, Any]] = []
    if args.coverage is not None and args.coverage.is_file():
        for row in json.loads(args.coverage.read_text())["results"]:
            if "checkpoint" in row:
                continue  # a run's earlier checkpoint: the table is of final models
            if "num_timesteps" in row:
                coverage[row["policy"]] = row
            else:
                references.append(row)
    rows = [row_of(path, args.root, coverage) for path in sorted(args.root.glob("evaluations_*.npz"))]
    if not rows:
        sys.exit(f"{args.root}: no evaluations_<trial>.npz")
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    text = io.StringIO()
    text.write("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS) + "\n")
    for row in rows:
        text.write("| " + " | ".join("-" if row[c] is None else f"{row[c]:.3f}" if isinstance(row[c], float)
                                     and c not in ("wall (h)", "cells per core-hour") else str(row[c])
                                     for c in COLUMNS) + " |\n")
    for ref in references:
        text.write(f"\n{ref['policy']}: {ref['cells']} cells, {ref.get('distance', '-')} m "
                   f"({ref['trajectories']} trajectories of {ref['steps']} steps)")
    with atomic_open(out.with_name(out.name + ".md"), "w") as file:
        file.write(text.getvalue().rstrip("\n") + "\n")
    with atomic_open(out.with_name(out.name + ".csv"), "w") as file:
        table.to_csv(file, index=False, quoting=csv.QUOTE_MINIMAL)
    print(text.getvalue())
    return 0


if __name__ == "__main__":
    sys.exit(main())
