"""Every bad input is refused by both entry points before any work starts, with the same words.

The corpus is tests/bad_inputs/<case>/ (written by tests/bad_inputs/make_corpus.py): the run
files of a folder that must be refused, and ``expected.txt`` with the substrings the single
error line must contain. For every case, ``starcrash.x`` and ``starcrash run`` must exit with
code 2, print exactly one error line naming the file and the field, the SAME line from both
(after their prefixes ``starcrash.x: error: `` and ``starcrash: error: ``, and with the run
folder's path, by which `starcrash run` names some files, and the free memory that the memory
guard quotes removed), and leave every file
of the folder as it was (the corpus files and the results of an "earlier run" added here). Every
ready run folder of inputs/ is accepted by both (each starts its run), and 40 random edits of a
small input (seeded) get the same answer from starcrash.x and the Python reader. The README's
bad-input row states the number of cases, which test_corpus_is_large_and_current checks.

starcrash.x runs as a singleton MPI process here (0.3 s a case; under mpirun a refusal costs
2.3 s because mpirun waits after a non-zero exit); a sample of cases also runs under
``mpirun -n 2`` through corehelp.run_exe.
"""

from __future__ import annotations

import hashlib
import importlib.util
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from corehelp import mpi_env, run_cli, run_exe, starcrash_exe

REPO = Path(__file__).resolve().parents[1]
CORPUS = REPO / "tests" / "bad_inputs"
CASES = sorted(p.name for p in CORPUS.iterdir() if (p / "expected.txt").is_file())
#: The ready run folders of inputs/ (evrard and sedov are made by their make_*.py scripts).
VALID = sorted(p.name for p in (REPO / "inputs").iterdir()
               if (p / "sph.input").is_file() and ((p / "sph.init").is_file()
                                                   or (p / "restart.sph").is_file()))

#: Cases also run under mpirun with two ranks (one of each kind of check).
MPI_SAMPLE = ["input_unknown_variable", "input_nnopt_equals_nnmax", "init_unknown_iname",
              "setup_pos_count_mismatch", "dump_bad_particle_marker", "input_memory_particles"]

#: Results of an earlier run that a refused start must not touch.
EARLIER = {"energy.sph": b"  0.1000000E+01 -0.7500000E+00\n", "out000.sph": b"previous results",
           "log.txt": b"an earlier log\n"}


def _folder(tmp_path: Path, case: str) -> tuple[Path, list[str]]:
    d = tmp_path / case
    shutil.copytree(CORPUS / case, d)
    expect = (d / "expected.txt").read_text().splitlines()
    (d / "expected.txt").unlink()
    for name, data in EARLIER.items():
        (d / name).write_bytes(data)
    return d, [e for e in expect if e]


def _snapshot(d: Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def _error_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1, text
    return lines[0]


def _check(proc: subprocess.CompletedProcess[str], expect: list[str]) -> None:
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = _error_line(proc.stderr)
    for sub in expect:
        assert sub in line, f"{sub!r} not in {line!r}"


# Validation V52 (README)
def test_corpus_is_large_and_current(tmp_path: Path) -> None:
    """The README states the number of cases; the folders are what make_corpus.py writes."""
    row = [ln for ln in (REPO / "README.md").read_text().splitlines()
           if re.match(r"\| V\d+ \| Bad input:", ln)]
    assert len(row) == 1, row
    stated = re.search(r"a corpus of (\d+) cases", row[0])
    assert stated, row[0]
    assert int(stated.group(1)) == len(CASES) >= 30
    assert "identical messages from both entry points" in row[0]
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS / "make_corpus.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    names = mod.write_corpus(tmp_path)
    assert names == CASES
    for case in CASES:
        assert _snapshot(tmp_path / case) == _snapshot(CORPUS / case), case


def _message(proc: subprocess.CompletedProcess[str], prefix: str) -> str:
    """The one error line of a refused start, without the entry point's prefix."""
    line = _error_line(proc.stderr)
    assert line.startswith(prefix), line
    return line[len(prefix):]


# Validation V52 (README)
@pytest.mark.parametrize("case", CASES)
def test_both_entry_points_refuse_with_the_same_message(tmp_path: Path, case: str) -> None:
    """starcrash.x, `starcrash run`: exit 2, the expected line, the same line, no file changed."""
    dx, expect = _folder(tmp_path / "x", case)
    before = _snapshot(dx)
    px = subprocess.run([starcrash_exe()], cwd=dx, env=mpi_env(), capture_output=True,
                        text=True, timeout=120)
    _check(px, expect)
    assert px.stderr.startswith("starcrash.x: error: ")
    assert _snapshot(dx) == before

    dp, _ = _folder(tmp_path / "py", case)
    pp = run_cli(["run", str(dp)], cwd=tmp_path, timeout=120)
    _check(pp, expect)
    assert _snapshot(dp) == before

    # starcrash.x names a file as it opens it, in the run folder ("sph.init"); `starcrash run`
    # by its full path where it opens it ("/.../case/sph.init"): the rest is the same line
    msg_py = _message(pp, "starcrash: error: ").replace(str(dp.resolve()) + "/", "")
    assert _same_run(_message(px, "starcrash.x: error: ")) == _same_run(msg_py)


def _same_run(msg: str) -> str:
    """The memory guard names MemAvailable, which changes between two starts: mask it."""
    return re.sub(r"only [0-9.]+ GB is available", "only (MemAvailable) GB is available", msg)


def _accepted(cmd: list[str], d: Path, timeout: float = 120) -> tuple[bool, str]:
    """Start `cmd` in run folder `d`; accepted once it writes a file (the checks come first).

    Returns (accepted, stderr). A refused start exits with code 2 before writing anything; an
    accepted one is stopped (SIGKILL) as soon as a new file appears, or may finish (code 0).
    """
    before = set(p.name for p in d.iterdir())
    err = d.parent / (d.name + ".stderr")
    with open(err, "w") as fh:
        proc = subprocess.Popen(cmd, cwd=d, env=mpi_env(), stdout=subprocess.DEVNULL, stderr=fh)
        t0 = time.monotonic()
        try:
            while proc.poll() is None and time.monotonic() - t0 < timeout:
                if set(p.name for p in d.iterdir()) - before:
                    return True, err.read_text()
                time.sleep(0.05)
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait()
    return proc.returncode == 0, err.read_text()


# Validation V52 (README)
@pytest.mark.parametrize("folder", VALID)
def test_both_entry_points_accept_every_ready_input_folder(tmp_path: Path, folder: str) -> None:
    """Each ready folder of inputs/ gets past the checks of starcrash.x and of `starcrash run`."""
    assert len(VALID) >= 13
    for name, cmd in (("x", [starcrash_exe()]), ("py", [sys.executable, "-m", "starcrash.cli",
                                                         "run", "."])):
        d = tmp_path / name
        shutil.copytree(REPO / "inputs" / folder, d)
        ok, err = _accepted(cmd, d)
        assert ok, f"{name}: {err[-2000:]}"
        assert "error" not in err.lower(), f"{name}: {err[-2000:]}"


@pytest.mark.parametrize("case", MPI_SAMPLE)
def test_starcrash_x_refuses_under_mpirun(tmp_path: Path, case: str) -> None:
    d, expect = _folder(tmp_path, case)
    before = _snapshot(d)
    proc = run_exe(d, nranks=2, timeout=120)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    # mpirun adds its own banner ("... returned a non-zero exit code"); ours is one line
    ours = [ln for ln in proc.stderr.splitlines() if ln.startswith("starcrash.x: error: ")]
    assert len(ours) == 1, proc.stderr
    for sub in expect:
        assert sub in ours[0]
    assert _snapshot(d) == before


#: Pieces of random sph.input files (test_random_inputs_get_the_same_answer_from_both_readers).
_FUZZ_VALUES = ["0", "1", "-1", "2", "3", "4", "8", "21", "95", "1.0", "0.0", "-2.5", "1e3",
                "1.0d0", "NaN", "Inf", "1.0e999", "'x'", "abc", ".true.", "T", "2*1.0", "",
                "3000000000", "+5", "1.3333333333333333"]
_FUZZ_NAMES = ["NAV", "ALPHA", "NGR", "XGRLIM", "XGRMAX", "HMIN", "HMAX", "TRELAX", "SEP0",
               "QDAR", "AMNS", "RNS", "RP", "VPEAK", "NGRAVRAD", "SOL", "NGRAV", "NNMAX", "NITCH",
               "DUMPBYTES", "GRAVSELF", "CHECKMIN", "NDENSPLOT", "TF", "GAM", "N", "NNOPT", "XYZ",
               "nnopt", "Gam"]
_FUZZ_BASE = [("TF", "1.0"), ("DTOUT", "1.0"), ("GAM", "2.0"), ("N", "300"), ("NNOPT", "30"),
              ("NGR", "1"), ("XGRMIN", "-1.5"), ("XGRMAX", "1.5"), ("YGRMIN", "-1.5"),
              ("YGRMAX", "1.5"), ("ZGRMIN", "-1.5"), ("ZGRMAX", "1.5"), ("NRELAX", "1"),
              ("TRELAX", "1.0")]


def _python_answer(d: Path) -> str | None:
    """What the Python reader says of folder d (None: accepted): read, validate, like prepare."""
    from starcrash import inputs

    try:
        run = inputs.read_input(d / "sph.input")
        iname = inputs.read_init(d / "sph.init")
        inputs.validate(run, "sph.input", iname=iname, need_polytrope=True)
    except inputs.InputError as exc:
        return str(exc).replace(str(d) + "/", "")
    return None


# Validation V52 (README)
@pytest.mark.parametrize("seed", range(4))
def test_random_inputs_get_the_same_answer_from_both_readers(tmp_path: Path, seed: int) -> None:
    """Random edits of a small 1es/1em/2qs input (values of every kind, repeats, unknown names,
    removed lines, an unknown INAME): starcrash.x refuses with the Python reader's line, or
    starts the run where it accepts (the setup-level checks of driver.prepare are not used)."""
    import random

    rng = random.Random(seed)
    for k in range(10):
        items = list(_FUZZ_BASE)
        for _ in range(rng.randint(1, 3)):
            r = rng.random()
            if r < 0.7:
                items.append((rng.choice(_FUZZ_NAMES), rng.choice(_FUZZ_VALUES)))
            elif r < 0.85:
                items.pop(rng.randrange(len(items)))
            else:
                i = rng.randrange(len(items))
                items[i] = (items[i][0], rng.choice(_FUZZ_VALUES))
        d = tmp_path / f"case{k}"
        d.mkdir()
        (d / "sph.input").write_text(" &INPUT\n" + "".join(f" {a}= {b} ,\n" for a, b in items)
                                     + " &END\n")
        code = rng.choice(["1es", "1em", "2qs", "xyz"])
        (d / "sph.init").write_text(f" &INITT\n INAME='{code}'\n &END\n")
        expect = _python_answer(d)
        if expect is None:
            ok, err = _accepted([starcrash_exe()], d)
            assert ok and "error" not in err.lower(), ((d / "sph.input").read_text(), err)
        else:
            proc = subprocess.run([starcrash_exe()], cwd=d, env=mpi_env(), capture_output=True,
                                  text=True, timeout=120)
            assert proc.returncode == 2, (expect, proc.stderr[-2000:])
            assert _message(proc, "starcrash.x: error: ") == expect, (d / "sph.input").read_text()
