"""The harness's job order: the jobs that took longest last time start first."""

import json

from corri2p.bench.harness import _predict_seconds, longest_first


def _results(tmp_path, times):
    path = tmp_path / "results.json"
    path.write_text(json.dumps({
        name: {"summary": {"n_pairs": 10, "time_net_s": net, "time_solver_s": solver}}
        for name, (net, solver) in times.items()} | {"submitted": {"summary": {"n_pairs": 3}}}))
    return path


def test_predictions_start_longest_first(tmp_path):
    seconds = _predict_seconds(_results(tmp_path, {"a": (0.1, 0.1), "b": (0.1, 2.0),
                                                   "c": (0.5, 0.0), "d": (float("nan"), 0.0)}))
    assert seconds == {"a": 2.0, "b": 21.0, "c": 5.0}  # no times, or NaN: left out
    jobs = [(f"predict {n}", n) for n in ("a", "b", "c", "d", "new")]
    order = [arg for _, arg in longest_first(jobs, seconds, "predict ")]
    assert order == ["d", "new", "b", "c", "a"]  # unknown first (in their order), then by time


def test_no_times_keep_the_order(tmp_path):
    for path in (tmp_path / "missing.json", tmp_path / "bad.json"):
        if path.name == "bad.json":
            path.write_text("{not json")
        assert _predict_seconds(path) == {}
    jobs = [("predict x", 1), ("predict y", 2)]
    assert longest_first(jobs, {}, "predict ") == jobs
