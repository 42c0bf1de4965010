"""Fixed SIMD code paths: an AVX-512 machine computing what an AVX2 one computes.

torch (ATen, oneDNN, MKL) and numpy pick their kernels by the CPU, and their AVX-512 kernels
round differently from the AVX2 ones: on an AMD EPYC with AVX-512 a clean clone's ``make bench``
differed from the committed (AVX2) leaderboards on 11 of 5,600 pair results, DeepI2P's from
numpy's AVX-512 loops, CorrI2P's from torch's. ``CORRI2P_ISA=avx2`` runs the entry point again
at once with the variables of :data:`AVX2_ENV` set, before numpy or torch loads, and every
process it starts inherits them: that run gave the committed rows exactly
(docs/REPRODUCIBILITY.md). On an AVX2 machine they change nothing. Nothing here imports numpy
or torch.
"""

from __future__ import annotations

import os
import platform
import sys

from .errors import Corri2pError

__all__ = ["ISA_VAR", "TORCH_AVX2_ENV", "AVX2_ENV", "isa_env", "exec_with_isa"]

ISA_VAR = "CORRI2P_ISA"
# torch's / oneDNN's / MKL's AVX2 ceilings (also the zoo probes' code paths:
# corri2p.bench.netprobe.PROBE_ISA_ENV, tests/conftest.py)
TORCH_AVX2_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "DNNL_MAX_CPU_ISA": "AVX2",
                  "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
# and numpy's AVX-512 dispatch targets off (those of the locked numpy 1.26.4's x86-64 wheel; a
# name a build does not dispatch only warns)
AVX2_ENV = {**TORCH_AVX2_ENV,
            "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX "
                                        "AVX512_CLX AVX512_CNL AVX512_ICL"}


def isa_env(value: str, machine: str = "") -> dict[str, str]:
    """The variables that ``CORRI2P_ISA=<value>`` sets: ``native`` (or empty) none,
    ``avx2`` :data:`AVX2_ENV` (x86-64 only); anything else is an error naming the choices."""
    value = value.strip().lower()
    if value in ("", "native"):
        return {}
    if value != "avx2":
        raise Corri2pError(f"{ISA_VAR}={value!r}: expected avx2 (the AVX2 code paths of torch "
                           "and numpy on any x86-64 CPU) or native (each library's own choice)")
    machine = machine or platform.machine()
    if machine.lower() not in ("x86_64", "amd64"):
        raise Corri2pError(f"{ISA_VAR}=avx2: this machine is {machine}, not x86-64")
    return dict(AVX2_ENV)


def exec_with_isa(argv: list[str] | None = None) -> None:
    """Where ``CORRI2P_ISA`` asks for fixed code paths and this process was not started with
    them, run this very command (``argv``: the interpreter's arguments, by default its own)
    again (``os.execv``) with them set; else return. Call it first
    in a command's ``__main__`` block: numpy and torch read the variables when they load."""
    try:
        env = isa_env(os.environ.get(ISA_VAR, ""))
    except Corri2pError as e:
        sys.exit(f"error: {e}")
    if all(os.environ.get(k) == v for k, v in env.items()):  # (none asked, or started so)
        return
    os.environ.update(env)
    print(f"{ISA_VAR}={os.environ[ISA_VAR]}: running on the AVX2 code paths of torch and numpy",
          file=sys.stderr)
    args = list(sys.orig_argv[1:] if argv is None else argv)  # the interpreter's options too
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, *args])
