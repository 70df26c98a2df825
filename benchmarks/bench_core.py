"""Benchmark of the starcrash core: CPU seconds per iteration and peak memory.

For each setup (1es, 1em), particle count (about 5k, 20k, 100k) and number of
MPI ranks (1, 2), a worker process started under ``mpirun`` drives the compiled
core through the f2py module exactly as ``starcrash run`` does:
``sc_set_input`` (the reference 1es inputs: NGRAV=64, NNOPT=48, NGR=1 on a fixed
box of +-1.5, NRELAX=1), ``sc_start`` (the setup and the first neighbour
search, timed separately and excluded), one untimed ``sc_step`` (one-off work),
then K calls of ``sc_step`` (one MAINIT each), each timed with
``time.process_time`` (CPU seconds of each rank) and wall time. The table
reports, per configuration, the mean over the iterations of the largest CPU
time of any rank and of the wall time (the mean, not the median: the neighbour
lists are rebuilt every few iterations), the peak resident set of the largest
rank (``ru_maxrss`` = ``VmHWM``) and the ratios to the original StarCrash 1.0
measured on this kind of machine. Further checks: back-to-back 1-rank/2-rank
pairs, two independent 1-rank runs at once, the particle order (as built,
Morton, random), and a ``perf`` profile by phase. See benchmarks/README.md.

The per-particle memory is the slope of the peak resident set between the
smallest and the largest N of one setup and rank count, so the fixed costs
(Python, MPI, FFTW plans, the gravity grid) drop out. The fixed gravity-grid
memory is measured separately as the difference of peak resident sets of two
small runs with NGR=1 and NGR=0 (and printed next to the array sizes it should
be).

Usage (from the repository root, with the virtual environment active)::

    python benchmarks/bench_core.py                 # full table (a few minutes on 2 cores)
    python benchmarks/bench_core.py --quick         # small sizes only, 5 iterations
    python benchmarks/bench_core.py --profile       # plus a perf breakdown at ~100k
    python benchmarks/bench_core.py --json out.json # also save the raw results
    python benchmarks/bench_core.py --from-json a.json b.json   # report saved runs

Time unit: seconds; memory: MB = 10^6 bytes (the original's 465 MB is taken as such).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

#: The &INPUT of ../shared/reference/1es/sph.input (the reference 1es run of the
#: original), with three changes for benchmarking: TF, DTOUT and TRELOFF are huge
#: so that no step ends the run, writes a dump or switches relaxation off; N is
#: set per configuration. The run-time settings not listed keep the defaults of
#: starcrash.inputs.RunInput (NGRAV=64, NNMAX=200, ...); NITCH is set larger than
#: any iteration count used here, so no restart.sph is written inside the timed
#: loop (the benchmark times the computation, not disk I/O).
BASE_INPUT: dict[str, float | int] = dict(
    tf=1.0e30, dtout=1.0e30, gam=2.0, n=16000, nnopt=48, nav=0, alpha=0.0, beta=0.0, eta2=0.0,
    ngr=1, xgrmin=-1.5, xgrmax=1.5, ygrmin=-1.5, ygrmax=1.5, zgrmin=-1.5, zgrmax=1.5,
    xgrlim=1.5, ygrlim=1.5, zgrlim=1.5, hmin=-1.0, hmax=1.0, nrelax=1, trelax=1.0, sep0=0.0,
    qdar=1.0, amns=1.0, rns=1.0, rp=0.0, vpeak=0.0, treloff=1.0e30, ngravrad=0, sol=1000.0,
    ngrav=64, nnmax=200, nitch=1_000_000,
)


def core_arguments(n_request: int, ngr: int, particleorder: int = 1) -> dict[str, float | int]:
    """Keyword arguments of ``_core.sc_set_input`` (as starcrash.driver builds them).

    particleorder: PARTICLEORDER (1, the default: the core keeps the particles in Morton order;
    0: in the order they were given). The environment variable STARCRASH_BENCH_NNMAX, when set,
    replaces NNMAX (the --nnmax option of the command line passes it to the workers).
    """
    from starcrash import inputs

    base = dict(BASE_INPUT)
    base.update(n=n_request, ngr=ngr, particleorder=particleorder)
    if os.environ.get("STARCRASH_BENCH_NNMAX"):
        base["nnmax"] = int(os.environ["STARCRASH_BENCH_NNMAX"])
    run = inputs.RunInput(**base)  # the other settings take the package defaults
    args: dict[str, float | int] = dict(run.as_dict())
    args["quiet"] = 1
    return args


#: Requested N per size class. 1es keeps about 0.49 N (the lattice inside the
#: star: 10000 -> 4921, 40000 -> 19477, 200000 -> 97713, spec Appendix B); 1em
#: keeps N, so it is asked for the same counts as the 1es lattice gives, which
#: makes the two setups comparable particle for particle.
SIZES: dict[str, list[int]] = {
    "1es": [10000, 40000, 200000],
    "1em": [4921, 19477, 97713],
}
SIZE_CLASSES = ["5k", "20k", "100k"]
QUICK_SIZES: dict[str, list[int]] = {
    "1es": [10000, 40000],
    "1em": [4921, 19477],
}

#: StarCrash 1.0 on this kind of machine (1es, NGRAV=64, NNOPT=48, 1 rank,
#: set-up excluded): CPU s per iteration by kept N, and resident MB at 97.7k.
ORIGINAL_CPU = {4921: 0.109, 19477: 0.186, 97713: 0.590}
ORIGINAL_RSS_MB_97K = 465.0

#: Targets of issue 8 (they include those of issue 2: 3x and 1.5x).
TARGET_SPEEDUP_97K = 5.0       # per iteration at 97.7k, 1 rank, against the original
TARGET_RANK_SPEEDUP = 1.7      # 2 ranks against 1 rank (wall per iteration)
TARGET_BYTES_PER_PARTICLE = 1024.0
#: Phantom on this kind of machine (issue 8): particle updates per CPU second with
#: self-gravity (tree, global timestep, 57 neighbours).
PHANTOM_UPDATES_PER_CPU_S = 18000.0


@dataclass
class Result:
    """One benchmark configuration (times in s, memory in kB as the kernel reports it)."""

    setup: str
    n_request: int
    npart: int
    ranks: int
    iters: int
    ngr: int
    setup_wall: float            # sc_start (setup + first NENE), wall s
    first_step_wall: float       # the untimed first sc_step, wall s
    cpu_per_iter: float          # mean over iterations of the busiest rank's CPU s
    cpu_per_iter_sum: float      # mean over iterations of the CPU s summed over ranks
    wall_per_iter: float         # mean over iterations of the wall s (slowest rank)
    maxrss_kb: int               # max over ranks of ru_maxrss (kB)
    vmhwm_kb: int                # max over ranks of VmHWM (kB)
    vmrss_kb: int                # max over ranks of VmRSS right after the timed loop (kB)
    base_rss_kb: int             # max over ranks of VmRSS before sc_start (Python + MPI + module)
    maxrss_kb_sum: int           # ru_maxrss summed over ranks
    t_end: float
    nit_end: int
    busy_before: float = 0.0     # fraction of the CPUs busy (other work) just before the start
    order: str = ""              # particle order of a reloaded run ('' = as the setup made it)
    cpu_median: float = 0.0      # median over iterations of the busiest rank's CPU s
    wall_median: float = 0.0     # median over iterations of the wall s
    nene_built: int = 0          # NENE calls in the timed loop that built the lists afresh
    nene_reused: int = 0         # ... that reused them (Verlet skin, module neighbours)


# ---------------------------------------------------------------------------
# Worker (runs under mpirun, one per configuration).

def _proc_status_kb(field: str) -> int:
    """A 'kB' field of /proc/self/status (VmHWM, VmRSS); 0 where /proc is missing."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def morton_order(x: np.ndarray, y: np.ndarray, z: np.ndarray, bits: int = 10) -> np.ndarray:
    """Permutation that sorts points along a Morton (Z-order) curve on a 2^bits grid per axis."""
    key = np.zeros(len(x), dtype=np.int64)
    for axis, v in enumerate((x, y, z)):
        lo, span = float(v.min()), float(np.ptp(v)) or 1.0
        q = np.minimum(((v - lo) / span * (1 << bits)).astype(np.int64), (1 << bits) - 1)
        for bit in range(bits):
            key |= ((q >> bit) & 1) << (3 * bit + axis)
    return np.argsort(key, kind="stable")


def _reload(comm: object, n_request: int, ngr: int, order: str) -> None:
    """Take the particles of the set-up run, permute them, and start again from them (INAME 'arr')
    with PARTICLEORDER = 0, so that the core keeps that order.

    order: 'none' (the set-up's own order), 'morton' or 'random'. The physics is
    unchanged (a relabelling); only the memory order of the particle arrays differs.
    """
    from starcrash import _core

    n, _ = _core.sc_npart()
    x, y, z, vx, vy, vz, am, hp, a, *_ = _core.sc_get_particles(n)
    _core.sc_finish()
    if order == "morton":
        perm = morton_order(x, y, z)
    elif order == "random":
        perm = np.random.default_rng(12345).permutation(n)
    else:
        perm = np.arange(n)
    _core.sc_set_input(**core_arguments(n_request, ngr, particleorder=0))
    _core.sc_load_particles(comm.py2f(), *(v[perm] for v in (x, y, z, vx, vy, vz, am, hp, a)))
    ierr, msg = _core.sc_start(comm.py2f(), "arr", "")
    if ierr != 0:
        raise SystemExit(f"bench_core: sc_start('arr'): {msg.decode(errors='replace').strip()}")


def worker(setup: str, n_request: int, iters: int, ngr: int, out: Path, order: str = "") -> None:
    """Set up one run, time `iters` iterations, reduce over ranks, rank 0 writes JSON to `out`.

    order ('', 'none', 'morton', 'random', 'core'): 'none', 'morton' and 'random' reload the
    particles of the setup in that order before the timing, kept by PARTICLEORDER = 0 (see
    _reload); 'core' and '' are the setup's particles in the core's own order (PARTICLEORDER = 1,
    the default: Morton order, renewed every 25 iterations).
    """
    from mpi4py import MPI

    from starcrash import _core

    comm = MPI.COMM_WORLD
    rank = comm.Get_rank()
    base_rss = _proc_status_kb("VmRSS")
    workdir = Path(tempfile.mkdtemp(prefix=f"scbench_{setup}_{n_request}_r{rank}_"))
    old = Path.cwd()
    os.chdir(workdir)  # the core writes energy.sph, com.sph, spin.sph here
    try:
        _core.sc_set_input(**core_arguments(n_request, ngr))
        ierr, msg = _core.sc_check_input("sph.input", 1)
        if ierr != 0:
            raise SystemExit(f"bench_core: sc_check_input: {msg.decode(errors='replace').strip()}")
        comm.Barrier()
        w0 = time.perf_counter()
        ierr, msg = _core.sc_start(comm.py2f(), setup, "")
        if ierr != 0:
            raise SystemExit(f"bench_core: sc_start: {msg.decode(errors='replace').strip()}")
        comm.Barrier()
        setup_wall = time.perf_counter() - w0
        if order and order != "core":
            _reload(comm, n_request, ngr, order)
        npart, _ = _core.sc_npart()

        # The first iteration does one-off work (the Green's spectrum of the fixed
        # grid, out000.sph): it is timed apart and counted as set-up.
        comm.Barrier()
        w0 = time.perf_counter()
        done, t, _dt, nit = _core.sc_step()
        comm.Barrier()
        first_wall = time.perf_counter() - w0

        nb0, nr0 = _core.sc_nene_counts()
        comm.Barrier()
        # each iteration timed on its own: the median resists short bursts of other
        # work on a shared machine, the mean is the plain average
        cpu_it = np.zeros(iters)
        wall_it = np.zeros(iters)
        for k in range(iters):
            c0 = time.process_time()
            w0 = time.perf_counter()
            done, t, _dt, nit = _core.sc_step()
            cpu_it[k] = time.process_time() - c0
            wall_it[k] = time.perf_counter() - w0
            if done:
                raise SystemExit("bench_core: the run ended inside the timed loop (TF too small)")
        nb1, nr1 = _core.sc_nene_counts()
        rss_loop = _proc_status_kb("VmRSS")  # steady state: what the iterations keep resident
        _core.sc_finish()
    finally:
        os.chdir(old)
        shutil.rmtree(workdir, ignore_errors=True)

    # per iteration: the busiest rank's CPU, the ranks' CPU summed, the slowest rank's wall
    cpu_max = np.zeros(iters)
    cpu_sum = np.zeros(iters)
    wall_max = np.zeros(iters)
    comm.Allreduce(cpu_it, cpu_max, op=MPI.MAX)
    comm.Allreduce(cpu_it, cpu_sum, op=MPI.SUM)
    comm.Allreduce(wall_it, wall_max, op=MPI.MAX)

    def med(v: np.ndarray) -> float:
        return float(np.median(v)) if len(v) else 0.0  # iters = 0: the profile's baseline run

    def mean(v: np.ndarray) -> float:
        return float(np.mean(v)) if len(v) else 0.0
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    vmhwm = _proc_status_kb("VmHWM")
    res = Result(
        setup=setup, n_request=n_request, npart=int(npart), ranks=comm.Get_size(), iters=iters,
        ngr=ngr, setup_wall=comm.allreduce(setup_wall, op=MPI.MAX),
        first_step_wall=comm.allreduce(first_wall, op=MPI.MAX),
        # the MEAN per iteration: the Verlet-skin lists are rebuilt every few iterations,
        # so the median would be a step without a rebuild and flatter the core
        cpu_per_iter=mean(cpu_max), cpu_per_iter_sum=mean(cpu_sum), wall_per_iter=mean(wall_max),
        cpu_median=med(cpu_max), wall_median=med(wall_max),
        maxrss_kb=comm.allreduce(maxrss, op=MPI.MAX), vmhwm_kb=comm.allreduce(vmhwm, op=MPI.MAX),
        vmrss_kb=comm.allreduce(rss_loop, op=MPI.MAX),
        base_rss_kb=comm.allreduce(base_rss, op=MPI.MAX),
        maxrss_kb_sum=comm.allreduce(maxrss, op=MPI.SUM), t_end=float(t), nit_end=int(nit),
        order=order, nene_built=int(nb1 - nb0), nene_reused=int(nr1 - nr0),
    )
    if rank == 0:
        out.write_text(json.dumps(asdict(res)))


# ---------------------------------------------------------------------------
# Driver (plain Python, starts the workers).

def _mpi_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    # One thread per rank: the numbers are per core.
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def _worker_cmd(setup: str, n: int, ranks: int, iters: int, ngr: int, out: Path,
                prefix: list[str] | None = None, order: str = "") -> list[str]:
    inner = [sys.executable, str(Path(__file__).resolve()), "--worker", "--setup", setup,
             "--n", str(n), "--iters", str(iters), "--ngr", str(ngr), "--out", str(out)]
    if order:
        inner += ["--order", order]
    # --bind-to none: the OS places the ranks; binding would pin rank 0 of every
    # concurrent mpirun (ours in ceiling(), or someone else's) to the same core.
    return ["mpirun", "-n", str(ranks), "--bind-to", "none", *(prefix or []), *inner]


def _cpu_busy(seconds: float = 0.5) -> float:
    """Fraction of all CPUs busy over `seconds` (from /proc/stat; 0 where it is missing)."""
    def snap() -> tuple[int, int]:
        with open("/proc/stat", encoding="ascii") as fh:
            vals = [int(v) for v in fh.readline().split()[1:]]
        idle = vals[3] + (vals[4] if len(vals) > 4 else 0)   # idle + iowait
        return sum(vals), idle
    try:
        t0, i0 = snap()
        time.sleep(seconds)
        t1, i1 = snap()
    except (OSError, ValueError, IndexError):
        return 0.0
    return 1.0 - (i1 - i0) / max(t1 - t0, 1)


def wait_idle(limit: float, threshold: float = 0.15) -> float:
    """Wait up to `limit` s for other work to leave the CPUs idle; the last busy fraction."""
    deadline = time.monotonic() + limit
    busy = _cpu_busy()
    while busy > threshold and time.monotonic() < deadline:
        time.sleep(2.0)
        busy = _cpu_busy()
    return busy


#: A run whose CPU time per iteration is below this fraction of its wall time shared
#: the cores with other work (on 2 ranks MPI busy-waits, so CPU ~ wall there too).
NOISY_CPU_OVER_WALL = 0.9


def run_one(setup: str, n: int, ranks: int, iters: int, ngr: int = 1, repeat: int = 1,
            idle_wait: float = 0.0, order: str = "", retries: int = 0) -> Result:
    """Start one worker under mpirun (`repeat` times) and return the fastest result (by wall time).

    On a shared machine other work inflates wall time more than CPU time; the
    fastest of a few repeats is the best estimate of the undisturbed cost, and a
    disturbed result (CPU/wall below NOISY_CPU_OVER_WALL) is run again up to
    `retries` more times. Before each start, up to `idle_wait` s are spent
    waiting for idle CPUs; the busy fraction seen just before the start is kept.
    """
    best: Result | None = None
    runs = 0
    while True:
        busy = wait_idle(idle_wait) if idle_wait > 0 else _cpu_busy()
        res = _run_workers([(setup, n, ranks, iters, ngr, order)])[0]
        res.busy_before = busy
        runs += 1
        if best is None or res.wall_per_iter < best.wall_per_iter:
            best = res
        disturbed = best.cpu_per_iter < NOISY_CPU_OVER_WALL * best.wall_per_iter
        if runs >= max(1, repeat) and (not disturbed or runs >= max(1, repeat) + retries):
            return best


class WorkerError(RuntimeError):
    """A worker stopped with an error; `message` is the core's one-line message."""

    def __init__(self, setup: str, n: int, ranks: int, code: int | None, output: str) -> None:
        lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
        core = [ln for ln in lines if ln.startswith(("starcrash:", "bench_core:"))]
        self.message = (core or lines[-1:] or ["no output"])[0] + f" (exit {code})"
        super().__init__(f"bench_core: worker {setup} N={n} ranks={ranks} failed: {self.message}")


#: One worker run: (setup, requested N, ranks, timed iterations, NGR, particle order).
Config = tuple[str, int, int, int, int, str]


def _run_workers(configs: list[Config]) -> list[Result]:
    """Run one mpirun per configuration, all at the same time; their results in order."""
    with tempfile.TemporaryDirectory(prefix="scbench_") as tmp:
        procs = []
        for k, (setup, n, ranks, iters, ngr, order) in enumerate(configs):
            out = Path(tmp) / f"result{k}.json"
            procs.append((out, subprocess.Popen(
                _worker_cmd(setup, n, ranks, iters, ngr, out, order=order), env=_mpi_env(),
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)))
        results = []
        for (setup, n, ranks, *_rest), (out, proc) in zip(configs, procs, strict=True):
            stdout, stderr = proc.communicate()
            if proc.returncode != 0 or not out.exists():
                raise WorkerError(setup, n, ranks, proc.returncode, stdout + stderr)
            results.append(Result(**json.loads(out.read_text())))
        return results


def paired_runs(setup: str, n: int, iters: int, count: int, idle_wait: float,
                retries: int) -> list[tuple[Result, Result]]:
    """`count` pairs of a 1-rank and a 2-rank run made back to back, `iters` iterations each
    (as many as the table's runs: the mean of fewer would weigh the list searches of the
    first iterations more, and those gain less from 2 ranks).

    A shared machine's speed drifts over minutes (other work, the host of the
    virtual machine); the ratio of two runs made seconds apart is much steadier
    than the ratio of two runs from different parts of a long benchmark. A pair
    in which either run was disturbed (CPU/wall < NOISY_CPU_OVER_WALL) is made
    again, up to `retries` more times per pair; one still disturbed is kept but
    left out of the target (see summary).
    """
    out = []
    for _ in range(count):
        for attempt in range(retries + 1):
            if idle_wait > 0:
                wait_idle(idle_wait)
            one = _run_workers([(setup, n, 1, iters, 1, "")])[0]
            two = _run_workers([(setup, n, 2, iters, 1, "")])[0]
            if (_undisturbed(one) and _undisturbed(two)) or attempt == retries:
                break
        out.append((one, two))
    return out


def ceiling(setup: str, n: int, iters: int, idle_wait: float) -> tuple[Result, list[Result]]:
    """One 1-rank worker alone, then two independent 1-rank workers at the same time.

    The slow-down of the pair is what two cores of this machine can give at best
    (shared caches, memory bandwidth, or virtual CPUs on one physical core):
    2 ranks can be at most 2 x solo/pair faster than 1 rank.
    """
    if idle_wait > 0:
        wait_idle(idle_wait)
    solo = _run_workers([(setup, n, 1, iters, 1, "")])[0]
    if idle_wait > 0:
        wait_idle(idle_wait)
    pair = _run_workers([(setup, n, 1, iters, 1, "")] * 2)
    return solo, pair


def _core_identity() -> str:
    """Path, build time, compiler and ISA (-march, meson option cpu) of the compiled core
    that the workers import."""
    import importlib.util

    spec = importlib.util.find_spec("starcrash._core")
    if spec is None or spec.origin is None:
        return "starcrash._core not found"
    built = time.strftime("%Y-%m-%d %H:%M", time.localtime(os.path.getmtime(spec.origin)))
    from starcrash import _core

    version, options = (v.decode(errors="replace").strip() for v in _core.sc_build_info())
    flags = " ".join(f for f in options.split() if f.startswith(("-march", "-O", "-ffp-contract")))
    return f"{spec.origin} (built {built}; {version} {flags})"


def _loadavg() -> str:
    """The 1-minute load average ('?' where unknown)."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "?"


def _mb(kb: float) -> float:
    return kb * 1024.0 / 1.0e6


def _original_cpu(npart: int) -> float | None:
    """The original's CPU s per iteration at the 1es count nearest `npart` (within 2 %)."""
    for n, cpu in ORIGINAL_CPU.items():
        if abs(npart - n) <= 0.02 * n:
            return cpu
    return None


def rank_speedup(one: Result, many: Result) -> float:
    """How much faster `many` ranks are than 1 rank per iteration.

    The 1-rank time is its CPU time: on one rank CPU = wall on a quiet machine,
    and CPU time does not grow when other work shares the cores. The many-rank
    time has to be wall time (its CPU time includes MPI's busy waiting).
    """
    return one.cpu_per_iter / many.wall_per_iter


def format_table(results: list[Result]) -> str:
    """The main table: one line per configuration, with ratio columns."""
    by_key = {(r.setup, r.n_request, r.ranks): r for r in results}
    head = (f"{'setup':5} {'N':>6} {'ranks':>5} {'set-up s':>8} {'CPU s/it':>8} {'wall s/it':>9} "
            f"{'us/upd':>6} {'upd/CPU-s':>9} {'HWM MB':>6} {'RSS MB':>6} "
            f"{'orig CPU':>8} {'speedup':>7} {'2r/1r':>5} {'c/w':>4} {'busy':>4}")
    lines = [head, "-" * len(head)]
    for r in results:
        orig = _original_cpu(r.npart)
        speed = f"{orig / r.cpu_per_iter:7.2f}" if orig else f"{'-':>7}"
        origs = f"{orig:8.3f}" if orig else f"{'-':>8}"
        one = by_key.get((r.setup, r.n_request, 1))
        rank_speed = (f"{rank_speedup(one, r):5.2f}"
                      if one is not None and r.ranks > 1 else f"{'-':>5}")
        upd = r.npart / r.cpu_per_iter_sum  # particle updates per CPU second, all ranks (issue 8)
        lines.append(
            f"{r.setup:5} {r.npart:6d} {r.ranks:5d} {r.setup_wall + r.first_step_wall:8.2f} "
            f"{r.cpu_per_iter:8.4f} {r.wall_per_iter:9.4f} {1e6 / upd:6.2f} {upd:9.0f} "
            f"{_mb(r.vmhwm_kb):6.0f} {_mb(r.vmrss_kb):6.0f} {origs} {speed} {rank_speed} "
            f"{r.cpu_per_iter / r.wall_per_iter:4.2f} {100 * r.busy_before:3.0f}%")
    return "\n".join(lines)


@dataclass
class Slope:
    """Memory per particle of one setup and rank count, between two particle counts."""

    setup: str
    ranks: int
    n_lo: int
    n_hi: int
    peak: float      # bytes per particle per rank, from VmHWM (set-up transients included)
    steady: float    # bytes per particle per rank, from VmRSS after the timed loop


def memory_slopes(results: list[Result]) -> list[Slope]:
    """Slopes of the resident set between the smallest and largest N of each (setup, ranks).

    With replicated data every rank holds every particle, so the slope is per rank.
    """
    out = []
    groups: dict[tuple[str, int], list[Result]] = {}
    for r in results:
        groups.setdefault((r.setup, r.ranks), []).append(r)
    for (setup, ranks), rs in groups.items():
        rs = sorted(rs, key=lambda r: r.npart)
        lo, hi = rs[0], rs[-1]
        if hi.npart == lo.npart:
            continue
        dn = hi.npart - lo.npart
        out.append(Slope(setup, ranks, lo.npart, hi.npart,
                         (hi.vmhwm_kb - lo.vmhwm_kb) * 1024.0 / dn,
                         (hi.vmrss_kb - lo.vmrss_kb) * 1024.0 / dn))
    return out


def grid_bytes(ngrav: int, ranks: int) -> dict[str, float]:
    """Bytes of the gravity arrays of gravity_fft on one rank (rank 0, the largest slabs), by
    name: the pruned FFT stores m = NGRAV+1 planes of m x NNGRAV complex (blocks of ceil(m/P)
    planes), on P > 1 ranks also the ky-slab m x ceil(NNGRAV/P) x m, and the Green's octant
    m^3 on every rank."""
    nn = 2 * ngrav
    m = ngrav + 1
    nz = -(-m // ranks)                       # z-planes of the largest slab
    ny = -(-nn // ranks)                      # ky-rows of the largest slab
    out = {"mesh buffer": 16.0 * m * nn * nz}
    if ranks > 1:
        out["ky-slab"] = 16.0 * m * ny * m
    out["Green's octant"] = 8.0 * m ** 3
    out["potential planes"] = 8.0 * m ** 3
    return out


def _verdict(ok: bool) -> str:
    return "MET" if ok else "MISSED"


def summary(results: list[Result], grid: dict[int, tuple[Result, Result]],
            pairs: list[tuple[Result, Result]] | None = None) -> str:
    """Memory slopes, gravity-grid memory and the targets.

    With `pairs` (1-rank and 2-rank runs made back to back, see paired_runs) the
    targets use the medians over all runs of the configuration, which resist the
    drift of a shared machine's speed better than one run.
    """
    pairs = pairs or []
    lines = ["Memory per particle and rank (slope between the smallest and largest N):"]
    slopes = memory_slopes(results)
    for sl in slopes:
        lines.append(f"  {sl.setup} {sl.ranks} rank(s), N {sl.n_lo} -> {sl.n_hi}: peak (VmHWM) "
                     f"{sl.peak:5.0f} B, during the iterations (VmRSS) {sl.steady:5.0f} B")
    ngrav = int(BASE_INPUT["ngrav"])
    lines.append(f"Gravity grid (NGRAV={ngrav}, FFT grid {2 * ngrav}^3), per rank:")
    for ranks, (with_grid, without) in sorted(grid.items()):
        measured = (with_grid.vmhwm_kb - without.vmhwm_kb) * 1024.0 / 1.0e6
        expect = grid_bytes(ngrav, ranks)
        parts = " + ".join(f"{v / 1e6:.1f} {k}" for k, v in expect.items())
        lines.append(f"  {ranks} rank(s): measured {measured:5.1f} MB (VmHWM, NGR=1 minus NGR=0, "
                     f"N={with_grid.npart}); arrays {sum(expect.values()) / 1e6:.1f} MB = {parts}")
    lines += ["", "Targets (issue 8; the original's times below are from an earlier day on this",
              "kind of machine, whose speed differs between sessions by up to 2x: for a",
              "comparison in one invocation run benchmarks/bench_original.py):"]
    def is97(r: Result) -> bool:
        return _original_cpu(r.npart) == ORIGINAL_CPU[97713]

    big = [r for r in results if r.setup == "1es" and r.ranks == 1 and is97(r)]
    big += [p[0] for p in pairs if p[0].setup == "1es" and is97(p[0]) and _undisturbed(p[0])]
    if big:
        cpus = np.array([r.cpu_per_iter for r in big])
        sp = ORIGINAL_CPU[97713] / float(np.median(cpus))
        lines.append(f"  >= {TARGET_SPEEDUP_97K:.0f}x faster per iteration than the original at "
                     f"97.7k (1es, 1 rank, CPU): {sp:.2f}x  {_verdict(sp >= TARGET_SPEEDUP_97K)}"
                     f"  (median of {len(cpus)} run(s): {np.median(cpus):.4f} s/it; fastest "
                     f"{cpus.min():.4f} s/it = {ORIGINAL_CPU[97713] / cpus.min():.2f}x)")
        lines.append(f"  peak resident at 97.7k: {_mb(big[0].vmhwm_kb):.0f} MB, Python and MPI "
                     f"included (original {ORIGINAL_RSS_MB_97K:.0f} MB)")
        ups = big[0].npart / float(np.median(cpus))
        lines.append(f"  particle updates per CPU-s at 97.7k: {ups:,.0f} (Phantom with "
                     f"self-gravity on this kind of machine: {PHANTOM_UPDATES_PER_CPU_S:,.0f}, "
                     f"{ups / PHANTOM_UPDATES_PER_CPU_S:.0f}x)")
    for setup in dict.fromkeys(r.setup for r in results):
        mine = [r for r in results if r.setup == setup]
        nmax = max(r.npart for r in mine)
        r1 = [r for r in mine if r.npart == nmax and r.ranks == 1]
        r2 = [r for r in mine if r.npart == nmax and r.ranks == 2]
        ratios = [rank_speedup(a, b) for a, b in pairs if a.setup == setup and a.npart == nmax
                  and _undisturbed(a) and _undisturbed(b)]
        if r1 and r2 and not ratios:
            ratios = [rank_speedup(r1[0], r2[0])]
        if ratios:
            sp = float(np.median(ratios))
            each = ", ".join(f"{x:.2f}" for x in ratios)
            lines.append(f"  2 ranks >= {TARGET_RANK_SPEEDUP}x faster than 1 ({setup}, N={nmax}): "
                         f"{sp:.2f}x  {_verdict(sp >= TARGET_RANK_SPEEDUP)}"
                         + (f"  (median of back-to-back pairs: {each})" if len(ratios) > 1 else ""))
    for sl in slopes:
        worst = max(sl.peak, sl.steady)
        lines.append(f"  <= 1 KB per particle beyond the grid ({sl.setup}, {sl.ranks} rank(s)): "
                     f"{worst:.0f} B  {_verdict(worst <= TARGET_BYTES_PER_PARTICLE)}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Profile: perf on one rank at ~100k particles.

#: Phase of a profile entry, by the first matching (dso substring, symbol prefix).
PHASES: list[tuple[str, str, str]] = [
    ("_core", "__neighbours_MOD_", "NENE + ADJUST (neighbours)"),
    # internal procedures of neighbours::nene carry no module prefix
    ("_core", "build_lists", "NENE + ADJUST (neighbours)"),
    ("_core", "gather_candidates", "NENE + ADJUST (neighbours)"),
    ("_core", "cell_of", "NENE + ADJUST (neighbours)"),
    ("_core", "count_true", "NENE + ADJUST (neighbours)"),
    ("_core", "__density_MOD_", "RHOS (density)"),
    ("_core", "__kernel_MOD_", "kernel W/DW calls (RHOS and forces)"),
    ("_core", "__forces_MOD_", "VDOTS hydro pair sums (forces)"),
    ("_core", "__viscosity_MOD_", "VDOTS hydro pair sums (forces)"),
    ("_core", "__gravity_fft_MOD_", "QGRAV gravity (mesh, interpolation)"),
    ("fftw", "", "QGRAV gravity (FFTW transforms)"),
    ("_core", "__history_io_MOD_", "OUTPUT/ENOUT (history)"),
    ("_core", "__dump_io_MOD_", "dumps"),
    ("_core", "__integrator_MOD_", "TSTEP + ADVANCE"),
    ("_core", "__relaxation_MOD_", "RELAX + CMADJ"),
    ("libm", "", "libm (pow, sqrt, ...)"),
    ("mpi", "", "MPI (messages and busy waiting)"),
    ("mca_", "", "MPI (messages and busy waiting)"),
    ("pmix", "", "MPI (messages and busy waiting)"),
    ("open-pal", "", "MPI (messages and busy waiting)"),
    ("libevent", "", "MPI (messages and busy waiting)"),
    ("kernel.kallsyms", "", "operating system"),
]


def _phase(dso: str, sym: str) -> str:
    if sym.endswith("@plt"):
        return "PLT stubs (calls between modules of _core)" if "_core" in dso else "other"
    for dso_part, prefix, phase in PHASES:
        if dso_part in dso.lower() and sym.startswith(prefix):
            return phase
    return "other (Python, libc, ...)"


def _perf_counts(data: Path) -> dict[tuple[str, str], float]:
    """{(dso, symbol): samples} of a perf.data file."""
    rep = subprocess.run(["perf", "report", "-i", str(data), "--stdio", "--no-children",
                          "--sort", "dso,sym", "-F", "sample,dso,sym", "-t", "|", "-q"],
                         capture_output=True, text=True)
    counts: dict[tuple[str, str], float] = {}
    for line in rep.stdout.splitlines():
        parts = [p.strip() for p in line.split("|")]
        if len(parts) < 3 or not parts[0].isdigit():
            continue
        sym = parts[2].split("] ", 1)[-1].strip()
        key = (parts[1], sym)
        counts[key] = counts.get(key, 0.0) + float(parts[0])
    return counts


def profile(setup: str, n: int, iters: int, top: int, ranks: int = 1, freq: int = 999) -> str:
    """perf record (cpu-clock sampling) of one worker per rank: phases and top routines.

    perf sees the whole process, set-up included, so the worker is also run with
    0 timed iterations and the two sample counts are subtracted symbol by
    symbol: what is left is the cost of `iters` iterations (both runs do the
    untimed first iteration). Sampling is by the cpu-clock software event
    (virtual machines often have no hardware counters). On several ranks each
    rank has its own perf file (named by OMPI_COMM_WORLD_RANK) and the phases
    are shown per rank; MPI time there includes busy waiting in collectives.
    """
    if shutil.which("perf") is None:
        return "perf not found (apt-get install linux-perf); no breakdown"
    with tempfile.TemporaryDirectory(prefix="scbench_perf_") as tmp:
        runs: list[list[dict[tuple[str, str], float]]] = []   # [iters run, 0 run][rank]
        results: list[Result] = []
        for k in (iters, 0):
            out = Path(tmp) / f"res{k}.json"
            # one perf file per rank: the rank is known only inside the launched process
            wrap = ['sh', '-c', f'exec perf record -e cpu-clock -F {freq} -q '
                    f'-o "{tmp}/perf{k}.${{OMPI_COMM_WORLD_RANK:-0}}.data" "$@"', 'sh']
            cmd = _worker_cmd(setup, n, ranks, k, 1, out, prefix=wrap)
            proc = subprocess.run(cmd, env=_mpi_env(), capture_output=True, text=True, cwd=tmp)
            if proc.returncode != 0 or not out.exists():
                return f"perf record failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}"
            runs.append([_perf_counts(Path(tmp) / f"perf{k}.{r}.data") for r in range(ranks)])
            results.append(Result(**json.loads(out.read_text())))
    diffs = [{key: v - base.get(key, 0.0) for key, v in full.items()}
             for full, base in zip(runs[0], runs[1], strict=True)]
    per_it = 1.0 / (freq * iters)
    res = results[0]
    lines = [f"perf breakdown: {setup}, N={res.npart}, {ranks} rank(s), {iters} iterations "
             f"({res.cpu_per_iter:.4f} CPU s/it of the busiest rank, {res.wall_per_iter:.4f} wall "
             f"s/it in this run;", f"  samples of the {iters}-iteration run minus a 0-iteration "
             f"run, {1000.0 / freq:.1f} ms each; CPU s/it per rank)"]
    phases: list[dict[str, float]] = []
    for diff in diffs:
        ph: dict[str, float] = {}
        for (dso, sym), v in diff.items():
            name = _phase(dso, sym)
            ph[name] = ph.get(name, 0.0) + v
        phases.append(ph)
    total = [sum(v for v in ph.values() if v > 0) for ph in phases]
    allph = sorted({k for ph in phases for k in ph},
                   key=lambda k: -sum(ph.get(k, 0.0) for ph in phases))
    cols = " ".join(f"{'rank ' + str(r):>9} {'share':>6}" for r in range(ranks))
    lines += ["By phase:", f"{cols}  phase"]
    for name in allph:
        vals = [ph.get(name, 0.0) for ph in phases]
        if max(vals) * per_it < 5e-4:
            continue
        cells = " ".join(f"{v * per_it:9.4f} {100 * v / t:5.1f}%"
                         for v, t in zip(vals, total, strict=True))
        lines.append(f"{cells}  {name}")
    lines.append(" ".join(f"{t * per_it:9.4f} {100.0:5.1f}%" for t in total) + "  total sampled")
    summed: dict[tuple[str, str], float] = {}
    for diff in diffs:
        for key, v in diff.items():
            summed[key] = summed.get(key, 0.0) + v
    grand = sum(v for v in summed.values() if v > 0)
    lines += ["Top routines (all ranks together):",
              f"{'share':>6} {'CPU s/it':>9}  routine [library]"]
    for (dso, sym), v in sorted(summed.items(), key=lambda kv: -kv[1])[:top]:
        if v <= 0:
            break
        lib = dso.split(".cpython")[0].split(".so")[0]
        lines.append(f"{100 * v / grand:5.1f}% {v * per_it:9.4f}  {_demangle(sym)} [{lib}]")
    return "\n".join(lines)


def _demangle(name: str) -> str:
    """__module_MOD_routine -> module::routine (gfortran's mangling)."""
    if name.startswith("__") and "_MOD_" in name:
        mod, _, sub = name[2:].partition("_MOD_")
        return f"{mod}::{sub}"
    return name


@dataclass
class Report:
    """Everything one benchmark run measured."""

    results: list[Result] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    grid: dict[int, tuple[Result, Result]] = field(default_factory=dict)
    ceiling: tuple[Result, list[Result]] | None = None
    orders: list[Result] = field(default_factory=list)
    pairs: list[tuple[Result, Result]] = field(default_factory=list)


def report_to_json(rep: Report) -> dict[str, object]:
    """A JSON-ready dict of a Report."""
    return {
        "results": [asdict(r) for r in rep.results],
        "failures": rep.failures,
        "grid": {str(k): [asdict(v[0]), asdict(v[1])] for k, v in rep.grid.items()},
        "ceiling": (None if rep.ceiling is None
                    else [asdict(rep.ceiling[0]), [asdict(r) for r in rep.ceiling[1]]]),
        "orders": [asdict(r) for r in rep.orders],
        "pairs": [[asdict(a), asdict(b)] for a, b in rep.pairs],
    }


def load_report(path: Path) -> Report:
    """Read a --json file (a Report, or a bare list of results)."""
    data = json.loads(path.read_text())
    if isinstance(data, list):
        return Report(results=[Result(**d) for d in data])
    ceil = data.get("ceiling")
    return Report(
        results=[Result(**d) for d in data.get("results", [])],
        failures=list(data.get("failures", [])),
        grid={int(k): (Result(**v[0]), Result(**v[1])) for k, v in data.get("grid", {}).items()},
        ceiling=None if not ceil else (Result(**ceil[0]), [Result(**d) for d in ceil[1]]),
        orders=[Result(**d) for d in data.get("orders", [])],
        pairs=[(Result(**a), Result(**b)) for a, b in data.get("pairs", [])],
    )


def _undisturbed(r: Result) -> bool:
    return r.cpu_per_iter >= NOISY_CPU_OVER_WALL * r.wall_per_iter


def _better(a: Result, b: Result) -> Result:
    """The more trustworthy of two runs of one configuration: undisturbed first, then faster."""
    if _undisturbed(a) != _undisturbed(b):
        return a if _undisturbed(a) else b
    return a if a.wall_per_iter <= b.wall_per_iter else b


def merge_reports(reps: list[Report]) -> Report:
    """One Report from several runs: per configuration the best run (see _better)."""
    def pick(lists: list[list[Result]]) -> list[Result]:
        best: dict[tuple[str, int, int, int, str], Result] = {}
        for rs in lists:
            for r in rs:
                key = (r.setup, r.n_request, r.ranks, r.ngr, r.order)
                best[key] = _better(best[key], r) if key in best else r
        return list(best.values())

    out = Report(results=pick([r.results for r in reps]), orders=pick([r.orders for r in reps]))
    done = {(r.setup, r.n_request, r.ranks) for r in out.results}
    for rep in reps:
        out.pairs += rep.pairs
        out.failures += [f for f in rep.failures if f not in out.failures]
        out.grid.update(rep.grid)
        if rep.ceiling is not None:
            solo, pair = rep.ceiling
            if out.ceiling is None or (max(p.wall_per_iter for p in pair) / solo.wall_per_iter <
                                       max(p.wall_per_iter for p in out.ceiling[1])
                                       / out.ceiling[0].wall_per_iter):
                out.ceiling = rep.ceiling
    out.failures = [f for f in out.failures
                    if not any(f.startswith(f"{s} N={n} (requested) ranks={k}:")
                               for s, n, k in done)]
    order = {s: i for i, s in enumerate(SIZES)}
    out.results.sort(key=lambda r: (order.get(r.setup, 99), r.n_request, r.ranks))
    out.orders.sort(key=lambda r: (order.get(r.setup, 99), r.ranks, r.order))
    return out


def print_report(rep: Report) -> None:
    """The table, the memory and target summary, the two-core and particle-order checks."""
    print(format_table(rep.results))
    for f in rep.failures:
        print(f"FAILED {f}")
    print()
    print(summary(rep.results, rep.grid, rep.pairs))
    if rep.ceiling is not None:
        solo, pair = rep.ceiling
        slow = max(r.wall_per_iter for r in pair) / solo.wall_per_iter
        cslow = max(r.cpu_per_iter for r in pair) / solo.cpu_per_iter
        print(f"Two cores at once ({solo.setup}, N={solo.npart}): two independent 1-rank runs "
              f"together each take {cslow:.2f}x the CPU time\n  of one alone ({slow:.2f}x the "
              f"wall time; more than the CPU ratio means other work shared the cores):\n"
              f"  shared caches and memory bandwidth let 2 ranks be at most {2.0 / cslow:.2f}x "
              f"faster than 1 here.")
    if rep.orders:
        print("Particle order (memory locality): the set-up's particles reloaded "
              "(INAME 'arr') in another order and kept so (PARTICLEORDER=0), and 'core': "
              "the core's own Morton order (PARTICLEORDER=1, the default):")
        for r in rep.orders:
            print(f"  {r.setup} N={r.npart} ranks={r.ranks} {r.order:7s} {r.cpu_per_iter:.4f} "
                  f"CPU s/it  {r.wall_per_iter:.4f} wall s/it  (c/w "
                  f"{r.cpu_per_iter / r.wall_per_iter:.2f})")
    print()
    if rep.results:
        print(COLUMNS.format(base=_mb(max(r.base_rss_kb for r in rep.results))))


COLUMNS = """Columns:
  set-up s   wall s of sc_start (setup, first NENE) plus the untimed first iteration
  CPU s/it   CPU seconds per iteration of the busiest rank (time.process_time), mean over the
             timed iterations (the Verlet-skin lists are rebuilt every few iterations: the mean
             counts those; the JSON also has the median)
  wall s/it  wall seconds per iteration, mean
  us/upd     CPU microseconds per particle update, all ranks together
  upd/CPU-s  particle updates per CPU second, all ranks together (Phantom's unit, issue 8)
  HWM, RSS   peak resident set (VmHWM = ru_maxrss) and resident set after the timed loop of the
             largest rank, MB; both include ~{base:.0f} MB of Python, numpy and MPI
  orig CPU   StarCrash 1.0 at this N (1es, 1 rank); speedup = orig CPU / CPU s/it
  orig CPU and speedup of 1em rows compare with the original's 1es at the same N
  2r/1r      CPU s/it on 1 rank / wall s/it on 2 ranks (on one rank CPU = wall when the machine is
             quiet, and CPU time is not inflated by other work)
  c/w        CPU s/it / wall s/it: well below 1 means other work took the cores during the run
  busy       CPUs busy with other work just before the run started (0% = a quiet machine)"""


# ---------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """Command line: the benchmark table, or (--worker) one configuration under mpirun."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--setup", default="1es", help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, default=16000, help=argparse.SUPPRESS)
    p.add_argument("--ngr", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--order", default="", choices=["", "none", "morton", "random", "core"],
                   help=argparse.SUPPRESS)
    p.add_argument("--iters", type=int, default=20, help="timed iterations per configuration (20)")
    p.add_argument("--setups", default="1es,1em", help="comma-separated setups (1es,1em)")
    p.add_argument("--ranks", default="1,2", help="comma-separated rank counts (1,2)")
    p.add_argument("--repeat", type=int, default=1,
                   help="run each configuration this many times, keep the fastest (1)")
    p.add_argument("--retries", type=int, default=2,
                   help="run a configuration again (up to this many times) when other work "
                        "disturbed it (CPU/wall < 0.9); keep the fastest (2)")
    p.add_argument("--sizes", default="5k,20k,100k",
                   help="comma-separated size classes to run (5k,20k,100k)")
    p.add_argument("--idle-wait", type=float, default=0.0, metavar="S",
                   help="before each run wait up to S seconds for idle CPUs (0: do not wait)")
    p.add_argument("--nnmax", type=int, default=0,
                   help="NNMAX of every run (default: the reference value, 200)")
    p.add_argument("--quick", action="store_true", help="the two small sizes, 5 iterations")
    p.add_argument("--pairs", type=int, default=2,
                   help="back-to-back 1-rank/2-rank pairs at the largest N per setup, for the "
                        "rank-speedup target (2; 0: use the table's runs)")
    p.add_argument("--no-ceiling", action="store_true",
                   help="skip the two-independent-processes check of what 2 cores can give")
    p.add_argument("--no-order", action="store_true",
                   help="skip the particle-order check (as built / Morton / random / the core's)")
    p.add_argument("--profile", action="store_true",
                   help="perf breakdown at ~100k per setup and rank count")
    p.add_argument("--profile-only", action="store_true", help="only the perf breakdown")
    p.add_argument("--profile-iters", type=int, default=10,
                   help="iterations of the profiled run (10)")
    p.add_argument("--json", type=Path, help="write the raw results to this file")
    p.add_argument("--from-json", type=Path, nargs="+", metavar="FILE",
                   help="print the report of saved --json files instead of running; with several "
                        "files, each configuration takes its least disturbed, fastest run")
    a = p.parse_args(argv)

    if a.worker:
        worker(a.setup, a.n, a.iters, a.ngr, a.out, a.order)
        return 0

    if a.nnmax > 0:
        os.environ["STARCRASH_BENCH_NNMAX"] = str(a.nnmax)  # inherited by the workers
    iters = 5 if a.quick and a.iters == 20 else a.iters
    sizes = QUICK_SIZES if a.quick else SIZES
    classes = [c.strip() for c in a.sizes.split(",") if c.strip()]
    for c in classes:
        if c not in SIZE_CLASSES:
            p.error(f"--sizes: unknown size class '{c}' (known: {', '.join(SIZE_CLASSES)})")
    if not a.quick:
        keep = [SIZE_CLASSES.index(c) for c in classes]
        sizes = {k: [v[i] for i in keep] for k, v in SIZES.items()}
    setups = [s.strip() for s in a.setups.split(",") if s.strip()]
    for setup in setups:
        if setup not in SIZES:
            p.error(f"--setups: unknown setup '{setup}' (known: {', '.join(SIZES)})")
    ranks = [int(r) for r in a.ranks.split(",")]
    t0 = time.perf_counter()
    if a.from_json:
        print_report(merge_reports([load_report(f) for f in a.from_json]))
    elif not a.profile_only:
        print(f"starcrash core benchmark: {iters} timed iterations per line, NGRAV=64, NNOPT=48, "
              f"NGR=1 (box +-1.5), NRELAX=1, NNMAX={core_arguments(1, 1)['nnmax']}; "
              f"{os.cpu_count()} CPUs; load average before: "
              f"{_loadavg()}\n  core: {_core_identity()}", flush=True)
        rep = Report()
        for setup in setups:
            for n in sizes[setup]:
                for r in ranks:
                    try:
                        res = run_one(setup, n, r, iters, repeat=a.repeat, idle_wait=a.idle_wait,
                                      retries=a.retries)
                    except WorkerError as exc:
                        rep.failures.append(f"{setup} N={n} (requested) ranks={r}: {exc.message}")
                        print(f"  {rep.failures[-1]}", flush=True)
                        continue
                    rep.results.append(res)
                    print(f"  {setup} N={res.npart} ranks={r}: {res.cpu_per_iter:.4f} CPU s/it, "
                          f"{res.wall_per_iter:.4f} wall s/it, {_mb(res.vmhwm_kb):.0f} MB "
                          f"(CPUs {100 * res.busy_before:.0f}% busy before)", flush=True)
        # Gravity grid: the same small run with and without the grid.
        for r in ranks:
            rep.grid[r] = (run_one("1es", 10000, r, 2, ngr=1), run_one("1es", 10000, r, 2, ngr=0))
        if a.pairs > 0 and not a.quick and 1 in ranks and 2 in ranks:
            for setup in setups:
                rep.pairs += paired_runs(setup, sizes[setup][-1], iters, a.pairs,
                                         a.idle_wait, a.retries)
        if not a.no_ceiling and not a.quick and 2 in ranks:
            setup = setups[0]
            rep.ceiling = ceiling(setup, sizes[setup][-1], iters, a.idle_wait)
        if not a.no_order and not a.quick:
            plan = [(1, o) for o in ("none", "morton", "random", "core")]
            plan += [(2, o) for o in ("none", "morton", "core") if 2 in ranks]
            for setup in setups:
                for nr, order in plan:
                    try:
                        rep.orders.append(run_one(setup, sizes[setup][-1], nr, iters,
                                                  repeat=a.repeat, idle_wait=a.idle_wait,
                                                  order=order, retries=a.retries))
                    except WorkerError as exc:
                        rep.failures.append(f"{setup} N={sizes[setup][-1]} (requested) ranks={nr} "
                                            f"order={order}: {exc.message}")
        print(f"load average after: {_loadavg()} (other work on the machine inflates wall times)")
        print()
        print_report(rep)
        if a.json:
            a.json.write_text(json.dumps(report_to_json(rep), indent=1))
    if a.profile or a.profile_only:
        print()
        for setup in (s for s in ("1es", "1em") if s in setups):
            for r in ranks:
                if a.idle_wait > 0:
                    wait_idle(a.idle_wait)
                print(profile(setup, SIZES[setup][-1], a.profile_iters, 15, ranks=r), flush=True)
                print()
    print(f"\n(total benchmark time {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
