"""Side by side with the original StarCrash 1.0 (issue 15): whole runs of both codes, interleaved.

Workloads (each a folder with sph.input + sph.init (+ pos.sph), run by the executables as users
run them, ``mpirun -n R --bind-to none EXE`` in a fresh copy of the folder):

- ``1es97k``: the &INPUT of ../shared/reference/1es with N = 200000 (the lattice keeps 97,713
  particles), TF = --tf-1es (0.5: ~21 iterations of the relaxation), DTOUT huge.
- ``hy1_ngr2``: the reference inputs ../shared/reference/hy1_ngr2 as they are (the collision of
  two relaxed 7803-particle stars, NGR = 2, to TF = 6; --tf-hy1 shortens it).
- ``hy1_2x50k``: built once per invocation with our code: a 1es star (N = 100000 -> ~49k
  particles) relaxed SHORTLY (to t = --relax-tf, 2.0; the reference relaxes to 10: a star good
  enough to collide for a benchmark, not for physics), ``starcrash b2pos`` of its last dump,
  then the hy1_ngr2 &INPUT (same SEP0, RP, VPEAK, NAV, NGR, ...) to TF = --tf-2x50k (0.5).
  Both codes get the same pos.sph; the original only the legacy 32 &INPUT variables.

Configurations: ours at 1 rank x 1 thread (ours1x1), 1 rank x 2 threads (ours1x2,
OMP_NUM_THREADS=2), 2 ranks x 1 thread (ours2x1); the original at 1 rank (orig1:
starcrash_orig_np1.x) and 2 ranks (orig2: starcrash_orig_np2.x), from --original DIR or
STARCRASH_ORIGINAL_BIN (without it only ours runs). Every repeat runs every configuration once
in turn, so a slow spell of a shared machine hits both codes alike; each full run is followed
by a probe run of the same configuration with TF = 1e-6 (the setup and one iteration).

Measured per run (seconds): the wall time of the whole mpirun (perf_counter), the iterations
(data lines of energy.sph) and the end time reached (the log's 'end of integration, t='). Per
iteration three figures are kept:

- ``core``: ours only, the 'total' row of the log's last TIMING table (max over ranks) over its
  iterations: the time inside the iterations, without the setup;
- ``diff``: both codes, (wall - probe wall) / (iterations - probe iterations): the setup,
  mpirun start and the first iteration cancel;
- ``wall``: wall / iterations (setup included).

The per-iteration speed-up ours/original uses core for ours and diff for the original, and
is shown like for like (diff/diff) beside it; "to the same end time" compares the whole-run
wall times (both codes run to the same TF, not necessarily with the same number of steps).
Of R repeats the fastest (--stat min, default) or the median is kept. Column c/w: the CPU
seconds of mpirun and its ranks (getrusage of the children) over wall x ranks, of the fastest
run minus the fastest probe (so that mpirun's start, mostly idle, cancels); below 0.9 ('!') the
run shared its cores with other work. It is 1 for an undisturbed run (the ranks poll in MPI
waits), up to 2 for ours1x2 when the core uses its two threads.

    python benchmarks/bench_original.py --original DIR [--repeat 3] [--json out.json]
    python benchmarks/bench_original.py --quick --repeat 1          # smoke test, ~1 min
    python benchmarks/bench_original.py --workloads hy1_ngr2 --tf-hy1 2 --stat median --repeat 3
    python benchmarks/bench_original.py --workloads 1es97k --configs ours1x1,orig1
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: name -> (code, ranks, threads); the order of the interleaving within a repeat
CONFIGS: dict[str, tuple[str, int, int]] = {
    "ours1x1": ("ours", 1, 1), "orig1": ("orig", 1, 1), "ours1x2": ("ours", 1, 2),
    "ours2x1": ("ours", 2, 1), "orig2": ("orig", 2, 1)}
WORKLOADS = ("1es97k", "hy1_ngr2", "hy1_2x50k")
PROBE_TF = "1e-6"
HUGE = "1.0E+06"


class BenchError(RuntimeError):
    """A failed run or a bad input: reported in one line (exit 1)."""


def reference() -> Path:
    """The reference runs (../shared/reference, or STARCRASH_SHARED/reference)."""
    return Path(os.environ.get("STARCRASH_SHARED", REPO.parent / "shared")) / "reference"


def copy_in(src: Path, folder: Path) -> None:
    """Copy a file into ``folder`` without its mode (the reference files are read-only)."""
    shutil.copyfile(src, folder / src.name)


def set_input(text: str, **values: object) -> str:
    """Set existing &INPUT variables of a legacy sph.input (each must occur once; none added)."""
    for name, value in values.items():
        text, count = re.subn(rf"(?m)^(\s*){name}=\s*[^,\n]*", rf"\g<1>{name}= {value} ", text)
        if count != 1:
            raise BenchError(f"sph.input: {name} found {count} times, expected once")
    return text


@dataclass
class Run:
    """One whole run. Times in seconds."""

    config: str
    wall: float              # s, perf_counter around mpirun
    nit: int                 # data lines of energy.sph
    t_end: float             # simulation time reached
    npart: int | None        # particles (the log's 'N=' parameter line)
    core_total: float | None  # s, ours: TIMING 'total' row, max over ranks
    core_nit: int | None     # iterations of that TIMING table
    setup: float | None      # s, ours: the TIMING 'setup'
    threads: int | None      # threads the log reports, if it does
    load: float              # 1-minute load average before the run
    cpu: float = 0.0         # s, user + system CPU of mpirun and its ranks


@dataclass
class Summary:
    """A configuration over its repeats: fastest (or median) values. Times in seconds."""

    wall: float              # s, whole run
    nit: int
    t_end: float
    npart: int | None
    it_core: float | None    # s/it, ours' timer inside the iterations
    it_diff: float | None    # s/it, (wall - probe wall) / (nit - probe nit)
    it_wall: float           # s/it, wall / nit
    setup: float | None      # s, ours' setup
    threads: int | None
    cpu_per_wall: float      # CPU s / (wall s x ranks), fastest run minus fastest probe

    @property
    def per_it(self) -> float:
        """s/it: core when the log has it, else diff, else wall."""
        return next(v for v in (self.it_core, self.it_diff, self.it_wall) if v is not None)


def parse_run(folder: Path, config: str, wall: float, load: float) -> Run:
    """Read the log and energy.sph of a finished run in ``folder``."""
    log = (folder / "log.txt").read_text(errors="replace")
    energy = folder / "energy.sph"
    lines = [ln for ln in energy.read_text().splitlines() if ln.strip()] if energy.exists() else []
    if not lines:
        raise BenchError(f"{config}: {energy} missing or empty (exit 0){tail(folder)}")
    m = re.findall(r"end of integration, t=\s*(\S+)", log)
    t_end = float(m[-1]) if m else float(lines[-1].split()[0].replace("D", "E"))
    n = re.search(r"(?m)^\s*N=\s*(\d+)\s+NNOPT=", log)
    core_total = core_nit = setup = None
    heads = list(re.finditer(r"TIMING at NIT=\d+.*?(\d+) iterations? on", log))
    if heads:
        rest = log[heads[-1].end():]
        tot = re.search(r"(?m)^\s*total\s+(\S+)\s+(\S+).*?setup\s+(\S+)\s*s", rest)
        if tot:
            core_nit, core_total, setup = int(heads[-1].group(1)), float(tot.group(2)), \
                float(tot.group(3))
    thr = next((m for pat in (r"parallel:\s*\d+\s+ranks?\s+x\s+(\d+)", r"ranks?\s+x\s+(\d+)\s+thr",
                              r"(\d+)\s+(?:OpenMP\s+)?threads?\b")
                if (m := re.search(pat, log, flags=re.I))), None)
    return Run(config, wall, len(lines), t_end, int(n.group(1)) if n else None, core_total,
               core_nit, setup, int(thr.group(1)) if thr else None, load)


def tail(folder: Path, k: int = 12) -> str:
    """The last ``k`` lines of the run's log before mpirun's own messages, indented."""
    try:
        lines = (folder / "log.txt").read_text(errors="replace").splitlines()
    except OSError:
        return ""
    cut = next((i for i, ln in enumerate(lines) if re.match(r"-{20}", ln)), len(lines))
    lines = (lines[:cut] or lines)[-k:]
    return "\n  last lines of " + str(folder / "log.txt") + ":\n" + "\n".join(
        "    " + ln for ln in lines)


def run_one(exe: Path, config: str, src: Path, dest: Path, mpirun: str, timeout: float,
            tf: str | None = None, keep: bool = False) -> Run:
    """Run ``exe`` in a fresh copy ``dest`` of workload folder ``src`` (TF replaced by ``tf``
    if given), check it, parse it; ``dest`` is removed after success unless ``keep``."""
    _, ranks, threads = CONFIGS[config]
    shutil.rmtree(dest, ignore_errors=True)
    shutil.copytree(src, dest, copy_function=shutil.copyfile)
    if tf is not None:
        inp = dest / "sph.input"
        inp.write_text(set_input(inp.read_text(), TF=tf))
    env = os.environ | {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                        "OMP_NUM_THREADS": str(threads)}
    cmd = [mpirun, "-n", str(ranks), "--bind-to", "none", "-x", "OMP_NUM_THREADS", str(exe)]
    load = os.getloadavg()[0]
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(dest / "log.txt", "w") as log:
        t0 = time.perf_counter()
        try:
            rc = subprocess.run(cmd, cwd=dest, env=env, stdout=log, stderr=subprocess.STDOUT,
                                timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            raise BenchError(f"{config} in {dest}: no end after {timeout:g} s"
                             f"{tail(dest)}") from None
        wall = time.perf_counter() - t0
    ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if rc != 0:
        raise BenchError(f"{config} in {dest}: exit {rc} ({' '.join(cmd)}){tail(dest)}")
    r = parse_run(dest, config, wall, load)
    r.cpu = ru1.ru_utime - ru0.ru_utime + ru1.ru_stime - ru0.ru_stime
    want = float(tf if tf is not None else re.search(
        r"(?m)^\s*TF=\s*([^,\s]+)", (src / "sph.input").read_text()).group(1))
    if abs(r.t_end - want) > 1e-4 * max(1.0, abs(want)):
        raise BenchError(f"{config} in {dest}: ended at t = {r.t_end:g}, not TF = {want:g}"
                         f"{tail(dest)}")
    if not keep:
        shutil.rmtree(dest, ignore_errors=True)
    return r


def prepare(name: str, a: argparse.Namespace, work: Path, ours: Path) -> tuple[Path, str]:
    """The folder of workload ``name`` under ``work`` and a one-line description."""
    ref = reference()
    d = work / name
    d.mkdir(parents=True, exist_ok=True)
    if name == "1es97k":
        text = (ref / "1es" / "sph.input").read_text()
        (d / "sph.input").write_text(set_input(text, N=a.n_1es, TF=a.tf_1es, DTOUT=HUGE))
        copy_in(ref / "1es" / "sph.init", d)
        return d, f"1es, N = {a.n_1es} requested, TF = {a.tf_1es:g} (relaxation, NGR = 1)"
    if name == "hy1_ngr2":
        for f in ("sph.input", "sph.init", "pos.sph"):
            copy_in(ref / "hy1_ngr2" / f, d)
        if a.tf_hy1 is not None:
            inp = d / "sph.input"
            inp.write_text(set_input(inp.read_text(), TF=a.tf_hy1))
        return d, f"reference hy1_ngr2 inputs, TF = {a.tf_hy1 if a.tf_hy1 is not None else 6:g}"
    if name == "hy1_2x50k":
        star = work / "build_star"
        src = work / "build_star_in"
        src.mkdir(exist_ok=True)
        text = (ref / "1es" / "sph.input").read_text()
        (src / "sph.input").write_text(set_input(text, N=a.n_star, TF=a.relax_tf, DTOUT=HUGE))
        copy_in(ref / "1es" / "sph.init", src)
        t0 = time.perf_counter()
        r = run_one(ours, "ours2x1", src, star, a.mpirun, a.timeout, keep=True)
        dumps = sorted(star.glob("out[0-9][0-9][0-9].sph"))
        if not dumps:
            raise BenchError(f"the star of hy1_2x50k: no dump in {star}")
        p = subprocess.run([sys.executable, "-m", "starcrash.cli", "b2pos", str(dumps[-1]),
                            "-o", str(d / "pos.sph"), "--force"], capture_output=True, text=True)
        if p.returncode != 0:
            raise BenchError(f"starcrash b2pos {dumps[-1]}: {(p.stderr or p.stdout).strip()}")
        (d / "pos.phys").unlink(missing_ok=True)   # only pos.sph, the same for both codes
        copy_in(ref / "hy1_ngr2" / "sph.init", d)
        text = (ref / "hy1_ngr2" / "sph.input").read_text()
        (d / "sph.input").write_text(set_input(text, TF=a.tf_2x50k))
        print(f"  hy1_2x50k: star of {r.npart} particles relaxed by ours (2 ranks) to t = "
              f"{a.relax_tf:g} in {r.nit} iterations, {time.perf_counter() - t0:.1f} s "
              f"(short relaxation); pos.sph from {dumps[-1].name}")
        shutil.rmtree(star, ignore_errors=True)
        return d, (f"hy1 of 2 x {r.npart} (1es N = {a.n_star} relaxed to t = {a.relax_tf:g}), "
                   f"hy1_ngr2 &INPUT, TF = {a.tf_2x50k:g}")
    raise BenchError(f"unknown workload {name!r} (choose from {', '.join(WORKLOADS)})")


def summarise(runs: list[Run], probes: list[Run], stat: str) -> Summary:
    """The fastest (``stat`` = min) or median run of a configuration, with its probes."""
    pick = min if stat == "min" else statistics.median
    best = min(runs, key=lambda r: r.wall)
    wall = pick([r.wall for r in runs])
    cores = [r.core_total / r.core_nit for r in runs if r.core_total and r.core_nit]
    it_diff = None
    cpu, cwall = best.cpu, best.wall
    if probes and best.nit > probes[0].nit:
        it_diff = (wall - pick([p.wall for p in probes])) / (best.nit - probes[0].nit)
        fast = min(probes, key=lambda r: r.wall)
        if best.wall - fast.wall > 0.05:   # the iterations alone: mpirun's start cancels
            cpu, cwall = best.cpu - fast.cpu, best.wall - fast.wall
    return Summary(wall, best.nit, best.t_end, best.npart, pick(cores) if cores else None,
                   it_diff, wall / best.nit, best.setup, best.threads,
                   cpu / (cwall * CONFIGS[best.config][1]))


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b, or None when either is missing."""
    return a / b if a is not None and b else None


def fmt(v: float | None, spec: str = ".4f", suffix: str = "") -> str:
    """A number or '-'."""
    return "-" if v is None else f"{v:{spec}}{suffix}"


def report(name: str, desc: str, s: dict[str, Summary]) -> dict[str, float | None]:
    """Print the table and speed-ups of one workload; returns the speed-ups."""
    print(f"\n{name}: {desc}")
    print(f"  {'config':8} {'R':>2} {'thr':>3} {'N':>7} {'it':>5} {'t_end':>7} {'wall s':>8} "
          f"{'s/it core':>10} {'s/it diff':>10} {'s/it wall':>10} {'setup s':>8} "
          f"{'c/w':>4} thr(log)")
    for c, v in s.items():
        _, ranks, threads = CONFIGS[c]
        print(f"  {c:8} {ranks:>2} {threads:>3} {fmt(v.npart, 'd'):>7} {v.nit:>5} "
              f"{v.t_end:>7.4g} {v.wall:>8.2f} {fmt(v.it_core):>10} {fmt(v.it_diff):>10} "
              f"{v.it_wall:>10.4f} {fmt(v.setup, '.2f'):>8} {v.cpu_per_wall:>4.2f}"
              f"{'!' if v.cpu_per_wall < 0.9 else ' '} {fmt(v.threads, 'd')}")
    if any(v.cpu_per_wall < 0.9 for v in s.values()):
        print("  ! c/w < 0.9: that run shared its cores with other work (rerun, or --repeat)")
    g = s.get
    sp: dict[str, float | None] = {}
    for k, (o, q) in {"1rank": ("ours1x1", "orig1"), "2ranks": ("ours2x1", "orig2")}.items():
        if g(o) and g(q):
            sp[f"per_it_{k}"] = ratio(g(q).per_it, g(o).per_it)
            sp[f"per_it_diff_{k}"] = ratio(g(q).it_diff, g(o).it_diff)
            sp[f"end_time_{k}"] = ratio(g(q).wall, g(o).wall)
            print(f"  ours/original, {k}: per iteration {fmt(sp[f'per_it_{k}'], '.2f', 'x')} "
                  f"(diff/diff {fmt(sp[f'per_it_diff_{k}'], '.2f', 'x')}), to the same end time "
                  f"(whole run) {fmt(sp[f'end_time_{k}'], '.2f', 'x')}")
    for k, c in {"threads": "ours1x2", "ranks": "ours2x1"}.items():
        if g("ours1x1") and g(c):
            sp[f"ours_{k}_per_it"] = ratio(g("ours1x1").per_it, g(c).per_it)
            sp[f"ours_{k}_whole"] = ratio(g("ours1x1").wall, g(c).wall)
            print(f"  ours {c[4:]} vs 1x1 ({k}): per iteration "
                  f"{fmt(sp[f'ours_{k}_per_it'], '.2f', 'x')}, whole run "
                  f"{fmt(sp[f'ours_{k}_whole'], '.2f', 'x')}")
    return sp


def targets(sp: dict[str, dict[str, float | None]], quick: bool) -> None:
    """Print the issue's targets and whether the measured speed-ups meet them."""
    print("\nTargets (issue 15)" + (" -- QUICK sizes, the targets are defined at the full "
                                     "sizes: indicative only" if quick else "") + ":")
    rows = [(w, "per_it_1rank", 5.0, f"{w}: ours >= 5x the original per iteration, 1 rank")
            for w in ("1es97k", "hy1_ngr2")]
    rows += [("1es97k", "ours_threads_per_it", 1.8, "1es97k: 1 rank x 2 threads >= 1.8x 1x1"),
             ("1es97k", "ours_ranks_per_it", 1.7, "1es97k: 2 ranks x 1 thread >= 1.7x 1x1")]
    for w, key, goal, text in rows:
        v = sp.get(w, {}).get(key)
        extra = ""
        if key == "per_it_1rank" and sp.get(w, {}).get("per_it_diff_1rank") is not None:
            extra = f" (diff/diff {sp[w]['per_it_diff_1rank']:.2f}x)"
        state = "not measured" if v is None else ("MET" if v >= goal else "MISSED")
        print(f"  {text}: {fmt(v, '.2f', 'x')}{extra} {state}")


def main(argv: list[str] | None = None) -> int:
    """Command line; returns the exit code."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--original", type=Path, help="folder of starcrash_orig_np1.x and "
                    "starcrash_orig_np2.x (default: $STARCRASH_ORIGINAL_BIN; none: ours only)")
    ap.add_argument("--ours", type=Path, default=REPO / ".venv" / "bin" / "starcrash.x",
                    help="our executable (.venv/bin/starcrash.x of the repository)")
    ap.add_argument("--workloads", default=",".join(WORKLOADS), help="comma-separated (all)")
    ap.add_argument("--configs", default=",".join(CONFIGS),
                    help=f"comma-separated subset of {','.join(CONFIGS)} (all)")
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (1)")
    ap.add_argument("--stat", choices=["min", "median"], default="min",
                    help="keep the fastest (min) or the median of the repeats (min)")
    ap.add_argument("--quick", action="store_true",
                    help="small sizes, short TF: 1es N=20000, hy1_ngr2 to 0.5, 2 x ~5k")
    ap.add_argument("--tf-1es", type=float, help="TF of 1es97k (0.5: ~21 iterations)")
    ap.add_argument("--tf-hy1", type=float, help="TF of hy1_ngr2 (the reference 6; quick 0.5)")
    ap.add_argument("--tf-2x50k", type=float, help="TF of hy1_2x50k (0.5; quick 0.3)")
    ap.add_argument("--relax-tf", type=float, help="relaxation of its star (2.0; quick 0.5)")
    ap.add_argument("--n-1es", type=int, help="N requested for 1es97k (200000; quick 20000)")
    ap.add_argument("--n-star", type=int, help="N of the 2x50k star (100000; quick 10000)")
    ap.add_argument("--no-probe", action="store_true",
                    help="skip the TF=1e-6 probe runs (no 'diff' per-iteration figure)")
    ap.add_argument("--mpirun", default="mpirun", help="the mpirun to use (mpirun)")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds per run (3600)")
    ap.add_argument("--workdir", type=Path, help="run here and keep it (default: a temp dir)")
    ap.add_argument("--json", type=Path, help="write the raw numbers here")
    a = ap.parse_args(argv)
    q = a.quick
    for k, full, quick in (("tf_1es", 0.5, 0.5), ("tf_hy1", None, 0.5), ("tf_2x50k", 0.5, 0.3),
                           ("relax_tf", 2.0, 0.5), ("n_1es", 200000, 20000),
                           ("n_star", 100000, 10000)):
        if getattr(a, k) is None:
            setattr(a, k, quick if q else full)
    configs = [c.strip() for c in a.configs.split(",") if c.strip()]
    names = [w.strip() for w in a.workloads.split(",") if w.strip()]
    bad = [c for c in configs if c not in CONFIGS] + [w for w in names if w not in WORKLOADS]
    if bad or a.repeat < 1:
        ap.error(f"unknown config/workload {', '.join(bad)}" if bad else "--repeat must be >= 1")
    if not a.ours.is_file():
        ap.error(f"--ours {a.ours}: no such file")
    orig_dir = a.original or (Path(os.environ["STARCRASH_ORIGINAL_BIN"])
                              if os.environ.get("STARCRASH_ORIGINAL_BIN") else None)
    exes = {c: a.ours for c in configs if CONFIGS[c][0] == "ours"}
    if orig_dir is None:
        print("bench_original: no original (--original DIR / STARCRASH_ORIGINAL_BIN unset): "
              "running only ours")
    elif not all((orig_dir / f"starcrash_orig_np{r}.x").is_file() for r in (1, 2)):
        if a.original:
            ap.error(f"--original {orig_dir}: starcrash_orig_np1.x / _np2.x not found")
        print(f"bench_original: no starcrash_orig_np1.x/np2.x in {orig_dir}: running only ours")
    else:
        exes |= {c: orig_dir / f"starcrash_orig_np{CONFIGS[c][1]}.x"
                 for c in configs if CONFIGS[c][0] == "orig"}
    configs = [c for c in configs if c in exes]
    if not configs:
        ap.error("no configuration left to run")
    work = a.workdir or Path(tempfile.mkdtemp(prefix="bench_original_"))
    work.mkdir(parents=True, exist_ok=True)
    has_orig = any(CONFIGS[c][0] == "orig" for c in configs)
    print(f"bench_original: ours {a.ours}; original {orig_dir if has_orig else '-'}; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}; repeat {a.repeat} "
          f"({a.stat}); {'QUICK ' if q else ''}workloads {','.join(names)}; configs "
          f"{','.join(configs)}")
    out: dict[str, object] = {"args": {k: str(v) for k, v in vars(a).items()},
                              "configs": {c: str(exes[c]) for c in configs}, "workloads": {}}
    speedups: dict[str, dict[str, float | None]] = {}
    t_start = time.perf_counter()
    try:
        for name in names:
            src, desc = prepare(name, a, work / "inputs", a.ours)
            runs: dict[str, list[Run]] = {c: [] for c in configs}
            probes: dict[str, list[Run]] = {c: [] for c in configs}
            for rep in range(a.repeat):
                for c in configs:
                    dest = work / "runs" / f"{name}_{c}_{rep}"
                    runs[c].append(run_one(exes[c], c, src, dest, a.mpirun, a.timeout))
                    if not a.no_probe:
                        probes[c].append(run_one(exes[c], c, src, dest.with_name(
                            dest.name + "_probe"), a.mpirun, a.timeout, tf=PROBE_TF))
                    print(f"  {name} repeat {rep + 1}/{a.repeat} {c}: {runs[c][-1].wall:.2f} s"
                          f", {runs[c][-1].nit} it", flush=True)
            summ = {c: summarise(runs[c], probes[c], a.stat) for c in configs}
            speedups[name] = report(name, desc, summ)
            out["workloads"][name] = {  # type: ignore[index]
                "description": desc, "speedups": speedups[name],
                "summary": {c: asdict(v) | {"per_it": v.per_it} for c, v in summ.items()},
                "runs": {c: [asdict(r) for r in runs[c]] for c in configs},
                "probes": {c: [asdict(r) for r in probes[c]] for c in configs}}
    except BenchError as e:
        print(f"bench_original: FAILED: {e}", file=sys.stderr)
        return 1   # the work folder stays, with the failed run's log
    finally:
        if a.json:
            a.json.write_text(json.dumps(out, indent=1))
    if a.workdir is None:
        shutil.rmtree(work, ignore_errors=True)
    targets(speedups, q)
    print("\n(c/w: CPU s / (wall s x ranks) of the run minus its probe (the iterations); "
          "1 when undisturbed, up to 2 for ours1x2 with threads)")
    print(f"(s/it core: ours' TIMING 'total' (max over ranks) / its iterations; s/it diff: "
          f"(wall - probe wall) / (it - probe it); ours/original per iteration: core for ours, "
          f"{'wall/it (--no-probe: setup included)' if a.no_probe else 'diff'} for the "
          f"original; {time.perf_counter() - t_start:.0f} s in all)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
