"""CORRI2P_ISA=avx2: a command runs itself again at once on torch's and numpy's AVX2 code
paths (an AVX-512 machine then computes what an AVX2 one does), and its processes inherit them."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from corri2p.errors import Corri2pError
from corri2p.isa import AVX2_ENV, ISA_VAR, isa_env

REPO = Path(__file__).resolve().parents[1]
X86 = platform.machine().lower() in ("x86_64", "amd64")


def test_the_choices():
    assert isa_env("") == isa_env("native") == {}
    assert isa_env("AVX2", machine="x86_64") == AVX2_ENV
    assert "AVX512F" in AVX2_ENV["NPY_DISABLE_CPU_FEATURES"].split()
    with pytest.raises(Corri2pError, match="'avx512': expected avx2 .* or native"):
        isa_env("avx512", machine="x86_64")
    with pytest.raises(Corri2pError, match="this machine is aarch64, not x86-64"):
        isa_env("avx2", machine="aarch64")


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in AVX2_ENV and k != ISA_VAR}
    return {**env, **extra}


SCRIPT = "\n".join([
    "import os, sys",
    "from corri2p.isa import exec_with_isa",
    "print('started', 'NPY_DISABLE_CPU_FEATURES' in os.environ, sys.argv[1:], flush=True)",
    "exec_with_isa()",
    "import numpy, torch",
    "from numpy.core._multiarray_umath import __cpu_features__ as f",
    "print('numpy AVX512F', f['AVX512F'], 'torch', torch.backends.cpu.get_cpu_capability())"])


@pytest.mark.skipif(not X86, reason="x86-64 only")
def test_avx2_runs_the_command_again_on_the_avx2_paths():
    run = subprocess.run([sys.executable, "-c", SCRIPT, "an", "argument"], text=True,
                         capture_output=True, env=_env(**{ISA_VAR: "avx2"}), check=True)
    lines = run.stdout.splitlines()
    assert lines[:2] == ["started False ['an', 'argument']", "started True ['an', 'argument']"]
    assert lines[2] == "numpy AVX512F False torch AVX2"
    assert "running on the AVX2 code paths" in run.stderr
    native = subprocess.run([sys.executable, "-c", SCRIPT], text=True, capture_output=True,
                            env=_env(), check=True).stdout.splitlines()
    assert native[0] == "started False []" and len(native) == 2  # not run again


def test_a_bad_value_fails_the_command_in_one_line():
    run = subprocess.run([sys.executable, str(REPO / "benchmark" / "run.py"), "--list-methods"],
                         text=True, capture_output=True, env=_env(**{ISA_VAR: "fast"}))
    assert run.returncode != 0 and run.stdout == ""
    assert run.stderr.strip().splitlines() == [
        "error: CORRI2P_ISA='fast': expected avx2 (the AVX2 code paths of torch and numpy on "
        "any x86-64 CPU) or native (each library's own choice)"]
