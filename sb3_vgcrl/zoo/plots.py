"""Plots (matplotlib, PNG): learning curves from run folders."""

import pathlib
import sys
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import matplotlib
import numpy as np
import yaml
from stable_baselines3.common.monitor import LoadMonitorResultsError
from stable_baselines3.common.results_plotter import load_results

from sb3_vgcrl.atomic import atomic_open
from sb3_vgcrl.zoo.aggregate import iqm_curve_interval

matplotlib.use("Agg")  # files only, no screen; before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import EngFormatter  # noqa: E402

PathLike = Union[str, pathlib.Path]


def _steps_axis(ax: Any) -> None:
    """x is env steps, its ticks as 50k, 100k, 1M (matplotlib's full numbers run into each other)."""
    ax.set_xlabel("env steps")
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))


def _save(fig, out: PathLike) -> pathlib.Path:
    """Write ``fig`` as a PNG (atomically) and close it."""
    fig.tight_layout()
    out = pathlib.Path(out)
    with atomic_open(out) as file:
        fig.savefig(file, format="png", dpi=100)
    plt.close(fig)
    return out


def plot_learning_curve(runs: Sequence[PathLike], out: PathLike, title: str = "", window: int = 10) -> Optional[pathlib.Path]:
    """Intrinsic episode return (monitor files, rolling mean over ``window`` episodes) and,
    where evaluations exist, eval F (nats per step) against env steps, one line per run.

    :return: the PNG's path, or ``None`` when no run has a finished episode yet.
    """
    fig, (ax_return, ax_f) = plt.subplots(1, 2, figsize=(11, 4))
    drew = evaluated = False
    for run in map(pathlib.Path, runs):
        try:
            frame = load_results(str(run))
        except LoadMonitorResultsError:
            frame = None
        if frame is not None and len(frame) > 0:
            steps = np.cumsum(frame["l"].values)
            returns = frame["r"].rolling(window, min_periods=1).mean().values
            ax_return.plot(steps, returns, label=run.name)
            drew = True
        evaluations = run / "evaluations.npz"
        if evaluations.is_file():
            data = np.load(evaluations)
            if "F" in data.files and len(data["F"]) > 0:
                ax_f.plot(data["timesteps"], data["F"], marker="o", label=run.name)
                evaluated = True
    if not drew:
        plt.close(fig)
        return None
    ax_return.set(ylabel="intrinsic return (nats)", title="training episodes")
    ax_f.set(ylabel="F (nats per step)", title="evaluation")
    if not evaluated:  # an empty panel says so, instead of ticks of an empty axis
        ax_f.text(0.5, 0.5, "no evaluations", ha="center", va="center", transform=ax_f.transAxes, color="0.4")
        ax_f.set_xticks([])
        ax_f.set_yticks([])
    for ax in (ax_return, ax_f) if evaluated else (ax_return,):
        _steps_axis(ax)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, out)


def _group_evaluations(runs: Sequence[pathlib.Path], metric: str, skipped: Optional[List[str]] = None):
    """Runs' ``metric`` from evaluations.npz on the timesteps all of them share: (steps, values (runs, steps)).

    :param skipped: gets one line per run left out, saying why."""
    series = []
    for run in runs:
        path = run / "evaluations.npz"
        if not path.is_file():
            reason = "no evaluations.npz"
        else:
            data = np.load(path)
            reason = f"no {metric!r} in its evaluations.npz" if metric not in data.files else \
                "its evaluations.npz holds no evaluation yet" if not len(data[metric]) else ""
            if not reason:
                series.append((data["timesteps"], np.asarray(data[metric], dtype=np.float64)))
        if reason and skipped is not None:
            skipped.append(f"{run}: {reason}")
    if not series:
        return None, None
    length = min(len(s[0]) for s in series)
    return series[0][0][:length], np.stack([s[1][:length] for s in series])


def _gap_markers(values: np.ndarray) -> Dict[str, Any]:
    """Markers for a curve with NaN gaps (evaluations without the metric), whose isolated points a line alone hides."""
    return {"marker": "o", "markersize": 4} if np.isnan(values).any() else {}


def plot_metric_curves(groups: Mapping[str, Sequence[PathLike]], out: PathLike, metrics: Sequence[str] = ("F",),
                       title: str = "", aggregate: str = "mean",
                       references: Optional[Mapping[str, Mapping[str, float]]] = None,
                       reference_curves: Optional[Mapping[str, Mapping[str, str]]] = None) -> pathlib.Path:
    """One panel per metric; per group, against env steps, the mean over its runs (seeds) and, with
    several, a band of +- one standard deviation (``aggregate="mean"``), or their IQM and its 95 %
    stratified-bootstrap interval (``"iqm"``). The F panel has a dashed ``log K`` line for groups with a
    categorical prior (the most F can be).

    :param references: per metric, ``{label: value}``: a grey horizontal line each (the paper's value, the
        zero-action policy's score), in the legend.
    :param reference_curves: per metric, ``{label: evaluations.npz key}``: a grey dashed curve each, the mean
        over all the groups' runs at each evaluation (the zero-action policy's LGR(z), which moves with q).

    :raises ValueError: when no run has evaluations of any requested metric.
    """
    if aggregate not in ("mean", "iqm"):
        raise ValueError(f"aggregate: {aggregate!r} is not one of 'mean', 'iqm'")
    # one step axis for all panels: a metric evaluated at fewer steps (NaN elsewhere) is drawn against the same range
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False, sharex=True)
    drew = False
    for ax, metric in zip(axes[0], metrics):
        for label, runs in groups.items():
            folders = [pathlib.Path(r) for r in runs]
            skipped: List[str] = []
            steps, values = _group_evaluations(folders, metric, skipped)
            for line in skipped:
                print(f"plot curves: {metric} of {label!r} leaves out {line}", file=sys.stderr)
            if steps is None:
                continue
            runs = f"{len(values)} run{'s' if len(values) > 1 else ''}"
            if aggregate == "iqm":
                centre, (low, high) = iqm_curve_interval(values) if len(values) > 1 else (values[0], (None, None))
                (line,) = ax.plot(steps, centre, label=f"{label} (IQM, {runs})", **_gap_markers(centre))
            else:
                with warnings.catch_warnings():  # a step no run evaluated stays NaN: a gap in the curve
                    warnings.simplefilter("ignore", RuntimeWarning)
                    centre = np.nanmean(values, axis=0)
                    spread = np.nanstd(values, axis=0)
                low, high = centre - spread, centre + spread
                (line,) = ax.plot(steps, centre, label=f"{label} ({runs})", **_gap_markers(centre))
            if len(values) > 1:
                ax.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
            drew = True
            if metric == "F":
                configs = [r / c.name / "config.yml" for r in folders for c in r.iterdir() if (r / c.name / "config.yml").is_file()]
                config = yaml.safe_load(configs[0].read_text()) if configs else {}
                if config.get("prior") == "categorical":
                    ax.axhline(np.log(config["latent_dim"]), color=line.get_color(), linestyle="--", linewidth=1,
                               label=f"log K = {np.log(config['latent_dim']):.2f}")
        every_run = [pathlib.Path(r) for runs in groups.values() for r in runs]
        for (label, key), style in zip((reference_curves or {}).get(metric, {}).items(), ("--", (0, (5, 1, 1, 1)))):
            steps, values = _group_evaluations(every_run, key)
            if steps is not None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    ax.plot(steps, np.nanmean(values, axis=0), color="0.4", linestyle=style, linewidth=1.2,
                            label=f"{label} (each evaluation)")
        for (label, value), style in zip((references or {}).get(metric, {}).items(), (":", "-.", "--")):
            ax.axhline(value, color="0.4", linestyle=style, linewidth=1.2, label=f"{label}: {value:.3f}")
        ax.set(ylabel=f"{metric}" + (" (nats per step)" if metric == "F" else ""), title=metric)
        _steps_axis(ax)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    if not drew:
        plt.close(fig)
        raise ValueError(f"no evaluations of {', '.join(metrics)} in the given runs")
    band = "95% bootstrap interval of the IQM" if aggregate == "iqm" else "band: +- one std"
    fig.suptitle(f"{title} ({band})" if title else band)
    return _save(fig, out)


def plot_skills(trajectories: Sequence[np.ndarray], latents: np.ndarray, out: PathLike, discrete: bool,
                title: str = "", axis_labels: Sequence[str] = ("x", "y"),
                walls: Sequence[Tuple[float, float, float]] = ()) -> pathlib.Path:
    """x-y trajectories ``(T_i, 2)`` (or ``(T_i, 1)`` against time) coloured by their latent, over a
    maze's ``walls`` (squares: centre x, centre y, side) when given."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for x, y, side in walls:
        ax.add_patch(plt.Rectangle((x - side / 2, y - side / 2), side, side, color="0.75", zorder=0))
    cmap = plt.get_cmap("tab10" if discrete else "hsv")
    for trajectory, z in zip(trajectories, latents):
        if discrete:
            color, label = cmap(int(np.argmax(z)) % 10), f"skill {int(np.argmax(z))}"
        else:
            angle = np.arctan2(z[1], z[0]) if len(z) > 1 else np.pi * z[0]
            color, label = cmap((angle + np.pi) / (2 * np.pi)), np.array2string(z[:2], precision=2, separator=",")
        if trajectory.shape[1] == 1:
            ax.plot(np.arange(len(trajectory)), trajectory[:, 0], color=color, label=label)
        else:
            ax.plot(trajectory[:, 0], trajectory[:, 1], color=color, label=label)
            ax.plot(trajectory[-1, 0], trajectory[-1, 1], "o", color=color)
    if trajectories and trajectories[0].shape[1] == 1:
        ax.set(xlabel="step", ylabel=axis_labels[0])
    else:
        ax.set(xlabel=axis_labels[0], ylabel=axis_labels[1])
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best", ncol=2)
    ax.set_title(title)
    return _save(fig, out)
