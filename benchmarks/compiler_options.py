"""What fishjax's CPU compiler options buy: ``jax.jit`` against ``fishjax.jit_rollout``
(region-based copy insertion, :data:`fishjax.runner.CPU_COMPILER_OPTIONS`) on the same
scan, in this process pinned to one core (as the command line runs one simulation).

    python benchmarks/compiler_options.py      # about 2 minutes on 2 cores

Cases: the explicit flow step (float32, 200 steps) at 128^2, 256^2 and 512x256, and the
default ``fishjax swim`` scene (200 coupled steps). Each timing is the fastest of 3
rounds of 5 runs, the two variants alternating; the results must agree bit for bit.
Writes ``benchmarks/results/compiler_options.json`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from fluid_step import _best, write_readme_section  # noqa: E402


def _scan(step, params, n):
    import jax

    return lambda s: jax.lax.fori_loop(0, n, lambda i, s: step(s, params), s)


def cases():
    """``(name, cells, steps, body, state, leaf)`` for each case; ``leaf(out)`` is the
    array compared between the two variants."""
    import jax.numpy as jnp
    import numpy as np

    import fishjax as fj
    from fishjax import fluid
    from fishjax.grid import Grid
    from fishjax.validation.flow_cases import random_solenoidal

    n = 200
    for nx, ny in ((128, 128), (256, 256), (512, 256)):
        grid = Grid(nx, ny, 2 * np.pi * nx / ny, 2 * np.pi)
        config = fluid.FlowConfig(grid, viscous="explicit")
        p = fluid.FlowParams(re=jnp.asarray(1e3, jnp.float32),
                             dt=jnp.asarray(0.2 * grid.hx, jnp.float32))
        state = fluid.init_flow_state(config, random_solenoidal(grid, dtype="float32"), p)
        step = fluid.make_flow_step(config)
        yield f"flow explicit {nx}x{ny}", nx * ny, n, _scan(step, p, n), state, lambda s: s.u
    config, params = fj.scene.build(fj.SwimSetup(**fj.scene.H005))
    step = fj.make_swim_step(config)
    state = fj.init_swim_state(config, params, dtype="float32")
    grid = config.flow.grid
    body = lambda s: fj.rollout(step, s, params, 2, n // 2, None, fj.swim_check(config))[0]
    yield (f"swim default ({grid.nx}x{grid.ny})", grid.nx * grid.ny, n, body, state,
           lambda s: s.x)


def measure() -> list[dict]:
    """One record per case: both variants' ns per cell per step and whether they agree."""
    import jax
    import numpy as np

    from fishjax.runner import jit_rollout

    records = []
    for name, cells, steps, body, state, leaf in cases():
        plain, tuned = jax.jit(body), jit_rollout(body)
        same = bool(np.array_equal(np.asarray(leaf(plain(state))), np.asarray(leaf(tuned(state)))))
        rounds = [(_best(plain, state, 5), _best(tuned, state, 5)) for _ in range(3)]
        t0, t1 = min(a for a, _ in rounds), min(b for _, b in rounds)
        rec = {"case": name, "jax_jit_ns_per_cell_step": t0 / (cells * steps) * 1e9,
               "jit_rollout_ns_per_cell_step": t1 / (cells * steps) * 1e9,
               "speedup": t0 / t1, "bitwise_equal": same, "jax": jax.__version__}
        records.append(rec)
        print(json.dumps(rec), flush=True)
    return records


def main():
    from fishjax.workers import one_core

    with one_core():      # entered before JAX starts its CPU backend
        records = measure()
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "compiler_options.json"), "w") as f:
        json.dump(records, f, indent=1)
    lines = ["## CPU compiler options (`benchmarks/compiler_options.py`)", "",
             "`jax.jit` against `fishjax.jit_rollout` (region-based copy insertion) on the same "
             "scan, one core, fastest of 3 alternating rounds. Measured "
             + time.strftime("%Y-%m-%d") + ".", "",
             "| case | jax.jit (ns/cell/step) | jit_rollout | speed-up | bitwise equal |",
             "|---|---|---|---|---|"]
    lines += [f"| {r['case']} | {r['jax_jit_ns_per_cell_step']:.2f} | "
              f"{r['jit_rollout_ns_per_cell_step']:.2f} | {r['speedup']:.2f}x | "
              f"{'yes' if r['bitwise_equal'] else 'no'} |" for r in records]
    write_readme_section("compiler_options", "\n".join(lines))


if __name__ == "__main__":
    main()
