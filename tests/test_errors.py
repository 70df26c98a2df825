"""Bad input: one-line error naming the file and the field, exit code 2, nothing on disk changed."""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from conftest import reference_file
from corehelp import run_cli, run_exe, write_init, write_input


def _snapshot(d: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.iterdir()) if p.is_file()}


def _folder(tmp_path: Path, case: str) -> Path:
    d = tmp_path / case
    d.mkdir()
    write_input(d / "sph.input", n=2000, tf=1.0)
    write_init(d / "sph.init", "1es")
    # files of an earlier run that must survive a refused start
    (d / "energy.sph").write_text("  0.1000000E+01 -0.7500000E+00\n")
    (d / "out000.sph").write_bytes(b"previous results")
    if case == "malformed":
        (d / "sph.input").write_text(" &INPUT\n TF= 1.0 ,\n GAM= = 2.0 ,\n &END\n")
    elif case == "unknown_iname":
        write_init(d / "sph.init", "xyz")
    elif case == "n_zero":
        write_input(d / "sph.input", n=0, tf=1.0)
    elif case == "truncated_dump":
        src = reference_file("1es", "restart.sph")
        (d / "restart.sph").write_bytes(src.read_bytes()[:5000])
    elif case == "nnopt_too_large":
        write_input(d / "sph.input", n=2000, tf=1.0, nnopt=250)
    return d


CASES = {
    "malformed": ("sph.input",),
    "unknown_iname": ("sph.init", "INAME", "xyz"),
    "n_zero": ("sph.input", "N=0"),
    "truncated_dump": ("restart.sph", "truncated"),
    "nnopt_too_large": ("sph.input", "NNOPT"),
}


def _one_error_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1, text
    return lines[0]


@pytest.mark.parametrize("case", sorted(CASES))
def test_starcrash_x_refuses(tmp_path: Path, case: str) -> None:
    d = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = run_exe(d, nranks=2)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    line = _one_error_line(proc.stdout + proc.stderr)
    for word in CASES[case]:
        assert word in line, line
    assert _snapshot(d) == before


@pytest.mark.parametrize("case", sorted(CASES))
def test_starcrash_run_refuses(tmp_path: Path, case: str) -> None:
    d = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = run_cli(["run", str(d)])
    assert proc.returncode == 2, proc.stdout + proc.stderr
    line = _one_error_line(proc.stderr)
    for word in CASES[case]:
        assert word in line, line
    assert _snapshot(d) == before
    shutil.rmtree(d)
