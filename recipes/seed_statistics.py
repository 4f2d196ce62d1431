r"""Statistics over a handful of seeds: what the paper's table reports per task, with its uncertainty.

- :func:`censored_quantiles`: the median and quartiles of the cycles or env steps to a test-success
  level, where a seed that never got there counts at its budget (censored, not dropped) and a
  quantile that rests on such a seed is flagged: the true one is later (:func:`censored_median`:
  the median alone, ``inf`` where flagged).
- :func:`ratio_of_medians`: the speed-up ``median(slower arm) / median(faster arm)`` in env steps to
  a level, with a percentile-bootstrap interval that resamples the seeds within each arm
  (:class:`RatioEstimate` says whether censoring makes it a lower or an upper bound);
  :func:`verdict` reads a paper's claim off it.
- :func:`iqm_interval` and :func:`probability_of_improvement`: the interquartile mean and the
  probability that one arm's seed beats the other's (Agarwal et al., 2021, *Deep RL at the Edge of
  the Statistical Precipice*), with rliable's stratified-bootstrap intervals.

rliable's bootstraps draw from numpy's global random state (their ``random_state`` argument does
not reach the draws): :func:`iqm_interval` and :func:`probability_of_improvement` seed it for the
call and restore it afterwards, so that a table regenerates digit for digit and a caller's own
stream is left as it was. Arrays in, arrays or floats out: no torch, no run folders
(``recipes/sweep.py`` reads those).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Iterator, Sequence

import numpy as np
import scipy.stats
from rliable import library as rly
from rliable import metrics as rly_metrics

#: Coverage of every interval here, and the bootstrap's replicates unless told otherwise.
CONFIDENCE = 0.95
REPS = 2000

#: :func:`verdict`'s readings of a claim.
REPRODUCED, NOT_REPRODUCED, REVERSED, NOT_REACHED = "reproduced", "not reproduced", "reversed", "not reached"


def censored_quantiles(
    values: Sequence[float] | np.ndarray,
    censored: Sequence[bool] | np.ndarray,
    q: Sequence[float] = (25.0, 50.0, 75.0),
    *,
    axis: int = -1,
) -> tuple[np.ndarray, np.ndarray]:
    """Quantiles of event times of which some are censored, and which of them are lower bounds.

    A censored entry (a seed that never reached the level) enters at its value, its budget. A
    quantile is flagged where it rests on a censored entry: moving the censored entries later
    moves it, so the true quantile is later than the one returned (a ``> x`` cell). With every seed
    on one budget, a median is flagged when at least half the seeds are censored.

    Args:
        values (array): the event times (cycles or env steps), censored ones at their budget.
        censored (array of bool): broadcastable to ``values``: the entries that are budgets.
        q (sequence of float): percentiles in [0, 100]. Defaults to the quartiles and the median.

    Keyword Args:
        axis (int): the axis of the seeds. Defaults to the last.

    Returns:
        ``(quantiles, flagged)``: two arrays of shape ``(len(q), *values' shape without axis)``.

    Examples:
        >>> quantiles, flagged = censored_quantiles([3, 5, 80], [False, False, True])
        >>> quantiles.tolist(), flagged.tolist()
        ([4.0, 5.0, 42.5], [False, False, True])
    """
    values = np.asarray(values, dtype=float)
    censored = np.broadcast_to(np.asarray(censored, dtype=bool), values.shape)
    if values.shape[axis] == 0:
        raise ValueError("censored_quantiles needs at least one value along the seeds' axis.")
    if np.isnan(values).any():
        raise ValueError("censored_quantiles got NaN: a censored entry enters at its budget, not as NaN.")
    at_budget = np.percentile(values, q, axis=axis)
    # every censored entry moved beyond every value: a quantile that moves with them rests on one
    later = values + censored * (2.0 * np.abs(values).max() + 1.0)
    return at_budget, np.percentile(later, q, axis=axis) != at_budget


def censored_median(values: Sequence[float] | np.ndarray, censored: Sequence[bool] | np.ndarray) -> float:
    """The median of :func:`censored_quantiles` over one set of seeds, ``inf`` where it rests on a
    censored entry (the true median is later: "not reached" where at least half the seeds did not get there).

    Args:
        values (array): the event times, censored ones at their budget, ``[n]``.
        censored (array of bool): the entries that are budgets, ``[n]``.

    Examples:
        >>> censored_median([3, 5, 80], [False, False, True]), censored_median([3, 80], [False, True])
        (5.0, inf)
    """
    (median,), (flagged,) = censored_quantiles(values, censored, [50.0])
    return float("inf") if flagged else float(median)


@dataclass(frozen=True)
class RatioEstimate:
    """``median(numerator) / median(denominator)`` and its bootstrap interval.

    ``bound`` is what censoring makes of it: ``"exact"`` where both medians were reached,
    ``"lower"`` where only the numerator's is censored (its true median is later, so the ratio is
    at least this: ``≥``), ``"upper"`` where only the denominator's is (``≤``), ``"none"`` where
    both are (neither arm's median reached the level: no ratio).
    """

    ratio: float
    low: float
    high: float
    bound: str

    def __str__(self) -> str:
        return self.format()

    def format(self, digits: int = 2) -> str:
        """``2.12 [1.50, 2.60]``, ``≥ 2.10 [1.60, 3.00]``, ``≤ 0.80 [...]`` or ``-`` (``bound="none"``)."""
        if self.bound == "none":
            return "-"
        sign = {"exact": "", "lower": "≥ ", "upper": "≤ "}[self.bound]
        return f"{sign}{self.ratio:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def ratio_of_medians(
    numerator: Sequence[float] | np.ndarray,
    denominator: Sequence[float] | np.ndarray,
    *,
    numerator_censored: Sequence[bool] | np.ndarray | None = None,
    denominator_censored: Sequence[bool] | np.ndarray | None = None,
    reps: int = REPS,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> RatioEstimate:
    """The ratio of two arms' median env steps to a level, with a percentile-bootstrap interval.

    Each replicate resamples the seeds of each arm with replacement, independently (the arms'
    seeds are not paired), and takes the ratio of the resampled medians, censored seeds at their
    budget; all replicates are drawn at once, as one ``[reps, seeds]`` index array per arm.

    Args:
        numerator (array): one arm's env steps per seed (e.g. HER's, the arm a paper calls slower).
        denominator (array): the other arm's (e.g. HERDT's).

    Keyword Args:
        numerator_censored (array of bool, optional): the numerator's seeds that never got there
            (their entry is their budget). Defaults to none.
        denominator_censored (array of bool, optional): the same for the denominator.
        reps (int): bootstrap replicates. Defaults to :data:`REPS`.
        confidence (float): the interval's coverage. Defaults to :data:`CONFIDENCE`.
        seed (int): the resampling's seed (the same data and seed give the same interval).

    Returns:
        a :class:`RatioEstimate`.

    Examples:
        >>> print(ratio_of_medians([180_000, 110_000, 187_500], [85_000, 77_500, 110_000]))
        2.12 [1.00, 2.42]
        >>> print(ratio_of_medians([210_000] * 3, [100_000, 92_500, 137_500], numerator_censored=[True] * 3))
        ≥ 2.10 [1.53, 2.27]
    """
    if not 0.0 < confidence < 1.0 or reps < 1:
        raise ValueError(f"need 0 < confidence < 1 and reps >= 1; got confidence={confidence}, reps={reps}.")
    arms = []
    for name, values, censored in (
        ("numerator", numerator, numerator_censored),
        ("denominator", denominator, denominator_censored),
    ):
        values = np.asarray(values, dtype=float)
        if values.ndim != 1 or values.size == 0 or not (values > 0).all():
            raise ValueError(f"{name} must be a non-empty 1-D array of positive env steps; got {values!r}.")
        censored = np.zeros(values.shape, bool) if censored is None else np.asarray(censored, dtype=bool)
        if censored.shape != values.shape:
            raise ValueError(f"{name}_censored has shape {censored.shape}; {name} has {values.shape}.")
        arms.append((values, censored))
    (num, num_censored), (den, den_censored) = arms
    num_median, num_flag = (a[0] for a in censored_quantiles(num, num_censored, [50.0]))
    den_median, den_flag = (a[0] for a in censored_quantiles(den, den_censored, [50.0]))
    bound = {(False, False): "exact", (True, False): "lower", (False, True): "upper", (True, True): "none"}[
        (bool(num_flag), bool(den_flag))
    ]
    rng = np.random.default_rng(seed)
    num_medians = np.median(num[rng.integers(0, num.size, (reps, num.size))], axis=1)
    den_medians = np.median(den[rng.integers(0, den.size, (reps, den.size))], axis=1)
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(num_medians / den_medians, [tail, 100.0 - tail])
    return RatioEstimate(float(num_median / den_median), float(low), float(high), bound)


def verdict(estimate: RatioEstimate, *, direction: int = 1) -> str:
    """What the ratio's interval says of a paper's claim about it.

    ``direction`` is the claim: ``1``, the ratio is above 1 (``slower / faster`` with the paper's
    faster arm in the denominator); ``-1``, below 1; ``0``, no difference. Then the claim is
    :data:`REPRODUCED` where the interval lies on the paper's side of 1 (for ``0``: contains 1),
    :data:`REVERSED` where it lies on the other side, :data:`NOT_REPRODUCED` where it contains 1
    (for ``0``: excludes it). A bound only speaks one way: a lower bound (``≥``) whose interval
    lies below 1 is no reversal (the true ratio may be larger), an upper bound (``≤``) whose
    interval lies above 1 no reproduction, and neither bound can show that there is no difference
    (the side it leaves open is unbounded); those read :data:`NOT_REPRODUCED`. :data:`NOT_REACHED`
    where neither arm's median reached the level.

    Args:
        estimate (RatioEstimate): from :func:`ratio_of_medians`.

    Keyword Args:
        direction (int): the paper's claim, ``1``, ``-1`` or ``0``. Defaults to ``1``.

    Examples:
        >>> verdict(RatioEstimate(2.1, 1.6, 3.0, "lower"))
        'reproduced'
        >>> verdict(RatioEstimate(1.1, 0.8, 1.5, "exact"))
        'not reproduced'
        >>> verdict(RatioEstimate(0.5, 0.3, 0.7, "exact"))
        'reversed'
    """
    if direction not in (1, -1, 0):
        raise ValueError(f"direction must be 1 (ratio above 1), -1 (below 1) or 0 (no difference); got {direction!r}.")
    if estimate.bound == "none":
        return NOT_REACHED
    above = estimate.low > 1.0 and estimate.bound != "upper"
    below = estimate.high < 1.0 and estimate.bound != "lower"
    if direction == 0:
        return REPRODUCED if estimate.bound == "exact" and not (above or below) else NOT_REPRODUCED
    if direction == -1:
        above, below = below, above
    return REPRODUCED if above else REVERSED if below else NOT_REPRODUCED


def iqm(scores: np.ndarray, *, axis: int | tuple[int, ...] = 0) -> np.ndarray:
    """The interquartile mean: the mean of the middle half, a quarter of the values cut at each end
    (for ``n`` values, ``floor(n / 4)`` at each end, as rliable's ``aggregate_iqm``).

    Args:
        scores (array): e.g. ``[seeds, points]``.

    Keyword Args:
        axis (int or tuple of int): the axes averaged over (flattened together). Defaults to 0.

    Examples:
        >>> float(iqm(np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 1.0])))  # mean of 0.2 .. 0.5
        0.35
    """
    scores = np.asarray(scores, dtype=float)
    axes = (axis,) if isinstance(axis, int) else tuple(axis)
    axes = tuple(a % scores.ndim for a in axes)
    rest = [a for a in range(scores.ndim) if a not in axes]
    flat = np.transpose(scores, (*axes, *rest)).reshape(-1, *(scores.shape[a] for a in rest))
    return scipy.stats.trim_mean(flat, 0.25, axis=0)


@contextlib.contextmanager
def _numpy_global_seed(seed: int) -> Iterator[None]:
    """numpy's global random state seeded for the block and restored after it: rliable's
    bootstraps draw from it whatever ``random_state`` they are given."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _runs_by_tasks(scores: np.ndarray, name: str, *, min_ndim: int = 2) -> np.ndarray:
    scores = np.asarray(scores, dtype=float)
    if scores.ndim < min_ndim or scores.shape[0] == 0:
        raise ValueError(f"{name} must be shaped [runs, tasks, ...] with at least one run; got shape {scores.shape}.")
    if np.isnan(scores).any():
        raise ValueError(f"{name} holds NaN (an untested cycle?): the bootstrap needs a score for every run.")
    return scores


def iqm_interval(
    scores: np.ndarray, *, reps: int = REPS, confidence: float = CONFIDENCE, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IQM over runs and tasks at each point, with stratified-bootstrap percentile intervals.

    rliable's ``get_interval_estimates``: each replicate resamples the runs within each task (the
    stratum), and the IQM of the replicate is taken over all its runs and tasks at each point (a
    cycle, a block of cycles). For one task's seeds, pass ``[seeds, 1, points]``.

    Args:
        scores (array): ``[runs, tasks]`` or ``[runs, tasks, points]``, no NaN.

    Keyword Args:
        reps (int): bootstrap replicates. Defaults to :data:`REPS`.
        confidence (float): the intervals' coverage. Defaults to :data:`CONFIDENCE`.
        seed (int): the resampling's seed.

    Returns:
        ``(iqm, low, high)``: arrays of shape ``scores.shape[2:]`` (``()`` for ``[runs, tasks]``).

    Examples:
        >>> point, low, high = iqm_interval(np.array([[0.2], [0.4], [0.6], [0.8]]), reps=200)
        >>> round(float(point), 2), bool(low <= point <= high)
        (0.5, True)
    """
    scores = _runs_by_tasks(scores, "scores")

    def statistic(sample: np.ndarray) -> np.ndarray:
        return np.atleast_1d(iqm(sample, axis=(0, 1)))

    with _numpy_global_seed(seed):
        points, intervals = rly.get_interval_estimates(
            {"scores": scores}, statistic, reps=reps, confidence_interval_size=confidence
        )
    shape = scores.shape[2:]
    return points["scores"].reshape(shape), intervals["scores"][0].reshape(shape), intervals["scores"][1].reshape(shape)


def probability_of_improvement(
    x: np.ndarray, y: np.ndarray, *, reps: int = REPS, confidence: float = CONFIDENCE, seed: int = 0
) -> tuple[float, float, float]:
    """``P(X > Y)``: the chance that a run of ``x`` scores above a run of ``y`` on the same task
    (ties count a half; averaged over tasks), with a stratified-bootstrap interval that resamples
    each algorithm's runs independently within each task (rliable).

    It is 1 where every run of ``x`` beats every run of ``y``, 0.5 for two identical sets of runs,
    0 where every run of ``y`` beats every run of ``x``.

    Args:
        x (array): ``[runs_x, tasks]`` scores of the algorithm said to improve (e.g. HERDT).
        y (array): ``[runs_y, tasks]`` scores of the other (e.g. HER).

    Keyword Args:
        reps (int): bootstrap replicates. Defaults to :data:`REPS`.
        confidence (float): the interval's coverage. Defaults to :data:`CONFIDENCE`.
        seed (int): the resampling's seed.

    Returns:
        ``(p, low, high)``.

    Examples:
        >>> p, low, high = probability_of_improvement(np.array([[0.9], [0.8]]), np.array([[0.1], [0.2]]), reps=200)
        >>> p, low, high
        (1.0, 1.0, 1.0)
    """
    x, y = _runs_by_tasks(x, "x"), _runs_by_tasks(y, "y")
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y must be [runs, tasks] over the same tasks; got shapes {x.shape} and {y.shape}.")
    with _numpy_global_seed(seed):
        points, intervals = rly.get_interval_estimates(
            {"pair": [x, y]}, rly_metrics.probability_of_improvement, reps=reps, confidence_interval_size=confidence
        )
    low, high = np.ravel(intervals["pair"])
    return float(points["pair"]), float(low), float(high)
