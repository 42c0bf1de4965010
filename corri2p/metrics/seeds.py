"""One method at several training seeds, on the same test pairs: the spread over seeds and the
pooled rate with its interval over the pairs.

For per-pair flags ``x[s, i]`` (seed ``s`` of ``S``, test pair ``i`` of ``N``):

- per seed: ``r_s = mean_i x[s, i]``;
- over seeds: ``mean_s r_s``, the sample standard deviation ``sd = sqrt(sum_s (r_s - mean)^2
  / (S - 1))`` (NaN for one seed), ``min_s r_s`` and ``max_s r_s``: how much the number moves
  when only the training seed changes;
- pooled: ``p = mean_{s,i} x[s, i]`` (equal to ``mean_s r_s``) with a percentile bootstrap 95 %
  interval that resamples **test pairs** (each pair with its ``S`` flags, since the seeds are
  scored on the same pairs and are not independent draws of pairs): the interval of
  ``mean_i (mean_s x[s, i])``. It answers "how well does this method do on pairs like these",
  averaged over training seeds; ``sd`` answers "how much does one training run vary".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .paired import mean_ci

__all__ = ["SeedSpread", "seed_spread"]


@dataclass(frozen=True)
class SeedSpread:
    """:func:`seed_spread`'s result (rates as fractions)."""

    seeds: tuple[int, ...]
    rates: tuple[float, ...]  # r_s, in ``seeds``' order
    mean: float
    sd: float
    low: float  # min_s r_s
    high: float  # max_s r_s
    pooled_ci_low: float
    pooled_ci_high: float
    n_pairs: int


def seed_spread(x: Any, seeds: tuple[int, ...] | list[int], level: float = 0.95,
                n_boot: int = 10000, seed: int = 0) -> SeedSpread:
    """The spread over seeds and the pooled interval (module doc) of ``x``, an ``(S, N)``
    array of per-pair values (0/1 flags or numbers) of ``S`` seeds on the same ``N`` test
    pairs; a pair with a non-finite value under any seed is left out of all."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] != len(seeds):
        raise ValueError(f"x must be (seeds, pairs) with {len(seeds)} seeds; got {x.shape}")
    x = x[:, np.isfinite(x).all(axis=0)]
    rates = x.mean(axis=1) if x.shape[1] else np.full(len(seeds), np.nan)
    sd = float(rates.std(ddof=1)) if len(seeds) > 1 and x.shape[1] else float("nan")
    pooled, lo, hi = mean_ci(x.mean(axis=0), level, n_boot, seed)
    return SeedSpread(tuple(int(s) for s in seeds), tuple(float(r) for r in rates), pooled, sd,
                      float(rates.min()) if x.shape[1] else float("nan"),
                      float(rates.max()) if x.shape[1] else float("nan"), lo, hi,
                      int(x.shape[1]))
