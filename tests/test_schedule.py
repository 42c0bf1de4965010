"""The harness's prediction jobs: methods sharing a network share a job, and the jobs that took
longest last time start first."""

import json

from corri2p.bench.scheduler import Job, longest_first, predict_seconds, share_groups


def _results(tmp_path, times):
    path = tmp_path / "results.json"
    path.write_text(json.dumps({
        name: {"summary": {"n_pairs": 10, "time_net_s": net, "time_solver_s": solver}}
        for name, (net, solver) in times.items()} | {"submitted": {"summary": {"n_pairs": 3}}}))
    return path


def test_predictions_start_longest_first(tmp_path):
    seconds = predict_seconds(_results(tmp_path, {"a": (0.1, 0.1), "b": (0.1, 2.0),
                                                   "c": (0.5, 0.0), "d": (float("nan"), 0.0)}))
    assert seconds == {"a": 2.0, "b": 21.0, "c": 5.0}  # no times, or NaN: left out
    jobs = [Job(f"predict {n}", n, name=n) for n in ("a", "b", "c", "d", "new")]
    order = [j.arg for j in longest_first(jobs, seconds)]
    assert order == ["d", "new", "b", "c", "a"]  # unknown first (in their order), then by time


def test_no_times_keep_the_order(tmp_path):
    for path in (tmp_path / "missing.json", tmp_path / "bad.json"):
        if path.name == "bad.json":
            path.write_text("{not json")
        assert predict_seconds(path) == {}
    jobs = [Job("predict x", 1, name="x"), Job("predict y", 2, name="y")]
    assert longest_first(jobs, {}) == jobs


def test_methods_sharing_a_network_share_a_job():
    nets = {"a": ("n1",), "b": ("n2",), "c": ("n1", "n3"), "d": ("n3",), "e": ("n4",)}
    seconds = {"a": 1.0, "b": 1.0, "c": 1.0, "d": 1.0, "e": 1.0}
    # a-c share n1 and c-d n3: one job, whose 3 s stay under the 5 s of one process's share
    assert share_groups(nets, seconds, jobs=1) == [["a", "c", "d"], ["b"], ["e"]]
    assert share_groups({}, {}, jobs=2) == []


def test_a_job_larger_than_a_process_share_is_split_balanced():
    nets = {"fast": ("net",), "slow1": ("net",), "slow2": ("net",), "other": ("x",)}
    seconds = {"fast": 2.0, "slow1": 50.0, "slow2": 40.0, "other": 8.0}
    # 100 s over 2 processes: the 92 s job is split in two, the largest first onto the least
    # loaded part (slow1 | slow2, then fast onto slow2's part)
    groups = share_groups(nets, seconds, jobs=2)
    assert groups == [["fast", "slow2"], ["slow1"], ["other"]]
    assert sorted(n for g in groups for n in g) == sorted(nets)
    # one process: nothing to balance, the shared network runs once
    assert share_groups(nets, seconds, jobs=1) == [["fast", "slow1", "slow2"], ["other"]]
    # without recorded seconds every method counts the same (1 s): 4 s over 2 processes
    assert share_groups(nets, {}, jobs=2) == [["fast", "slow2"], ["slow1"], ["other"]]
    # a method without a time counts as the mean of the known ones
    assert share_groups(nets, {"fast": 1.0, "slow1": 1.0, "other": 100.0}, jobs=2) == [
        ["fast", "slow1", "slow2"], ["other"]]
    # methods recorded at 0 s: the 6 s job is split (3 parts asked), and no part is empty
    assert share_groups({"a": ("n",), "b": ("n",), "c": ("n",)}, {"a": 6.0, "b": 0.0, "c": 0.0},
                        jobs=3) == [["a"], ["b", "c"]]


def test_a_prediction_process_computes_with_its_threads_in_every_pool():
    """`cpu_threads` shrinks torch's, OpenCV's and numpy's BLAS pools (OpenBLAS would run a
    thread per core in each of the harness's processes): grown to 3 first, then 1 each while
    it holds, and 3 again after (a job run in the harness's own process leaves no limit)."""
    import os
    import subprocess
    import sys

    code = "\n".join([
        "import cv2, torch",
        "from threadpoolctl import threadpool_info, threadpool_limits",
        "from corri2p.bench.methodruns import cpu_threads",
        "def pools():",
        "    blas = max(p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas')",
        "    return [torch.get_num_threads(), cv2.getNumThreads(), blas]",
        "torch.set_num_threads(3); cv2.setNumThreads(3); threadpool_limits(3, user_api='blas')",
        "before = pools()",
        "with cpu_threads(1):",
        "    inside = pools()",
        "print(before, inside, pools())"])
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.strip()
    # (the most threads of any BLAS library loaded); restored after
    assert out == "[3, 3, 3] [1, 1, 1] [3, 3, 3]"
