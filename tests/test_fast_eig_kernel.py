"""The fast solver's C kernel as a build artefact (rotlearn.so3.fast_eig_cpu) and backend selection.

Answers of both backends are tested in tests/test_fast_eig.py.
"""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from rotlearn.so3.fast_eig import BACKEND_ENV, resolve_backend, symmat_min_eig_fast
from rotlearn.so3.qcqp import theta_to_unitquat


def test_backend_names_are_checked(monkeypatch):
    with pytest.raises(ValueError, match="allowed: auto, c, torch"):
        symmat_min_eig_fast(torch.eye(4).expand(3, 4, 4), backend="numba")
    monkeypatch.setenv(BACKEND_ENV, "fortran")
    with pytest.raises(ValueError, match=r"\$ROTLEARN_FAST_EIG_BACKEND='fortran'"):
        theta_to_unitquat(torch.randn(3, 10))
    assert resolve_backend("auto", torch.device("meta")) == "torch"  # the kernel is CPU-only
    with pytest.raises(RuntimeError, match="CPU only"):
        resolve_backend("c", torch.device("meta"))


def test_kernel_build_failure_falls_back_to_torch(tmp_path):
    """No working C compiler: one warning naming the reason, then the torch path's answers."""
    code = (
        "import warnings, torch\n"
        "from rotlearn.so3.fast_eig import resolve_backend, symmat_min_eig_fast\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    assert resolve_backend(None, torch.device('cpu')) == 'torch'\n"
        "    q, _ = symmat_min_eig_fast(torch.diag(torch.tensor([3.0, 1.0, 2.0, 4.0])).expand(600, 4, 4))\n"
        "assert torch.allclose(q, torch.tensor([0.0, 1.0, 0.0, 0.0])), q\n"
        "msgs = [str(x.message) for x in w if 'could not be built' in str(x.message)]\n"
        "assert len(msgs) == 1 and 'false' in msgs[0], msgs\n"
    )
    env = {**os.environ, "CC": "false", "ROTLEARN_CACHE_DIR": str(tmp_path), BACKEND_ENV: "auto"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert not list(tmp_path.glob("*.so"))


def test_kernel_is_cached_by_source_and_machine(tmp_path):
    """A fresh cache directory gets one build; a second process reuses it."""
    code = "from rotlearn.so3 import fast_eig_cpu; assert fast_eig_cpu.available(), fast_eig_cpu.unavailable_reason()"
    env = {**os.environ, "ROTLEARN_CACHE_DIR": str(tmp_path)}
    for _ in range(2):
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    built = list(tmp_path.glob("min_eig4-*.so"))
    assert len(built) == 1 and not list(tmp_path.glob("tmp*"))
