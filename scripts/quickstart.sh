#!/usr/bin/env bash
# Install everything (scripts/install.sh), then run the default example: the n = 1 polytrope of
# inputs/1es relaxed to t = 10 and evolved dynamically to t = 15, on 2 MPI ranks, in runs/1es.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
# shellcheck disable=SC1091
source .venv/bin/activate
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1
rm -rf runs/1es
mkdir -p runs
cp -r inputs/1es runs/1es
mpirun -n 2 starcrash run runs/1es --progress-every 50
