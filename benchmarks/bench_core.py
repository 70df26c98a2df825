"""Benchmark of the starcrash core: CPU seconds per iteration and peak memory.

For each setup (1es, 1em), particle count (about 5k, 20k, 100k) and number of
MPI ranks (1, 2), a worker process started under ``mpirun`` drives the compiled
core through the f2py module exactly as ``starcrash run`` does:
``sc_set_input`` (the reference 1es inputs: NGRAV=64, NNOPT=48, NGR=1 on a fixed
box of +-1.5, NRELAX=1), ``sc_start`` (the setup and the first neighbour
search, timed separately and excluded), then K calls of ``sc_step`` (one MAINIT
each), timed with ``time.process_time`` (CPU seconds of each rank) and wall
time. The table reports, per configuration, the largest CPU time of any rank
per iteration, the wall time per iteration, the peak resident set of the
largest rank (``ru_maxrss`` and ``VmHWM``) and the ratios to the original
StarCrash 1.0 measured on this kind of machine.

The per-particle memory is the slope of the peak resident set between the
smallest and the largest N of one setup and rank count, so the fixed costs
(Python, MPI, FFTW plans, the gravity grid) drop out. The fixed gravity-grid
memory is measured separately as the difference of peak resident sets of two
small runs with NGR=1 and NGR=0 (and printed next to the array sizes it should
be).

Usage (from the repository root, with the virtual environment active)::

    python benchmarks/bench_core.py                 # full table (a few minutes on 2 cores)
    python benchmarks/bench_core.py --quick         # small sizes only, 5 iterations
    python benchmarks/bench_core.py --profile       # plus a perf breakdown at ~100k, 1 rank
    python benchmarks/bench_core.py --json out.json # also save the raw results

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
from dataclasses import asdict, dataclass
from pathlib import Path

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


def core_arguments(n_request: int, ngr: int) -> dict[str, float | int]:
    """Keyword arguments of ``_core.sc_set_input`` (as starcrash.driver builds them)."""
    from starcrash import inputs

    base = dict(BASE_INPUT)
    base.update(n=n_request, ngr=ngr)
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
QUICK_SIZES: dict[str, list[int]] = {
    "1es": [10000, 40000],
    "1em": [4921, 19477],
}

#: StarCrash 1.0 on this kind of machine (1es, NGRAV=64, NNOPT=48, 1 rank,
#: set-up excluded): CPU s per iteration by kept N, and resident MB at 97.7k.
ORIGINAL_CPU = {4921: 0.109, 19477: 0.186, 97713: 0.590}
ORIGINAL_RSS_MB_97K = 465.0

#: Targets of issue 2.
TARGET_SPEEDUP_97K = 3.0       # per iteration at 97.7k, 1 rank, against the original
TARGET_RANK_SPEEDUP = 1.5      # 2 ranks against 1 rank (wall per iteration)
TARGET_BYTES_PER_PARTICLE = 1024.0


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
    cpu_per_iter: float          # max over ranks of CPU seconds per iteration
    cpu_per_iter_sum: float      # sum over ranks of CPU seconds per iteration
    wall_per_iter: float         # max over ranks of wall seconds per iteration
    maxrss_kb: int               # max over ranks of ru_maxrss (kB)
    vmhwm_kb: int                # max over ranks of VmHWM (kB)
    vmrss_kb: int                # max over ranks of VmRSS right after the timed loop (kB)
    base_rss_kb: int             # max over ranks of VmRSS before sc_start (Python + MPI + module)
    maxrss_kb_sum: int           # ru_maxrss summed over ranks
    t_end: float
    nit_end: int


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


def worker(setup: str, n_request: int, iters: int, ngr: int, out: Path) -> None:
    """Set up one run, time `iters` iterations, reduce over ranks, rank 0 writes JSON to `out`."""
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
        npart, _ = _core.sc_npart()

        # The first iteration does one-off work (the Green's spectrum of the fixed
        # grid, out000.sph): it is timed apart and counted as set-up.
        comm.Barrier()
        w0 = time.perf_counter()
        done, t, _dt, nit = _core.sc_step()
        comm.Barrier()
        first_wall = time.perf_counter() - w0

        comm.Barrier()
        c0 = time.process_time()
        w0 = time.perf_counter()
        t = 0.0
        nit = 0
        for _ in range(iters):
            done, t, _dt, nit = _core.sc_step()
            if done:
                raise SystemExit("bench_core: the run ended inside the timed loop (TF too small)")
        cpu = time.process_time() - c0
        wall = time.perf_counter() - w0
        rss_loop = _proc_status_kb("VmRSS")  # steady state: what the iterations keep resident
        _core.sc_finish()
    finally:
        os.chdir(old)
        shutil.rmtree(workdir, ignore_errors=True)

    per = 1.0 / max(iters, 1)  # iters = 0: set-up only (the profile's baseline run)
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    vmhwm = _proc_status_kb("VmHWM")
    res = Result(
        setup=setup, n_request=n_request, npart=int(npart), ranks=comm.Get_size(), iters=iters,
        ngr=ngr, setup_wall=comm.allreduce(setup_wall, op=MPI.MAX),
        first_step_wall=comm.allreduce(first_wall, op=MPI.MAX),
        cpu_per_iter=comm.allreduce(cpu, op=MPI.MAX) * per,
        cpu_per_iter_sum=comm.allreduce(cpu, op=MPI.SUM) * per,
        wall_per_iter=comm.allreduce(wall, op=MPI.MAX) * per,
        maxrss_kb=comm.allreduce(maxrss, op=MPI.MAX), vmhwm_kb=comm.allreduce(vmhwm, op=MPI.MAX),
        vmrss_kb=comm.allreduce(rss_loop, op=MPI.MAX),
        base_rss_kb=comm.allreduce(base_rss, op=MPI.MAX),
        maxrss_kb_sum=comm.allreduce(maxrss, op=MPI.SUM), t_end=float(t), nit_end=int(nit),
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
                prefix: list[str] | None = None) -> list[str]:
    inner = [sys.executable, str(Path(__file__).resolve()), "--worker", "--setup", setup,
             "--n", str(n), "--iters", str(iters), "--ngr", str(ngr), "--out", str(out)]
    return ["mpirun", "-n", str(ranks), "--bind-to", "core", *(prefix or []), *inner]


def run_one(setup: str, n: int, ranks: int, iters: int, ngr: int = 1, repeat: int = 1) -> Result:
    """Start one worker under mpirun (`repeat` times) and return the fastest result (by wall time).

    On a shared machine other work inflates wall time more than CPU time; the
    fastest of a few repeats is the best estimate of the undisturbed cost.
    """
    best: Result | None = None
    for _ in range(max(1, repeat)):
        res = _run_worker(setup, n, ranks, iters, ngr)
        if best is None or res.wall_per_iter < best.wall_per_iter:
            best = res
    assert best is not None
    return best


def _run_worker(setup: str, n: int, ranks: int, iters: int, ngr: int) -> Result:
    with tempfile.TemporaryDirectory(prefix="scbench_") as tmp:
        out = Path(tmp) / "result.json"
        proc = subprocess.run(_worker_cmd(setup, n, ranks, iters, ngr, out), env=_mpi_env(),
                              capture_output=True, text=True)
        if proc.returncode != 0 or not out.exists():
            raise RuntimeError(f"bench_core: worker {setup} N={n} ranks={ranks} failed "
                               f"(exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
        return Result(**json.loads(out.read_text()))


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


def format_table(results: list[Result]) -> str:
    """The main table: one line per configuration, with ratio columns."""
    by_key = {(r.setup, r.n_request, r.ranks): r for r in results}
    head = (f"{'setup':5} {'N':>7} {'ranks':>5} {'setup s':>8} {'CPU s/it':>9} {'wall s/it':>9} "
            f"{'us/part-step':>12} {'upd/CPU-s':>10} {'RSS MB':>7} {'HWM MB':>7} "
            f"{'orig CPU':>8} {'speedup':>7} {'2r/1r':>6}")
    lines = [head, "-" * len(head)]
    for r in results:
        orig = _original_cpu(r.npart)
        speed = f"{orig / r.cpu_per_iter:7.2f}" if orig else f"{'-':>7}"
        origs = f"{orig:8.3f}" if orig else f"{'-':>8}"
        one = by_key.get((r.setup, r.n_request, 1))
        rank_speed = (f"{one.wall_per_iter / r.wall_per_iter:6.2f}"
                      if one is not None and r.ranks > 1 else f"{'-':>6}")
        # particle updates per CPU second, over all ranks (Phantom's unit, issue 8)
        upd = r.npart / r.cpu_per_iter_sum
        lines.append(
            f"{r.setup:5} {r.npart:7d} {r.ranks:5d} {r.setup_wall:8.2f} {r.cpu_per_iter:9.4f} "
            f"{r.wall_per_iter:9.4f} {1e6 * r.cpu_per_iter_sum / r.npart:12.2f} {upd:10.0f} "
            f"{_mb(r.maxrss_kb):7.1f} {_mb(r.vmhwm_kb):7.1f} {origs} {speed} {rank_speed}")
    return "\n".join(lines)


def memory_slopes(results: list[Result]) -> list[tuple[str, int, int, int, float]]:
    """(setup, ranks, N small, N large, bytes per particle per rank) from the peak RSS slope.

    With replicated data every rank holds every particle, so the slope is per rank.
    """
    out = []
    groups: dict[tuple[str, int], list[Result]] = {}
    for r in results:
        groups.setdefault((r.setup, r.ranks), []).append(r)
    for (setup, ranks), rs in groups.items():
        rs = sorted(rs, key=lambda r: r.npart)
        if len(rs) < 2:
            continue
        lo, hi = rs[0], rs[-1]
        slope = (hi.vmhwm_kb - lo.vmhwm_kb) * 1024.0 / (hi.npart - lo.npart)
        out.append((setup, ranks, lo.npart, hi.npart, slope))
    return out


def grid_bytes(ngrav: int, ranks: int) -> dict[str, float]:
    """Bytes of the gravity arrays of gravity_fft on one rank (the largest slab), by name."""
    nn = 2 * ngrav
    nz = -(-nn // ranks)                      # z-planes of the largest slab (FFTW's block)
    return {
        "FFT buffer (complex, (nn/2+1) x nn x nz)": 16.0 * (nn // 2 + 1) * nn * nz,
        "Green's spectrum (real, (nn/2+1) x nn x ny)": 8.0 * (nn // 2 + 1) * nn * nz,
        "potential planes ((NGRAV+1)^3, every rank)": 8.0 * (ngrav + 1) ** 3,
    }


def summary(results: list[Result], grid: dict[int, tuple[Result, Result]]) -> str:
    """Memory slopes, gravity-grid memory and the targets."""
    lines = []
    lines.append("Per-particle memory (peak VmHWM slope between the smallest and largest N):")
    slopes = memory_slopes(results)
    for setup, ranks, nlo, nhi, slope in slopes:
        lines.append(f"  {setup} {ranks} rank(s): N {nlo} -> {nhi}: {slope:7.0f} bytes/particle per rank")
    lines.append("Gravity grid (NGRAV=64, FFT grid 128^3), per rank:")
    for ranks, (with_grid, without) in sorted(grid.items()):
        measured = (with_grid.vmhwm_kb - without.vmhwm_kb) * 1024.0 / 1.0e6
        expect = grid_bytes(int(BASE_INPUT["ngrav"]), ranks)
        lines.append(f"  {ranks} rank(s): measured {measured:6.1f} MB (VmHWM NGR=1 minus NGR=0 at "
                     f"N={with_grid.npart}); arrays {sum(expect.values()) / 1e6:6.1f} MB = "
                     + " + ".join(f"{v / 1e6:.1f} {k}" for k, v in expect.items()))
    lines.append("")
    lines.append("Targets (issue 2):")
    one = [r for r in results if r.setup == "1es" and r.ranks == 1 and _original_cpu(r.npart) == 0.590]
    if one:
        sp = 0.590 / one[0].cpu_per_iter
        lines.append(f"  >= {TARGET_SPEEDUP_97K:.0f}x faster than the original at 97.7k, 1 rank: "
                     f"{sp:.2f}x  {'MET' if sp >= TARGET_SPEEDUP_97K else 'MISSED'}")
        lines.append(f"  resident at 97.7k: {_mb(one[0].vmhwm_kb):.0f} MB (original {ORIGINAL_RSS_MB_97K:.0f} MB)")
    for setup in ("1es", "1em"):
        big = [r for r in results if r.setup == setup]
        if not big:
            continue
        nmax = max(r.npart for r in big)
        r1 = [r for r in big if r.npart == nmax and r.ranks == 1]
        r2 = [r for r in big if r.npart == nmax and r.ranks == 2]
        if r1 and r2:
            sp = r1[0].wall_per_iter / r2[0].wall_per_iter
            lines.append(f"  2 ranks >= {TARGET_RANK_SPEEDUP}x faster than 1 ({setup}, N={nmax}, wall): "
                         f"{sp:.2f}x  {'MET' if sp >= TARGET_RANK_SPEEDUP else 'MISSED'}")
    for setup, ranks, _nlo, _nhi, slope in slopes:
        lines.append(f"  <= 1 KB per particle beyond the grid ({setup}, {ranks} rank(s)): {slope:.0f} B  "
                     f"{'MET' if slope <= TARGET_BYTES_PER_PARTICLE else 'MISSED'}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Profile: perf on one rank at ~100k particles.

#: Phase of a profile entry, by the first matching (dso substring, symbol prefix).
PHASES: list[tuple[str, str, str]] = [
    ("_core", "__neighbours_MOD_", "NENE + ADJUST (neighbours)"),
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
    ("mpi", "", "MPI"),
    ("pmix", "", "MPI"),
    ("open-pal", "", "MPI"),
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


def profile(setup: str, n: int, iters: int, top: int, freq: int = 999) -> str:
    """perf record (cpu-clock sampling) of one worker on 1 rank: top routines and phases.

    perf sees the whole process, set-up included, so the worker is also run with
    0 timed iterations and the two sample counts are subtracted symbol by
    symbol: what is left is the cost of `iters` iterations (both runs do the
    untimed first iteration). Sampling is by the cpu-clock software event
    (virtual machines often have no hardware counters).
    """
    if shutil.which("perf") is None:
        return "perf not found (apt-get install linux-perf); no breakdown"
    with tempfile.TemporaryDirectory(prefix="scbench_perf_") as tmp:
        samples: list[dict[tuple[str, str], float]] = []
        results: list[Result] = []
        for k in (iters, 0):
            data = Path(tmp) / f"perf{k}.data"
            out = Path(tmp) / f"res{k}.json"
            cmd = _worker_cmd(setup, n, 1, k, 1, out,
                              prefix=["perf", "record", "-e", "cpu-clock", "-F", str(freq), "-q",
                                      "-o", str(data)])
            proc = subprocess.run(cmd, env=_mpi_env(), capture_output=True, text=True, cwd=tmp)
            if proc.returncode != 0 or not out.exists():
                return f"perf record failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}"
            samples.append(_perf_counts(data))
            results.append(Result(**json.loads(out.read_text())))
    full, base = samples
    diff = {k: v - base.get(k, 0.0) for k, v in full.items()}
    total = sum(v for v in diff.values() if v > 0)
    per_it = 1.0 / (freq * iters)
    lines = [f"perf breakdown: {setup}, N={results[0].npart}, 1 rank, {iters} iterations "
             f"({results[0].cpu_per_iter:.4f} CPU s/it in this run; samples of the {iters}-iteration"
             f" run minus a 0-iteration run, {1000.0 / freq:.1f} ms each)",
             "By phase:", f"{'share':>7} {'CPU s/it':>9}  phase"]
    phases: dict[str, float] = {}
    for (dso, sym), v in diff.items():
        ph = _phase(dso, sym)
        phases[ph] = phases.get(ph, 0.0) + v
    for ph, v in sorted(phases.items(), key=lambda kv: -kv[1]):
        if v > 0:
            lines.append(f"{100 * v / total:6.1f}% {v * per_it:9.4f}  {ph}")
    lines += ["Top routines:", f"{'share':>7} {'CPU s/it':>9}  routine [library]"]
    for (dso, sym), v in sorted(diff.items(), key=lambda kv: -kv[1])[:top]:
        if v <= 0:
            break
        lib = dso.split(".cpython")[0].split(".so")[0]
        lines.append(f"{100 * v / total:6.1f}% {v * per_it:9.4f}  {_demangle(sym)} [{lib}]")
    return "\n".join(lines)


def _demangle(name: str) -> str:
    """__module_MOD_routine -> module::routine (gfortran's mangling)."""
    if name.startswith("__") and "_MOD_" in name:
        mod, _, sub = name[2:].partition("_MOD_")
        return f"{mod}::{sub}"
    return name


# ---------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """Command line: the benchmark table, or (--worker) one configuration under mpirun."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--setup", default="1es", help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, default=16000, help=argparse.SUPPRESS)
    p.add_argument("--ngr", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--iters", type=int, default=20, help="timed iterations per configuration (20)")
    p.add_argument("--setups", default="1es,1em", help="comma-separated setups (1es,1em)")
    p.add_argument("--ranks", default="1,2", help="comma-separated rank counts (1,2)")
    p.add_argument("--repeat", type=int, default=1,
                   help="run each configuration this many times, keep the fastest (1)")
    p.add_argument("--quick", action="store_true", help="the two small sizes, 5 iterations")
    p.add_argument("--profile", action="store_true", help="perf breakdown at ~100k, 1 rank, per setup")
    p.add_argument("--profile-only", action="store_true", help="only the perf breakdown")
    p.add_argument("--profile-iters", type=int, default=10,
                   help="iterations of the profiled run (10)")
    p.add_argument("--json", type=Path, help="write the raw results to this file")
    a = p.parse_args(argv)

    if a.worker:
        worker(a.setup, a.n, a.iters, a.ngr, a.out)
        return 0

    iters = 5 if a.quick and a.iters == 20 else a.iters
    sizes = QUICK_SIZES if a.quick else SIZES
    setups = [s.strip() for s in a.setups.split(",") if s.strip()]
    ranks = [int(r) for r in a.ranks.split(",")]
    results: list[Result] = []
    grid: dict[int, tuple[Result, Result]] = {}
    t0 = time.perf_counter()
    if not a.profile_only:
        print(f"starcrash core benchmark: {iters} timed iterations per line, NGRAV=64, NNOPT=48, "
              f"NGR=1 (box +-1.5), NRELAX=1; {os.cpu_count()} CPUs; load average before: "
              f"{_loadavg()}", flush=True)
        for setup in setups:
            for n in sizes[setup]:
                for r in ranks:
                    res = run_one(setup, n, r, iters, repeat=a.repeat)
                    results.append(res)
                    print(f"  {setup} N={res.npart} ranks={r}: {res.cpu_per_iter:.4f} CPU s/it, "
                          f"{res.wall_per_iter:.4f} wall s/it, {_mb(res.vmhwm_kb):.0f} MB", flush=True)
        # Gravity grid: same small run with and without the grid.
        for r in ranks:
            grid[r] = (run_one("1es", 10000, r, 2, ngr=1), run_one("1es", 10000, r, 2, ngr=0))
        print(f"load average after: {_loadavg()} (other work on the machine inflates wall times)")
        print()
        print(format_table(results))
        print()
        print(summary(results, grid))
        print()
        print("Columns: CPU s/it = largest CPU time of a rank per iteration; wall s/it = wall time per"
              " iteration;\n  us/part-step = CPU us per particle-update summed over ranks; upd/CPU-s ="
              " particle updates per CPU second (all ranks);\n  RSS/HWM = peak ru_maxrss / VmHWM of the"
              " largest rank (includes ~"
              f"{_mb(max(r.base_rss_kb for r in results)):.0f} MB of Python, numpy, MPI before the core"
              " starts);\n  orig CPU = StarCrash 1.0 at that N (1es, 1 rank); speedup = orig CPU / CPU s/it;"
              " 2r/1r = wall(1 rank)/wall(2 ranks).")
    if a.profile or a.profile_only:
        print()
        for setup in (s for s in ("1es", "1em") if s in setups):
            print(profile(setup, SIZES[setup][-1], a.profile_iters, 15), flush=True)
            print()
    print(f"\n(total benchmark time {time.perf_counter() - t0:.0f} s)")
    if a.json:
        a.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
