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


# Validation V65 (README)
def test_sigusr1_to_mpirun_stops_cleanly(straight: dict[int, Path], tmp_path: Path) -> None:
    """Validation row 'SIGUSR1 to mpirun': forwarded to the ranks unchanged, so the default
    odls_base_sigkill_timeout (which ends a job whose rank died quickly) suffices for a clean
    stop; the continuation is bit-identical."""
    d = _setup(tmp_path / "usr1")
    p = subprocess.Popen(["mpirun", "-n", "2", starcrash_exe()], cwd=d, env=mpi_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoint(d, p, 10)
    p.send_signal(signal.SIGUSR1)
    _, err = p.communicate(timeout=120)
    m = re.search(r"starcrash.x: stopped by SIGUSR1 at NIT=(\d+), T=", err)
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
    # a crash dump cannot be restarted by mistake (copied with its checksum file, so that the
    # checksum matches and the values are what refuses it)
    shutil.copy(d / m.group(6), d / "restart.sph")
    shutil.copy(d / (m.group(6) + ".sha256"), d / "restart.sph.sha256")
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


# ---------------------------------------------------------------------------------------------
# One run per folder (starcrash.lock), checksums beside the dumps, a rank that dies
# ---------------------------------------------------------------------------------------------


def _lock_holder(d: Path, p: subprocess.Popen, timeout: float = 60) -> str:
    """The holder line of starcrash.lock once the run `p` has written it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert p.poll() is None, "the run ended before its lock was seen"
        try:
            line = (d / "starcrash.lock").read_text()
        except FileNotFoundError:
            line = ""
        if line.endswith("\n"):
            return line.strip()
        time.sleep(0.01)
    pytest.fail("no holder line in starcrash.lock")


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir()) if p.is_file()}


# Validation V66 (README)
def test_second_run_in_a_folder_is_refused(straight: dict[int, Path], tmp_path: Path) -> None:
    """Validation row 'Two runs in one folder': the second run, by either entry point, stops
    with exit 2 and one line naming the running one, and the first run finishes with the
    files of a lone run."""
    from corehelp import run_cli

    d = _setup(tmp_path / "twice")
    p = subprocess.Popen([starcrash_exe()], cwd=d, env=mpi_env(), stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    holder = _lock_holder(d, p)
    assert re.fullmatch(rf"host=\S+ pid={p.pid} started=\d{{4}}-\d\d-\d\dT[\d:]+Z "
                        r"entry=starcrash\.x", holder), holder
    p.send_signal(signal.SIGSTOP)  # the first run holds the lock, paused, while others try
    try:
        before = _files(d)
        want = (f"starcrash.lock: this folder is in use by another run ({holder}); wait for it "
                f"to end, or run in another folder")
        second = [_exe(d), _exe(d, 2), run_cli(["run", str(d)]), run_cli(["run", str(d)], nranks=2)]
        for proc, prefix in zip(second, ("starcrash.x", "starcrash.x", "starcrash", "starcrash"),
                                strict=True):
            assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr
            errs = [ln for ln in proc.stderr.splitlines() if "error" in ln]
            assert errs == [f"{prefix}: error: {want}"], proc.stderr
        assert _files(d) == before  # the refused runs touched nothing
    finally:
        p.send_signal(signal.SIGCONT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    _same_results(straight[1], d)
    assert not (d / "starcrash.lock").exists()  # removed at the end of the run


# Validation V66 (README)
def test_python_run_excludes_starcrash_x(tmp_path: Path) -> None:
    """Validation row 'Two runs in one folder' (its last part): `starcrash run` holds the lock,
    starcrash.x is refused."""
    d = _setup(tmp_path / "py_first")
    p = subprocess.Popen([sys.executable, "-m", "starcrash.cli", "run", str(d)], env=mpi_env(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    holder = _lock_holder(d, p)
    assert f"pid={p.pid} " in holder and holder.endswith("entry=starcrash run"), holder
    p.send_signal(signal.SIGSTOP)
    try:
        before = _files(d)
        proc = _exe(d)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.strip() == (f"starcrash.x: error: starcrash.lock: this folder is in "
                                       f"use by another run ({holder}); wait for it to end, or "
                                       f"run in another folder")
        assert _files(d) == before
    finally:
        p.send_signal(signal.SIGCONT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert not (d / "starcrash.lock").exists()


# Validation V67 (README)
@pytest.mark.parametrize("first", ["starcrash.x", "starcrash run"])
def test_kill9_leaves_no_stale_lock(straight: dict[int, Path], tmp_path: Path,
                                    first: str) -> None:
    """Validation row 'kill -9 of a run, then a new run by the other entry point': the OS
    dropped the lock; the next
    run (the other entry point) takes over, notes the earlier holder, and finishes exactly."""
    from corehelp import run_cli

    d = _setup(tmp_path / "stale")
    cmd = [starcrash_exe()] if first == "starcrash.x" else \
        [sys.executable, "-m", "starcrash.cli", "run", str(d)]
    p = subprocess.Popen(cmd, cwd=d, env=mpi_env(), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    _wait_for_checkpoint(d, p, 5)
    holder = _lock_holder(d, p)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert (d / "starcrash.lock").read_text().strip() == holder  # the file stays, the lock not
    note = (f"starcrash.lock: taking over from an earlier run that did not remove its lock file "
            f"({holder}; killed?)")
    if first == "starcrash.x":
        proc = run_cli(["run", str(d)])
        assert proc.returncode == 0, proc.stderr
        assert f"starcrash: warning: {note}" in proc.stderr.splitlines(), proc.stderr
        _same_results(straight[1], d)
    else:
        proc = _exe(d)
        _ok(proc)
        assert f" INIT: {note}" in proc.stdout.splitlines(), proc.stdout[:3000]
        _same_results(straight[1], d)
    assert not (d / "starcrash.lock").exists()


# Validation V68 (README)
def test_lock_host_pid_check(tmp_path: Path) -> None:
    """Validation row 'Lock file naming another host with STARCRASH_LOCK=hostpid'.

    Where OS locks are node-local (STARCRASH_LOCK=hostpid), a holder line of another host
    refuses the run; without the setting the flock decides and the stale line is noted."""
    d = _setup(tmp_path / "hostpid", tf=0.2)
    line = "host=elsewhere.example pid=4242 started=2026-01-01T00:00:00Z entry=starcrash.x"
    (d / "starcrash.lock").write_text(line + "\n")
    env = mpi_env()
    env["STARCRASH_LOCK"] = "hostpid"
    proc = subprocess.run([starcrash_exe()], cwd=d, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (
        f"starcrash.x: error: starcrash.lock: this folder is in use by a run on another host "
        f"according to the lock file ({line}), which cannot be checked from here; delete "
        f"starcrash.lock if that run has ended")
    assert not any(p.name.startswith("out") for p in d.iterdir())
    proc = _exe(d)  # the flock alone: nobody holds it, so the run goes ahead
    _ok(proc)
    assert any("taking over from an earlier run" in ln for ln in proc.stdout.splitlines())


def _flip(path: Path, offset: int) -> None:
    b = bytearray(path.read_bytes())
    b[offset] ^= 0x10
    path.write_bytes(bytes(b))


# Validation V69, V70 (README)
def test_restart_verifies_the_checksum(straight: dict[int, Path], tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Validation rows 'Restart from a dump with one flipped byte in a particle record': refused
    by both entry points and the Python reader with the same message (exit 2, nothing changed);
    and 'Restart from a dump without checksum file' (ours renamed): the same dump without its
    restart.sph.sha256 restarts, with the note, to the same files."""
    from corehelp import run_cli

    src = straight[1]
    d = tmp_path / "flipped"
    shutil.copytree(src, d)
    for name in _results(d):
        if name.startswith("out"):
            (d / name).unlink()
    side = (d / "restart.sph.sha256").read_text()
    assert re.fullmatch(r"[0-9a-f]{64}  restart\.sph\n", side), side
    dump = scio.read_dump(d / "restart.sph")
    assert dump.realsize == 8
    # one byte inside the 7th particle record (its VX): the file still parses
    _flip(d / "restart.sph", 256 + 8 + 6 * (21 * 8 + 8) + 4 + 6 * 8 + 3)
    scio.read_dump(d / "restart.sph", verify=False)

    def refusal(p: str) -> str:
        return (f"{p}: does not match its checksum in {p}.sha256 (changed after it was written: "
                f"damaged storage, or replaced by another file; delete {p}.sha256 to use it "
                f"anyway)")

    want = refusal("restart.sph")
    monkeypatch.chdir(d)
    with pytest.raises(scio.DumpError) as exc:
        scio.read_dump("restart.sph")
    assert str(exc.value) == want
    before = _files(d)
    proc = _exe(d, 2)
    assert proc.returncode == 2, proc.stderr
    assert [ln for ln in proc.stderr.splitlines() if "error" in ln] == \
        [f"starcrash.x: error: {want}"], proc.stderr
    proc = run_cli(["run", "."], cwd=d)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"starcrash: error: {refusal(str(d.resolve() / 'restart.sph'))}"
    assert _files(d) == before

    # the undamaged dump without a checksum file: accepted as a legacy dump, with a note
    shutil.copy(src / "restart.sph", d / "restart.sph")
    (d / "restart.sph.sha256").unlink()
    proc = _exe(d)
    _ok(proc)
    assert (" INIT: restart.sph: no checksum file restart.sph.sha256 (a legacy dump): not "
            "verified") in proc.stdout.splitlines()
    ra, rb = _results(src), _results(d)
    assert set(HISTORY) & set(ra) <= set(rb) and any(n.startswith("out") for n in rb)
    assert [n for n in rb if rb[n] != ra[n]] == []  # histories and the dumps after the restart
    # every dump the run wrote has its checksum, as `sha256sum -c` checks it
    for name in _results(d):
        if name.endswith(".sph") and name not in HISTORY:
            check = subprocess.run(["sha256sum", "-c", f"{name}.sha256"], cwd=d,
                                   capture_output=True, text=True)
            assert check.returncode == 0 and check.stdout.strip() == f"{name}: OK", check.stdout


# Validation V70 (README)
def test_original_dump_restarts_without_checksum(tmp_path: Path) -> None:
    """Validation row 'Restart from a dump without checksum file' (the original's reference
    dump): it restarts as before, with the note, through both entry points."""
    from corehelp import run_cli

    ref = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "1es"
    if not (ref / "restart.sph").exists():
        pytest.skip("reference dump not available")
    d = tmp_path / "legacy"
    d.mkdir()
    r = scio.read_dump(ref / "restart.sph")
    shutil.copy(ref / "restart.sph", d / "restart.sph")
    write_input(d / "sph.input", n=r.n, tf=r.t + 0.05, dtout=1.0, nitch=1000)
    proc = _exe(d)
    _ok(proc)
    assert (" INIT: restart.sph: no checksum file restart.sph.sha256 (a legacy dump): not "
            "verified") in proc.stdout.splitlines()
    assert not (d / "restart.sph.sha256").exists()  # no checkpoint was written: nothing new
    proc = run_cli(["run", str(d)])
    assert proc.returncode == 0, proc.stderr
    assert ("starcrash: warning: restart.sph: no checksum file restart.sph.sha256 (a legacy "
            "dump): not verified") in proc.stderr.splitlines()


def test_checksum_file_valid_at_every_moment_of_a_rewrite(tmp_path: Path) -> None:
    """The write protocol of the checksum files: before the rename the .sha256 lists the old
    and the new digest, after it the new one alone; a file without one gets it afterwards."""
    import hashlib

    bases = _base_dumps(tmp_path)
    p = tmp_path / "restart.sph"
    side = scio.checksum_path(p)
    scio.commit_with_checksum(p, bases[0])
    dig = [hashlib.sha256(b).hexdigest() for b in bases[:2]]
    assert side.read_text() == f"{dig[0]}  restart.sph\n"
    # the moment between the two renames of a rewrite: the old file in place, both digests
    side.write_text(f"{dig[1]}  restart.sph\n{dig[0]}  restart.sph\n")
    assert scio.verify_checksum(p)
    scio.commit_with_checksum(p, bases[1])
    assert side.read_text() == f"{dig[1]}  restart.sph\n"
    assert scio.verify_checksum(p)
    side.write_text("not a checksum\n")
    with pytest.raises(scio.DumpError, match=r"restart\.sph\.sha256: not a checksum file"):
        scio.read_dump(p)
    side.unlink()
    assert not scio.verify_checksum(p)  # a legacy file
    scio.write_dump(p, scio.read_dump(p))
    assert scio.verify_checksum(p)
    scio.write_dump(p, scio.read_dump(p), checksum=False)  # the old one would no longer match
    assert not side.exists()


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _dead(pid: int) -> bool:
    """The process is gone or a zombie (ended, not yet reaped by its new parent)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


# Validation V71 (README)
def test_kill9_one_of_two_ranks(straight: dict[int, Path], tmp_path: Path) -> None:
    """Validation row 'kill -9 of one of two ranks': mpirun ends the other rank within
    seconds, and the folder restarts to the files of the uninterrupted 2-rank run."""
    d = _setup(tmp_path / "rankdies")
    p = subprocess.Popen(["mpirun", "-n", "2", starcrash_exe()], cwd=d, env=mpi_env(),
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for_checkpoint(d, p, 10)
    ranks = []
    while len(ranks) < 2:
        ranks = [c for c in _children(p.pid)
                 if Path(f"/proc/{c}/exe").resolve().name == "starcrash.x"]
    holder = _lock_holder(d, p)
    rank0 = int(re.search(r"pid=(\d+)", holder).group(1))
    victim = next(c for c in ranks if c != rank0)  # rank 1: rank 0 is the lock's holder
    os.kill(victim, signal.SIGKILL)
    t0 = time.monotonic()
    _, err = p.communicate(timeout=60)
    stopped = time.monotonic() - t0
    assert p.returncode != 0
    assert "exited on signal 9" in err, err
    assert stopped < 10, stopped
    assert _dead(rank0)
    scio.read_dump(d / "restart.sph")  # complete and verified
    proc = _exe(d, 2)
    _ok(proc)
    assert any("taking over from an earlier run" in ln for ln in proc.stdout.splitlines())
    _same_results(straight[2], d)
