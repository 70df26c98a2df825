"""Every bad input is refused by both entry points before any work starts.

The corpus is tests/bad_inputs/<case>/ (written by tests/bad_inputs/make_corpus.py): the run
files of a folder that must be refused, and ``expected.txt`` with the substrings the single
error line must contain. For every case, ``starcrash.x`` and ``starcrash run`` must exit with
code 2, print exactly one error line naming the file and the field, and leave every file of the
folder as it was (the corpus files and the results of an "earlier run" added here).

starcrash.x runs as a singleton MPI process here (0.3 s a case; under mpirun a refusal costs
2.3 s because mpirun waits after a non-zero exit); a sample of cases also runs under
``mpirun -n 2`` through corehelp.run_exe.
"""

from __future__ import annotations

import hashlib
import importlib.util
import shutil
import subprocess
from pathlib import Path

import pytest

from corehelp import mpi_env, run_cli, run_exe, starcrash_exe

CORPUS = Path(__file__).resolve().parent / "bad_inputs"
CASES = sorted(p.name for p in CORPUS.iterdir() if (p / "expected.txt").is_file())

#: Cases also run under mpirun with two ranks (one of each kind of check).
MPI_SAMPLE = ["input_unknown_variable", "input_nnopt_equals_nnmax", "init_unknown_iname",
              "setup_pos_count_mismatch", "dump_bad_particle_marker", "input_memory_particles"]

#: Results of an earlier run that a refused start must not touch.
EARLIER = {"energy.sph": b"  0.1000000E+01 -0.7500000E+00\n", "out000.sph": b"previous results",
           "log.txt": b"an earlier log\n"}


def _folder(tmp_path: Path, case: str) -> tuple[Path, list[str]]:
    d = tmp_path / case
    shutil.copytree(CORPUS / case, d)
    expect = (d / "expected.txt").read_text().splitlines()
    (d / "expected.txt").unlink()
    for name, data in EARLIER.items():
        (d / name).write_bytes(data)
    return d, [e for e in expect if e]


def _snapshot(d: Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _error_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1, text
    return lines[0]


def _check(proc: subprocess.CompletedProcess[str], expect: list[str]) -> None:
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = _error_line(proc.stderr)
    for sub in expect:
        assert sub in line, f"{sub!r} not in {line!r}"


# Validation V52 (README)
def test_corpus_is_large_and_current(tmp_path: Path) -> None:
    """At least 30 cases, and the folders are what make_corpus.py writes."""
    assert len(CASES) >= 30
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS / "make_corpus.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    names = mod.write_corpus(tmp_path)
    assert names == CASES
    for case in CASES:
        assert _snapshot(tmp_path / case) == _snapshot(CORPUS / case), case


# Validation V52 (README)
@pytest.mark.parametrize("case", CASES)
def test_starcrash_x_refuses(tmp_path: Path, case: str) -> None:
    d, expect = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = subprocess.run([starcrash_exe()], cwd=d, env=mpi_env(), capture_output=True,
                          text=True, timeout=120)
    _check(proc, expect)
    assert proc.stderr.startswith("starcrash.x: error: ")
    assert _snapshot(d) == before


# Validation V52 (README)
@pytest.mark.parametrize("case", CASES)
def test_starcrash_run_refuses(tmp_path: Path, case: str) -> None:
    d, expect = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = run_cli(["run", str(d)], cwd=tmp_path, timeout=120)
    _check(proc, expect)
    assert _snapshot(d) == before


@pytest.mark.parametrize("case", MPI_SAMPLE)
def test_starcrash_x_refuses_under_mpirun(tmp_path: Path, case: str) -> None:
    d, expect = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = run_exe(d, nranks=2, timeout=120)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    # mpirun adds its own banner ("... returned a non-zero exit code"); ours is one line
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("starcrash.x: error: ")]
    assert len(ours) == 1, proc.stderr
    for sub in expect:
        assert sub in ours[0]
    assert _snapshot(d) == before
