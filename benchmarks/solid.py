"""Stiffness study of the solid-only explicit integrator, and the cost of a force evaluation.

    python benchmarks/solid.py          # about 5 minutes on 2 cores

1. The largest stable dt of the undamped explicit integrator (density 1, no fluid) for
   G in {1e2, 1e3, 1e4} x K0 in {1e3, 1e4, 1e5} on three meshes, found by bisection:
   a dt is stable when 3000 steps with the seed's sinusoidal actuation (alpha = 0.1,
   T = 2) end healthy (no inverted element, no non-finite value) with the kinetic energy
   below 10x the largest seen at half that dt. Beside it, ``2 / omega_max`` from power
   iteration on ``M^-1 K`` (the linear stability limit of symplectic Euler).
2. The cost of one internal-force evaluation in microseconds per element, batch 1 and 64.

Writes ``benchmarks/results/solid.json`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from fishjax.actuation import Sinusoidal  # noqa: E402
from fishjax.beam import BeamGeometry, make_beam_mesh  # noqa: E402
from fishjax.material import Material, internal_forces  # noqa: E402
from fishjax.runner import OK, rollout  # noqa: E402
from fishjax.solid import (SolidParams, init_solid_state, make_solid_step, max_frequency,  # noqa: E402
                           solid_check)

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
MESHES = [(40, 3), (80, 4), (160, 8)]
GS = [1e2, 1e3, 1e4]
K0S = [1e3, 1e4, 1e5]
N_STEPS = 3000


def runner(mesh):
    step = make_solid_step(mesh, Sinusoidal(period=2.0))
    ke = lambda s, p: 0.5 * jnp.sum(mesh.area[:, None] * s.v**2)

    @jax.jit
    def run(G, K0, dt):
        p = SolidParams(material=Material(G=G, K0=K0), alpha_l=jnp.asarray(0.1),
                        alpha_r=jnp.asarray(0.1), dt=dt)
        _, st, e = rollout(step, init_solid_state(mesh), p, 30, N_STEPS // 30, ke, solid_check(mesh))
        return st.code, jnp.max(e)

    return run


def largest_stable_dt(run, G, K0, guess):
    lo, hi = 0.0, 4 * guess
    e_ref = None
    for _ in range(14):
        dt = 0.5 * (lo + hi) if lo > 0 else hi / 2
        code, emax = run(jnp.asarray(G), jnp.asarray(K0), jnp.asarray(dt))
        healthy = int(code) == OK and np.isfinite(float(emax))
        if healthy and e_ref is None:
            e_ref = float(emax)
        if healthy and float(emax) < 10 * max(e_ref, 1e-30):
            lo = dt
        else:
            hi = dt
        if lo > 0 and hi / lo < 1.02:
            break
    return lo


def force_cost(mesh, batch, repeats=20):
    mat = Material(G=jnp.asarray(1e3), K0=jnp.asarray(1e4))
    lam = jnp.ones_like(jnp.asarray(mesh.iso.w)) * 0.95
    x = jnp.asarray(mesh.X) + 1e-3 * jnp.asarray(np.random.default_rng(0).standard_normal(mesh.X.shape))
    f = lambda x: internal_forces(mesh, x, mat, lam)
    if batch > 1:
        x = jnp.broadcast_to(x, (batch,) + x.shape)
        f = jax.vmap(f)
    g = jax.jit(lambda x: jax.lax.fori_loop(0, 100, lambda i, y: y + 1e-9 * f(y), x))
    jax.block_until_ready(g(x))
    best = min(_time(g, x) for _ in range(repeats))
    return best / 100 / (batch * mesh.n_elements) * 1e6


def _time(f, x):
    t = time.perf_counter()
    jax.block_until_ready(f(x))
    return time.perf_counter() - t


def main():
    geom = BeamGeometry()
    stab, cost = [], []
    for na, nc in MESHES:
        mesh = make_beam_mesh(geom, na, nc)
        run = runner(mesh)
        for G in GS:
            for K0 in K0S:
                mat = Material(G=jnp.asarray(G), K0=jnp.asarray(K0))
                dt_lin = 2 / max_frequency(mesh, mat)
                dt = largest_stable_dt(run, G, K0, dt_lin)
                rec = {"mesh": f"{na}x{nc}", "ds": geom.length / na, "dY": geom.thickness / nc,
                       "G": G, "K0": K0, "dt_stable": dt, "dt_linear": dt_lin,
                       "ratio": dt / dt_lin}
                stab.append(rec)
                print(json.dumps(rec), flush=True)
        for b in (1, 64):
            rec = {"mesh": f"{na}x{nc}", "elements": mesh.n_elements, "batch": b,
                   "us_per_element": force_cost(mesh, b)}
            cost.append(rec)
            print(json.dumps(rec), flush=True)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "solid.json"), "w") as f:
        json.dump({"stability": stab, "force_cost": cost, "n_steps": N_STEPS,
                   "jax": jax.__version__, "dtype": "float64"}, f, indent=1)
    lines = ["## Solid-only explicit integrator (`benchmarks/solid.py`)", "",
             f"Largest stable dt (bisection, {N_STEPS} steps, sinusoidal alpha = 0.1, density 1, "
             "no damping, no fluid) and, in brackets, its ratio to the linear limit 2/omega_max "
             "from power iteration. Q1-SRI, float64. Measured " + time.strftime("%Y-%m-%d") + ".", "",
             "| mesh | G | " + " | ".join(f"K0 = {k:.0e}" for k in K0S) + " |",
             "|---|---|" + "---|" * len(K0S)]
    for na, nc in MESHES:
        for G in GS:
            row = [r for r in stab if r["mesh"] == f"{na}x{nc}" and r["G"] == G]
            lines.append(f"| {na}x{nc} | {G:.0e} | " + " | ".join(
                f"{r['dt_stable']:.2e} ({r['ratio']:.2f})" for r in row) + " |")
    lines += ["", "Cost of one internal-force evaluation (hand-coded P, scatter-add), microseconds per "
              "element:", "", "| mesh | elements | batch 1 | batch 64 |", "|---|---|---|---|"]
    for na, nc in MESHES:
        row = {r["batch"]: r for r in cost if r["mesh"] == f"{na}x{nc}"}
        lines.append(f"| {na}x{nc} | {row[1]['elements']} | {row[1]['us_per_element']:.4f} | "
                     f"{row[64]['us_per_element']:.4f} |")
    write_readme_section("solid", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
