"""Shared pytest fixtures for starcrash.

* ``reference_dir``: the folder of reference runs of StarCrash 1.0 (read-only). It is
  ``$STARCRASH_SHARED/reference`` when the environment variable STARCRASH_SHARED is set, otherwise
  ``<repo>/../shared/reference``. Tests that need it are skipped when it does not exist.
* ``tmp_copy``: copy reference files into a fresh temporary folder and return the new paths.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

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


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """Path of the reference runs; skips the test when they are not available."""
    ref = reference_path()
    if not ref.is_dir():
        pytest.skip(f"reference runs not found at {ref} (set STARCRASH_SHARED)")
    return ref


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
