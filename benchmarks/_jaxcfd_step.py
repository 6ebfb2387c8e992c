"""jax-cfd's standard periodic finite-volume step, timed like fishjax's (run by
benchmarks/fluid_step.py inside a separate virtual environment, because jax-cfd 0.2.1
needs an older JAX). Prints one JSON record per (grid, batch)."""

import json
import sys
import time

import jax
import jax.numpy as jnp
import jax_cfd.base as cfd
import numpy as np


def bench(nx, ny, batch, n_steps, repeats):
    grid = cfd.grids.Grid((nx, ny), domain=((0, 2 * np.pi * nx / ny), (0, 2 * np.pi)))
    dt = 0.2 * grid.step[0]
    step = cfd.equations.semi_implicit_navier_stokes(density=1.0, viscosity=1e-3, dt=dt,
                                                     grid=grid)
    roll = cfd.funcutils.repeated(step, n_steps)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    v0 = [cfd.initial_conditions.filtered_velocity_field(k, grid, maximum_velocity=1.0,
                                                         peak_wavenumber=4) for k in keys]
    if batch == 1:
        f, x = jax.jit(roll), v0[0]
    else:
        f, x = jax.jit(jax.vmap(roll)), jax.tree_util.tree_map(lambda *a: jnp.stack(a), *v0)
    jax.block_until_ready(f(x))
    best = min(_time(f, x) for _ in range(repeats))
    return best / (n_steps * nx * ny * batch) * 1e9


def _time(f, x):
    t = time.perf_counter()
    jax.block_until_ready(f(x))
    return time.perf_counter() - t


if __name__ == "__main__":
    cases = json.loads(sys.argv[1])
    for nx, ny, batch, n_steps, repeats in cases:
        print(json.dumps({"impl": "jax-cfd", "nx": nx, "ny": ny, "batch": batch,
                          "dtype": "float32", "ns_per_cell_step": bench(nx, ny, batch, n_steps,
                                                                        repeats),
                          "jax_version": jax.__version__}), flush=True)
