"""Paired comparison of two rows scored on the same test pairs: the difference of their
success rates with a paired bootstrap interval, and an exact McNemar test.

Two rows of one leaderboard are scored on the same P pairs, so their per-pair success flags
``a_i, b_i`` are paired: the noise of "which pairs are hard" is shared and cancels in the
difference. Comparing their separate intervals ignores that and calls far too many
differences undecided; these functions use the pairing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["PairedComparison", "paired_diff_ci", "mcnemar_exact", "compare_paired",
           "paired_mean_diff_ci", "mean_ci"]


def _flags(a: Any, b: Any) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a).reshape(-1)
    b = np.asarray(b).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"paired flags need the same pairs: {a.size} and {b.size} flags")
    for x in (a, b):
        if x.size and not np.isin(x.astype(np.float64), (0.0, 1.0)).all():
            raise ValueError("paired comparisons take 0/1 flags")
    return a.astype(bool), b.astype(bool)


def paired_diff_ci(a: Any, b: Any, level: float = 0.95, n_boot: int = 10000, seed: int = 0
                   ) -> tuple[float, float]:
    """Paired percentile bootstrap interval of ``mean(a) - mean(b)`` over P pairs.

    Each resample draws P pair indices with replacement and takes the same pairs for both
    rows, so the resampled difference is ``(k10 - k01) / P`` with ``(k10, k01, rest)`` drawn
    from ``Multinomial(P, (n10 / P, n01 / P, 1 - (n10 + n01) / P))``, where ``n10`` counts the
    pairs only ``a`` registers and ``n01`` those only ``b`` does (drawn directly: O(n_boot)
    memory; a generator seeded by ``seed``, so the interval is a pure function of the flags).
    The interval is the ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles. ``(nan, nan)``
    for no pairs; ``(0, 0)`` when the rows agree on every pair.
    """
    a, b = _flags(a, b)
    P = a.size
    if P == 0:
        return float("nan"), float("nan")
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    probs = np.array([n10, n01, P - n10 - n01], dtype=np.float64) / P
    k = np.random.default_rng(seed).multinomial(P, probs, size=n_boot)
    diffs = (k[:, 0] - k[:, 1]) / P
    lo, hi = np.quantile(diffs, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def mcnemar_exact(a: Any, b: Any) -> float:
    """Exact (binomial) two-sided McNemar p-value of paired 0/1 flags.

    Under "the two rows register as often", each of the ``n = n10 + n01`` discordant pairs is
    ``a``'s with probability 1/2, so ``p = min(1, 2 * sum_{k <= min(n10, n01)} C(n, k) / 2^n)``
    (``scipy.stats.binomtest``); concordant pairs carry no information. 1.0 when ``n = 0``.
    """
    from scipy.stats import binomtest

    a, b = _flags(a, b)
    n10, n01 = int((a & ~b).sum()), int((~a & b).sum())
    if n10 + n01 == 0:
        return 1.0
    return float(min(1.0, binomtest(n10, n10 + n01, 0.5, alternative="two-sided").pvalue))


@dataclass(frozen=True)
class PairedComparison:
    """Row ``a`` against row ``b`` on the same pairs (rates are fractions)."""

    n_pairs: int
    rate_a: float
    rate_b: float
    diff: float  # rate_a - rate_b
    ci_low: float  # paired bootstrap interval of diff
    ci_high: float
    a_only: int  # pairs only a registers (n10)
    b_only: int  # pairs only b registers (n01)
    p_mcnemar: float
    level: float = 0.95

    @property
    def decided(self) -> bool:
        """The interval excludes 0 (the difference is not sampling noise at ``level``)."""
        return self.ci_low > 0 or self.ci_high < 0

    @property
    def verdict(self) -> str:
        """``a better``, ``b better`` or ``not decided`` (by the paired interval)."""
        if self.ci_low > 0:
            return "a better"
        if self.ci_high < 0:
            return "b better"
        return "not decided"

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "verdict": self.verdict}


def compare_paired(a: Any, b: Any, level: float = 0.95, n_boot: int = 10000, seed: int = 0
                   ) -> PairedComparison:
    """:class:`PairedComparison` of the 0/1 flags ``a`` and ``b`` of the same pairs."""
    fa, fb = _flags(a, b)
    lo, hi = paired_diff_ci(fa, fb, level, n_boot, seed)
    P = fa.size
    rate_a = float(fa.mean()) if P else float("nan")
    rate_b = float(fb.mean()) if P else float("nan")
    return PairedComparison(P, rate_a, rate_b, rate_a - rate_b, lo, hi,
                            int((fa & ~fb).sum()), int((~fa & fb).sum()),
                            mcnemar_exact(fa, fb), level)


def paired_mean_diff_ci(x: Any, y: Any, level: float = 0.95, n_boot: int = 10000,
                        seed: int = 0) -> tuple[float, float, float]:
    """``mean(x - y)`` of paired real values and its paired percentile bootstrap interval
    (the same resampled pairs for both; pairs where either is not finite left out):
    ``(diff, lo, hi)``, NaNs for no pair."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    y = np.asarray(y, dtype=np.float64).reshape(-1)
    if x.shape != y.shape:
        raise ValueError(f"paired values need the same pairs: {x.size} and {y.size}")
    d = (x - y)[np.isfinite(x) & np.isfinite(y)]
    if d.size == 0:
        return float("nan"), float("nan"), float("nan")
    return (float(d.mean()), *_mean_ci(d, level, n_boot, seed))


def mean_ci(x: Any, level: float = 0.95, n_boot: int = 10000, seed: int = 0
            ) -> tuple[float, float, float]:
    """``mean(x)`` over the finite values and its percentile bootstrap interval:
    ``(mean, lo, hi)``, NaNs for none."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    return (float(x.mean()), *_mean_ci(x, level, n_boot, seed))


def _mean_ci(d: np.ndarray, level: float, n_boot: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    means = np.empty(n_boot)
    for start in range(0, n_boot, 1000):  # 1000 resamples at a time: bounded memory
        idx = rng.integers(0, d.size, size=(min(1000, n_boot - start), d.size))
        means[start:start + len(idx)] = d[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)
