"""Reliability of starcrash.x: nothing lost on a crash, exact restarts, clean stops.

* kill -9 at 10 moments (half of them aimed at a dump being written, at least one landing
  while its temporary file exists): every time the
  folder holds a readable restart.sph, and the run restarted from it finishes with files
  identical, bit for bit, to those of an uninterrupted run (8-byte dumps; the history files
  are continued, spec §11 B22);
* SIGTERM / SIGINT write restart.sph and stop cleanly (exit code 143 / 130; under mpirun the
  ranks get the signal and mpirun reports its own code); the restarted run is exact too;
* CHECKMIN writes restart.sph on a wall-clock timer;
* a restart from the last checkpoint of a finished run, with its full history files present,
  rewrites exactly the same files (lines after the restart time dropped, then appended);
* results are reproducible run to run on the same rank count, and 1 and 2 ranks agree to
  round-off;
* a NaN/Inf stops the run with a crash_NNNNNN.sph; the NNMAX cap never drops neighbours;
* a failed dump write (file size limit, like a full disk) leaves the old file untouched;
* fuzzing: the Python and the Fortran dump readers never fail other than with their error.
"""

from __future__ import annotations

import os
import random
import re
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from corehelp import mpi_env, starcrash_exe, write_init, write_input
from starcrash import io as scio

#: The run every test compares with: a 1es star (N=2000 requested, ~950 particles), no
#: relaxation (so that biout.sph and gwdata.sph are written too), a dump every 3 iterations,
#: a checkpoint every 5, 8-byte dumps.
RUN = dict(n=2000, tf=8.0, dtout=-3, nitch=5, dumpbytes=8, nrelax=0)
HISTORY = ("energy.sph", "com.sph", "spin.sph", "biout.sph", "gwdata.sph")


def _setup(d: Path, **overrides: float | int) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    vals = dict(RUN)
    vals.update(overrides)
    write_input(d / "sph.input", **vals)
    write_init(d / "sph.init", "1es")
    return d


def _exe(d: Path, nranks: int = 0, timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    """starcrash.x in d: a singleton process (nranks=0) or under mpirun."""
    cmd = [starcrash_exe()] if nranks == 0 else ["mpirun", "-n", str(nranks), starcrash_exe()]
    return subprocess.run(cmd, cwd=d, env=mpi_env(), capture_output=True, text=True,
                          timeout=timeout, **kw)


def _ok(proc: subprocess.CompletedProcess) -> None:
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _results(d: Path) -> dict[str, bytes]:
    """The files a run produces (dumps and histories), by name."""
    names = [p.name for p in d.iterdir() if re.fullmatch(r"out\d+\.sph", p.name)]
    names += [h for h in HISTORY if (d / h).exists()]
    return {n: (d / n).read_bytes() for n in sorted(names)}


def _same_results(a: Path, b: Path) -> None:
    ra, rb = _results(a), _results(b)
    assert sorted(ra) == sorted(rb)
    different = [n for n in ra if ra[n] != rb[n]]
    assert not different, f"files differ: {different}"


def _no_temporaries(d: Path) -> None:
    assert not [p.name for p in d.iterdir() if p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> dict[int, Path]:
    """The uninterrupted run on 1 rank (singleton) and on 2 ranks (mpirun)."""
    out = {}
    for nranks in (1, 2):
        d = _setup(tmp_path_factory.mktemp(f"straight{nranks}"))
        _ok(_exe(d, 0 if nranks == 1 else 2))
        _no_temporaries(d)
        out[nranks] = d
    return out


_DUMP_TMP = re.compile(r"\.(restart|out\d+)\.sph\.tmp")


def _temporaries(d: Path) -> list[str]:
    """Temporary files of dumps being written (restart.sph, outNNN.sph)."""
    return [e.name for e in os.scandir(d) if _DUMP_TMP.fullmatch(e.name)]


# Validation V53 (README)
def test_kill9_at_random_moments_then_finish(straight: dict[int, Path], tmp_path: Path) -> None:
    d = _setup(tmp_path / "killed")
    (d / "energy.sph").write_text("garbage of an older run\n")  # a new run truncates it
    rng = random.Random(7)
    last_nit = -1
    during_dump = 0
    for k in range(10):
        log = open(d / f"log{k}.txt", "w")
        p = subprocess.Popen([starcrash_exe()], cwd=d, env=mpi_env(), stdout=log,
                             stderr=subprocess.STDOUT)
        start = time.monotonic()
        while not (d / "restart.sph").exists():  # the first checkpoint (NIT=5) of the new run
            assert p.poll() is None, "the run ended before its first checkpoint"
            time.sleep(0.005)
        if k % 2 == 0:
            time.sleep(rng.uniform(0.0, 0.8))
        else:
            # the moment a dump (restart.sph or outNNN.sph) is being written
            deadline = start + 3.0
            while not _temporaries(d) and time.monotonic() < deadline and p.poll() is None:
                pass
        p.send_signal(signal.SIGKILL)
        p.wait()
        log.close()
        assert p.returncode == -signal.SIGKILL, f"kill {k}: the run finished before the kill"
        if _temporaries(d):
            during_dump += 1
        dump = scio.read_dump(d / "restart.sph")  # readable every time
        assert dump.nit >= last_nit and dump.nit % RUN["nitch"] == 0
        last_nit = dump.nit
    assert during_dump >= 1, "no kill landed while a dump was being written"
    assert last_nit > 0
    proc = _exe(d)
    _ok(proc)
    _no_temporaries(d)
    _same_results(straight[1], d)


def _wait_for_checkpoint(d: Path, p: subprocess.Popen, nit_min: int) -> None:
    while True:
        assert p.poll() is None, "the run ended too early"
        if (d / "restart.sph").exists():
            try:
                if scio.read_dump(d / "restart.sph").nit >= nit_min:
                    return
            except scio.DumpError:
                pass
        time.sleep(0.01)


# Validation V54 (README)
def test_sigint_and_sigterm_singleton(straight: dict[int, Path], tmp_path: Path) -> None:
    d = _setup(tmp_path / "signals")
    for sig, code, name, nit_min in ((signal.SIGINT, 130, "SIGINT", 5),
                                     (signal.SIGTERM, 143, "SIGTERM", 30)):
        p = subprocess.Popen([starcrash_exe()], cwd=d, env=mpi_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        _wait_for_checkpoint(d, p, nit_min)
        time.sleep(0.05)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert p.returncode == code, err
        m = re.search(rf"starcrash.x: stopped by {name} at NIT=(\d+), T=", err)
        assert m, err
        assert scio.read_dump(d / "restart.sph").nit == int(m.group(1))
    _ok(_exe(d))
    _same_results(straight[1], d)


# Validation V54 (README)
def test_sigterm_under_mpirun_two_ranks(straight: dict[int, Path], tmp_path: Path) -> None:
    d = _setup(tmp_path / "mpisig")
    env = mpi_env()
    # time for the last iteration and the dump (mpirun waits about twice this long)
    env["OMPI_MCA_odls_base_sigkill_timeout"] = "5"
    p = subprocess.Popen(["mpirun", "-n", "2", starcrash_exe()], cwd=d, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoint(d, p, 10)
    time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    m = re.search(r"starcrash.x: stopped by SIGTERM at NIT=(\d+), T=", err)
    assert m, err
    assert scio.read_dump(d / "restart.sph").nit == int(m.group(1))
    _ok(_exe(d, 2))
    _same_results(straight[2], d)


def test_checkmin_writes_restart_on_a_timer(straight: dict[int, Path], tmp_path: Path) -> None:
    d = _setup(tmp_path / "checkmin", nitch=100000, checkmin=0.0005)  # every 30 ms
    proc = _exe(d)
    _ok(proc)
    lines = [ln for ln in proc.stdout.splitlines() if "CHECKPT" in ln]
    assert len(lines) >= 3 and all("(CHECKMIN)" in ln for ln in lines), lines
    nit = scio.read_dump(d / "restart.sph").nit
    assert nit > 0
    # NITCH and CHECKMIN do not change the physics: the same files as the straight run
    _same_results(straight[1], d)


def test_restart_from_last_checkpoint_rewrites_the_same_files(straight: dict[int, Path],
                                                              tmp_path: Path) -> None:
    """The histories of the whole run are present; a restart keeps the lines up to T only."""
    for nranks in (1, 2):
        d = tmp_path / f"again{nranks}"
        shutil.copytree(straight[nranks], d)
        for name in _results(d):
            if name.startswith("out"):
                (d / name).unlink()
        r = scio.read_dump(d / "restart.sph")
        e = scio.read_energy(d / "energy.sph")
        assert e["t"][-1] > r.t  # lines after the checkpoint exist and must go
        _ok(_exe(d, 0 if nranks == 1 else 2))
        ra, rb = _results(straight[nranks]), _results(d)
        for name in HISTORY:
            if name in ra:
                assert rb[name] == ra[name], name
        for name in rb:
            assert rb[name] == ra[name], name


# Validation V55 (README)
def test_restart_exact_with_artificial_viscosity(tmp_path: Path) -> None:
    """NAV=2 (Monaghan): the first TSTEP needs the AV signal speeds of the last iteration,
    which the legacy layout cannot hold; restart.aux carries them (2 ranks)."""
    av = dict(nav=2, alpha=0.5, beta=1.0, eta2=0.01)
    part = _setup(tmp_path / "part", tf=1.5, **av)  # its last checkpoint is mid-way
    _ok(_exe(part, 2))
    full = _setup(tmp_path / "full", tf=3.0, **av)
    _ok(_exe(full, 2))
    assert scio.read_dump(part / "restart.sph").t < 1.5
    for with_aux in (True, False):
        d = tmp_path / f"resumed_{with_aux}"
        d.mkdir()
        shutil.copy(full / "sph.input", d / "sph.input")
        shutil.copy(part / "restart.sph", d / "restart.sph")
        if with_aux:
            shutil.copy(part / "restart.aux", d / "restart.aux")
        proc = _exe(d, 2)
        _ok(proc)
        outs = [n for n in _results(d) if n.startswith("out")]
        same = all((d / n).read_bytes() == (full / n).read_bytes() for n in outs)
        assert same == with_aux, (with_aux, outs)
        assert ("no matching restart.aux" in proc.stdout) == (not with_aux)


def test_reproducible_run_to_run_and_ranks_agree(straight: dict[int, Path],
                                                 tmp_path: Path) -> None:
    again = _setup(tmp_path / "again2")
    _ok(_exe(again, 2))
    _same_results(straight[2], again)
    again1 = _setup(tmp_path / "again1")
    _ok(_exe(again1))
    _same_results(straight[1], again1)
    # 1 and 2 ranks: the same sums in another order; the differences start at round-off
    # (~1e-16) and grow in this unrelaxed, oscillating star, as any perturbation does
    outs = sorted(n for n in _results(straight[1]) if n.startswith("out"))
    for name, tol in ((outs[1], 1e-11), (outs[-1], 1e-7)):
        d1, d2 = scio.read_dump(straight[1] / name), scio.read_dump(straight[2] / name)
        assert d1.nit == d2.nit and d1.t == pytest.approx(d2.t, rel=1e-12)
        for f in ("x", "y", "z", "vx", "vy", "vz", "hp", "rho", "a", "vxdot", "grpot"):
            a1, a2 = np.asarray(getattr(d1, f)), np.asarray(getattr(d2, f))
            assert np.max(np.abs(a1 - a2)) <= tol * np.max(np.abs(a1)), (name, f)
    e1 = scio.read_energy(straight[1] / "energy.sph")
    e2 = scio.read_energy(straight[2] / "energy.sph")
    np.testing.assert_allclose(e1["etot"], e2["etot"], rtol=2e-6)


def test_nan_stops_with_a_crash_dump(straight: dict[int, Path], tmp_path: Path) -> None:
    d = tmp_path / "nan"
    d.mkdir()
    shutil.copy(straight[1] / "sph.input", d / "sph.input")
    dump = scio.read_dump(straight[1] / "restart.sph")
    dump.hp[0] = 1e-110  # h**3 underflows: the density of particle 1 becomes Inf
    scio.write_dump(d / "restart.sph", dump, realsize=8)
    before = (d / "restart.sph").read_bytes()
    proc = _exe(d)
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr
    m = re.search(r"starcrash: error: (NaN|Inf) in (X|Y|Z|VX|VY|VZ|HP|RHO|A) \(\w+( \w+)?\) of "
                  r"particle (\d+) at NIT=(\d+), T=.*; the state is in (crash_\d{6}\.sph)",
                  proc.stderr)
    assert m, proc.stderr
    assert int(m.group(5)) == dump.nit + 1
    crash = scio.read_dump(d / m.group(6))
    table = crash.particle_table()
    assert not np.all(np.isfinite(table))
    assert (d / "restart.sph").read_bytes() == before  # the good checkpoint is kept
    assert not any(p.name.startswith("out") for p in d.iterdir())  # no dump of the bad state
    # a crash dump cannot be restarted by mistake
    shutil.copy(d / m.group(6), d / "restart.sph")
    proc = _exe(d)
    assert proc.returncode == 2 and "is not finite" in proc.stderr, proc.stderr


def test_nnmax_lists_grow_and_warn_once(tmp_path: Path) -> None:
    d = _setup(tmp_path / "grow", nnmax=50, tf=0.5)
    proc = _exe(d)
    _ok(proc)
    warn = [ln for ln in proc.stdout.splitlines() if "NENE: warning:" in ln]
    assert len(warn) == 1, warn
    assert re.search(r"\d+ particles have more than NNMAX=50 neighbours \(largest list \d+\)",
                     warn[0])
    d2 = _setup(tmp_path / "guard", nnmax=50, hmin=1.0, tf=0.5)
    proc = _exe(d2)
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr
    m = re.search(r"NENE: (\d+) particles have more than NNMAX=50 neighbours and the largest "
                  r"list \((\d+)\) exceeds the memory guard 10\*NNMAX=500; set NNMAX >= (\d+)",
                  proc.stderr)
    assert m, proc.stderr
    assert int(m.group(3)) == -(-int(m.group(2)) // 10)


def test_failed_dump_leaves_the_old_file(tmp_path: Path) -> None:
    """A write error (EFBIG from a 60 kB file size limit, as ENOSPC from a full disk).

    The limit is set by a shell inside mpirun (only starcrash.x gets it: OpenMPI's own
    session files are larger); starcrash.x ignores SIGXFSZ, so the write fails cleanly.
    """
    d = _setup(tmp_path / "full")
    (d / "out000.sph").write_bytes(b"an older dump")
    proc = subprocess.run(["mpirun", "-n", "1", "bash", "-c",
                           f"ulimit -f 60; exec {starcrash_exe()}"], cwd=d, env=mpi_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3, proc.stdout[-2000:] + proc.stderr
    errs = [ln for ln in proc.stderr.splitlines() if "error" in ln]
    assert len(errs) == 1, proc.stderr
    assert errs[0].startswith("starcrash: error: DUMP: out000.sph: write failed (target left "
                              "unchanged)"), errs
    assert (d / "out000.sph").read_bytes() == b"an older dump"
    _no_temporaries(d)


# ---------------------------------------------------------------------------------------------
# Fuzzing the dump readers
# ---------------------------------------------------------------------------------------------


def _base_dumps(tmp_path: Path) -> list[bytes]:
    """Valid dumps of 60 particles: 4- and 8-byte reals, both byte orders."""
    rng = np.random.default_rng(11)
    n = 60
    fields = {f: rng.uniform(-1, 1, n) for f in scio.PARTICLE_FIELDS}
    fields["hp"] = rng.uniform(0.1, 0.3, n)
    dump = scio.Dump(n=n, nnopt=48, gam=2.0, tf=1.0, nleft=n, nit=5, t=0.25, sol=1000.0,
                     q2=np.zeros(6), **fields)
    out = []
    for rs in (4, 8):
        for bo in ("<", ">"):
            p = tmp_path / f"base{rs}{bo}.sph"
            scio.write_dump(p, dump, realsize=rs, byteorder=bo)
            out.append(p.read_bytes())
    return out


def _mutate(data: bytes, rng: random.Random) -> bytes:
    kind = rng.randrange(6)
    b = bytearray(data)
    if kind == 0:  # truncation
        return bytes(b[: rng.randrange(len(b))])
    if kind == 1:  # a few random bytes
        for _ in range(rng.randint(1, 8)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b)
    if kind == 2:  # one bit
        k = rng.randrange(len(b))
        b[k] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 3:  # an int32 (marker, N, NLEFT, ...) replaced by a wild value
        k = rng.randrange(0, len(b) - 4, 4)
        v = rng.choice([0, -1, 1, 2**31 - 1, -(2**31), rng.randrange(-2**31, 2**31)])
        b[k:k + 4] = struct.pack(rng.choice("<>") + "i", v)
        return bytes(b)
    if kind == 4:  # extra bytes
        return bytes(b) + bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    # a chunk moved
    i, j = sorted(rng.randrange(len(b)) for _ in range(2))
    chunk = b[i:j]
    del b[i:j]
    k = rng.randrange(len(b) + 1)
    return bytes(b[:k] + chunk + b[k:])


# Validation V56 (README)
def test_fuzz_python_dump_reader(tmp_path: Path) -> None:
    rng = random.Random(1234)
    bases = _base_dumps(tmp_path)
    path = tmp_path / "fuzz.sph"
    accepted = refused = 0
    signal.alarm(120)  # a hang fails the test instead of stalling the suite
    try:
        for _ in range(3000):
            data = _mutate(rng.choice(bases), rng)
            path.write_bytes(data)
            t0 = time.perf_counter()
            try:
                scio.read_dump(path)
                accepted += 1
            except scio.DumpError as exc:
                msg = str(exc)
                assert msg.startswith(str(path)) and "\n" not in msg
                refused += 1
            assert time.perf_counter() - t0 < 2.0
    finally:
        signal.alarm(0)
    assert refused > 1000 and accepted > 50


_FORTRAN_FUZZ = textwrap.dedent("""
    import json, sys
    from mpi4py import MPI
    from starcrash import _core
    sys.path.insert(0, sys.argv[1])
    from corehelp import set_input
    set_input(nnopt=2)
    out = []
    for path in sys.argv[2:]:
        n, nleft, nit, nout, t, ierr, msg = _core.sc_read_restart_info(MPI.COMM_WORLD.py2f(), path)
        out.append([int(ierr), msg.decode(errors="replace").strip()])
    print(json.dumps(out))
""")


# Validation V56 (README)
def test_fuzz_fortran_dump_reader(tmp_path: Path) -> None:
    """A few hundred mutated dumps through the core's reader (in a subprocess: a crash or a
    hang there fails this test); it refuses everything the Python reader refuses."""
    import json

    rng = random.Random(99)
    bases = _base_dumps(tmp_path)
    paths, py_ok = [], []
    for k in range(400):
        p = tmp_path / f"f{k:03d}.sph"
        p.write_bytes(_mutate(rng.choice(bases), rng))
        paths.append(str(p))
        try:
            scio.read_dump(p)
            py_ok.append(True)
        except scio.DumpError:
            py_ok.append(False)
    script = tmp_path / "fuzz.py"
    script.write_text(_FORTRAN_FUZZ)
    proc = subprocess.run([sys.executable, str(script), str(Path(__file__).parent), *paths],
                          env=mpi_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(results) == len(paths)
    for path, ok, (ierr, msg) in zip(paths, py_ok, results, strict=True):
        if ierr != 0:
            assert msg.startswith((path, "sph.input: NNOPT")) and "\n" not in msg, msg
        elif not ok:
            pytest.fail(f"{path}: the Fortran reader accepted what the Python reader refused")
    assert sum(1 for ierr, _ in results if ierr != 0) > 100
    assert sum(1 for ierr, _ in results if ierr == 0) > 10
