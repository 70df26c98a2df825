"""Shared pytest fixtures for starcrash.

* ``reference_dir``: the folder of reference runs of StarCrash 1.0 (read-only). It is
  ``$STARCRASH_SHARED/reference`` when the environment variable STARCRASH_SHARED is set, otherwise
  ``<repo>/../shared/reference``.
* ``tmp_copy``: copy reference files into a fresh temporary folder and return the new paths.
* ``reference_file(*parts)``, ``require_module(name)``, ``require_program(name)``: the
  preconditions of a test. Every missing precondition goes through ``missing_precondition``: in
  CI (environment variable ``CI=true``, as `.ci/run` is run) it FAILS the test with the reason,
  so that a validation can never turn into a silent skip; elsewhere it skips, saying why.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# Make the in-tree package importable when it is not installed.
if importlib.util.find_spec("starcrash") is None:
    sys.path.insert(0, str(REPO_ROOT / "python"))


def shared_dir() -> Path:
    """The shared folder: $STARCRASH_SHARED, or the sibling ``shared`` of the repository."""
    env = os.environ.get("STARCRASH_SHARED")
    if env:
        return Path(env).expanduser().resolve()
    return REPO_ROOT.parent / "shared"


def reference_path() -> Path:
    """Folder of the StarCrash 1.0 reference runs (it may not exist)."""
    return shared_dir() / "reference"


def in_ci() -> bool:
    """True where CI runs the suite (`.ci/run` is started with CI=true)."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def missing_precondition(reason: str) -> None:
    """A test cannot run: fail in CI (a validation must not vanish), skip elsewhere."""
    if in_ci():
        pytest.fail(f"precondition missing in CI: {reason}", pytrace=False)
    pytest.skip(reason)


def reference_file(*parts: str) -> Path:
    """A file or folder of the reference runs (e.g. ``reference_file('1es', 'out010.sph')``)."""
    path = reference_path().joinpath(*parts)
    if not path.exists():
        missing_precondition(f"reference file {path} not found (set STARCRASH_SHARED)")
    return path


def require_module(name: str) -> ModuleType:
    """Import a test dependency (e.g. yt, pynbody); a missing or broken one is a precondition."""
    try:
        return importlib.import_module(name)
    except Exception as exc:  # ImportError, or a broken install that fails while importing
        missing_precondition(f"{name} cannot be imported ({type(exc).__name__}: {exc}); "
                             f"`pip install {name}` (scripts/install.sh installs it)")
        raise  # not reached: missing_precondition raises


def require_program(name: str) -> str:
    """The path of a program on PATH (mpirun, gfortran)."""
    path = shutil.which(name)
    if path is None:
        missing_precondition(f"{name} is not on PATH")
    return str(path)


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """Path of the reference runs (a missing folder fails in CI, skips elsewhere)."""
    return reference_file()


@pytest.fixture
def tmp_copy(tmp_path: Path, reference_dir: Path) -> Callable[..., Path | list[Path]]:
    """Return ``copy(*relpaths, dest=None)``: copy reference files into a temporary folder.

    Each ``relpath`` is relative to the reference folder (e.g. ``'1es/out010.sph'``). The copies
    keep their base names (or get ``dest`` when a single file is copied) and are writable. One
    path gives one Path back, several give a list.
    """

    def copy(*relpaths: str, dest: str | None = None) -> Path | list[Path]:
        if dest is not None and len(relpaths) != 1:
            raise ValueError("dest= needs exactly one file")
        out = []
        for rel in relpaths:
            src = reference_dir / rel
            target = tmp_path / (dest if dest is not None else Path(rel).name)
            shutil.copyfile(src, target)
            target.chmod(0o644)
            out.append(target)
        return out[0] if len(out) == 1 else out

    return copy
