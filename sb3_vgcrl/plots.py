"""Plots (matplotlib, PNG): learning curves from run folders."""

import pathlib
from typing import Optional, Sequence, Union

import numpy as np

PathLike = Union[str, pathlib.Path]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_learning_curve(runs: Sequence[PathLike], out: PathLike, title: str = "", window: int = 10) -> Optional[pathlib.Path]:
    """Intrinsic episode return (monitor files, rolling mean over ``window`` episodes) and,
    where evaluations exist, eval F (nats per step) against env steps, one line per run.

    :return: the PNG's path, or ``None`` when no run has a finished episode yet.
    """
    from stable_baselines3.common.monitor import LoadMonitorResultsError
    from stable_baselines3.common.results_plotter import load_results

    from sb3_vgcrl.atomic import atomic_open

    plt = _pyplot()
    fig, (ax_return, ax_f) = plt.subplots(1, 2, figsize=(11, 4))
    drew = False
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
    if not drew:
        plt.close(fig)
        return None
    ax_return.set(xlabel="env steps", ylabel="intrinsic return (nats)", title="training episodes")
    ax_f.set(xlabel="env steps", ylabel="F (nats per step)", title="evaluation")
    for ax in (ax_return, ax_f):
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    out = pathlib.Path(out)
    with atomic_open(out) as file:
        fig.savefig(file, format="png", dpi=100)
    plt.close(fig)
    return out
