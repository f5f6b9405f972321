"""Small statistics for the sweep (numpy only; scipy is not a dependency).

- :func:`bootstrap_ci` -- percentile bootstrap confidence interval, seeded.
- :func:`mann_whitney_u` -- two-sided Mann-Whitney U test, normal approximation with
  tie correction and continuity correction.
- :func:`spearman` -- Spearman rank correlation (average ranks for ties).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np


def rankdata(values: Sequence[float]) -> np.ndarray:
    """Ranks 1..n, ties get the average of the ranks they span."""
    x = np.asarray(values, dtype=np.float64)
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x), dtype=np.float64)
    sorted_x = x[order]
    i = 0
    while i < len(x):
        j = i
        while j + 1 < len(x) and sorted_x[j + 1] == sorted_x[i]:
            j += 1
        ranks[order[i : j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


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

    ``U1 = R1 - n1 (n1 + 1) / 2`` with ``R1`` the rank sum of ``x`` in the pooled sample;
    ``mu = n1 n2 / 2``; ``sigma^2 = n1 n2 / 12 * ((n + 1) - sum(t^3 - t) / (n (n - 1)))``
    over tie groups of size t; ``z = (U1 - mu -+ 0.5) / sigma`` (continuity correction
    towards mu); ``p = erfc(|z| / sqrt 2)``.  All values equal: z = 0, p = 1.
    """
    a = np.asarray(x, dtype=np.float64)
    b = np.asarray(y, dtype=np.float64)
    n1, n2 = len(a), len(b)
    if n1 == 0 or n2 == 0:
        raise ValueError("mann_whitney_u: both samples must be non-empty")
    pooled = np.concatenate([a, b])
    ranks = rankdata(pooled)
    r1 = float(ranks[:n1].sum())
    u1 = r1 - n1 * (n1 + 1) / 2.0
    u2 = n1 * n2 - u1
    n = n1 + n2
    _, counts = np.unique(pooled, return_counts=True)
    ties = float(np.sum(counts.astype(np.float64) ** 3 - counts))
    var = n1 * n2 / 12.0 * ((n + 1) - ties / (n * (n - 1))) if n > 1 else 0.0
    mu = n1 * n2 / 2.0
    if var <= 0:
        return MannWhitney(u1=u1, u2=u2, z=0.0, p=1.0, n1=n1, n2=n2)
    diff = u1 - mu
    if continuity:
        diff = math.copysign(max(abs(diff) - 0.5, 0.0), diff)
    z = diff / math.sqrt(var)
    p = min(1.0, math.erfc(abs(z) / math.sqrt(2.0)))
    return MannWhitney(u1=u1, u2=u2, z=z, p=p, n1=n1, n2=n2)


def bootstrap_ci(
    values: Sequence[float],
    statistic: Callable[[np.ndarray], float] = np.mean,
    *,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic``; same seed, same interval.

    Resamples are drawn with ``Generator(PCG64(seed)).integers(0, n, (n_boot, n))``;
    the bounds are the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles (numpy's
    default linear interpolation) of the resampled statistics.  NaN for no values.
    """
    x = np.asarray(values, dtype=np.float64)
    if len(x) == 0:
        return (math.nan, math.nan)
    rng = np.random.Generator(np.random.PCG64(seed))
    idx = rng.integers(0, len(x), size=(n_boot, len(x)))
    stats = np.array([statistic(x[row]) for row in idx], dtype=np.float64)
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's rho: Pearson correlation of the average ranks (NaN if a side is constant)."""
    rx, ry = rankdata(x), rankdata(y)
    rx -= rx.mean()
    ry -= ry.mean()
    den = math.sqrt(float((rx * rx).sum() * (ry * ry).sum()))
    return float((rx * ry).sum() / den) if den > 0 else math.nan


def spearman_p(x: Sequence[float], y: Sequence[float]) -> float:
    """Two-sided p of rho = 0 by the large-sample t approximation, via the normal
    (``z = rho sqrt(n - 1)``); adequate for the n >= 30 we use it on."""
    rho = spearman(x, y)
    n = len(x)
    if math.isnan(rho) or n < 3:
        return math.nan
    z = rho * math.sqrt(n - 1)
    return min(1.0, math.erfc(abs(z) / math.sqrt(2.0)))
