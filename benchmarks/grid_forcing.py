"""The channel's obstacle held on the grid's nodes instead of on Lagrangian points (issue 13,
item 3): two candidate forcings measured, neither in the library.

    python benchmarks/grid_forcing.py          # the sweep (resumable), then the table
    python benchmarks/grid_forcing.py --table  # only redraw the table

The rigid Turek-Hron channel (:mod:`fishjax.validation.channel_cases`: walls on points as
always, the inflow fringe) with the obstacle left out of the point cloud and held after
every step of fishjax's rigid step, on the nodes, by one of:

- ``fraction``: every node's velocity times ``1 - chi``, ``chi`` the area fraction of the
  node's cell inside the body (16 x 16 samples a cell): the volume-fraction forcing of
  Kajishima et al. (2001), without memory;
- ``reconstruction``: the nodes inside at rest, and each fluid node with a neighbour inside
  set to the linear profile from ``u = 0`` at its nearest face point to the velocity
  interpolated (bilinear) :data:`DELTA` cells further out along that normal: the direct
  forcing of Fadlun et al. (2000), a sharp interface.

The force on the obstacle is the momentum the holding takes out of the fluid per unit time,
``rho sum (u - u_held) h^2 / dt``. Cases (:data:`RUNS`): ``2d2``, the cylinder alone
(Schafer & Turek's 2D-2, Re = 100, t = 10 s, peaks over t = 8-10 s), its disk moved by
``shift`` cells against the grid with walls and inflow fixed (as ``fsi.py
cylinder-placement``); ``cfd2`` (cylinder and bar, Re = 100, t = 8 s, means over the last
second) and ``cfd3`` (Re = 200, t = 20 s, the last 2 s), the whole scene moved up by
``placement`` cells. Float32, one core, dt at CFL 0.25 of 1.5 U (2D-2 at 20 cells also at
0.125 and 0.0625). One record per run in
``benchmarks/results/grid_forcing.json``; a killed sweep resumes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "grid_forcing.json")
#: The reconstruction's interpolation point: this many cells beyond the forced node, along
#: the normal (far enough that its stencil holds no forced or inside node).
DELTA = 1.5
#: Samples per cell side for the area fractions.
SAMPLES = 16
FORCINGS = ("fraction", "reconstruction")
#: ``(case, cells per D, shift (cells, the disk alone), placement (cells, the scene), CFL)``.
RUNS = ([("2d2", 20, s, 0.0, 0.25) for s in ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5),
                                             (0.25, 0.25))]
        + [("2d2", n, s, 0.0, 0.25) for n in (30, 40) for s in ((0.0, 0.0), (0.0, 0.5))]
        + [("cfd2", n, (0.0, 0.0), p, 0.25) for n in (20, 30) for p in (0.0, 0.5)]
        + [("cfd3", 20, (0.0, 0.0), 0.0, 0.25)]
        + [("2d2", 20, (0.0, 0.0), 0.0, c) for c in (0.125, 0.0625)])
#: Per case: mean inflow (m/s), Reynolds number on D, run length (s), the bar.
CASES = {"2d2": (1.0, 100.0, 10.0, False), "cfd2": (1.0, 100.0, 8.0, True),
         "cfd3": (2.0, 200.0, 20.0, True)}


def key(r: dict) -> tuple:
    return r["case"], r["forcing"], r["cells"], tuple(r["shift"]), r["placement"], r["cfl"]


def obstacle(centre, bar: bool):
    """``closest(P (n, 2)) -> (nearest face point (n, 2), distance (n,), inside (n,))`` of
    the channel's cylinder (radius 0.05 m at `centre`), with the bar behind it (0.02 m
    thick, to x = 0.6 m in the benchmark's frame) if `bar`. Distances of outside points are
    exact (the least over the two shapes); inside points get the disk's."""
    from fishjax.validation.channel_cases import (BAR_END, BAR_THICKNESS, CYLINDER_CENTRE,
                                                  CYLINDER_RADIUS)
    c, R = np.asarray(centre, float), CYLINDER_RADIUS
    lo = np.array([c[0], c[1] - BAR_THICKNESS / 2])
    hi = np.array([c[0] + BAR_END - CYLINDER_CENTRE[0], c[1] + BAR_THICKNESS / 2])

    def closest(P):
        v = P - c
        r = np.linalg.norm(v, axis=1)
        face = c + R * v / np.maximum(r, 1e-300)[:, None]
        inside, dist = r < R, np.abs(r - R)
        if bar:
            q = np.clip(P, lo, hi)
            in_bar = np.all((P > lo) & (P < hi), 1)
            dq = np.linalg.norm(P - q, axis=1)
            nearer = ~inside & ~in_bar & (dq < dist)
            face[nearer], dist[nearer] = q[nearer], dq[nearer]
            inside |= in_bar
        return face, dist, inside

    return closest


def fraction_hold(grid, closest):
    """``hold(u) = (1 - chi) u`` with ``chi`` (nx, ny) the sampled area fraction of each
    node's cell inside the body."""
    import jax.numpy as jnp
    X, Y = grid.nodes()
    o = ((np.arange(SAMPLES) + 0.5) / SAMPLES - 0.5) * grid.hx
    chi = np.zeros(X.size)
    for a in o:
        for b in o:
            chi += closest(np.stack([X.ravel() + a, Y.ravel() + b], 1))[2]
    keep = jnp.asarray(1 - chi.reshape(X.shape) / SAMPLES**2, jnp.float32)
    return lambda u: keep * u


def reconstruction_hold(grid, closest):
    """``hold(u)``: nodes inside at rest; each node outside with an inside neighbour (of
    four) set to ``u(p) d / (d + DELTA h)``, ``d`` its distance to the face (0 on it), ``p``
    the point ``DELTA h`` beyond it along the normal, ``u(p)`` bilinear."""
    import jax.numpy as jnp
    X, Y = grid.nodes()
    h = grid.hx
    P = np.stack([X.ravel(), Y.ravel()], 1)
    face, d, inside = closest(P)
    inside = inside.reshape(X.shape)
    near = np.zeros_like(inside)
    for axis in (0, 1):
        for s in (1, -1):
            near |= np.roll(inside, s, axis)
    forced = np.nonzero(((~inside) & near).ravel())[0]
    on_face = d[forced] < 1e-9 * h              # held at rest: any normal, zero weights
    normal = np.where(on_face[:, None], 1.0, P[forced] - face[forced]) / np.where(
        on_face, np.sqrt(2.0), d[forced])[:, None]
    xi = (P[forced] + DELTA * h * normal) / h
    base = np.floor(xi).astype(int)
    f = xi - base
    corners = [(a, b) for a in (0, 1) for b in (0, 1)]
    index = np.stack([((base[:, 0] + a) % grid.nx) * grid.ny + (base[:, 1] + b) % grid.ny
                      for a, b in corners], 1)
    weight = np.stack([(f[:, 0] if a else 1 - f[:, 0]) * (f[:, 1] if b else 1 - f[:, 1])
                       for a, b in corners], 1) * (d[forced] / (d[forced] + DELTA * h))[:, None]
    keep = jnp.asarray(~inside, jnp.float32)
    index, weight = jnp.asarray(index), jnp.asarray(weight, jnp.float32)

    def hold(u):
        values = jnp.sum(u.reshape(2, -1)[:, index] * weight, -1)
        return (keep * u).reshape(2, -1).at[:, forced].set(values).reshape(u.shape)

    return hold


def run(case: str, forcing: str, cells: int, shift, placement: float, cfl: float = 0.25) -> dict:
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    from fishjax.diagnostics import flow_check
    from fishjax.rigid import RigidParams, init_rigid_state, make_rigid_step
    from fishjax.runner import describe, jit_rollout, rollout
    from fishjax.validation.channel_cases import (CYLINDER_CENTRE, CYLINDER_RADIUS,
                                                  FLUID_DENSITY, channel_box, channel_config,
                                                  channel_corner, oscillation)

    velocity, re_d, t_end, bar = CASES[case]
    grid, fringe, walls, h = channel_box(cells, velocity, placement=placement)
    centre = np.asarray(CYLINDER_CENTRE) + channel_corner(fringe) + h * np.asarray(shift)
    hold = (fraction_hold if forcing == "fraction" else reconstruction_hold)(
        grid, obstacle(centre, bar))
    config = channel_config(grid, fringe, walls)
    dt = cfl * h / (1.5 * velocity)
    params = RigidParams(re=jnp.asarray(re_d / (velocity * 2 * CYLINDER_RADIUS)),
                         dt=jnp.asarray(dt), velocity=jnp.zeros(2))
    rigid = make_rigid_step(config)

    def step(carry, p):
        new = rigid(carry[0], p)
        held = hold(new.flow.u)
        load = FLUID_DENSITY * jnp.sum(new.flow.u - held, (1, 2)) * grid.cell_area / p.dt
        return eqx.tree_at(lambda s: s.flow.u, new, held), load

    every = max(1, int(round(1e-3 / dt)))
    n = int(round(t_end / (every * dt)))
    check = flow_check(grid, cfl_max=1.0)
    state = (init_rigid_state(config, params, dtype="float32"), jnp.zeros(2, jnp.float32))
    t0 = time.perf_counter()
    _, status, forces = jit_rollout(lambda s: rollout(
        step, s, params, n, every, lambda s, p: s[1],
        lambda s, p: check(s[0].flow, p.flow_params())))(state)
    jax.block_until_ready(forces)
    rec = {"case": case, "forcing": forcing, "cells": cells, "shift": list(shift),
           "placement": placement, "delta": DELTA, "cfl": cfl, "dt": dt,
           "wall_s": time.perf_counter() - t0, "status": describe(status, dt)}
    if rec["status"] != "ok":
        return rec
    t, forces = dt * every * np.arange(1, n + 1), np.asarray(forces, float)
    if case == "2d2":
        sel, co = t > 8.0, 2.0 / (FLUID_DENSITY * velocity**2 * 2 * CYLINDER_RADIUS)
        rec.update(cd_max=co * forces[sel, 0].max(), cl_max=co * forces[sel, 1].max(),
                   cl_min=co * forces[sel, 1].min())
    elif case == "cfd2":
        rec.update(zip(("drag", "lift"), forces[t > t_end - 1.0].mean(0)))
    else:
        sel = t > t_end - 2.0
        rec["drag"], _, _ = oscillation(t[sel], forces[sel, 0])
        rec["lift_mean"], rec["lift_amplitude"], rec["lift_frequency"] = oscillation(
            t[sel], forces[sel, 1])
    return rec


def _load() -> list:
    return json.load(open(OUT))["records"] if os.path.exists(OUT) else []


def table(records: list[dict]) -> str:
    """One row per run, the reference in the header."""
    from fishjax.validation.channel_cases import CFD2_REFERENCE, CFD3_REFERENCE
    fmt = lambda v, ref: f"{v:.3f} ({v / ref - 1:+.1%})"
    rows = ["Published: 2D-2 peak c_D 3.22-3.24, peak c_L 0.99-1.01 (the errors below against "
            "3.23 and 1.00); CFD2 drag / lift "
            f"{CFD2_REFERENCE['drag']} / {CFD2_REFERENCE['lift']} N/m; CFD3 drag mean "
            f"{CFD3_REFERENCE['drag'][0]} N/m, lift amplitude {CFD3_REFERENCE['lift'][1]} N/m "
            f"at {CFD3_REFERENCE['lift'][2]} Hz.", "",
            "| case | forcing | cells per D | disk shift / scene placement (cells) | CFL "
            "| drag (2D-2: peak c_D) | lift (2D-2: peak c_L; CFD3: amplitude) | wall s |",
            "|---|---|---|---|---|---|---|---|"]
    for r in sorted(records, key=lambda r: (r["case"], r["forcing"], r["cells"], -r["cfl"])):
        where = (f"{r['shift'][0]:g}, {r['shift'][1]:g}" if r["case"] == "2d2"
                 else f"{r['placement']:g}")
        if r["status"] != "ok":
            drag = lift = r["status"]
        elif r["case"] == "2d2":
            drag, lift = fmt(r["cd_max"], 3.23), fmt(r["cl_max"], 1.0)
        elif r["case"] == "cfd2":
            drag = fmt(r["drag"], CFD2_REFERENCE["drag"])
            lift = fmt(r["lift"], CFD2_REFERENCE["lift"])
        else:
            drag = fmt(r["drag"], CFD3_REFERENCE["drag"][0])
            lift = (f"{r['lift_amplitude']:.3g} N/m"
                    + (f" at {r['lift_frequency']:.2f} Hz" if r["lift_amplitude"] > 1 else ""))
        rows.append(f"| {r['case']} | {r['forcing']} | {r['cells']} | {where} | {r['cfl']:g} "
                    f"| {drag} | {lift} | {r['wall_s']:.0f} |")
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--table", action="store_true", help="only redraw the table")
    args = ap.parse_args()
    if not args.table:
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
        for case, cells, shift, placement, cfl in RUNS:
            for forcing in FORCINGS:
                if (case, forcing, cells, shift, placement, cfl) in {key(r) for r in _load()}:
                    continue
                rec = run(case, forcing, cells, shift, placement, cfl)
                print(json.dumps(rec), flush=True)
                os.makedirs(os.path.dirname(OUT), exist_ok=True)
                json.dump({"records": _load() + [rec],
                           "measured": time.strftime("%Y-%m-%d")}, open(OUT, "w"), indent=1)
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section
    write_readme_section("grid-forcing", table(_load()))


if __name__ == "__main__":
    main()
