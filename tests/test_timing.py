"""The timing table of the core (fortran/timing.f90): wall seconds by phase.

starcrash.x and `starcrash run` print it after each outNNN.sph before the last and at the
end; the phases are exclusive, so they add up to the time spent in the iterations; comm is
0 on one rank and positive on two; QGRAV is 0 without gravity; quiet Python runs print
nothing and starcrash.driver.timings() gives the numbers. No assertion is on speed.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from corehelp import comm_handle, core, run_cli, run_exe, set_input, write_init, write_input

#: Rows of the table, in the order the core prints them (driver.TIMER_PHASES minus setup).
ROWS = ("NENE", "RHOS", "VDOTS hydro", "QGRAV", "I/O", "comm", "other")

_HEADER = re.compile(r"^ TIMING at NIT=(\d+), T=\s*(\S+), (\d+) iterations? on (\d+) ranks? "
                     r"x (\d+) threads?:")
_ROW = re.compile(r"^   (.{11})\s*(\S+)\s+(\S+)\s+(\S+)\s+(\S+)%")
_WALL = re.compile(r"\(wall (\S+) s; setup (\S+) s")


@dataclass
class Table:
    nit: int
    iterations: int
    nranks: int
    nthreads: int
    mean: dict[str, float]
    max: dict[str, float]
    per_it: dict[str, float]
    percent: dict[str, float]
    wall: float
    setup: float


def parse_tables(text: str) -> list[Table]:
    """Every timing table in a log, in order."""
    lines = text.splitlines()
    tables = []
    for k, line in enumerate(lines):
        m = _HEADER.match(line)
        if not m:
            continue
        mean, mx, per, pct = {}, {}, {}, {}
        for row in lines[k + 1:k + 1 + len(ROWS) + 1]:
            r = _ROW.match(row)
            assert r, f"not a timing row: {row!r}"
            name = r.group(1).strip()
            mean[name], mx[name], per[name], pct[name] = (float(r.group(i)) for i in range(2, 6))
        assert tuple(mean) == (*ROWS, "total"), list(mean)
        w = _WALL.search(lines[k + 1 + len(ROWS)])
        assert w, lines[k + 1 + len(ROWS)]
        tables.append(Table(int(m.group(1)), int(m.group(3)), int(m.group(4)), int(m.group(5)),
                            mean, mx, per, pct, float(w.group(1)), float(w.group(2))))
    return tables


def _folder(d: Path, **overrides: float | int) -> Path:
    """A small 1es run: ~1000 particles, ~15 iterations, dumps at t = 0.5, 1, ... , 2."""
    d.mkdir()
    params: dict[str, float | int] = dict(n=2000, tf=2.0, dtout=0.5)
    params.update(overrides)
    write_input(d / "sph.input", **params)
    write_init(d / "sph.init", "1es")
    return d


def _check_table(tab: Table, nranks: int, gravity: bool = True) -> None:
    assert tab.nranks == nranks and tab.iterations == tab.nit >= 1
    assert tab.nthreads == 1   # OMP_NUM_THREADS unset: one thread per rank
    # exclusive accounting: the phases add up to the total (4-decimal rounding of 7 rows)
    assert sum(tab.mean[r] for r in ROWS) == pytest.approx(tab.mean["total"], abs=4e-4)
    assert sum(tab.percent[r] for r in ROWS) == pytest.approx(100.0, abs=0.5)
    # the table covers the whole loop of starcrash.x: total ~ wall since INIT
    assert tab.max["total"] == pytest.approx(tab.wall, rel=0.02, abs=2e-3)
    assert tab.setup > 0
    assert tab.mean["NENE"] > 0 and tab.mean["RHOS"] > 0 and tab.mean["I/O"] > 0
    assert all(tab.max[r] >= tab.mean[r] for r in (*ROWS, "total"))
    if gravity:
        assert tab.mean["QGRAV"] > 0
    else:
        assert tab.mean["QGRAV"] == 0 and tab.max["QGRAV"] == 0
    # comm: nothing on one rank; on two, printed to 4 decimals, > 0 by the end of the run
    assert tab.max["comm"] == 0 if nranks == 1 else tab.max["comm"] >= 0


@pytest.mark.parametrize("nranks", [1, 2])
def test_executable_prints_table_at_dumps_and_end(tmp_path: Path, nranks: int) -> None:
    d = _folder(tmp_path / "run")
    proc = run_exe(d, nranks=nranks)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    dumps = sorted(p.name for p in d.glob("out*.sph"))
    assert dumps == [f"out{i:03d}.sph" for i in range(len(dumps))] and len(dumps) >= 3
    tables = parse_tables(proc.stdout)
    # one after every dump but the last, which is followed by the table of the end
    assert len(tables) == len(dumps)
    out = proc.stdout.splitlines()
    duout = [k for k, ln in enumerate(out) if "DUOUT: writing file" in ln]
    heads = [k for k, ln in enumerate(out) if _HEADER.match(ln)]
    for k_dump, k_tab in zip(duout[:-1], heads[:-1], strict=True):
        assert k_tab == k_dump + 1, out[k_dump:k_tab + 1]
    assert out.index(next(ln for ln in out if "MAIN: end of integration" in ln)) < heads[-1]
    for tab in tables:
        _check_table(tab, nranks)
    if nranks > 1:
        assert tables[-1].max["comm"] > 0
    # cumulative since the start of the run
    assert [t.iterations for t in tables] == sorted(t.iterations for t in tables)
    assert tables[-1].mean["total"] >= tables[0].mean["total"]


def test_executable_without_gravity(tmp_path: Path) -> None:
    d = _folder(tmp_path / "ngr0", ngr=0)
    proc = run_exe(d, nranks=2)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    tables = parse_tables(proc.stdout)
    assert tables
    for tab in tables:
        _check_table(tab, 2, gravity=False)
    assert tables[-1].max["comm"] > 0


@pytest.mark.parametrize("nranks", [1, 2])
def test_cli_run_prints_table(tmp_path: Path, nranks: int) -> None:
    d = _folder(tmp_path / "cli")
    proc = run_cli(["run", str(d)], nranks=nranks)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    tables = parse_tables(proc.stdout)
    assert len(tables) == len(list(d.glob("out*.sph")))
    for tab in tables:
        assert tab.nranks == nranks
        assert sum(tab.mean[r] for r in ROWS) == pytest.approx(tab.mean["total"], abs=4e-4)
        assert tab.mean["NENE"] > 0 and tab.mean["QGRAV"] > 0
        assert tab.max["comm"] == 0 if nranks == 1 else tab.max["comm"] >= 0
    # the end table comes before the summary
    assert proc.stdout.rindex(" TIMING at NIT=") < proc.stdout.index("starcrash run finished")
    quiet = run_cli(["run", str(_folder(tmp_path / "notiming")), "--no-timing"])
    assert quiet.returncode == 0, quiet.stdout[-3000:] + quiet.stderr[-3000:]
    assert "TIMING" not in quiet.stdout


def test_quiet_python_run_prints_nothing(tmp_path: Path, capfd: pytest.CaptureFixture[str]
                                         ) -> None:
    from starcrash import driver

    d = _folder(tmp_path / "quiet", ngr=0)
    capfd.readouterr()
    summary = driver.run(d, quiet=True)
    out, _ = capfd.readouterr()
    assert "TIMING" not in out
    tm = summary.timings
    assert set(tm) == {*driver.TIMER_PHASES, "total", "wall"}
    assert summary.timed_iterations == summary.nit >= 1
    assert tm["qgrav"] == 0.0 and tm["comm"] == 0.0
    assert tm["nene"] > 0 and tm["rhos"] > 0 and tm["hydro"] > 0 and tm["setup"] > 0
    per_iteration = [p for p in driver.TIMER_PHASES if p != "setup"]
    assert sum(tm[p] for p in per_iteration) == pytest.approx(tm["total"], rel=1e-12)
    assert tm["total"] <= tm["wall"] * (1 + 1e-9)
    # the same run with timing=True prints the table at the dumps and at the end, even quiet
    d2 = _folder(tmp_path / "forced", ngr=0)
    driver.run(d2, quiet=True, timing=True)
    out, _ = capfd.readouterr()
    assert len(parse_tables(out)) == len(list(d2.glob("out*.sph")))


def test_phases_add_up_to_the_wall_time_of_the_steps(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch,
                                                     capfd: pytest.CaptureFixture[str]) -> None:
    """The core's per-iteration total is the wall time spent in sc_step, measured from Python."""
    from starcrash import driver

    monkeypatch.chdir(tmp_path)
    _core = core()
    # no dumps, no checkpoints: only the computation (as benchmarks/bench_core.py)
    set_input(n=2000, tf=1e30, dtout=1e30, treloff=1e30, nitch=1_000_000, quiet=1)
    _core.sc_timers_config(-1)
    ierr, msg = _core.sc_start(comm_handle(), "1es", "")
    assert ierr == 0, msg
    assert driver.timed_iterations() == 0
    assert driver.timings()["total"] == 0.0 and driver.timings()["setup"] > 0
    inside = 0.0
    nsteps = 8
    for _ in range(nsteps):
        t0 = time.perf_counter()
        _core.sc_step()
        inside += time.perf_counter() - t0
    tm = driver.timings()
    assert driver.timed_iterations() == nsteps
    assert tm["total"] == pytest.approx(inside, rel=0.01, abs=1e-3)
    assert sum(tm[p] for p in driver.TIMER_PHASES if p != "setup") == \
        pytest.approx(tm["total"], rel=1e-12)
    assert tm["qgrav"] > 0 and tm["nene"] > 0 and tm["comm"] == 0 and tm["io"] > 0
    # between steps nothing is charged: on one rank max and mean are this rank's seconds
    assert driver.timings(reduce="max")["nene"] == driver.timings(reduce="mean")["nene"] == \
        tm["nene"]
    with pytest.raises(ValueError):
        driver.timings(reduce="median")
    _core.sc_timers_reset()
    assert driver.timed_iterations() == 0 and driver.timings()["nene"] == 0.0
    _core.sc_finish()
    out, _ = capfd.readouterr()
    assert "TIMING" not in out  # quiet: the benchmark's setting prints nothing


_TWO_RANK_SCRIPT = """
import json, sys
from mpi4py import MPI
from starcrash import driver
summary = driver.run(sys.argv[1], quiet=True)
tmax = driver.timings(reduce="max")    # collective, after the run: the same numbers
if MPI.COMM_WORLD.Get_rank() == 0:
    print("JSON" + json.dumps({"mean": summary.timings, "max": tmax,
                               "n": summary.timed_iterations}))
"""


def test_two_rank_python_run_counts_communication(tmp_path: Path) -> None:
    """Exact numbers (not the printed 4 decimals): comm > 0 on two ranks, QGRAV with NGR = 1."""
    import json
    import subprocess
    import sys

    from corehelp import mpi_env

    d = _folder(tmp_path / "two")
    proc = subprocess.run(["mpirun", "-n", "2", sys.executable, "-c", _TWO_RANK_SCRIPT, str(d)],
                          env=mpi_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "TIMING" not in proc.stdout
    line = next(ln for ln in proc.stdout.splitlines() if ln.startswith("JSON"))
    res = json.loads(line[4:])
    tm = res["mean"]
    assert res["n"] >= 1
    assert tm["comm"] > 0 and tm["qgrav"] > 0 and tm["nene"] > 0
    assert all(res["max"][k] >= v for k, v in tm.items() if k != "wall")
    assert sum(v for k, v in tm.items() if k not in ("setup", "total", "wall")) == \
        pytest.approx(tm["total"], rel=1e-12)
