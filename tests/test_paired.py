"""Paired comparisons (corri2p.metrics.paired) against direct computations on constructed
flags, and `benchmark/evaluate.py --compare` on a leaderboard folder."""

from __future__ import annotations

import json
from math import comb

import numpy as np
import pytest

from corri2p.metrics.paired import compare_paired, mcnemar_exact, paired_diff_ci


def _direct_mcnemar(n10: int, n01: int) -> float:
    n = n10 + n01
    if n == 0:
        return 1.0
    tail = sum(comb(n, k) for k in range(min(n10, n01) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def _flags(n11: int, n10: int, n01: int, n00: int, seed: int = 0):
    a = np.array([1] * n11 + [1] * n10 + [0] * n01 + [0] * n00, bool)
    b = np.array([1] * n11 + [0] * n10 + [1] * n01 + [0] * n00, bool)
    order = np.random.default_rng(seed).permutation(a.size)  # the order must not matter
    return a[order], b[order]


@pytest.mark.parametrize("n11,n10,n01,n00", [(50, 18, 37, 55), (10, 0, 0, 150), (0, 0, 0, 160),
                                             (0, 12, 0, 148), (100, 3, 1, 56), (0, 80, 80, 0)])
def test_mcnemar_matches_the_binomial_sum(n11, n10, n01, n00):
    a, b = _flags(n11, n10, n01, n00)
    assert mcnemar_exact(a, b) == pytest.approx(_direct_mcnemar(n10, n01), rel=1e-9, abs=1e-15)
    assert mcnemar_exact(b, a) == pytest.approx(mcnemar_exact(a, b), rel=1e-12)


def test_the_paired_interval_is_the_bootstrap_of_the_pairs():
    """The multinomial draw equals resampling the pairs: a direct index bootstrap of the
    same flags gives the same interval to Monte-Carlo precision."""
    a, b = _flags(50, 18, 37, 55)
    lo, hi = paired_diff_ci(a, b, n_boot=20000)
    rng = np.random.default_rng(1)
    idx = rng.integers(0, a.size, size=(20000, a.size))
    diffs = a[idx].mean(axis=1) - b[idx].mean(axis=1)
    dlo, dhi = np.quantile(diffs, [0.025, 0.975])
    assert abs(lo - dlo) < 0.01 and abs(hi - dhi) < 0.01
    assert lo < (18 - 37) / 160 < hi and hi < 0  # b better, decided
    c = compare_paired(a, b)
    assert (c.a_only, c.b_only, c.n_pairs) == (18, 37, 160)
    assert c.diff == pytest.approx((68 - 87) / 160) and c.verdict == "b better" and c.decided
    assert paired_diff_ci(a, b) == paired_diff_ci(a, b)  # seeded: a pure function of the flags


def test_all_equal_and_one_sided_cases():
    a, b = _flags(40, 0, 0, 120)  # every pair agrees
    c = compare_paired(a, b)
    assert (c.ci_low, c.ci_high, c.p_mcnemar, c.verdict) == (0.0, 0.0, 1.0, "not decided")
    a, b = _flags(0, 12, 0, 148)  # only a ever registers where they differ
    c = compare_paired(a, b)
    assert c.ci_low > 0 and c.verdict == "a better"
    assert c.p_mcnemar == pytest.approx(2 / 2 ** 12)
    a, b = _flags(0, 1, 0, 159)  # one discordant pair decides nothing
    c = compare_paired(a, b)
    assert c.p_mcnemar == 1.0 and c.ci_low == 0.0
    assert np.isnan(paired_diff_ci([], [])[0])
    with pytest.raises(ValueError, match="same pairs"):
        compare_paired([1, 0], [1])
    with pytest.raises(ValueError, match="0/1"):
        compare_paired([2, 0], [1, 0])


def test_compare_cli_on_a_leaderboard(tiny_data, tmp_path):
    from factories import ground_truth
    from runcli import run_cli

    from corri2p.eval.predictions import test_set_fingerprint, write_predictions
    from corri2p.eval.results import submit

    test = tiny_data / "test.h5"
    ids, T = ground_truth(test)
    wrong = T.copy()
    wrong[:2, 0, 3] += 50.0  # two pairs off by 50 m
    for name, poses in (("Exact", T), ("Two wrong", wrong)):
        path = write_predictions(tmp_path / f"{name}.h5", [
            {"pair_id": i, "T_est": t} for i, t in zip(ids, poses)],
            {"test_set": test_set_fingerprint(test)})
        submit(tmp_path / "lb", path, test, name)
    out = tmp_path / "cmp.json"
    proc = run_cli("benchmark/evaluate.py", "--compare", "exact", "Two wrong", "--leaderboard",
                   str(tmp_path / "lb"), "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    s = doc["success_5m_10deg"]
    assert (s["a_only"], s["b_only"], s["n_pairs"]) == (2, 0, len(ids))
    assert s["p_mcnemar"] == pytest.approx(0.5) and s["verdict"] == "not decided"
    assert "only exact: 2, only Two wrong: 0" in proc.stdout
    bad = run_cli("benchmark/evaluate.py", "--compare", "exact", "nope", "--leaderboard",
                  str(tmp_path / "lb"))
    assert bad.returncode == 2 and "no row 'nope'" in bad.stderr
