"""`starcrash run` (Python, f2py, mpi4py) runs the same core as starcrash.x: same results."""

from __future__ import annotations

from pathlib import Path

import pytest

from corehelp import run_cli, run_exe, write_init, write_input
from starcrash import io as scio


def _folder(d: Path) -> Path:
    d.mkdir()
    write_input(d / "sph.input", n=4000, tf=1.0, dtout=0.5, dumpbytes=8)
    write_init(d / "sph.init", "1es")
    return d


# Validation V19 (README)
@pytest.mark.parametrize("nranks", [1, 2])
def test_cli_run_equals_executable(tmp_path: Path, nranks: int) -> None:
    exe_dir = _folder(tmp_path / "exe")
    cli_dir = _folder(tmp_path / "cli")
    proc = run_exe(exe_dir, nranks=nranks)
    assert proc.returncode == 0, proc.stderr
    proc = run_cli(["run", str(cli_dir)], nranks=nranks)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "potential energy" in proc.stdout and "virial ratio" in proc.stdout
    for name in ("out000.sph", "out001.sph", "out002.sph", "energy.sph"):
        assert (exe_dir / name).read_bytes() == (cli_dir / name).read_bytes(), name
    d = scio.read_dump(cli_dir / "out002.sph")
    assert d.t == pytest.approx(1.0)
    assert d.realsize == 8
