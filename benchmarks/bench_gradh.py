"""Cost of the conservative formulation: NGRADH = 1 against NGRADH = 0 per iteration.

The 1es setup of bench_core.py (the reference inputs: NNOPT = 48, NGRAV = 64, NGR = 1, relaxing
with NRELAX = 1) at about 97.7k particles (N = 200000 requested), 1 rank. Each configuration runs
in its own process: the setup, two untimed iterations (the first h-density solve of NGRADH = 1
starts from the setup's h), then K timed iterations (CPU seconds of the process per sc_step), and
the core's phase timers (NENE, RHOS = the h-density solve, VDOTS hydro, QGRAV). The two
formulations alternate (A B A B ...), so that a slow spell of a shared machine hits both; the
median of each is reported with their ratio (issue 18's target: at most 1.3).

    python benchmarks/bench_gradh.py [--n 200000] [--iters 10] [--repeat 2] [--nav 0] [--ngrav 64]

Option --nav 4 (with --alpha 1 --beta 2) times the dynamical phase with AV instead (NRELAX = 0
from the relaxed-looking setup state): StarCrash 1.0 needs two density passes per step there,
NGRADH = 1 one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
PHASES = ["NENE", "RHOS", "VDOTS hydro", "QGRAV", "I/O", "comm", "other"]


def worker(n_request: int, iters: int, ngradh: int, nav: int, alpha: float, beta: float,
           out: Path, ngrav: int = 0) -> None:
    """One configuration; writes {cpu: [...], phases: {...}, npart} as JSON to `out`."""
    from mpi4py import MPI

    sys.path.insert(0, str(HERE))
    from bench_core import core_arguments  # the benchmark inputs of bench_core
    from starcrash import _core

    comm = MPI.COMM_WORLD
    old = Path.cwd()
    work = Path(tempfile.mkdtemp(prefix="scbench_gradh_"))
    os.chdir(work)
    try:
        args = core_arguments(n_request, 1) | {"ngradh": ngradh}
        if ngrav:
            args["ngrav"] = ngrav
        if nav:
            args |= {"nav": nav, "alpha": alpha, "beta": beta, "eta2": 0.01, "nrelax": 0}
        _core.sc_set_input(**args)
        ierr, msg = _core.sc_start(comm.py2f(), "1es", "")
        if ierr != 0:
            raise SystemExit(f"bench_gradh: sc_start: {msg.decode(errors='replace').strip()}")
        npart, _ = _core.sc_npart()
        for _ in range(2):
            _core.sc_step()
        _core.sc_timers_reset()
        cpu = []
        for _ in range(iters):
            c0 = time.process_time()
            done, *_ = _core.sc_step()
            cpu.append(time.process_time() - c0)
            if done:
                raise SystemExit("bench_gradh: the run ended inside the timed loop")
        _tl, tmax, _tm, niter, _nr = _core.sc_timers(1)
        _core.sc_finish()
    finally:
        os.chdir(old)
    phases = {name: float(tmax[k]) / max(niter, 1) for k, name in enumerate(PHASES)}
    out.write_text(json.dumps({"cpu": cpu, "phases": phases, "npart": int(npart)}))


def run_one(n: int, iters: int, ngradh: int, nav: int, alpha: float, beta: float,
            ngrav: int = 0) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "r.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--n", str(n),
               "--iters", str(iters), "--ngradh", str(ngradh), "--nav", str(nav),
               "--alpha", str(alpha), "--beta", str(beta), "--ngrav", str(ngrav), "--out", str(out)]
        env = dict(os.environ, OMP_NUM_THREADS="1")
        subprocess.run(cmd, check=True, env=env)
        return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--ngradh", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, default=200000, help="requested N (1es keeps ~0.49 N)")
    p.add_argument("--iters", type=int, default=10, help="timed iterations per run (10)")
    p.add_argument("--repeat", type=int, default=2, help="runs of each formulation (2)")
    p.add_argument("--nav", type=int, default=0, help="0: relaxation (default); 2 or 4: "
                   "dynamical with that AV")
    p.add_argument("--alpha", type=float, default=1.0)
    p.add_argument("--beta", type=float, default=2.0)
    p.add_argument("--ngrav", type=int, default=0, help="NGRAV of both runs (0: 64)")
    a = p.parse_args(argv)
    if a.worker:
        worker(a.n, a.iters, a.ngradh, a.nav, a.alpha, a.beta, a.out, a.ngrav)
        return 0
    results: dict[int, list[dict]] = {0: [], 1: []}
    for _ in range(a.repeat):
        for g in (0, 1):
            results[g].append(run_one(a.n, a.iters, g, a.nav, a.alpha, a.beta, a.ngrav))
    npart = results[0][0]["npart"]
    print(f"1es, N = {npart}, 1 rank, NAV = {a.nav}, NGRAV = {a.ngrav or 64}: CPU s per iteration "
          f"(median of {a.repeat} x {a.iters}), and the phases (mean s/it of the last run)")
    med = {}
    for g in (0, 1):
        cpu = np.concatenate([r["cpu"] for r in results[g]])
        med[g] = float(np.median(cpu))
        ph = results[g][-1]["phases"]
        parts = "  ".join(f"{k} {ph[k]:.4f}" for k in ("NENE", "RHOS", "VDOTS hydro", "QGRAV"))
        print(f"  NGRADH = {g}: {med[g]:.4f} s/it   ({parts})")
    print(f"  ratio NGRADH 1 / 0: {med[1] / med[0]:.3f}  (target <= 1.3)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
