"""How long the coupled step takes to compile, against how long it takes to run.

    python benchmarks/compile_time.py            # about 3 minutes on one core
    python benchmarks/compile_time.py --label L  # tag the records (e.g. a commit)

A notebook's first call, every test and every worker of a population pays the compile
once per program, so it is part of the cost of a rollout. Cases, float32, one process
pinned to one core, no persistent compilation cache:

- ``blocktri``: the implicit update's factorisation and solve alone
  (``fishjax.blocktri.factor`` and ``apply``) on the beam's block sizes, 81 blocks of
  10 x 10 (h = 0.05 at h_E = 1/64) and 161 of 18 x 18 (1/128), random symmetric positive
  definite diagonal blocks;
- ``coupled``: a jitted rollout of 40 coupled steps of the default (calibrated) swimmer,
  box 3 x 1.5, multiplier at stride 2 x 2, at the tracking study's two settings: Peskin-4
  at h_E = 1/128 and bilinear at 1/192.

Each program is compiled once (``lower(...).compile()``, timed alone); the run time is the
best of 10 calls. Compile times vary by about 20% from run to run on this shared host.
Appends the records to ``benchmarks/results/compile_time.json`` (one list per label) and
redraws its table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from fluid_step import write_readme_section  # noqa: E402

OUT = os.path.join(HERE, "results", "compile_time.json")


def _measure(fun, *args, calls=10):
    """``(compile_s, run_s)`` of ``fishjax.jit_rollout(fun)`` on `args`: one compile (a
    second of the same program would come from JAX's cache) and the best of `calls` runs."""
    import jax
    from fishjax.runner import jit_rollout

    lowered = jit_rollout(fun).trace(*args).lower()
    t0 = time.perf_counter()
    compiled = lowered.compile()
    best_c = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    best_r = float("inf")
    for _ in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best_r = min(best_r, time.perf_counter() - t0)
    return best_c, best_r


def measure() -> list[dict]:
    import jax.numpy as jnp
    import numpy as np
    from fishjax import blocktri
    from fishjax.coupling import init_swim_state, make_swim_step
    from fishjax.runner import rollout
    from fishjax.scene import SwimSetup, build

    recs = []
    rng = np.random.default_rng(0)
    for n, b in ((81, 10), (161, 18)):
        M = rng.standard_normal((n, b, b))
        D = jnp.asarray(M @ np.swapaxes(M, 1, 2) + 8 * b * np.eye(b), jnp.float32)
        U = jnp.asarray(0.5 * rng.standard_normal((n - 1, b, b)), jnp.float32)
        r = jnp.ones((n, b), jnp.float32)
        c, t = _measure(lambda D, U, r: blocktri.apply(blocktri.factor(D, U), r), D, U, r)
        recs.append({"case": "blocktri", "blocks": n, "block": b, "compile_s": c, "run_ms": 1e3 * t})
        print(json.dumps(recs[-1]), flush=True)
    for cells, kernel in ((128, "peskin4"), (192, "bilinear")):
        config, params = build(SwimSetup(cells_per_length=cells, kernel=kernel,
                                         coupling_stride=(2, 2), box=(3.0, 1.5)))
        state = init_swim_state(config, params, dtype="float32")
        step = make_swim_step(config)
        c, t = _measure(lambda s: rollout(step, s, params, 1, 40)[0], state)
        recs.append({"case": "coupled", "cells_per_length": cells, "kernel": kernel,
                     "steps": 40, "compile_s": c, "run_ms_per_step": 1e3 * t / 40})
        print(json.dumps(recs[-1]), flush=True)
    return recs


def table(results: dict) -> str:
    labels = list(results)
    rows = ["| case | " + " | ".join(f"{l}: compile s, run ms" for l in labels) + " |",
            "|---|" + "---|" * len(labels)]
    for i, rec in enumerate(results[labels[0]]):
        name = (f"factor + solve, {rec['blocks']} blocks of {rec['block']}" if rec["case"] == "blocktri"
                else f"40 coupled steps, 1/{rec['cells_per_length']} {rec['kernel']}")
        cells = []
        for l in labels:
            r = results[l][i]
            run = r.get("run_ms", r.get("run_ms_per_step"))
            cells.append(f"{r['compile_s']:.1f}, {run:.3f}" + ("" if r["case"] == "blocktri" else " /step"))
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--label", default="current")
    args = ap.parse_args()
    if not os.path.exists("/dev/nvidiactl"):                   # a CPU host: one core, before JAX starts
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    results = json.load(open(OUT)) if os.path.exists(OUT) else {}
    results[args.label] = measure()
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    json.dump(results, open(OUT, "w"), indent=1)
    write_readme_section("compile_time", "## Compile time of the coupled step "
                         "(`benchmarks/compile_time.py`)\n\n" + table(results))


if __name__ == "__main__":
    main()
