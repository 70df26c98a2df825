"""Issue 17 (1): a validation whose precondition is missing fails in CI and skips elsewhere.

Runs one reference-file test (the HDF5 round trip of the original's out010.sph) and one
test-dependency check (yt) in a child pytest with the reference folder pointed nowhere or
with yt made unimportable, with and without CI=true.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REFERENCE_TEST = "test_hdf5.py::test_round_trip_of_the_reference_dump"


def _child_pytest(tmp_path: Path, target: str, ci: bool,
                  **env: str) -> subprocess.CompletedProcess[str]:
    full = {k: v for k, v in os.environ.items() if k != "CI"}
    full.update(env)
    if ci:
        full["CI"] = "true"
    cmd = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
           str(HERE / target)]
    return subprocess.run(cmd, cwd=tmp_path, env=full, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.parametrize("ci", [True, False])
def test_missing_reference_folder(tmp_path: Path, ci: bool) -> None:
    proc = _child_pytest(tmp_path, REFERENCE_TEST, ci, STARCRASH_SHARED=str(tmp_path / "none"))
    out = proc.stdout + proc.stderr
    assert "reference file" in out and "not found" in out, out[-2000:]
    if ci:
        assert proc.returncode == 1 and "1 failed" in out and "precondition missing in CI" in out
    else:
        assert proc.returncode == 0 and "1 skipped" in out


@pytest.mark.parametrize("ci", [True, False])
def test_missing_test_dependency(tmp_path: Path, ci: bool) -> None:
    # a module named yt that fails to import shadows the installed one
    (tmp_path / "yt.py").write_text("raise ImportError('yt hidden by the test')\n")
    target = "test_hdf5.py::test_yt_opens_the_snapshot"
    proc = _child_pytest(tmp_path, target, ci, PYTHONPATH=str(tmp_path))
    out = proc.stdout + proc.stderr
    assert "yt cannot be imported" in out, out[-2000:]
    assert (proc.returncode, "1 failed" in out) == ((1, True) if ci else (0, False))
