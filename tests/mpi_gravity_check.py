"""Gravity on however many MPI ranks this is launched with; saves the results for comparison.

Usage: ``mpirun -n 2 python tests/mpi_gravity_check.py OUTFILE``

Every rank computes QGRAV (spec §6) for the same deterministic particle set (a clumpy cloud
with two particles off the mesh) on a fixed box (NGR = 1) and on the particle extent
(NGR = 2), and, for the pruned FFT, a cloud filling every cell of an anisotropic mesh with
NGRAV = 20 (an odd number NGRAV+1 = 21 of stored planes, split 11 + 10 on two ranks; keys
``ng20_*``, compared against a full-mesh numpy FFT by tests/test_gravity.py).
Rank 0 writes OUTFILE (npz: gx, gy, gz, grpot, npout, box for each case);
every other rank r writes OUTFILE with ``.rank<r>`` before the suffix, so a test can check
that all ranks hold identical arrays (replicated data) and that the result does not depend
on the rank count (spec §11 B3). Units: code units, G = 1.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from starcrash import _core

NGRAV = 32  #: mass nodes per dimension (FFT grid 64^3)
N = 3000  #: particles


def particles() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Deterministic test particles: x, y, z (length) and masses (total 1)."""
    rng = np.random.default_rng(20031)
    pos = rng.normal(scale=0.35, size=(N, 3))
    pos[: N // 3] = rng.uniform(-1.0, 1.0, size=(N // 3, 3))
    pos[0] = [4.0, 0.3, -0.2]  # off the fixed mesh
    pos[1] = [-0.1, -3.5, 2.0]
    am = rng.uniform(0.5, 1.5, size=N)
    am /= am.sum()
    return pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), am


NGRAV_PRUNE = 20  #: mesh of the pruning case
BOX_PRUNE = np.array([-1.0, 1.0, -0.7, 1.1, -0.5, 0.4, 0.0, 0.0, 0.0])  #: its fixed box


def pruning_particles(ngrav: int, box: np.ndarray, n: int, seed: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """n particles uniform over the whole inside region of the mesh (spec §6.2: grid
    coordinate 1 <= xi < NGRAV), so that the first and the last cells (masses on nodes 1 and
    NGRAV, stencils reading node NGRAV+1) are populated; masses uniform in [0.5, 1.5]."""
    rng = np.random.default_rng(seed)
    h = (box[1:6:2] - box[0:6:2]) / (ngrav - 2.2)
    lo = box[0:6:2] - 1.1 * h
    xi = rng.uniform(1.0, ngrav - 1e-9, size=(n, 3))
    return lo + (xi - 1.0) * h, rng.uniform(0.5, 1.5, size=n)


def run(fcomm: int) -> dict[str, np.ndarray]:
    """QGRAV with NGR = 1 (box +-1.2, self-correction on) and NGR = 2 on communicator fcomm."""
    x, y, z, am = particles()
    out: dict[str, np.ndarray] = {}
    for ngr0 in (1, 2):
        box = np.array([-1.2, 1.2, -1.1, 1.3, -1.0, 1.0, 0.0, 0.0, 0.0])
        ngr, box, gx, gy, gz, grpot, npout = _core.sc_qgrav(
            fcomm, NGRAV, x, y, z, am, ngr0, box, 0.0, 1
        )
        tag = f"ngr{ngr0}"
        out[f"{tag}_gx"] = gx
        out[f"{tag}_gy"] = gy
        out[f"{tag}_gz"] = gz
        out[f"{tag}_grpot"] = grpot
        out[f"{tag}_npout"] = np.array(npout)
        out[f"{tag}_box"] = box
        out[f"{tag}_ngr"] = np.array(ngr)
    pos, am = pruning_particles(NGRAV_PRUNE, BOX_PRUNE, 1500, seed=4242)
    ngr, box, gx, gy, gz, grpot, npout = _core.sc_qgrav(
        fcomm, NGRAV_PRUNE, pos[:, 0].copy(), pos[:, 1].copy(), pos[:, 2].copy(), am, 1,
        BOX_PRUNE.copy(), 0.0, 0)
    out.update(ng20_gx=gx, ng20_gy=gy, ng20_gz=gz, ng20_grpot=grpot, ng20_npout=np.array(npout))
    return out


def main(argv: list[str]) -> int:
    """Entry point: compute on every rank, write one npz per rank."""
    if len(argv) != 2:
        print("usage: mpirun -n 2 python tests/mpi_gravity_check.py OUTFILE", file=sys.stderr)
        return 2
    outfile = Path(argv[1])
    fcomm, rank, size = _core.sc_gravity_comm_world()
    result = run(fcomm)
    result["nranks"] = np.array(size)
    if rank == 0:
        target = outfile
    else:
        target = outfile.with_name(f"{outfile.stem}.rank{rank}{outfile.suffix or '.npz'}")
    np.savez(target, **result)
    _core.sc_gravity_finalize()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
