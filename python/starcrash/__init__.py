"""starcrash: smoothed particle hydrodynamics of stars and compact binaries.

A modern revival of the StarCrash 1.0 SPH code (Fortran 77 + MPI, 2003): the
physics runs in a Fortran 2008 + MPI + FFTW3 core, compiled into the f2py
module ``starcrash._core`` and the executable ``starcrash.x``; this package is
the Python side of it.  Code units are those of the original (G = 1, lengths,
masses and times in the units of the run's inputs).

Importing ``starcrash`` is cheap and does not initialise MPI.  The submodules
are imported explicitly by the user, or lazily on first attribute access
(``starcrash.io`` works after ``import starcrash``):

* ``starcrash.io``       -- legacy dumps (restart.sph, outNNN.sph), pos.sph, history files
* ``starcrash.inputs``   -- the sph.input / sph.init namelists and their validation
  (a strict reader sharing its rules with starcrash.x)
* ``starcrash.driver``   -- runs through the compiled core, with the communicator from mpi4py
* ``starcrash.cli``      -- the ``starcrash`` command
* ``starcrash.analysis`` -- energies, profiles and other diagnostics of runs
* ``starcrash.mesa``     -- MESA stellar-structure profiles (profileN.data) in cgs
"""

from __future__ import annotations

import importlib
from types import ModuleType

__version__ = "0.1.0"

# Submodules reachable as attributes of the package, imported on first access
# (PEP 562) so that `import starcrash` never pulls in mpi4py or the core.
_LAZY_SUBMODULES = frozenset({"io", "inputs", "driver", "cli", "analysis", "hdf5", "plot",
                               "mesa"})

__all__ = ["__version__"]


def __getattr__(name: str) -> ModuleType:
    """Import the submodule ``starcrash.<name>`` on first access."""
    if name in _LAZY_SUBMODULES:
        module = importlib.import_module(f"{__name__}.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """Names of the package, the lazily imported submodules included."""
    return sorted(set(globals()) | _LAZY_SUBMODULES)
