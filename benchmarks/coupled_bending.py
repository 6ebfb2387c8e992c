"""Quasi-static bending in quiescent fluid: how many grid cells across the thickness each
transfer kernel needs for the coupled body to reach the solid-only curvature.

    python benchmarks/coupled_bending.py                 # the whole study (about 1.5 hours)
    python benchmarks/coupled_bending.py --only 64       # one resolution

The beam of the seed (h = 0.05, delta = 0.4, G = 1e3, K0 = 1e4) under a constant one-face
contraction alpha in {0.05, 0.15}, in a 2 x 1.5 periodic box of fluid at rest (Re = 50: the
equilibrium does not depend on Re, and the higher viscosity damps the approach), for
h_E = 1/n with n in {64, 96, 128} (h/h_E = 3.2, 4.8, 6.4) and both kernels. The
Lagrangian mesh keeps its spacing at about 0.8 h_E. The curvature of a circle fitted to
the midline over 0.12 < s < 0.48 (inside the active segment) is compared with the
Newton equilibrium of the same mesh without fluid.

Writes ``benchmarks/results/coupled_bending.json`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from fishjax import fluid  # noqa: E402
from fishjax.actuation import Constant  # noqa: E402
from fishjax.beam import BeamGeometry, make_beam_mesh  # noqa: E402
from fishjax.coupling import (SwimmerConfig, SwimParams, init_swim_state, make_swim_step,  # noqa: E402
                              swim_check)
from fishjax.grid import Grid  # noqa: E402
from fishjax.frame import Fixed  # noqa: E402
from fishjax.kernels import kernel_from_name  # noqa: E402
from fishjax.material import Material  # noqa: E402
from fishjax.runner import describe, rollout  # noqa: E402
from fishjax.solid import fit_circle, max_frequency, solve_equilibrium  # noqa: E402
from fishjax.solid_update import Explicit  # noqa: E402

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "coupled_bending.json")
MAT = dict(G=1e3, K0=1e4)
WINDOW = (0.12, 0.48)


def curvature(mesh, x):
    s = mesh.s[mesh.right]
    sel = (s > WINDOW[0]) & (s < WINDOW[1])
    return fit_circle(np.asarray(mesh.midline(np.asarray(x)))[sel])[0]


def one(n, kernel, alpha, t_end=3.0, re=50.0, dtype="float32"):
    geom = BeamGeometry()
    h_e = 1.0 / n
    n_across = max(3, int(round(geom.thickness / (0.8 * h_e))))
    mesh = make_beam_mesh(geom, int(round(1.25 * n)), n_across)
    mat = Material(G=jnp.asarray(MAT["G"]), K0=jnp.asarray(MAT["K0"]))
    lam = Constant()(geom, mesh.iso.s, mesh.iso.Y, 0.0, alpha, 0.0)
    xs, _ = solve_equilibrium(mesh, mat, lam)
    k_solid = curvature(mesh, xs)
    grid = Grid(2 * n, int(1.5 * n), 2.0, 1.5)
    config = SwimmerConfig(flow=fluid.FlowConfig(grid, viscous="explicit"), mesh=mesh,
                           actuation=Constant(), kernel=kernel_from_name(kernel), frame=Fixed(),
                           solid_update=Explicit(), coupling_stride=(1, 1), jump_correction=False)
    dt = 0.5 / max_frequency(mesh, mat)        # half the explicit coupled limit 1/omega_max
    params = SwimParams(re=jnp.asarray(re), dt=jnp.asarray(dt), material=mat,
                        alpha_l=jnp.asarray(alpha), alpha_r=jnp.asarray(0.0))
    state = init_swim_state(config, params, dtype=dtype)
    n_chunks = 30
    every = int(np.ceil(t_end / dt / n_chunks))
    step = make_swim_step(config)
    obs = lambda s, p: s.x
    t0 = time.time()
    _, status, xs_t = jax.block_until_ready(jax.jit(
        lambda s: rollout(step, s, params, n_chunks, every, obs, swim_check(config)))(state))
    wall = time.time() - t0
    ks = [curvature(mesh, x) for x in np.asarray(xs_t)]
    return {"n": n, "h_over_hE": geom.thickness * n, "kernel": kernel, "alpha": alpha,
            "n_along": mesh.n_along, "n_across": n_across, "dt": dt, "re": re, "t_end": t_end,
            "kappa_solid": k_solid, "kappa_coupled": ks[-1], "ratio": ks[-1] / k_solid,
            "settling": abs(ks[-1] - ks[-6]) / max(abs(ks[-1]), 1e-12),
            "kappa_history": ks, "status": describe(status, dt), "wall_s": wall}


def table(recs):
    lines = ["## Quasi-static bending in quiescent fluid (`benchmarks/coupled_bending.py`)", "",
             "Coupled curvature / solid-only curvature over 0.12 < s < 0.48 after t = 3 "
             "(Re = 50, alpha on the L face, box 2 x 1.5, float32); in brackets the relative "
             "change over the last sixth of the run. Band: within 5%.", "",
             "| h_E | h/h_E | kernel | alpha = 0.05 | alpha = 0.15 | wall s (each) |",
             "|---|---|---|---|---|---|"]
    keys = sorted({(r["n"], r["kernel"]) for r in recs})
    for n, k in keys:
        row = {r["alpha"]: r for r in recs if r["n"] == n and r["kernel"] == k}
        cell = lambda a: (f"{row[a]['ratio']:.3f} ({row[a]['settling']:.1%})"
                          + ("" if row[a]["status"] == "ok" else f" {row[a]['status']}")) if a in row else "-"
        wall = max(r["wall_s"] for r in row.values())
        lines.append(f"| 1/{n} | {0.05 * n:.1f} | {k} | {cell(0.05)} | {cell(0.15)} | {wall:.0f} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", type=int, default=None)
    args = ap.parse_args()
    recs = json.load(open(OUT)) if os.path.exists(OUT) else []
    for n in ([args.only] if args.only else [64, 96, 128]):
        for kernel in ("peskin4", "bilinear"):
            for alpha in (0.05, 0.15):
                r = one(n, kernel, alpha)
                print(json.dumps({k: v for k, v in r.items() if k != "kappa_history"}), flush=True)
                recs = [q for q in recs if (q["n"], q["kernel"], q["alpha"]) != (n, kernel, alpha)]
                recs.append(r)
                os.makedirs(os.path.dirname(OUT), exist_ok=True)
                json.dump(recs, open(OUT, "w"), indent=1)
    write_readme_section("coupled_bending", table(recs))
    print(table(recs))


if __name__ == "__main__":
    main()
