"""Rows at several training seeds: the spread and pooled interval against a direct
computation, the seed groups of a folder, claims over every seed pairing, Table I's columns,
and the method configs' `seed_of` checked."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from corri2p.errors import Corri2pError
from corri2p.eval.results import Entry
from corri2p.eval.score import Scores
from corri2p.methods import load_methods
from corri2p.metrics.seeds import seed_spread
from corri2p.report.claims import Claim, check_claims, claims_frame, combine
from corri2p.report.seeds import seed_groups, seeds_frame, spreads, write_seeds

BETTER = Claim("c1", "Table I", "a beats b", "a", "success_5m_10deg", b="b")


def _entry(name: str, success, seed: int = 0, seed_of: str = "", ids=None) -> Entry:
    ids = ids if ids is not None else [f"p{i}" for i in range(len(success))]
    df = pd.DataFrame({"pair_id": ids, "success_5m_10deg": success,
                       "success_2m_5deg": np.zeros(len(success))})
    info = {"train_seed": {"network": seed}, **({"seed_of": seed_of} if seed_of else {})}
    return Entry(name, name, "method", ("table1",), "ts", Scores(df, {}, {}), info=info)


def test_seed_spread_matches_a_direct_computation():
    rng = np.random.default_rng(3)
    x = (rng.random((3, 50)) < [[0.7], [0.5], [0.6]]).astype(float)
    s = seed_spread(x, [0, 1, 2], n_boot=4000, seed=7)
    rates = x.mean(axis=1)
    assert s.rates == pytest.approx(tuple(rates))
    assert (s.mean, s.sd) == pytest.approx((rates.mean(), rates.std(ddof=1)))
    assert (s.low, s.high) == (rates.min(), rates.max())
    # the pooled interval resamples pairs, each with its three flags
    boot = np.random.default_rng(7)
    per_pair = x.mean(axis=0)
    means = np.concatenate([per_pair[boot.integers(0, 50, (1000, 50))].mean(axis=1)
                            for _ in range(4)])
    assert (s.pooled_ci_low, s.pooled_ci_high) == pytest.approx(
        tuple(np.quantile(means, [0.025, 0.975])))
    # all seeds equal: no spread; one seed: no sd
    same = seed_spread(np.ones((3, 10)), [0, 1, 2])
    assert (same.sd, same.low, same.high, same.pooled_ci_low) == (0.0, 1.0, 1.0, 1.0)
    assert np.isnan(seed_spread(np.ones((1, 10)), [0]).sd)
    # a pair non-finite under one seed leaves every seed's
    y = np.ones((2, 4))
    y[1, 0] = np.nan
    assert seed_spread(y, [0, 1]).n_pairs == 3
    with pytest.raises(ValueError, match="2 seeds"):
        seed_spread(np.ones((3, 4)), [0, 1])


def test_seed_groups_align_the_common_pairs(tmp_path):
    a0 = _entry("a", [1, 1, 0, 0])
    a1 = _entry("a_seed1", [1, 0, 0], seed=1, seed_of="a", ids=["p0", "p1", "p3"])
    a2 = _entry("a_seed2", [0, 1, 1, 1], seed=2, seed_of="a")
    other = _entry("b", [1, 1, 1, 1])
    (g,) = seed_groups([a2, a0, other, a1])
    assert (g.name, g.seeds) == ("a", (0, 1, 2))
    s = spreads(g)["success_5m_10deg"]
    assert s.n_pairs == 3  # p0, p1, p3
    assert s.rates == pytest.approx((2 / 3, 1 / 3, 2 / 3))
    df = seeds_frame([g])
    assert df.loc[0, "success_5m_10deg seed 1"] == pytest.approx(1 / 3)
    written = write_seeds(tmp_path, [a0, a1, a2, other], "ds")
    assert [p.name for p in written] == ["seeds.csv", "seeds.md"]
    assert "66.7 / 33.3 / 66.7 %" in (tmp_path / "seeds.md").read_text()
    assert write_seeds(tmp_path, [a0, other], "ds") == []  # no group: the files go
    assert not (tmp_path / "seeds.md").exists()


def test_combine_over_pairings():
    assert combine(["holds"] * 4) == "holds"
    assert combine(["reversed"] * 2) == "reversed"
    assert combine(["holds", "not decided at this size"]) == "not decided at this size"
    assert combine(["holds", "reversed"]) == "not decided at this size"
    assert combine(["not measured"]) == "not measured"


def test_a_claim_holds_only_when_every_seed_pairing_does():
    strong, weak = [1] * 60 + [0] * 40, [1] * 20 + [0] * 80
    rows = [_entry("a", strong), _entry("a_seed1", strong, 1, "a"), _entry("b", weak),
            _entry("b_seed1", weak, 1, "b"), _entry("b_seed2", weak, 2, "b")]
    (v,) = check_claims(rows, [BETTER])
    assert v.verdict == "holds" and len(v.pairings) == 6
    assert set(v.pairings) == {(sa, sb) for sa in (0, 1) for sb in (0, 1, 2)}
    assert claims_frame([v]).loc[0, "seed pairings"] == "6 seed pairings: 6 hold"
    # one seed of b as strong as a: that pairing is not decided, so the claim is not
    rows[-1] = _entry("b_seed2", strong, 2, "b")
    (v,) = check_claims(rows, [BETTER])
    assert v.verdict == "not decided at this size"
    assert v.pairings[(0, 2)] == "not decided at this size" and v.pairings[(1, 0)] == "holds"
    assert v.diff == pytest.approx(0.4)  # the values shown are the rows' own
    # an `above` claim: every seed of a
    above = Claim("p", "T", "a above 0.5", "a", "success_5m_10deg", kind="above", value=0.5)
    rows2 = [_entry("a", [1] * 90 + [0] * 10), _entry("a_seed1", [1] * 50 + [0] * 50, 1, "a")]
    (v,) = check_claims(rows2, [above])
    assert v.pairings == {(0, 0): "holds", (1, 0): "not decided at this size"}
    assert v.verdict == "not decided at this size"
    # without seed rows, no pairings
    (v,) = check_claims(rows[:1] + rows[2:3], [BETTER])
    assert v.pairings == {} and claims_frame([v]).loc[0, "seed pairings"] == ""


def test_table1_shows_the_spread_beside_the_row():
    from corri2p.metrics.seeds import seed_spread as sp
    from corri2p.report.rows import MethodResult, RowSource
    from corri2p.report.tables import build_tables

    summary = {"paper": {"success_rate": 0.5, "success_rate_ci95": [0.4, 0.6], "rte_mean": 1,
                         "rte_std": 1, "rre_mean": 1, "rre_std": 1},
               "all_pairs": {"accuracy": 0.2, "accuracy_ci95": [0.1, 0.3], "rte_mean": 1,
                             "rte_std": 1, "rre_mean": 1, "rre_std": 1},
               "rte_median": 1, "rre_median": 1, "rre_geodesic_mean": 1, "n_pairs": 4,
               "n_missing": 0}
    rows = [MethodResult(RowSource(n, n, ("table1",)), Scores(pd.DataFrame(), summary, {}))
            for n in ("a", "b")]
    protocol = {"dataset": "d", "perturbation": "p", "image": "i", "profile": "cpu",
                "paper_key": "kitti", "points": 8}
    spread = sp(np.array([[1, 1, 0, 0], [1, 0, 0, 0]], float), [0, 1])
    t1 = build_tables(rows, protocol, {"a": spread})[0]
    cell = t1.md["succ. over training seeds"].tolist()
    assert cell[0].startswith("2 seeds: 37.5 ± 17.7 % (25.0 to 50.0)") and cell[1] == ""
    assert t1.csv.loc[0, "succ. rate seed sd"] == pytest.approx(spread.sd)
    assert "succ. over training seeds" not in build_tables(rows, protocol)[0].md


def test_shipped_seed_methods_and_bad_seed_of(tmp_path):
    methods = load_methods(check_training=False)
    seeded = {m.name: m.conf.seed_of for m in methods.values() if m.conf.get("seed_of")}
    assert {"corri2p", "grid_cls_epnp", "deepi2p_2d", "deepi2p_3d"} == set(seeded.values())
    for bad, why in [("seed_of: nothing", "no method 'nothing'"),
                     ("seed_of: corri2p", "at 'corri2p''s seed 0"),
                     ("seed_of: corri2p_seed1\nnetwork: {train: {seed: 5}}", "itself a seed"),
                     ("seed_of: grid_cls_epnp\nnetwork: {train: {seed: 5}}", "another family")]:
        (tmp_path / "mine.yaml").write_text(f"family: corri2p\n{bad}\n")
        with pytest.raises(Corri2pError, match=why):
            load_methods([tmp_path], check_training=False, strict=True)
