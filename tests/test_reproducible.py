"""Same commit, same seed, same bytes on every machine (docs/REPRODUCIBILITY.md).

The tiny synthetic raw data and their prepared pairs must match the committed golden checksums
(tests/golden/tiny.json) here, and again in a process whose BLAS kernel, numpy SIMD loops,
glibc libm variants, OpenCV dispatch and libjpeg-turbo SIMD are all switched to other code
paths, as another machine would pick them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from golden import (
    GOLDEN,
    PREPS,
    VARIANTS,
    checksums,
    diff,
    load_variants,
    matching_variant,
    prepare,
)
from numpy.core._multiarray_umath import __cpu_features__

from corri2p import exact

REPO = Path(__file__).resolve().parent.parent

# Code paths another x86-64 machine may take: OpenBLAS's Haswell or SSE3 kernels instead of
# this CPU's, numpy without AVX-512 / AVX2 / FMA loops, glibc's libm without its FMA and AVX2
# variants, OpenCV without its dispatched SIMD, libjpeg-turbo without SIMD, one OpenMP thread.
OTHER_MACHINE = {
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX2 FMA3 F16C AVX",
    "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F,-AVX",
    "OPENCV_CPU_DISABLE": "AVX512_SKX,AVX2,FMA3,AVX,SSE4_2,SSE4_1,POPCNT,SSSE3,FP16",
    "JSIMD_FORCENONE": "1",
    "OMP_NUM_THREADS": "1",
}


@pytest.fixture(scope="module")
def golden():
    return json.loads(GOLDEN.read_text())


@pytest.fixture(scope="module")
def here(synth_kitti_root, synth_nuscenes_root, tmp_path_factory):
    raw = {"kitti": synth_kitti_root, "nuscenes": synth_nuscenes_root}
    base = tmp_path_factory.mktemp("golden")
    prepared = {name: prepare(name, raw[src], base / name) for name, (src, _, _) in PREPS.items()}
    return checksums(raw, prepared)


def _check(sums: dict, golden: dict, where: str) -> None:
    changed = diff(sums, golden)
    if not changed or matching_variant(sums, golden, load_variants()) is not None:
        return
    pending = json.loads(VARIANTS.read_text()).get("pending", {}) if VARIANTS.exists() else {}
    if set(changed) <= set(pending):  # a file the golden's own machine has yet to record
        pytest.skip(f"{', '.join(changed)}: {pending[changed[0]]}")
    raise AssertionError(
        f"{len(changed)} files differ from {GOLDEN} {where} (first: {changed[:5]}), and no "
        "recorded machine variant (tests/golden/tiny-variants.json) explains them; if the "
        "change is deliberate, run `python tests/golden.py`")


def test_golden_checksums(here, golden):
    _check(here, golden, "on this machine")


def test_variants_are_narrow(golden):
    """A recorded machine variant names a few files with other checksums, never a folder, and
    explains only itself: the golden file with one file changed matches no variant."""
    variants = load_variants()
    for variant in variants:
        files = variant["files"]
        assert variant["machine"] and 0 < len(files) <= 10, variant
        assert all(f in {f"{d}/{n}" for d, fs in golden.items() for n in fs} for f in files)
        other = json.loads(json.dumps(golden))
        for name, h in files.items():
            folder, rel = name.split("/", 1)
            other[folder][rel] = h
        assert matching_variant(other, golden, [variant]) is variant
        folder, rel = next(iter(files)).split("/", 1)
        other[folder][rel] = "0" * 64
        assert matching_variant(other, golden, variants) is None


@pytest.mark.slow
def test_same_bytes_under_other_kernels(golden):
    env = {**os.environ, **OTHER_MACHINE, "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, str(REPO / "tests" / "golden.py"), "--print"],
                          capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    other = json.loads(proc.stdout.strip().splitlines()[-1])
    _check(other, golden, f"under {OTHER_MACHINE}")


@pytest.mark.skipif(not __cpu_features__.get("AVX2"),
                    reason="this CPU has no AVX2: numpy and OpenBLAS already run the baseline "
                           "code the switches select, so there is nothing to switch away from")
def test_the_switches_do_change_the_kernels():
    """The environment above really reaches other code paths: numpy's own sin and matmul give
    other bits under it (so the test above is not vacuous), exact's do not."""
    code = ("import numpy as np, hashlib, corri2p.exact as E\n"
            "x = np.random.default_rng(0).uniform(-50, 50, 100000)\n"
            "A = np.random.default_rng(1).normal(size=(1000, 3)); R = A[:3].T\n"
            "h = lambda a: hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()\n"
            "print(h(np.sin(x)), h(A @ R), h(np.exp(x)), h(E.sin(x)), h(E.matmul(A, R)),"
            " h(E.exp(x)), h(E.atan2(x, x[::-1])))\n")
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, **extra, "PYTHONPATH": str(REPO)}).stdout.split()
            for extra in ({}, OTHER_MACHINE)]
    numpy_same = [a == b for a, b in zip(runs[0][:3], runs[1][:3])]
    assert not all(numpy_same), "the switches changed none of numpy's kernels"
    assert runs[0][3:] == runs[1][3:]


def test_exact_functions_are_accurate():
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-100, 100, 200_000), rng.uniform(-100, 100, 200_000)

    def ulps(a, b):
        return np.max(np.abs(a - b) / np.spacing(np.maximum(np.abs(b), 1e-300)))

    s, c = exact.sincos(x)
    assert ulps(s, np.sin(x)) <= 4 and ulps(c, np.cos(x)) <= 4
    assert ulps(exact.exp(x * 7), np.exp(x * 7)) <= 4
    assert np.max(np.abs(exact.atan2(y, x) - np.arctan2(y, x))) < 4e-15
    special = np.array([0.0, -0.0, 1.0, -1.0])
    for a in special:
        for b in special:
            assert exact.atan2(a, b) == pytest.approx(np.arctan2(a, b), abs=1e-15)
    A, B = rng.normal(size=(7, 5, 3)), rng.normal(size=(3, 4))
    np.testing.assert_allclose(exact.matmul(A, B), A @ B, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(exact.norm(A), np.linalg.norm(A, axis=-1), rtol=1e-15)
    with pytest.raises(ValueError, match="shapes"):
        exact.matmul(A, A)


def test_exact_rotations_match_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(4)
    for _ in range(20):
        a = rng.uniform(-3, 3, 3)
        np.testing.assert_allclose(exact.rotation_zyx(*a),
                                   Rotation.from_euler("ZYX", a).as_matrix(), atol=1e-15)
        v = rng.normal(0, 1, 3)
        R = Rotation.from_rotvec(v).as_matrix()
        np.testing.assert_allclose(exact.rotation_from_rotvec(v), R, atol=1e-15)
        q = exact.matrix_to_quaternion(R)
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        np.testing.assert_allclose(q, np.sign(w) * np.array([w, x, y, z]), atol=1e-15)
        np.testing.assert_allclose(exact.quaternion_to_matrix(q * 3.0), R, atol=1e-15)
