"""The report's statistics, rliable's (Agarwal et al., NeurIPS 2021): percentile
stratified-bootstrap 95% confidence intervals over seeds, of a mean and of a whole curve, and
the probability of improvement of one agent over another (a Mann-Whitney statistic over the
seeds' scores). The same scores give the same intervals: the bootstrap is seeded."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from hdreprel.grids.results import Run

BOOTSTRAP_REPS = 2000
"""Bootstrap resamples of every interval."""


def interval(values: Sequence[float]) -> tuple[float, float, float]:
    """The mean of ``values`` (one per seed) and its 95% stratified-bootstrap CI."""
    from rliable import library, metrics

    scores = np.asarray(values, dtype=float).reshape(-1, 1)
    if len(scores) == 1 or np.all(scores == scores[0]):
        v = float(scores.mean())
        return v, v, v
    point, ci = _bootstrap(
        library,
        {"x": scores},
        lambda s: np.array([metrics.aggregate_mean(s)]),
        reps=BOOTSTRAP_REPS,
    )
    return float(point["x"][0]), float(ci["x"][0][0]), float(ci["x"][1][0])


def _bootstrap(library: Any, scores: dict[str, Any], func: Any, **kwargs: Any) -> Any:
    """rliable's interval estimates, the same for the same scores: its stratified bootstrap
    draws from numpy's global generator whatever ``random_state`` says (rliable 1.2), so the
    global one is seeded here and put back after."""
    state = np.random.get_state()
    np.random.seed(0)
    try:
        with warnings.catch_warnings():  # rliable hands arch a RandomState the deprecated way
            warnings.simplefilter("ignore", FutureWarning)
            return library.get_interval_estimates(scores, func, **kwargs)
    finally:
        np.random.set_state(state)


def improvement(ours: Sequence[float], theirs: Sequence[float]) -> tuple[float, float, float]:
    """P(a run of ours scores higher than one of theirs), with its 95% bootstrap CI."""
    from rliable import library, metrics

    x = np.asarray(ours, dtype=float).reshape(-1, 1)
    y = np.asarray(theirs, dtype=float).reshape(-1, 1)
    if len(x) < 2 or len(y) < 2:
        p = float(metrics.probability_of_improvement(x, y))
        return p, p, p
    point, ci = _bootstrap(
        library,
        {"pair": (x, y)},
        metrics.probability_of_improvement,
        reps=BOOTSTRAP_REPS,
    )
    low, high = np.ravel(ci["pair"])
    return float(np.ravel(point["pair"])[0]), float(low), float(high)


def curve(runs: list[Run], metric: Callable[[Run], np.ndarray]) -> tuple[np.ndarray, ...]:
    """Steps, mean and CI bounds of ``metric`` over ``runs`` at the evaluations all share:
    one bootstrap of the whole curve (rliable's way for sample-efficiency curves)."""
    from rliable import library, metrics

    steps = runs[0].steps
    for r in runs[1:]:
        steps = np.intersect1d(steps, r.steps)
    # runs x 1 task x evaluations
    scores = np.array([[metric(r)[np.searchsorted(r.steps, steps)]] for r in runs], dtype=float)
    if len(runs) == 1:
        mean = scores[0, 0]
        return steps, mean, mean, mean

    def means(s: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_mean(s[..., i]) for i in range(s.shape[-1])])

    point, ci = _bootstrap(library, {"x": scores}, means, reps=BOOTSTRAP_REPS)
    return steps, point["x"], ci["x"][0], ci["x"][1]
