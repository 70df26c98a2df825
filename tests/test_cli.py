"""The `starcrash` command end to end in temporary folders: init, run (progress, validation,
Ctrl-C and restart, --hdf5, DENSPLOT), info, convert, b2pos, including the failure paths
(one-line messages, exit codes, nothing written)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import reference_file
from corehelp import mpi_env, run_cli, write_init, write_input
from starcrash import analysis, inputs
from starcrash import io as scio


def _ok(proc: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _refused(proc: subprocess.CompletedProcess[str], *words: str) -> str:
    """Exit code 2 and exactly one 'starcrash: error:' line containing every word."""
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("starcrash: error:")]
    assert len(lines) == 1, proc.stderr
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


def _small_run(d: Path, **overrides: float | int) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    args: dict[str, float | int] = dict(n=2000, tf=0.3, dtout=0.1, nrelax=0, trelax=0.0)
    args.update(overrides)
    write_input(d / "sph.input", **args)
    write_init(d / "sph.init", "1es")
    return d


# ---------------------------------------------------------------------------------------------
# help
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cmd", [[], ["init"], ["run"], ["info"], ["convert"], ["plot"],
                                 ["b2pos"]])
def test_help(cmd: list[str]) -> None:
    proc = _ok(run_cli([*cmd, "--help"]))
    assert "usage: starcrash" in proc.stdout
    if not cmd:
        for sub in ("init", "run", "info", "convert", "plot", "b2pos"):
            assert sub in proc.stdout


def test_no_command_is_a_usage_error() -> None:
    proc = run_cli([])
    assert proc.returncode == 2 and "usage:" in proc.stderr


# ---------------------------------------------------------------------------------------------
# init
# ---------------------------------------------------------------------------------------------


def test_init_1es_defaults_and_options(tmp_path: Path) -> None:
    d = tmp_path / "star"
    proc = _ok(run_cli(["init", str(d), "--setup", "1es", "--n", "20000", "--amns", "0.5",
                        "--rns", "2"]))
    run = inputs.read_input(d / "sph.input")
    assert inputs.read_init(d / "sph.init") == "1es"
    assert (run.n, run.amns, run.rns, run.gam) == (20000, 0.5, 2.0, 2.0)
    tdyn = math.sqrt(2.0**3 / 0.5)            # sqrt(R^3/M) = 4
    assert run.trelax == pytest.approx(tdyn)
    assert run.tf == pytest.approx(10 * tdyn)
    assert run.treloff > run.tf               # relax the whole run
    assert run.nrelax == 1 and run.nav == 0
    assert run.ngr == 1
    for lo, hi in ((run.xgrmin, run.xgrmax), (run.ygrmin, run.ygrmax), (run.zgrmin, run.zgrmax)):
        assert lo == pytest.approx(-3.0) and hi == pytest.approx(3.0)   # 1.5 R
    assert 32 <= run.nnopt <= run.nnmax // 2
    assert run.dtout == pytest.approx(run.tf / 10)
    for word in ("1es", "NNOPT", "TRELAX", "box", "starcrash run"):
        assert word in proc.stdout
    # the particle count printed is the real SETUP1ES count for N = 20000 (about 0.49 N)
    line = next(ln for ln in proc.stdout.splitlines() if "about" in ln)
    count = int(line.split("about")[1].split()[0])
    assert 0.45 * 20000 < count < 0.52 * 20000


def test_init_dynamical_run_gets_viscosity(tmp_path: Path) -> None:
    """The Cullen-Dehnen switch for a new run (ALPHA its maximum), Monaghan AV with --legacy."""
    for legacy, nav in ((False, 4), (True, 2)):
        d = tmp_path / f"dyn{nav}"
        _ok(run_cli(["init", str(d), "--setup", "1em", "--nrelax", "0", "--tf", "5",
                     *(["--legacy"] if legacy else [])]))
        run = inputs.read_input(d / "sph.input")
        assert run.nrelax == 0 and run.tf == 5.0
        assert (run.nav, run.alpha, run.beta, run.eta2) == (nav, 0.5, 1.0, 0.01)


def test_init_binaries_cover_the_stars(tmp_path: Path) -> None:
    d = tmp_path / "bin"
    _ok(run_cli(["init", str(d), "--setup", "2cs", "--sep0", "3"]))
    run = inputs.read_input(d / "sph.input")
    assert run.nrelax == 2 and run.sep0 == 3.0
    # the boxes of the reference runs: x, y out to SEP0/2 + R + 0.2 R, z 1.3 R
    assert run.xgrmax == pytest.approx(2.7) and run.ygrmax == pytest.approx(2.7)
    assert run.zgrmax == pytest.approx(1.3)


def test_init_irrotational_writes_axes_and_copies_pos(tmp_path: Path) -> None:
    pos = reference_file("1es", "pos.sph")
    d = tmp_path / "irr"
    proc = _ok(run_cli(["init", str(d), "--setup", "2i1", "--pos", str(pos),
                        "--axes1", "1.1", "1.0", "0.9"]))
    assert (d / "pos.sph").read_bytes() == pos.read_bytes()
    text = (d / "axes1.sph").read_text()
    assert text == "  0.1100000E+01  0.1000000E+01  0.9000000E+00\n"
    run = inputs.read_input(d / "sph.input")
    p = scio.read_pos(pos)
    assert run.n == p.n and run.gam == p.gam and run.nnopt == p.nnopt
    assert run.nrelax == 0
    assert "axes1.sph" in proc.stdout


INIT_REFUSALS = {
    "unknown_setup": (["--setup", "xyz"], ("unknown setup", "xyz")),
    "no_setup": ([], ("--setup",)),
    "sep0_single": (["--setup", "1es", "--sep0", "3"], ("--sep0", "single-star")),
    "nrelax_corot": (["--setup", "2cs", "--nrelax", "1"], ("--nrelax 1", "NRELAX=2")),
    "qdar_equal": (["--setup", "2cs", "--qdar", "0.5"], ("--qdar",)),
    "qdar_range": (["--setup", "2qs", "--qdar", "1.5"], ("--qdar 1.5", "(0, 1]")),
    "nnopt_cap": (["--setup", "1es", "--nnopt", "160"], ("--nnopt 160", "NNMAX")),
    "box_small": (["--setup", "1es", "--box", "0.5"], ("--box", "does not cover")),
    "missing_pos": (["--setup", "2cr"], ("pos.sph", "not found", "b2pos")),
    "overlap": (["--setup", "2cs", "--sep0", "1.5"], ("--sep0 1.5", "overlap")),
    "bad_gam": (["--setup", "2qs", "--gam", "1.2"], ("--gam 1.2", "4/3")),
    "negative_tf": (["--setup", "1es", "--tf", "-1"], ("--tf",)),
}


@pytest.mark.parametrize("case", sorted(INIT_REFUSALS))
def test_init_refuses(tmp_path: Path, case: str) -> None:
    args, words = INIT_REFUSALS[case]
    d = tmp_path / "x"
    _refused(run_cli(["init", str(d), *args]), *words)
    assert not (d / "sph.input").exists() and not (d / "sph.init").exists()


def test_init_refuses_to_overwrite(tmp_path: Path) -> None:
    d = tmp_path / "x"
    _ok(run_cli(["init", str(d), "--setup", "1es"]))
    before = (d / "sph.input").read_bytes()
    _refused(run_cli(["init", str(d), "--setup", "1em", "--n", "3000"]), "already exists",
             "--force")
    assert (d / "sph.input").read_bytes() == before
    _ok(run_cli(["init", str(d), "--setup", "1em", "--n", "3000", "--force"]))
    assert inputs.read_init(d / "sph.init") == "1em"


def _dialogue(args: list[str], answers: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "starcrash.cli", *args]
    return subprocess.run(cmd, input=answers, env=mpi_env(), capture_output=True, text=True,
                          timeout=120)


def test_init_interactive(tmp_path: Path) -> None:
    d = tmp_path / "ask"
    # setup 1em; AMNS default; RNS 2; N: a bad answer first ('lots'), then 3000; NNOPT default;
    # NRELAX 0 (no drag: TRELAX/TRELOFF are not asked); TF 4; DTOUT default; GAM 1.5;
    # NAV default (4 for a dynamical run) and its three parameters by default.
    answers = "1em\n\n2\nlots\n3000\n\n0\n4\n\n1.5\n\n\n\n\n"
    proc = _ok(_dialogue(["init", str(d), "--interactive"], answers))
    assert "is not an integer" in proc.stdout
    assert "TRELAX" not in proc.stdout.split("starcrash init:")[0]   # not asked with NRELAX=0
    run = inputs.read_input(d / "sph.input")
    assert inputs.read_init(d / "sph.init") == "1em"
    assert (run.amns, run.rns, run.n, run.nrelax, run.tf, run.gam) == (1.0, 2.0, 3000, 0, 4.0,
                                                                        1.5)
    assert run.dtout == pytest.approx(0.4) and run.nav == 4


def test_init_interactive_end_of_input(tmp_path: Path) -> None:
    _refused(_dialogue(["init", str(tmp_path / "ask"), "--interactive", "--setup", "1es"], "1\n"),
             "end of input")


# ---------------------------------------------------------------------------------------------
# run: validation, progress, summary
# ---------------------------------------------------------------------------------------------


def test_init_then_run(tmp_path: Path) -> None:
    d = tmp_path / "s"
    _ok(run_cli(["init", str(d), "--legacy", "--setup", "1es", "--n", "2000", "--tf", "0.3",
                 "--nrelax", "0", "--dtout", "0.1"]))
    proc = _ok(run_cli(["run", str(d), "--progress-every", "2"]))
    prog = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("it ")]
    assert len(prog) >= 2
    for word in ("t =", "/ 0.3", "dt =", "dE/E", "off-grid 0", "ETA"):
        assert word in prog[-1], prog[-1]
    assert "(100.0%)" in prog[-1]
    assert "starcrash run finished" in proc.stdout and "energy drift" in proc.stdout
    e = scio.read_energy(d / "energy.sph")
    drift = float(prog[-1].split("dE/E")[1].split()[0])
    assert drift == pytest.approx((e.etot[-1] - e.etot[0]) / abs(e.etot[0]), abs=2e-3)
    assert (d / "out003.sph").exists()


RUN_REFUSALS = {
    "box_small": (dict(xgrmin=-0.5, xgrmax=0.5), ("XGRMIN..XGRMAX", "does not cover", "NGR=2")),
    "nnopt_vs_particles": (dict(n=60, nnopt=40), ("NNOPT=40", "particles")),
}


@pytest.mark.parametrize("case", sorted(RUN_REFUSALS))
def test_run_refuses(tmp_path: Path, case: str) -> None:
    overrides, words = RUN_REFUSALS[case]
    d = _small_run(tmp_path / case, **overrides)
    before = sorted(p.name for p in d.iterdir())
    _refused(run_cli(["run", str(d)]), *words)
    assert sorted(p.name for p in d.iterdir()) == before


def test_run_refuses_missing_relaxed_star(tmp_path: Path) -> None:
    d = _small_run(tmp_path / "r", sep0=3.0, xgrmin=-2.7, xgrmax=2.7, ygrmin=-2.7, ygrmax=2.7)
    write_init(d / "sph.init", "2cr")
    _refused(run_cli(["run", str(d)]), "pos.sph")


def test_run_missing_folder() -> None:
    _refused(run_cli(["run", "/nonexistent/run/folder"]), "not a directory")


def test_run_hdf5_snapshots_beside_dumps(tmp_path: Path) -> None:
    from starcrash import hdf5

    d = _small_run(tmp_path / "h", dumpbytes=8, dtout=-1.0)
    proc = _ok(run_cli(["run", str(d), "--hdf5", "--progress-every", "1"]))
    dumps = scio.iter_dumps(d)
    prog = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("it ")]
    nit = int(prog[-1].split()[1])
    assert len(dumps) == nit >= 3       # DTOUT = -1: a dump every iteration
    for dp in dumps:
        snap = hdf5.hdf5_name_for(dp)
        assert snap.exists(), snap
        back = tmp_path / "back.sph"
        scio.write_dump(back, hdf5.hdf5_to_dump(snap))
        assert back.read_bytes() == dp.read_bytes()
    assert "snapshot_000.hdf5" in proc.stdout


# Validation V50 (README)
def test_run_densplot_grid(tmp_path: Path) -> None:
    """NDENSPLOT = 5 writes dens0005.dat; it equals the numpy DENSPLOT of the 8-byte dump written
    in the same iteration (DTOUT = -5: a dump every 5 iterations)."""
    d = _small_run(tmp_path / "dp", tf=1.5, dtout=-5.0, ndensplot=5, dumpbytes=8)
    _ok(run_cli(["run", str(d)]))
    grid = analysis.read_densplot(d / "dens0005.dat")
    assert (d / "dens0005.dat").stat().st_size == 96 * 96 * 48 * 4 + 8
    dump = scio.read_dump(d / "out001.sph")
    assert dump.nit == 5
    _, expect = analysis.densplot_grid(dump.pos, dump.am, dump.hp)
    assert grid.max() == 254
    assert np.count_nonzero(grid != expect) <= 10 and np.abs(grid - expect).max() <= 1
    # the star sits at the centre node (x = y = z = 0)
    assert np.unravel_index(np.argmax(grid), grid.shape) == (23, 47, 47)


# ---------------------------------------------------------------------------------------------
# run: Ctrl-C
# ---------------------------------------------------------------------------------------------


def _start(cmd: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(cmd, env=mpi_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for_progress(proc: subprocess.Popen[str], lines: int, timeout: float = 120) -> list[str]:
    seen: list[str] = []
    t0 = time.monotonic()
    while len(seen) < lines:
        line = proc.stdout.readline()
        if not line:
            raise AssertionError("run ended before the progress lines: " + "".join(seen)
                                 + proc.stderr.read())
        if line.strip().startswith("it "):
            seen.append(line)
        assert time.monotonic() - t0 < timeout
    return seen


def _children(pid: int) -> list[int]:
    kids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            kids.append(int(entry.name))
    return kids


def test_ctrl_c_writes_restart_and_run_continues(tmp_path: Path) -> None:
    d = _small_run(tmp_path / "c", tf=1000.0, dtout=0.0, nitch=100000)
    proc = _start([sys.executable, "-m", "starcrash.cli", "run", str(d), "--progress-every", "3"])
    seen = _wait_for_progress(proc, 3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, out + err
    assert "interrupted by SIGINT" in err and "restart.sph" in err and "starcrash run" in err
    dump = scio.read_dump(d / "restart.sph")
    last_it = int(seen[-1].split()[1])
    assert dump.nit >= last_it and 0 < dump.t < 1000.0
    # continue: the next launch restarts from restart.sph and runs to the new TF
    write_input(d / "sph.input", n=2000, tf=dump.t + 0.1, dtout=0.1, nrelax=0, trelax=0.0)
    again = _ok(run_cli(["run", str(d), "--progress-every", "1"]))
    first = next(ln for ln in again.stdout.splitlines() if ln.strip().startswith("it "))
    assert int(first.split()[1]) == dump.nit + 1
    final = scio.read_dump(d / "out000.sph")
    assert final.t >= dump.t and final.nit > dump.nit


def test_signal_to_one_rank_stops_all_ranks(tmp_path: Path) -> None:
    """Under mpirun only one rank gets the signal; the all-reduce stops every rank at the same
    iteration, rank 0 writes restart.sph, and the job exits with 128 + the signal."""
    d = _small_run(tmp_path / "m", tf=1000.0, dtout=0.0, nitch=100000)
    proc = _start(["mpirun", "-n", "2", sys.executable, "-m", "starcrash.cli", "run", str(d),
                   "--progress-every", "3"])
    _wait_for_progress(proc, 2)
    ranks = _children(proc.pid)
    assert len(ranks) == 2, ranks
    os.kill(max(ranks), signal.SIGINT)   # one rank only
    out, err = proc.communicate(timeout=120)
    assert "interrupted by SIGINT" in err, out + err
    assert proc.returncode == 130, out + err
    dump = scio.read_dump(d / "restart.sph")
    assert dump.nit > 0 and dump.n > 0


# ---------------------------------------------------------------------------------------------
# info, b2pos, convert
# ---------------------------------------------------------------------------------------------


def test_info_reference_dump() -> None:
    ref = reference_file("1es", "out010.sph")
    proc = _ok(run_cli(["info", str(ref)]))
    out = proc.stdout
    for word in ("4-byte reals", "t = 10", "N = 7803", "NLEFT = 7803", "single star",
                 "mass: total 0.99999", "W = -0.7548", "U = 0.2500", "extent:", "h: [", "rho: [",
                 "GAM = 2", "NNOPT = 48"):
        assert word in out, (word, out)


def test_info_pos_and_several_files(tmp_path: Path) -> None:
    files = [reference_file("1es", "pos.sph"), reference_file("1es", "out000.sph")]
    proc = _ok(run_cli(["info", *map(str, files)]))
    assert "pos.sph format" in proc.stdout and "N = 7803" in proc.stdout
    assert proc.stdout.count("StarCrash dump") == 1


def test_info_failures(tmp_path: Path) -> None:
    _refused(run_cli(["info", str(tmp_path / "nope.sph")]), "no such file")
    bad = tmp_path / "trunc.sph"
    bad.write_bytes(reference_file("1es", "out010.sph").read_bytes()[:4000])
    _refused(run_cli(["info", str(bad)]), "trunc.sph", "truncated")


def test_b2pos(tmp_path: Path) -> None:
    src = reference_file("1es", "out010.sph")
    out = tmp_path / "pos.sph"
    proc = _ok(run_cli(["b2pos", str(src), "-o", str(out)]))
    assert "N = 7803" in proc.stdout
    p = scio.read_pos(out)
    d = scio.read_dump(src)
    assert p.n == d.n and p.trelax == d.trelax    # the sixth field is TRELAX (§11 B24 fixed)
    np.testing.assert_allclose(p.x, d.x, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(p.a, d.a, rtol=1e-6)
    _refused(run_cli(["b2pos", str(src), "-o", str(out)]), "already exists")
    junk = tmp_path / "junk.sph"
    junk.write_bytes(b"\x00" * 100)
    _refused(run_cli(["b2pos", str(junk), "-o", str(tmp_path / "p2.sph")]), "junk.sph")


def test_convert_round_trip_and_failures(tmp_path: Path) -> None:
    src = tmp_path / "out010.sph"
    src.write_bytes(reference_file("1es", "out010.sph").read_bytes())
    _ok(run_cli(["convert", str(src), "--to", "hdf5"]))
    snap = tmp_path / "snapshot_010.hdf5"
    assert snap.exists()
    _refused(run_cli(["convert", str(snap), "--to", "sph"]), "out010.sph", "already exists")
    _ok(run_cli(["convert", str(snap), "--to", "sph", "-o", str(tmp_path / "back.sph")]))
    assert (tmp_path / "back.sph").read_bytes() == src.read_bytes()
    _refused(run_cli(["convert", str(snap), "--to", "hdf5"]), "already an HDF5")
    _refused(run_cli(["convert", str(src), "--to", "sph"]), "not an HDF5")
    _refused(run_cli(["convert", str(src), str(snap), "--to", "hdf5", "-o", "x.hdf5"]),
             "exactly one")
    _refused(run_cli(["convert", str(tmp_path / "none.sph"), "--to", "hdf5"]), "no such file")
