"""The paper's claims as data (corri2p/report/claims.yaml), measured on constructed rows: each
verdict, the protocols, and a claim whose rows are missing reported as such."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from corri2p.errors import ConfigError
from corri2p.eval.results import Entry
from corri2p.eval.score import Scores
from corri2p.report.claims import Claim, check_claims, claims_frame, load_claims, summary_line


def _entry(name: str, success: list[int], **cols) -> Entry:
    n = len(success)
    df = pd.DataFrame({"pair_id": [f"p{i}" for i in range(n)], "success_5m_10deg": success,
                       **cols})
    return Entry(name, name, "method", ("table1",), "ts", Scores(df, {}, {}))


BETTER = Claim("c1", "Table I", "a beats b", "a", "success_5m_10deg", b="b")


def test_verdicts_of_constructed_rows():
    strong = [1] * 60 + [0] * 40
    weak = [1] * 20 + [0] * 80
    (v,) = check_claims([_entry("a", strong), _entry("b", weak)], [BETTER])
    assert (v.verdict, v.protocol, v.n_pairs) == ("holds", "corrected", 100)
    assert v.diff == pytest.approx(0.4) and v.ci_low > 0 and v.p_mcnemar < 1e-6
    (v,) = check_claims([_entry("a", weak), _entry("b", strong)], [BETTER])
    assert v.verdict == "reversed"
    (v,) = check_claims([_entry("a", strong), _entry("b", strong)], [BETTER])
    assert v.verdict == "not decided at this size" and v.p_mcnemar == 1.0


def test_a_claim_whose_rows_are_missing_is_reported():
    entries = [_entry("a", [1, 0]), _entry("a@official", [1, 1])]
    verdicts = check_claims(entries, [BETTER])
    assert [(v.protocol, v.verdict, v.missing) for v in verdicts] == [
        ("corrected", "rows missing", ["b"]), ("official", "rows missing", ["b@official"])]
    df = claims_frame(verdicts)
    assert list(df["measured"]) == ["rows missing: `b`", "rows missing: `b@official`"]
    assert summary_line(verdicts) == "2 with rows missing"


def test_numbers_lower_is_better_and_above():
    rng = np.random.default_rng(0)
    fast, slow = rng.normal(0.01, 0.001, 80), rng.normal(0.05, 0.001, 80)
    a = _entry("a", [1] * 80, time_net_s=fast, precision=np.full(80, 0.95))
    b = _entry("b", [1] * 80, time_net_s=slow)
    faster = Claim("t", "Table IV", "a infers faster", "a", "time_net_s", b="b", lower=True)
    above = Claim("p", "Table V", "precision above 0.9", "a", "precision", kind="above",
                  value=0.9)
    missing_col = Claim("m", "Table V", "b's precision", "b", "precision", kind="above",
                        value=0.9)
    v1, v2, v3 = check_claims([a, b], [faster, above, missing_col])
    assert v1.verdict == "holds" and v1.diff == pytest.approx(fast.mean() - slow.mean())
    assert v2.verdict == "holds" and v2.value_a == pytest.approx(0.95)
    assert v3.verdict == "not measured"
    v1, = check_claims([a, b], [Claim("t", "T", "b faster", "b", "time_net_s", b="a",
                                      lower=True)])
    assert v1.verdict == "reversed"


def test_the_shipped_claims_load_and_name_the_issue_s_claims(tmp_path):
    claims = load_claims()
    sources = {c.source for c in claims}
    assert {"Table I", "Table II", "Table III", "Table IV", "Table V", "Fig. 7a"} <= sources
    t1 = {c.b for c in claims if c.source == "Table I"}
    assert t1 == {"grid_cls_epnp", "deepi2p_2d", "deepi2p_3d"}
    bad = tmp_path / "claims.yaml"
    bad.write_text("claims:\n  - {id: x, source: T, text: t, a: a, metric: m, kind: worse}\n")
    with pytest.raises(ConfigError, match="kind 'worse'"):
        load_claims(bad)
    bad.write_text("claims:\n  - {id: x, source: T, text: t, a: a, metric: m}\n")
    with pytest.raises(ConfigError, match="needs b"):
        load_claims(bad)
