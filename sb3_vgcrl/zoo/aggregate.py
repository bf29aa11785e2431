"""Aggregates of a metric over runs (seeds): mean and std, and the interquartile mean (IQM) with a
stratified-bootstrap confidence interval (rliable; Agarwal et al., NeurIPS 2021).

Each run is one score (a run's last evaluation) or one score per evaluation step. The bootstrap
resamples runs with replacement (one task: the stratified bootstrap of rliable reduces to this).
Decision: 2,000 bootstrap replications (rliable's default is 50,000) and a fixed seed, so that a table
is the same each time it is made; both are parameters. rliable 1.2 draws its resamples from NumPy's
global generator whatever ``random_state`` says, so the seed is set there and the caller's state put back. With fewer than two finite runs there is no
interval (NaN). rliable's IQM over 3 runs cuts none of them (``trim_mean`` drops ``int(0.25 n)`` at each
end), so with 3 seeds the IQM is the mean and only its interval says more.
"""

import warnings
from typing import Tuple

import numpy as np
import scipy.stats
from rliable import library

#: bootstrap replications and their seed (see the module's docstring)
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95


def mean_std(values: np.ndarray) -> Tuple[float, float]:
    """Mean and standard deviation (ddof 0) of the finite values of ``values`` (runs,); NaN where
    there are none (the std: fewer than two)."""
    finite = values[np.isfinite(values)]
    return (float(finite.mean()) if len(finite) else float("nan"),
            float(finite.std()) if len(finite) > 1 else float("nan"))


def iqm_interval(values: np.ndarray, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE,
                 seed: int = BOOTSTRAP_SEED) -> Tuple[float, float, float]:
    """IQM over the finite runs of ``values`` (runs,) and its bootstrap interval: (iqm, low, high)."""
    finite = np.asarray(values, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if len(finite) == 0:
        return float("nan"), float("nan"), float("nan")
    if len(finite) == 1:
        return float(finite[0]), float("nan"), float("nan")
    iqm, (low, high) = iqm_curve_interval(finite[:, None], reps, confidence, seed)
    return float(iqm[0]), float(low[0]), float(high[0])


def iqm_curve_interval(values: np.ndarray, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE,
                       seed: int = BOOTSTRAP_SEED) -> Tuple[np.ndarray, np.ndarray]:
    """Per evaluation step, the IQM over runs of ``values`` (runs, steps) and its interval:
    ``(iqm (steps,), interval (2, steps))``, the interval's rows being the low and high ends."""
    scores = {"runs": np.asarray(values, dtype=np.float64)[:, None, :]}  # rliable's (runs, tasks, steps)

    def iqm_per_step(x: np.ndarray) -> np.ndarray:  # rliable's aggregate_iqm, on every step at once
        return scipy.stats.trim_mean(x.reshape(-1, x.shape[-1]), proportiontocut=0.25, axis=0)

    outside = np.random.get_state()  # rliable draws its resamples from NumPy's global generator
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():  # arch's note that RandomState will give way to Generator
            warnings.simplefilter("ignore", FutureWarning)
            points, intervals = library.get_interval_estimates(scores, iqm_per_step, reps=reps,
                                                               confidence_interval_size=confidence,
                                                               random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(outside)
    return points["runs"], intervals["runs"]
