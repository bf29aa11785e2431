"""The paper's Table 5 layout from finished runs, with the paper's value beside each cell.

    python -m sb3_vgcrl.table logs/halfcheetah_small -o benchmarks/results/table_halfcheetah_small
    python -m sb3_vgcrl.table "logs/*/vgcrl_sac/HalfCheetah-v4_*" --curves
"""

import argparse
import csv
import dataclasses
import glob
import importlib.resources
import io
import pathlib
import sys
from typing import Dict, List, Optional, Tuple

import numpy as np
import yaml

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.checks import UserError
from sb3_vgcrl.experiments.sweep import evaluation_rows
from sb3_vgcrl.target_states import REFERENCE_KEYS
from sb3_vgcrl.zoo.aggregate import iqm_interval, mean_std
from sb3_vgcrl.zoo.cli import exit_on_user_error
from sb3_vgcrl.zoo.plots import plot_metric_curves
from sb3_vgcrl.zoo.run_metrics import random_metrics
from sb3_vgcrl.zoo.runs import evaluation_folders, load_run_config, recorded_flags, training_eval_of

#: the rest of ``--help`` below the module docstring
USAGE = """Each argument is a run folder, a folder holding runs (a sweep's grid folder, a log folder), or a quoted
glob. A run's cell is read off its ``<Env>/config.yml``: the goal size |G| (``latent_dim``), the variant
(q's family and std, P-HER on when ``n_sampled_goal > 0``, SN on when ``spectral_norm > 0``, named as in
:data:`sb3_vgcrl.experiments.sweep.VARIANTS`), what q reads (:func:`goal_of`) and the env; its values are those of its last evaluation
(``evaluations.npz``: F in nats per step, LGR_v(s), LGR(z)). A cell shows the mean +- std over its runs
(seeds) and, in brackets, the paper's value (``sb3_vgcrl/data/table5.csv``, the appendix's Table 5), then
the interquartile mean over the runs with its 95 % stratified-bootstrap interval (rliable; see
:mod:`sb3_vgcrl.zoo.aggregate`; with one run, no interval).
The last two columns are the target-state set's reference scores on the same targets (mean over the
cell's runs): LGR_v(s) and LGR(z) of a zero-action policy and of the set's expert (LGR(z) through each
run's own q), so that a cell reads against standing still and against the expert.
Writes ``OUT.md`` and ``OUT.csv``, and with ``--curves`` one learning-curve PNG per cell (``plot curves``),
with the paper's value as a horizontal line and the zero-action policy's LGR(z) as a dashed curve (it
is scored through q, so it moves as q trains).

Runs whose evaluations have positions (a maze, a torso's x-y) get a second table: coverage (cells), distance
from the start, and in a maze zero-shot goal reaching (distance left, share reached), each the mean +- std over
the cell's runs and the IQM with its interval, beside uniformly random actions on the same env (built from the
cell's first run's config, as many episodes as its evaluations, seed 0; ``--no-random-actions`` leaves them out).
It goes below the first in ``OUT.md`` and to ``OUT_coverage.csv``; with ``--curves`` each env also gets
``OUT_<env>_coverage.png`` (all its cells), random actions as horizontal lines. A METRA run's variant is ``metra`` (the mean
constraint) or ``metra_norm``, and its F is the mean phi-reward per step, not Table 5's F.
"""

TABLE_METRICS = ("F", "LGR_v", "LGR_z")
#: the coverage table's metrics, read beside random actions' (``<metric>_random``)
COVERAGE_METRICS = ("coverage", "distance", "goal_distance", "goal_success")
PAPER_FILE = "table5.csv"


def paper_table() -> Dict[Tuple[int, str, str], Dict[str, float]]:
    """(|G|, variant, env name without version) -> the paper's F, LGR_v, LGR_z."""
    text = importlib.resources.files("sb3_vgcrl.data").joinpath(PAPER_FILE).read_text()
    rows = csv.DictReader(line for line in io.StringIO(text) if not line.startswith("#"))
    return {(int(r["G"]), r["variant"], r["env"]): {m: float(r[m]) for m in TABLE_METRICS} for r in rows}


def variant_of(config: Dict) -> str:
    """The Table 5 name of a run's q: ``fixed``, ``learned``, ``full`` or ``gmm``, then ``+pher``, ``+sn``;
    ``metra`` or ``metra_norm`` (its constraint) for METRA's objective, which has no q."""
    if config.get("objective") == "metra":
        return "metra" + ("_norm" if (config.get("metra") or {}).get("constraint") == "norm" else "")
    posterior = config.get("posterior") or {}
    family = posterior.get("family", "gaussian")
    name = "gmm" if family == "gmm" else family if family != "gaussian" else posterior.get("std", "learned")
    if config.get("n_sampled_goal", 4) > 0 and config.get("relabel", True):
        name += "+pher"
    if config.get("spectral_norm", 0.0) > 0:
        name += "+sn"
    return name


def goal_of(config: Dict) -> str:
    """What q reads, from a run's config: ``observation`` (the paper's q(z|s); a GoalEnv's achieved goal),
    ``observation[13, 14]``, ``info[x_position, y_position]`` or both joined by `` + ``; `` x5`` when q
    scales its input (``posterior.input_scale``)."""
    parts = []
    if config.get("goal_indices") is not None:
        parts.append(f"observation{list(config['goal_indices'])}")
    if config.get("goal_info_keys"):
        parts.append(f"info[{', '.join(config['goal_info_keys'])}]")
    posterior = config.get("posterior")
    scale = posterior.get("input_scale", 1.0) if isinstance(posterior, dict) else 1.0
    return " + ".join(parts or ["observation"]) + (f" x{scale:g}" if scale != 1.0 else "")


@dataclasses.dataclass
class Run:
    folder: pathlib.Path
    env_id: str
    latent_dim: int
    variant: str
    goal: str
    timesteps: int
    values: Dict[str, float]


def find_runs(specs: List[str]) -> List[Run]:
    """Every run folder (one holding ``<Env>/config.yml`` and ``evaluations.npz``) under the arguments."""
    folders = set()
    for spec in specs:
        matches = [pathlib.Path(p) for p in glob.glob(spec)] or [pathlib.Path(spec)]
        for path in matches:
            folders |= set(evaluation_folders(path))
    runs = []
    for folder in sorted(folders):
        configs = sorted(folder.glob("*/config.yml"))
        rows = evaluation_rows(folder)
        if not configs or not rows:
            continue
        config = yaml.safe_load(configs[0].read_text())
        runs.append(Run(folder, configs[0].parent.name, int(config.get("latent_dim", 2)), variant_of(config),
                        goal_of(config), int(rows[-1]["timesteps"]),
                        {m: rows[-1][m] for m in (*TABLE_METRICS, *REFERENCE_KEYS, *COVERAGE_METRICS)}))
    if not runs:
        raise UserError(f"table: no run with evaluations under {', '.join(specs)}")
    return runs


def cells(runs: List[Run]) -> Dict[Tuple[int, str, str, str], List[Run]]:
    """(|G|, variant, env, what q reads) -> its runs."""
    grouped: Dict[Tuple[int, str, str, str], List[Run]] = {}
    for run in runs:
        grouped.setdefault((run.latent_dim, run.variant, run.env_id, run.goal), []).append(run)
    return dict(sorted(grouped.items()))


def seed_statistics(members: List[Run], metric: str) -> Dict[str, float]:
    """``metric`` over a cell's runs: ``<metric>_mean``, ``_std`` (:func:`mean_std`) and ``_iqm``, ``_ci_low``,
    ``_ci_high`` (:func:`iqm_interval`), over the runs where it is finite."""
    values = np.array([r.values[metric] for r in members], dtype=float)
    (mean, std), (iqm, low, high) = mean_std(values), iqm_interval(values)
    return {f"{metric}_mean": mean, f"{metric}_std": std, f"{metric}_iqm": iqm, f"{metric}_ci_low": low,
            f"{metric}_ci_high": high}


def summary_rows(runs: List[Run]) -> List[Dict[str, object]]:
    """One row per cell: mean and std over seeds of each metric, and the paper's value."""
    paper = paper_table()
    rows = []
    for (latent_dim, variant, env_id, goal), members in cells(runs).items():
        row: Dict[str, object] = {"G": latent_dim, "variant": variant, "env": env_id, "q_reads": goal,
                                  "n_runs": len(members),
                                  "timesteps": min(r.timesteps for r in members)}
        reference = paper.get((latent_dim, variant, env_id.split("-v")[0]))
        for metric in TABLE_METRICS:
            row.update(seed_statistics(members, metric))
            row[f"paper_{metric}"] = reference[metric] if reference else float("nan")
        for key in REFERENCE_KEYS:
            values = np.array([r.values[key] for r in members], dtype=float)
            row[key] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
        rows.append(row)
    return rows


def _number(value: object, digits: int = 3) -> str:
    """A table's number: ``-`` for NaN."""
    return "-" if np.isnan(float(value)) else f"{float(value):.{digits}f}"  # type: ignore[arg-type]


def _cell(row: Dict[str, object], metric: str) -> str:
    mean, std, paper = (float(row[f"{metric}_mean"]), float(row[f"{metric}_std"]),  # type: ignore[arg-type]
                        float(row[f"paper_{metric}"]))  # type: ignore[arg-type]
    text = "-" if np.isnan(mean) else f"{mean:.3f}" + ("" if np.isnan(std) else f" ± {std:.3f}")
    return text + ("" if np.isnan(paper) else f" ({paper:.3f})")


def _iqm(row: Dict[str, object], metric: str, digits: int = 3) -> str:
    iqm, low, high = (row[f"{metric}_{key}"] for key in ("iqm", "ci_low", "ci_high"))
    interval = "" if np.isnan(float(low)) else f" [{_number(low, digits)}, {_number(high, digits)}]"  # type: ignore[arg-type]
    return _number(iqm, digits) + ("" if np.isnan(float(iqm)) else interval)  # type: ignore[arg-type]


def _markdown_table(header: List[str], body: List[List[object]]) -> str:
    """A Markdown table of ``header`` and ``body``'s rows of cells, newline-ended."""
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(map(str, cells)) + " |" for cells in body]) + "\n"


def _pair(row: Dict[str, object], metric: str) -> str:
    values = [float(row[f"{metric}_{who}"]) for who in ("zero", "expert")]  # type: ignore[arg-type]
    return " / ".join("-" if np.isnan(v) else f"{v:.3f}" for v in values)


def markdown(rows: List[Dict[str, object]]) -> str:
    header = ["G", "variant", "env", "q reads", "runs", "steps", "F (paper)", "LGR_v(s) (paper)", "LGR(z) (paper)",
              "F IQM [95% CI]", "LGR_v(s) IQM [95% CI]", "LGR(z) IQM [95% CI]", "LGR_v(s) zero-action / expert",
              "LGR(z) zero-action / expert"]
    return _markdown_table(header, [
        [row["G"], row["variant"], row["env"], row["q_reads"], row["n_runs"], row["timesteps"],
         *(_cell(row, m) for m in TABLE_METRICS), *(_iqm(row, m) for m in TABLE_METRICS),
         _pair(row, "LGR_v"), _pair(row, "LGR_z")] for row in rows])


def random_references(run: Run, cache: Dict[str, Dict[str, Optional[float]]]) -> Dict[str, Optional[float]]:
    """Random actions' :data:`COVERAGE_METRICS` (``<metric>_random``) on ``run``'s env as its config builds it, as
    many episodes as its evaluations (``--eval-episodes``, else 10), seed 0; computed once per distinct env setting."""
    config = load_run_config(run.folder, run.env_id)
    _, n_episodes, _ = training_eval_of(recorded_flags(run.folder, run.env_id))
    key = repr((run.env_id, config.env_kwargs, config.env_wrapper, n_episodes))
    if key not in cache:
        cache[key] = random_metrics(run.env_id, config, n_episodes)
    return cache[key]


def coverage_rows(runs: List[Run], random_actions: bool = True) -> List[Dict[str, object]]:
    """One row per cell whose runs have coverage or distance: mean, std, IQM and interval over seeds of each of
    :data:`COVERAGE_METRICS` over the runs that recorded it (``<metric>_n`` of them), and random actions' (NaN where
    left out or not applicable)."""
    rows: List[Dict[str, object]] = []
    cache: Dict[str, Dict[str, Optional[float]]] = {}
    for (latent_dim, variant, env_id, goal), members in cells(runs).items():
        if not any(np.isfinite(r.values[m]) for r in members for m in ("coverage", "distance")):
            continue
        row: Dict[str, object] = {"G": latent_dim, "variant": variant, "env": env_id, "reads": goal,
                                  "n_runs": len(members), "timesteps": min(r.timesteps for r in members)}
        random = random_references(members[0], cache) if random_actions else {}
        for metric in COVERAGE_METRICS:
            row.update(seed_statistics(members, metric))
            # runs evaluated before a metric was recorded lack it
            row[f"{metric}_n"] = sum(bool(np.isfinite(r.values[metric])) for r in members)
            value = random.get(f"{metric}_random")
            row[f"{metric}_random"] = float("nan") if value is None else float(value)
        rows.append(row)
    return rows


#: decimals of each coverage metric in the markdown
_DIGITS = {"coverage": 1, "distance": 2, "goal_distance": 2, "goal_success": 2}


def coverage_markdown(rows: List[Dict[str, object]]) -> str:
    def spread(row: Dict[str, object], metric: str) -> str:
        mean, std, digits = row[f"{metric}_mean"], row[f"{metric}_std"], _DIGITS[metric]
        text = _number(mean, digits) + ("" if np.isnan(float(std)) else f" ± {_number(std, digits)}")  # type: ignore[arg-type]
        short = 0 < int(row[f"{metric}_n"]) < int(row["n_runs"])  # type: ignore[call-overload]
        return text + (f" ({row[f'{metric}_n']} runs)" if short else "")

    header = ["G", "variant", "env", "reads", "runs", "steps", "cells", "distance", "goal distance", "goal success",
              "cells IQM [95% CI]", "distance IQM [95% CI]",
              "random actions: cells / distance / goal distance / goal success"]
    return _markdown_table(header, [
        [row["G"], row["variant"], row["env"], row["reads"], row["n_runs"], row["timesteps"],
         *(spread(row, m) for m in COVERAGE_METRICS), *(_iqm(row, m, _DIGITS[m]) for m in ("coverage", "distance")),
         " / ".join(_number(row[f"{m}_random"], _DIGITS[m]) for m in COVERAGE_METRICS)] for row in rows])


def reference_lines(row: Dict[str, object]) -> Dict[str, Dict[str, float]]:
    """A summary row's references for its curves: metric -> {label: value}; the paper's value (at 1M steps),
    where known. The zero-action score is a curve (:data:`REFERENCE_CURVES`): LGR(z)'s moves with q."""
    lines: Dict[str, Dict[str, float]] = {}
    for metric in ("F", "LGR_z"):
        value = float(row[f"paper_{metric}"])  # type: ignore[arg-type]
        lines[metric] = {"paper (1M steps)": value} if np.isfinite(value) else {}
    return lines


#: the curves' per-evaluation references: metric -> {label: evaluations.npz key}
REFERENCE_CURVES = {"LGR_z": {"zero-action": "LGR_z_zero"}}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_vgcrl.table", description=__doc__ + "\n" + USAGE,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="run folders, folders of runs, or quoted globs")
    parser.add_argument("-o", "--out", default=None,
                        help="write OUT.md and OUT.csv (OUT_coverage.csv too; and PNGs with --curves)")
    parser.add_argument("--curves", action="store_true",
                        help="a learning-curve PNG per cell (F, LGR_z) and one per env of coverage, distance, goal distance")
    parser.add_argument("--random-actions", action=argparse.BooleanOptionalAction, default=True,
                        help="random actions beside the coverage table (builds each env once; default: on)")
    return parser


def table(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    runs = find_runs(args.runs)
    rows = summary_rows(runs)
    text = markdown(rows)
    covered = coverage_rows(runs, args.random_actions)
    if covered:
        text += ("\nCoverage (cells), distance from the start and zero-shot goal reaching (a maze's), each run's last "
                 "evaluation; random actions on the same env beside them:\n\n" + coverage_markdown(covered))
    print(text, end="")
    if args.out:
        out = pathlib.Path(args.out)
        with atomic_open(out.with_name(out.name + ".md"), "w") as file:
            file.write(text)
        with atomic_open(out.with_name(out.name + ".csv"), "w") as file:
            writer = csv.DictWriter(file, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        written = f"table: {out}.md, {out}.csv"
        if covered:
            with atomic_open(out.with_name(out.name + "_coverage.csv"), "w") as file:
                writer = csv.DictWriter(file, fieldnames=list(covered[0]))
                writer.writeheader()
                writer.writerows(covered)
            written += f", {out}_coverage.csv"
        print(written)
        if args.curves:
            shared_goal = len({r.goal for r in runs}) == 1  # file names as before unless q's input tells cells apart
            for row, ((latent_dim, variant, env_id, goal), members) in zip(rows, cells(runs).items()):
                suffix = "" if shared_goal else "_" + "".join(c if c.isalnum() else "-" for c in goal).strip("-")
                png = out.with_name(f"{out.name}_{env_id}_G{latent_dim}_{variant}{suffix}.png")
                plot_metric_curves({variant: [r.folder for r in members]}, png, ("F", "LGR_z"),
                                   title=f"{env_id} |G|={latent_dim} {variant}, q reads {goal}",
                                   references=reference_lines(row), reference_curves=REFERENCE_CURVES)
                print(f"curves: {png}")
            if covered:
                plot_coverage_curves(covered, cells(runs), out)
    return 0


def plot_coverage_curves(rows: List[Dict[str, object]], grouped: Dict[Tuple[int, str, str, str], List[Run]],
                         out: pathlib.Path) -> None:
    """One PNG per env of the coverage rows: each cell's coverage and distance (and goal distance where there is
    one) against env steps, all the env's cells together, random actions as horizontal lines (the first row's)."""
    for env_id in dict.fromkeys(str(row["env"]) for row in rows):
        mine = [row for row in rows if row["env"] == env_id]
        metrics = [m for m in ("coverage", "distance", "goal_distance")
                   if any(np.isfinite(float(row[f"{m}_mean"])) for row in mine)]  # type: ignore[arg-type]
        references = {m: {"random actions": float(mine[0][f"{m}_random"])} for m in metrics  # type: ignore[arg-type]
                      if np.isfinite(float(mine[0][f"{m}_random"]))}  # type: ignore[arg-type]
        shared_goal = len({row["reads"] for row in mine}) == 1
        groups = {f"|G|={row['G']} {row['variant']}" + ("" if shared_goal else f", reads {row['reads']}"):
                  [r.folder for r in grouped[(row["G"], row["variant"], row["env"], row["reads"])]]  # type: ignore[index]
                  for row in mine}
        png = out.with_name(f"{out.name}_{env_id}_coverage.png")
        plot_metric_curves(groups, png, metrics, title=f"{env_id}: coverage and distance", references=references)
        print(f"curves: {png}")


def main(argv: Optional[List[str]] = None) -> int:
    return exit_on_user_error(table, argv)


if __name__ == "__main__":
    sys.exit(main())
