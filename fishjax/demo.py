"""The flow demo: a double shear layer rolling up (Bell, Colella & Glaz 1989).

Box [0, 1]^2, u = tanh(rho (y - 1/4)) for y <= 1/2 and tanh(rho (3/4 - y)) above,
v = delta sin(2 pi (x + 1/4)), with rho = 30, delta = 0.05, Re = 1e4 (Bell, Colella & Glaz 1989; Minion & Brown 1997).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from . import fluid
from .diagnostics import flow_check, kinetic_energy, max_divergence, vorticity
from .grid import Grid, _require
from .io import write_series
from .params import check_positive
from .runner import describe, jit_rollout, rollout


def double_shear_layer(grid: Grid, rho: float = 30.0, delta: float = 0.05):
    X, Y = grid.nodes()
    u = np.where(Y <= 0.5, np.tanh(rho * (Y - 0.25)), np.tanh(rho * (0.75 - Y)))
    v = delta * np.sin(2 * np.pi * (X + 0.25))
    return np.stack([u, v])


def run_demo(out_dir="fishjax-out", n: int = 256, t_end: float = 1.0, re: float = 1e4,
             snapshots: int = 20, dtype="float32", progress: bool = True) -> dict:
    """Run the demo and write ``demo.h5`` and ``demo.png`` into ``out_dir``; ``ValueError``
    for ``n`` not an even integer >= 16 or ``t_end`` not a finite number > 0."""
    _require(isinstance(n, int) and n >= 16 and n % 2 == 0, "n", "an even integer >= 16", n)
    check_positive("t_end", t_end)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    grid = Grid(n, n, 1.0, 1.0)
    config = fluid.FlowConfig(grid, advection="skew")
    dt = fluid.stable_dt(config, umax=1.0, re=re, cfl=0.2)
    every = max(1, int(np.ceil(t_end / snapshots / dt)))
    dt = t_end / (every * snapshots)
    params = fluid.FlowParams(re=jnp.asarray(re, dtype), dt=jnp.asarray(dt, dtype))
    state = fluid.init_flow_state(config, jnp.asarray(double_shear_layer(grid), dtype), params)
    step = fluid.make_flow_step(config)
    observe = lambda s, p: {"vorticity": vorticity(s.u, grid),
                            "kinetic_energy": kinetic_energy(s.u, grid),
                            "max_divergence": max_divergence(s.u, grid)}
    chunk = jit_rollout(lambda s, st: rollout(step, s, params, 1, every, observe,
                                          flow_check(grid), st))
    status, frames = None, []
    for _ in tqdm(range(snapshots), desc="double shear layer", disable=not progress):
        state, status, obs = chunk(state, status)
        frames.append(jax.tree.map(lambda a: np.asarray(a[0]), obs))
    series = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
    time = dt * every * np.arange(1, snapshots + 1)
    os.makedirs(out_dir, exist_ok=True)
    h5 = os.path.join(out_dir, "demo.h5")
    cfg = {"scene": "double-shear-layer", "nx": n, "ny": n, "lx": 1.0, "ly": 1.0, "re": re,
           "dt": dt, "t_end": t_end, "rho": 30.0, "delta": 0.05, "dtype": dtype,
           "status": describe(status, dt)}
    write_series(h5, cfg, time, series)
    png = os.path.join(out_dir, "demo.png")
    w = series["vorticity"][-1]
    lim = float(np.percentile(np.abs(w), 99.5))
    fig, ax = plt.subplots(figsize=(5, 4.4))
    im = ax.imshow(w.T, origin="lower", extent=(0, 1, 0, 1), cmap="RdBu_r", vmin=-lim, vmax=lim)
    ax.set(title=f"double shear layer, vorticity at t = {t_end:g} ({n}x{n}, Re = {re:g})",
           xlabel="x", ylabel="y")
    ax.title.set_fontsize(9)
    fig.colorbar(im, ax=ax, shrink=0.85)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return {"h5": h5, "png": png, "status": describe(status, dt),
            "kinetic_energy_ratio": float(series["kinetic_energy"][-1] / series["kinetic_energy"][0]),
            "max_divergence": float(series["max_divergence"].max())}
