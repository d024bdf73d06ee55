"""Point estimates and bootstrap intervals for a handful of seeds.

Follows rliable's definitions (Agarwal et al., 2021) so our numbers can be compared with the papers
that report them: IQM is the 25% trimmed mean over all runs pooled, intervals come from a
percentile bootstrap that resamples seeds *within* each task (stratified), and the probability of
improvement is the Mann-Whitney statistic normalised by the number of pairs. Every random function
takes an explicit seed or generator; nothing here touches the global numpy state or any file.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.stats
from numpy.typing import ArrayLike

Statistic = Callable[..., np.ndarray | float]
Scores = ArrayLike | Mapping[str, ArrayLike]
SeedLike = int | np.random.Generator

# ----------------------------------------------------------------------------- point estimates


def mean(x: ArrayLike, axis: int | None = None) -> np.ndarray | float:
    """Mean of the pooled runs (axis=None) or along an axis, for vectorised bootstraps."""
    return np.mean(np.asarray(x, dtype=float), axis=axis)


def median(x: ArrayLike, axis: int | None = None) -> np.ndarray | float:
    """Median of the pooled runs: robust to one diverged seed, but coarse with few seeds."""
    return np.median(np.asarray(x, dtype=float), axis=axis)


def iqm(x: ArrayLike, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: rliable's 25% trimmed mean over all runs pooled (axis=None)."""
    return scipy.stats.trim_mean(np.asarray(x, dtype=float), proportiontocut=0.25, axis=axis)


def optimality_gap(x: ArrayLike, axis: int | None = None, gamma: float = 1.0) -> np.ndarray | float:
    """rliable's optimality gap: the mean shortfall below ``gamma`` (1 = the paper's value on
    scores normalized by it); runs above it count 0, so lower is better."""
    return np.mean(np.maximum(gamma - np.asarray(x, dtype=float), 0.0), axis=axis)


_AGGREGATES: dict[str, Statistic] = {"mean": mean, "median": median, "iqm": iqm}
_VECTORISED = (*_AGGREGATES.values(), optimality_gap)


def aggregate(name: str) -> Statistic:
    """Look a statistic up by the name a protocol file uses."""
    try:
        return _AGGREGATES[name]
    except KeyError:
        raise ValueError(f"unknown statistic {name!r}; expected one of {sorted(_AGGREGATES)}") from None


def _statistic(statistic: str | Statistic) -> Statistic:
    return aggregate(statistic) if isinstance(statistic, str) else statistic


def _apply_rows(statistic: Statistic, samples: np.ndarray) -> np.ndarray:
    """Statistic of each bootstrap row: vectorised for ours, a loop for a caller's plain function."""
    if statistic in _VECTORISED:
        return np.asarray(statistic(samples, axis=-1), dtype=float)
    return np.array([float(statistic(row)) for row in samples])


def _rng(seed: SeedLike) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _as_tasks(scores: Scores) -> dict[str, np.ndarray]:
    """One shape for both inputs: a single task's seeds become a one-task dict."""
    if isinstance(scores, Mapping):
        return {str(k): np.asarray(v, dtype=float).ravel() for k, v in scores.items()}
    return {"": np.asarray(scores, dtype=float).ravel()}


def _percentiles(boot: np.ndarray, confidence: float) -> tuple[float, float]:
    alpha = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(boot, [alpha, 100.0 - alpha])
    return float(lo), float(hi)


def _stratified_resample(
    tasks: Mapping[str, np.ndarray], n_resamples: int, rng: np.random.Generator
) -> np.ndarray:
    """[n_resamples, total_runs]: seeds redrawn with replacement inside each task, then pooled."""
    parts = []
    for runs in tasks.values():
        if runs.size:
            parts.append(runs[rng.integers(0, runs.size, size=(n_resamples, runs.size))])
    return np.concatenate(parts, axis=1)


# ----------------------------------------------------------------------------- intervals


def bootstrap_ci(
    scores: Scores,
    statistic: str | Statistic = "mean",
    n_resamples: int = 10_000,
    confidence: float = 0.95,
    seed: SeedLike = 0,
) -> tuple[float, float, float]:
    """(point, lo, hi): percentile bootstrap, stratified by task when `scores` is a dict.

    The point estimate is the statistic of the data themselves, not the bootstrap mean. One seed
    gives a zero-width interval (honest: the bootstrap cannot see variation it never sampled);
    no seeds give NaNs.
    """
    stat = _statistic(statistic)
    tasks = _as_tasks(scores)
    pooled = np.concatenate(list(tasks.values()))
    if pooled.size == 0:
        return (math.nan, math.nan, math.nan)
    point = float(stat(pooled))
    boot = _apply_rows(stat, _stratified_resample(tasks, n_resamples, _rng(seed)))
    lo, hi = _percentiles(boot, confidence)
    return point, lo, hi


def normalize(scores: Mapping[str, ArrayLike], ranges: Mapping[str, tuple[float, float]]) -> dict[str, np.ndarray]:
    """Per-task (x - min) / (max - min), so tasks with different return scales can be pooled."""
    out = {}
    for task, runs in scores.items():
        if task not in ranges:
            raise KeyError(f"no normalisation range for task {task!r}")
        lo, hi = ranges[task]
        if hi == lo:
            raise ValueError(f"empty normalisation range for task {task!r}: ({lo}, {hi})")
        out[task] = (np.asarray(runs, dtype=float).ravel() - lo) / (hi - lo)
    return out


def normalized_iqm(
    scores: Mapping[str, ArrayLike],
    ranges: Mapping[str, tuple[float, float]],
    n_resamples: int = 10_000,
    confidence: float = 0.95,
    seed: SeedLike = 0,
) -> tuple[float, float, float]:
    """(point, lo, hi) of the IQM across tasks after per-task (min, max) normalisation."""
    return bootstrap_ci(normalize(scores, ranges), "iqm", n_resamples, confidence, seed)


# ----------------------------------------------------------------------------- improvement


def _poi_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) + 0.5 P(X = Y) for each row pair, through ranks (Mann-Whitney U / (nx ny))."""
    nx, ny = x.shape[-1], y.shape[-1]
    ranks = scipy.stats.rankdata(np.concatenate([x, y], axis=-1), axis=-1)
    u = ranks[..., :nx].sum(axis=-1) - nx * (nx + 1) / 2.0
    return u / (nx * ny)


def probability_of_improvement(x: Scores, y: Scores) -> float:
    """P(X > Y) + 0.5 P(X = Y); with dicts, averaged over the tasks both share (rliable)."""
    tx, ty = _as_tasks(x), _as_tasks(y)
    shared = [t for t in tx if t in ty and tx[t].size and ty[t].size]
    if not shared:
        return math.nan
    return float(np.mean([_poi_rows(tx[t][None], ty[t][None])[0] for t in shared]))


def probability_of_improvement_ci(
    x: Scores,
    y: Scores,
    n_resamples: int = 10_000,
    confidence: float = 0.95,
    seed: SeedLike = 0,
) -> tuple[float, float, float]:
    """(point, lo, hi) of the probability of improvement; both arms resampled per task."""
    tx, ty = _as_tasks(x), _as_tasks(y)
    shared = [t for t in tx if t in ty and tx[t].size and ty[t].size]
    if not shared:
        return (math.nan, math.nan, math.nan)
    rng = _rng(seed)
    boot = np.zeros(n_resamples)
    for t in shared:
        xs = tx[t][rng.integers(0, tx[t].size, size=(n_resamples, tx[t].size))]
        ys = ty[t][rng.integers(0, ty[t].size, size=(n_resamples, ty[t].size))]
        boot += _poi_rows(xs, ys)
    boot /= len(shared)
    lo, hi = _percentiles(boot, confidence)
    return probability_of_improvement(x, y), lo, hi


# ----------------------------------------------------------------------------- steps to threshold


def steps_to_threshold(
    env_steps: ArrayLike, returns: ArrayLike, threshold: float | ArrayLike, budget: float
) -> tuple[float, bool]:
    """(first env step whose evaluation return >= threshold, censored).

    ``threshold`` is a number, or one per evaluation (the lidar planners are measured against
    the random planner's return at the same evaluation, under the same mapper). A run that never
    gets there within the budget is right-censored: we only know its value exceeds the budget, so
    it comes back as (budget, True), never as a made-up number.
    """
    steps = np.asarray(env_steps, dtype=float).ravel()
    rets = np.asarray(returns, dtype=float).ravel()
    if steps.shape != rets.shape:
        raise ValueError(f"env_steps and returns differ in length: {steps.size} vs {rets.size}")
    thr = np.broadcast_to(np.asarray(threshold, dtype=float), rets.shape)
    order = np.argsort(steps, kind="stable")
    steps, rets, thr = steps[order], rets[order], thr[order]
    hit = (rets >= thr) & (steps <= budget)
    if not hit.any():
        return float(budget), True
    return float(steps[np.argmax(hit)]), False


# ----------------------------------------------------------------------------- profiles, curves


def performance_profile(
    scores: Scores,
    taus: ArrayLike,
    n_resamples: int = 2_000,
    confidence: float = 0.95,
    seed: SeedLike = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(profile, lo, hi) over `taus`: the fraction of runs scoring above each tau.

    With a dict, the fraction is taken per task and averaged (rliable's run-score distribution),
    so a task with more seeds does not weigh more; bands from the stratified bootstrap.
    """
    tasks = {k: v for k, v in _as_tasks(scores).items() if v.size}
    tau = np.asarray(taus, dtype=float).ravel()
    if not tasks:
        nan = np.full(tau.shape, math.nan)
        return nan, nan.copy(), nan.copy()
    rng = _rng(seed)
    point = np.mean([(runs[:, None] > tau).mean(axis=0) for runs in tasks.values()], axis=0)
    boot = np.zeros((n_resamples, tau.size))
    for runs in tasks.values():
        sample = runs[rng.integers(0, runs.size, size=(n_resamples, runs.size))]
        boot += (sample[:, :, None] > tau).mean(axis=1)
    boot /= len(tasks)
    alpha = 100.0 * (1.0 - confidence) / 2.0
    lo, hi = np.percentile(boot, [alpha, 100.0 - alpha], axis=0)
    return point, lo, hi


def mean_curve(curves: Sequence[tuple[ArrayLike, ArrayLike]]) -> tuple[np.ndarray, np.ndarray]:
    """Mean over seeds of several eval curves, on the steps where every seed has a value.

    Seeds usually share the evaluation schedule; when they do not, each is interpolated onto
    the union of steps inside the range all of them cover, never extrapolated.
    """
    cleaned = []
    for xs, ys in curves:
        x = np.asarray(xs, dtype=float).ravel()
        y = np.asarray(ys, dtype=float).ravel()
        keep = np.isfinite(x) & np.isfinite(y)
        x, y = x[keep], y[keep]
        if x.size:
            order = np.argsort(x, kind="stable")
            cleaned.append((x[order], y[order]))
    if not cleaned:
        return np.zeros(0), np.zeros(0)
    first = cleaned[0][0]
    if all(x.shape == first.shape and np.array_equal(x, first) for x, _ in cleaned):
        return first, np.mean([y for _, y in cleaned], axis=0)
    start = max(x[0] for x, _ in cleaned)
    stop = min(x[-1] for x, _ in cleaned)
    grid = np.unique(np.concatenate([x for x, _ in cleaned]))
    grid = grid[(grid >= start) & (grid <= stop)]
    if grid.size == 0:
        return np.zeros(0), np.zeros(0)
    return grid, np.mean([np.interp(grid, x, y) for x, y in cleaned], axis=0)
