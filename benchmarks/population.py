"""Throughput of the batched closed-loop rollout: genome-rollouts per hour and cost per
genome against population size, compile time and peak memory, batched vs sequential.

    python benchmarks/population.py                 # about 10 minutes on 2 cores
    python benchmarks/population.py --devices 2     # population split over 2 CPU devices

Scene: the quick preset's swimmer (h_E = 1/64, box 3 x 1.5) tracking a straight target,
run for ``--t-end`` (default 0.1) so that every size fits in a few minutes; costs scale
linearly with the run length. The committed results were measured with the explicit
solid update (4,200 steps for t = 0.1); the implicit default takes 18x fewer, dearer steps. Sequential = the same jitted single-genome rollout called once per
genome. Writes ``benchmarks/results/population.json`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=0.1)
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 8, 16, 64])
    ap.add_argument("--devices", type=int, default=1)
    args = ap.parse_args()
    if args.devices > 1:
        os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={args.devices}"
    import jax
    import jax.numpy as jnp
    import numpy as np

    from fishjax.optimize import make_population_evaluator, tracking_setup
    from fishjax.population import make_tracking_rollout
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    cfg = tracking_setup("quick", t_end=args.t_end)
    rng = np.random.default_rng(0)
    hi = np.array([0.5, 0.05, 2.0, 0.2, 0.02, 1.0])
    records = []
    ev = make_population_evaluator(cfg)
    run = jax.jit(make_tracking_rollout(ev.scene))
    dtype = jnp.dtype(cfg["dtype"])
    scalars = [jnp.asarray(v, dtype) for v in (cfg["re"], ev.dt, cfg["G"], cfg["K0"])]
    g0 = jnp.asarray(rng.uniform(0, hi), dtype)
    t0 = time.time()
    jax.block_until_ready(run(g0, *scalars))
    compile_single = time.time() - t0
    t0 = time.time()
    jax.block_until_ready(run(g0, *scalars))
    seq = time.time() - t0
    for n in args.sizes:
        X = rng.uniform(0, hi, (n, 6))
        t0 = time.time()
        ev(X)
        first = time.time() - t0
        t0 = time.time()
        ev(X)
        wall = time.time() - t0
        rec = {"population": n, "devices": jax.device_count(), "t_end": args.t_end,
               "steps": ev.scene.n_control * ev.scene.steps_per_control,
               "wall_s": wall, "compile_s": first - wall, "s_per_genome": wall / n,
               "sequential_s_per_genome": seq, "batched_over_sequential": (wall / n) / seq,
               "genome_rollouts_per_hour_at_t80": 3600 / (wall / n * 80 / args.t_end),
               "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        records.append(rec)
        print(json.dumps(rec), flush=True)
    out = os.path.join(HERE, "results", "population.json")
    old = json.load(open(out)) if os.path.exists(out) else []
    old = [r for r in old if r.get("devices") != jax.device_count()]
    json.dump(old + records, open(out, "w"), indent=1)
    rows = old + records
    lines = ["## Batched closed-loop rollouts (`benchmarks/population.py`)", "",
             f"Quick-preset swimmer (h_E = 1/64, box 3 x 1.5, float32), t = {args.t_end} per genome "
             f"({records[0]['steps']} coupled steps); the single-genome jitted rollout took "
             f"{seq:.1f} s after a {compile_single:.0f} s compile. Peak RSS is the process maximum.",
             "", "| devices | population | s per genome | batched / sequential | compile s | "
             "genome-rollouts per hour at t = 80 | peak RSS MB |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['devices']} | {r['population']} | {r['s_per_genome']:.2f} | "
                     f"{r['batched_over_sequential']:.2f} | {r['compile_s']:.0f} | "
                     f"{r['genome_rollouts_per_hour_at_t80']:.2f} | {r['peak_rss_mb']:.0f} |")
    write_readme_section("population", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
