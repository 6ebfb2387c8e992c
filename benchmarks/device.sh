#!/usr/bin/env bash
# The GPU checks of the coupled step and the population, as one command for a lent
# accelerator machine (the device tool of this workplace): its image has JAX, equinox,
# optax, h5py and tqdm; fishjax runs from the tree (no install, nothing fetched).
#
#     bash benchmarks/device.sh          # about 5 minutes; the JSON also to $OUT/*_gpu.json
#
# coupled_step.py timing: every solid update's step against the flow step at h_E = 1/64
# and 1/128 (on a GPU nothing is pinned); population.py: the vmapped population in one
# process (one batch per call) at 8 and 64 genomes. Each record names the device.
set -euo pipefail
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
python3 -c "import jax; print(jax.__version__, jax.devices())"
timeout 300 python3 benchmarks/coupled_step.py timing table
timeout 300 python3 benchmarks/population.py --sizes 8 64
if [ -n "${OUT:-}" ]; then
    cp benchmarks/results/coupled_step.json "$OUT/coupled_step_gpu.json"
    cp benchmarks/results/population.json "$OUT/population_gpu.json"
fi
