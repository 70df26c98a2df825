"""OpenMP threads inside a rank (fortran/threads.f90): the same bits for any thread count.

Every threaded loop either writes only its own particles' values (filters, densities of the
grad-h solve, interpolation, FFT planes) or adds to neighbours inside a window of the
particle index that no earlier thread reaches, recording the rest in order and replaying it
afterwards (module threads), so each sum is formed in exactly the serial order. These tests
run the same inputs with 1, 2 and 3 threads (and 2 ranks x 2 threads) and compare every output
file byte for byte: relaxation of a lattice star (list builds, reuse, volatile owners), a
dynamical collision with AV and NGR = 2 (VDOTS, ADOTS, the moving gravity box), Monte Carlo
particles in random memory order (almost everything recorded), and the variational
formulation (NGRADH = 1). They also check the log line and the warning for more threads than
cores.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import reference_file
from corehelp import mpi_env, starcrash_exe, write_init, write_input
from starcrash import initial, inputs

REPO = Path(__file__).resolve().parents[1]


def _run(d: Path, threads: int, nranks: int = 1, bind: bool = False,
         region_scale: float = 0.0) -> subprocess.CompletedProcess[str]:
    """starcrash.x in d with OMP_NUM_THREADS=threads; without `bind` the ranks may use every
    core (--bind-to none), as a hybrid run must. region_scale > 0: the threads' regions of the
    list buffers that much smaller (STARCRASH_REGION_SCALE), so that their overflow is used."""
    env = mpi_env()
    env["OMP_NUM_THREADS"] = str(threads)
    if region_scale > 0:
        env["STARCRASH_REGION_SCALE"] = str(region_scale)
    cmd = ["mpirun", "-n", str(nranks)]
    if not bind:
        cmd += ["--bind-to", "none"]
    cmd.append(starcrash_exe())
    proc = subprocess.run(cmd, cwd=d, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _outputs(d: Path) -> dict[str, bytes]:
    """Every file a run wrote (dumps, history files), by name."""
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())
            if p.is_file() and p.name not in ("sph.input", "sph.init", "pos.sph", "log.txt")}


def _compare_threads(src: Path, tmp: Path, threads: tuple[int, ...], nranks: int = 1,
                     region_scale: float = 0.0) -> dict[int, str]:
    """Run the folder src with each thread count in a copy; all outputs equal byte for byte.
    Returns the stdout of each thread count."""
    results = {}
    logs = {}
    for t in threads:
        d = tmp / f"r{nranks}t{t}s{region_scale}"
        shutil.copytree(src, d)
        proc = _run(d, t, nranks, region_scale=region_scale if t > 1 else 0.0)
        assert f"x {t} OpenMP thread" in proc.stdout
        results[t] = _outputs(d)
        logs[t] = proc.stdout
    first = results[threads[0]]
    assert any(name.startswith("out") for name in first)
    for t in threads[1:]:
        assert sorted(results[t]) == sorted(first)
        for name, data in first.items():
            assert results[t][name] == data, f"{name} differs between {threads[0]} and {t} threads"
    return logs


def _contested_loops(log: str) -> tuple[int, int]:
    """(pair loops with contested windows, pair loops) from the last TIMING table of a log."""
    found = re.findall(r"threads: (\d+) of (\d+) pair loops had contested windows", log)
    assert found, log[-2000:]
    return int(found[-1][0]), int(found[-1][1])


# Validation V107 (README)
def test_relaxing_star_same_bits(tmp_path: Path) -> None:
    """1es with about 4900 particles relaxed to t = 2 (list builds, Verlet reuse, volatile
    owners, fused densities, gravity): 1, 2 and 3 threads write the same bytes, also when the
    threads' regions of the list buffers overflow."""
    src = tmp_path / "src"
    src.mkdir()
    write_input(src / "sph.input", n=10000, tf=2.0, dtout=1.0)
    write_init(src / "sph.init", "1es")
    _compare_threads(src, tmp_path, (1, 2, 3))
    # the threads' list regions 100 times too small: the overflow buffers hold most lists
    _compare_threads(src, tmp_path, (1, 2), region_scale=0.01)


# Validation V107 (README)
def test_collision_with_av_same_bits(tmp_path: Path) -> None:
    """The hy1_ngr2 reference collision (2 x 7803 particles, NAV = 2, NGR = 2) to t = 1.4:
    pair sums with AV, dA/dt, the box that follows the particles. The stars touch from t ~ 1.1
    on, and their particles are numbered star by star, so that the first star's contact layer
    has neighbours all through the second's numbers: the pair loops then run with contested
    windows (module threads; counted in the log), and still give the serial bits, on 1 and 2
    ranks."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("sph.init", "pos.sph"):
        shutil.copy(reference_file("hy1_ngr2", name), src / name)
    run = dataclasses.replace(inputs.read_input(reference_file("hy1_ngr2", "sph.input")), tf=1.4,
                              dtout=0.35)
    inputs.write_input(src / "sph.input", run)
    for nranks in (1, 2):
        logs = _compare_threads(src, tmp_path, (1, 2), nranks=nranks)
        contested, loops = _contested_loops(logs[2])
        assert 0 < contested < loops, (nranks, contested, loops)
        assert "contested" not in logs[1]


# Validation V107 (README)
@pytest.mark.parametrize("particleorder", [0, 1])
def test_random_order_and_two_ranks_same_bits(tmp_path: Path, particleorder: int) -> None:
    """1em on 1 rank with 1 and 2 threads, and on 2 ranks with 1 and 2 threads each: with
    PARTICLEORDER = 0 its Monte Carlo particles stay in random memory order (nearly every
    contribution of the second thread is recorded and replayed); with 1 the core keeps them in
    spatial order, renewed every 25 iterations and after each dump (31 steps here)."""
    src = tmp_path / "src"
    src.mkdir()
    write_input(src / "sph.input", n=3000, tf=1.2, dtout=0.4, nnopt=32,
                particleorder=particleorder)
    write_init(src / "sph.init", "1em")
    _compare_threads(src, tmp_path, (1, 2))
    _compare_threads(src, tmp_path, (1, 2), nranks=2)


# Validation V107 (README)
def test_gradh_same_bits(tmp_path: Path) -> None:
    """The Evrard collapse with NGRADH = 1 and the Cullen-Dehnen switch (1000 particles, t = 0.3):
    the grad-h solve, its pair loops and the kernel-softened gravity with 1 and 2 threads."""
    src = tmp_path / "src"
    run = dataclasses.replace(inputs.read_input(REPO / "inputs" / "evrard" / "sph.input"),
                              ngradh=1, nav=4, tf=0.3, dtout=0.15)
    p = initial.evrard(1000, nnopt=run.nnopt, gam=run.gam, ngradh=1, nkernel=run.nkernel)
    initial.write_run(src, *p.arrays(), run)
    _compare_threads(src, tmp_path, (1, 2))
    _compare_threads(src, tmp_path, (1, 2), region_scale=0.01)


@pytest.mark.skipif((os.cpu_count() or 1) > 64, reason="needs more threads than cores")
def test_more_threads_than_cores_warns(tmp_path: Path) -> None:
    """OMP_NUM_THREADS above the cores a rank may use (mpirun binds each rank to a core by
    default): one warning line on stderr, and the run goes on (exit 0)."""
    d = tmp_path / "run"
    d.mkdir()
    write_input(d / "sph.input", n=2000, tf=0.1, dtout=0.1)
    write_init(d / "sph.init", "1es")
    proc = _run(d, 128, bind=True)
    warnings = [ln for ln in proc.stderr.splitlines() if "OMP_NUM_THREADS=128" in ln]
    assert len(warnings) == 1 and "warning" in warnings[0] and "--bind-to none" in warnings[0]
    assert "1 rank x 128 OpenMP threads" in proc.stdout
    assert " on 1 rank x 128 threads: wall seconds" in proc.stdout


def test_unset_means_one_thread(tmp_path: Path) -> None:
    """Without OMP_NUM_THREADS a rank runs one thread (a plain MPI run stays as it was)."""
    d = tmp_path / "run"
    d.mkdir()
    write_input(d / "sph.input", n=2000, tf=0.05, dtout=0.05)
    write_init(d / "sph.init", "1es")
    env = mpi_env()
    env.pop("OMP_NUM_THREADS", None)
    proc = subprocess.run(["mpirun", "-n", "1", "--bind-to", "none", starcrash_exe()], cwd=d,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "parallel: 1 rank x 1 OpenMP thread" in proc.stdout


# Validation V107 (README)
def test_cli_run_reports_threads(tmp_path: Path) -> None:
    """`starcrash run` with OMP_NUM_THREADS=2 names ranks x threads before its progress and in
    its summary, prints the timing table's header with them, and writes the same dump as
    starcrash.x with one thread."""
    src = tmp_path / "src"
    src.mkdir()
    write_input(src / "sph.input", n=4000, tf=0.3, dtout=0.3)
    write_init(src / "sph.init", "1es")
    a, b = tmp_path / "x1", tmp_path / "cli2"
    shutil.copytree(src, a)
    shutil.copytree(src, b)
    _run(a, 1)
    env = mpi_env()
    env["OMP_NUM_THREADS"] = "2"
    proc = subprocess.run(["mpirun", "-n", "1", "--bind-to", "none", sys.executable, "-m",
                           "starcrash.cli", "run", str(b)], env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "parallel: 1 rank x 2 OpenMP threads" in proc.stdout
    assert "  parallel           1 rank x 2 OpenMP threads" in proc.stdout
    assert " on 1 rank x 2 threads: wall seconds" in proc.stdout
    assert (a / "out001.sph").read_bytes() == (b / "out001.sph").read_bytes()


# Validation V107 (README)
def test_exact_restart_with_threads(tmp_path: Path) -> None:
    """A Sedov blast with NGRADH = 1 and NAV = 4, DUMPBYTES = 8: run part way on 2 threads,
    resumed from its checkpoint (restart.sph + restart.aux) on 2 threads, it writes the same dumps
    as the uninterrupted run on 1 thread."""
    changes = dict(ngradh=1, nav=4, cn=0.3, dumpbytes=8, nitch=3, dtout=0.005)
    run = dataclasses.replace(inputs.read_input(REPO / "inputs" / "sedov" / "sph.input"),
                              **changes)
    p = initial.sedov(1500, nnopt=run.nnopt, gam=run.gam, ngradh=1, nkernel=run.nkernel)
    full, part, resumed = tmp_path / "full", tmp_path / "part", tmp_path / "resumed"
    initial.write_run(full, *p.arrays(), dataclasses.replace(run, tf=0.02))
    initial.write_run(part, *p.arrays(), dataclasses.replace(run, tf=0.012))
    _run(full, 1)
    _run(part, 2)
    resumed.mkdir()
    shutil.copy(full / "sph.input", resumed / "sph.input")
    for name in ("restart.sph", "restart.aux"):
        shutil.copy(part / name, resumed / name)
    _run(resumed, 2)
    outs = sorted(f.name for f in resumed.glob("out*.sph"))
    assert len(outs) >= 2
    for name in outs:
        assert (resumed / name).read_bytes() == (full / name).read_bytes(), name
