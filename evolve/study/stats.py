"""Statistics for the sweep: thin, documented wrappers over :mod:`scipy.stats`.

Episode-level (every episode one observation):

- :func:`bootstrap_ci` -- percentile bootstrap confidence interval, seeded
  (:func:`scipy.stats.bootstrap`, vectorized).
- :func:`mann_whitney_u` -- two-sided Mann-Whitney U test, normal approximation with
  tie and continuity corrections (:func:`scipy.stats.mannwhitneyu`).
- :func:`spearman`, :func:`spearman_p` -- Spearman's rank correlation and its p
  (:func:`scipy.stats.spearmanr`).

Run-level (the unit is a run, i.e. one evolved network; its episodes share that network
and are not independent of each other):

- :func:`run_means` -- each run's episodes reduced to their mean.
- :func:`compare_runs` -- Mann-Whitney U on the run means, exact for small samples; for
  two sets of replicated runs (networks against networks).
- :func:`compare_run_means` -- Welch's t-test of the difference in means on the run
  means (the cluster-summary analysis) with its confidence interval; for networks against
  a hand-written baseline, one fixed policy whose episodes are its independent units.
- :func:`cluster_bootstrap_ci` -- percentile bootstrap CI of the mean that resamples runs.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

EXACT_MAX_SPLITS = 200_000
""":func:`compare_runs` computes the exact p when the two samples can be split in at most
this many ways (``comb(n1 + n2, n1)``; 10 against 10 runs is 184,756).  With ties the
permutation p enumerates every split: about 3 s for 10 against 10, 0.7 s for 9 against 9."""


def rankdata(values: Sequence[float]) -> np.ndarray:
    """Ranks 1..n, ties get the average of the ranks they span (``scipy.stats.rankdata``,
    ``method="average"``)."""
    return _st.rankdata(np.asarray(values, dtype=np.float64), method="average")


@dataclass(frozen=True)
class MannWhitney:
    u1: float
    """U of the first sample: pairs (x, y) with x > y, plus half the ties."""
    u2: float
    z: float
    """Normal deviate of U1 (positive: the first sample tends to be larger)."""
    p: float
    """Two-sided p-value."""
    n1: int
    n2: int

    @property
    def effect(self) -> float:
        """Common-language effect size U1 / (n1 n2): P(X > Y) + P(X = Y)/2."""
        return self.u1 / (self.n1 * self.n2)


def mann_whitney_u(
    x: Sequence[float], y: Sequence[float], *, continuity: bool = True
) -> MannWhitney:
    """Two-sided Mann-Whitney U test, normal approximation with tie correction.

    ``U1`` and ``p`` are :func:`scipy.stats.mannwhitneyu` (``alternative="two-sided"``,
    ``method="asymptotic"``, ``use_continuity=continuity``): ``U1 = R1 - n1 (n1 + 1) / 2``
    with ``R1`` the rank sum of ``x`` in the pooled sample; ``mu = n1 n2 / 2``;
    ``sigma^2 = n1 n2 (n + 1) / 12 * tiecorrect`` (``scipy.stats.tiecorrect``:
    ``1 - sum(t^3 - t) / (n^3 - n)`` over tie groups of size t); ``z = (U1 - mu -+ 0.5) /
    sigma`` (continuity correction towards mu, never past it); ``p = erfc(|z| / sqrt 2)``.
    scipy returns no z, so ``z`` is computed here from the same terms.  All values equal:
    z = 0, p = 1.
    """
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    n1, n2 = len(a), len(b)
    if n1 == 0 or n2 == 0:
        raise ValueError("mann_whitney_u: both samples must be non-empty")
    n = n1 + n2
    pooled = np.concatenate([a, b])
    tie = float(_st.tiecorrect(_st.rankdata(pooled))) if n > 1 else 0.0
    var = n1 * n2 * (n + 1) / 12.0 * tie
    if var <= 0:  # all values equal (or n = 2 with a tie): no evidence either way
        u1 = n1 * n2 / 2.0
        return MannWhitney(u1=u1, u2=u1, z=0.0, p=1.0, n1=n1, n2=n2)
    res = _st.mannwhitneyu(
        a, b, alternative="two-sided", method="asymptotic", use_continuity=continuity
    )
    u1 = float(res.statistic)
    diff = u1 - n1 * n2 / 2.0
    if continuity:
        diff = math.copysign(max(abs(diff) - 0.5, 0.0), diff)
    z = diff / math.sqrt(var)
    return MannWhitney(u1=u1, u2=n1 * n2 - u1, z=z, p=float(res.pvalue), n1=n1, n2=n2)


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable[..., float] = np.mean,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic``; same seed, same interval.

    :func:`scipy.stats.bootstrap` with ``method="percentile"``, ``n_resamples=n_boot``,
    ``confidence_level=level`` and ``rng=Generator(PCG64(seed))``: ``n_boot`` resamples of
    ``len(values)`` values drawn with replacement; the bounds are the ``(1 - level) / 2``
    and ``(1 + level) / 2`` quantiles (linear interpolation) of the resampled statistics.
    A ``statistic`` that takes ``axis`` (``np.mean``, ``np.median``) is evaluated on all
    resamples at once; any other is called once per resample.  NaN for no values; one
    value ``v`` gives ``(v, v)`` (every resample is that value; scipy needs two).
    """
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return (math.nan, math.nan)
    if len(x) == 1:
        v = float(statistic(x))
        return (v, v)
    with warnings.catch_warnings():
        # constant data: scipy warns although the percentile interval (v, v) is exact
        warnings.simplefilter("ignore", _st.DegenerateDataWarning)
        res = _st.bootstrap(
            (x,),
            statistic,
            n_resamples=n_boot,
            confidence_level=level,
            method="percentile",
            rng=np.random.Generator(np.random.PCG64(seed)),
        )
    ci = res.confidence_interval
    return (float(ci.low), float(ci.high))


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rho (``scipy.stats.spearmanr``): Pearson correlation of the average
    ranks; NaN if a side is constant."""
    return _spearmanr(x, y)[0]


def spearman_p(x: Sequence[float], y: Sequence[float]) -> float:
    """Two-sided p of rho = 0 from ``scipy.stats.spearmanr``: Student's t with n - 2
    degrees of freedom, ``t = rho sqrt((n - 2) / (1 - rho^2))``.  NaN if a side is
    constant or n < 3."""
    if len(x) < 3:
        return math.nan
    return _spearmanr(x, y)[1]


def _spearmanr(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    if len(a) != len(b):
        raise ValueError("spearman: x and y must have the same length")
    if len(a) < 2 or np.all(a == a[0]) or np.all(b == b[0]):
        return (math.nan, math.nan)
    res = _st.spearmanr(a, b)
    return (float(res.statistic), float(res.pvalue))


# ---------------------------------------------------------------------- run level


def run_means(runs: Sequence[Sequence[float]]) -> np.ndarray:
    """The mean of each run's episodes (one value per run)."""
    if any(len(r) == 0 for r in runs):
        raise ValueError("run_means: every run needs at least one episode")
    return np.array([float(np.mean(np.asarray(r, dtype=np.float64))) for r in runs])


@dataclass(frozen=True)
class RunTest:
    """A test in which each run is one observation."""

    u: float
    """Mann-Whitney U of the first side's run means (pairs a > b, plus half the ties)."""
    p: float
    """Two-sided p-value."""
    runs_a: int
    runs_b: int
    method: str
    """``"exact"`` (no ties), ``"permutation"`` (exact, conditional on the ties) or
    ``"asymptotic"`` (normal approximation with tie and continuity corrections)."""

    @property
    def effect(self) -> float:
        """U / (runs_a runs_b): P(a run of a beats a run of b) + P(tie)/2."""
        return self.u / (self.runs_a * self.runs_b)


def compare_runs(a_runs: Sequence[Sequence[float]], b_runs: Sequence[Sequence[float]]) -> RunTest:
    """Two-sided Mann-Whitney U test with runs, not episodes, as the unit.

    Each run's episodes are reduced to their mean (:func:`run_means`); the run means of
    ``a`` and ``b`` are compared by :func:`scipy.stats.mannwhitneyu`.  While the samples
    can be split in at most :data:`EXACT_MAX_SPLITS` ways the p is exact: without ties
    scipy's exact null distribution of U (``method="exact"``); with ties (e.g. several
    runs at 100 % success) the exact permutation distribution of U given the tied values
    (a ``PermutationMethod`` over every split).  Larger samples: the normal approximation,
    as :func:`mann_whitney_u`.  Example: 3 runs, all above 3 others: U = 9 and
    p = 2 / comb(6, 3) = 0.1.
    """
    a, b = run_means(a_runs), run_means(b_runs)
    n1, n2 = len(a), len(b)
    if n1 == 0 or n2 == 0:
        raise ValueError("compare_runs: both sides need at least one run")
    pooled = np.concatenate([a, b])
    if np.all(pooled == pooled[0]):
        return RunTest(u=n1 * n2 / 2.0, p=1.0, runs_a=n1, runs_b=n2, method="exact")
    ties = len(np.unique(pooled)) < len(pooled)
    if math.comb(n1 + n2, n1) > EXACT_MAX_SPLITS:
        method: str = "asymptotic"
        how: object = "asymptotic"
    elif not ties:
        method = how = "exact"
    else:
        method = "permutation"
        how = _st.PermutationMethod(n_resamples=np.inf)
    res = _st.mannwhitneyu(a, b, alternative="two-sided", method=how)
    p = min(1.0, float(res.pvalue))
    return RunTest(u=float(res.statistic), p=p, runs_a=n1, runs_b=n2, method=method)


@dataclass(frozen=True)
class MeanDifference:
    """Welch's t-test of mean(a) - mean(b), each side's unit its runs."""

    diff: float
    """Mean of a's run means minus mean of b's."""
    ci_low: float
    ci_high: float
    """Welch confidence interval of ``diff``."""
    t: float
    df: float
    """Welch-Satterthwaite degrees of freedom."""
    p: float
    """Two-sided p-value."""
    runs_a: int
    runs_b: int


def compare_run_means(
    a_runs: Sequence[Sequence[float]],
    b_runs: Sequence[Sequence[float]],
    *,
    level: float = 0.95,
) -> MeanDifference:
    """Cluster-summary test of a difference in means: Welch's t on the run means.

    Each run is reduced to its mean (:func:`run_means`), then
    :func:`scipy.stats.ttest_ind` with ``equal_var=False`` compares the two sets of run
    means; the interval is its ``confidence_interval(level)``.  The variance of a side is
    its between-run variance, so episodes of one network are not counted as independent.
    A side that is one fixed policy (a hand-written baseline, evaluated once) has no runs:
    pass its episodes as runs of one episode each, its independent units.  (A rank test
    of run means against single episodes would compare distributions of different spread,
    and against the baseline's one mean can never reach p < 2 / (runs + 1).)

    One side constant (say every run at 100 % success): the other side's variance alone.
    Both sides constant: p = 1 if the means are equal, else 0, and the interval is the
    difference itself.  NaN where a side has one unit and the other is not constant.
    """
    a, b = run_means(a_runs), run_means(b_runs)
    if len(a) == 0 or len(b) == 0:
        raise ValueError("compare_run_means: both sides need at least one run")
    diff = float(a.mean() - b.mean())
    if np.all(a == a[0]) and np.all(b == b[0]):
        t = 0.0 if diff == 0 else math.copysign(math.inf, diff)
        p = 1.0 if diff == 0 else 0.0
        return MeanDifference(diff, diff, diff, t, math.nan, p, len(a), len(b))
    if len(a) < 2 or len(b) < 2:
        # Welch needs a variance on each side; scipy would warn and return NaN
        return MeanDifference(
            diff, math.nan, math.nan, math.nan, math.nan, math.nan, len(a), len(b)
        )
    with warnings.catch_warnings():
        # a constant side (every run at 100 % success) has variance exactly 0, but scipy
        # warns of "catastrophic cancellation" for it; the other side's variance stands
        if np.all(a == a[0]) or np.all(b == b[0]):
            warnings.filterwarnings("ignore", "Precision loss", RuntimeWarning)
        res = _st.ttest_ind(a, b, equal_var=False)
    ci = res.confidence_interval(confidence_level=level)
    return MeanDifference(
        diff=diff,
        ci_low=float(ci.low),
        ci_high=float(ci.high),
        t=float(res.statistic),
        df=float(res.df),
        p=float(res.pvalue),
        runs_a=len(a),
        runs_b=len(b),
    )


def cluster_bootstrap_ci(
    runs: Sequence[Sequence[float]],
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean that resamples whole runs.

    :func:`bootstrap_ci` of the run means (:func:`run_means`): the statistic is the mean
    of the run means, which is the pooled episode mean when every run has as many
    episodes (as in the sweep).  Runs of one episode each make it the episode bootstrap.
    NaN for no runs.
    """
    if len(runs) == 0:
        return (math.nan, math.nan)
    return bootstrap_ci(run_means(runs), n_boot=n_boot, level=level, seed=seed)
