"""Pictures of a swimming run file: the wake with the body, and the trajectories."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np


def plot_swim(path: str, out_prefix: str | None = None, snapshot: int = -1) -> list[str]:
    """PNGs of a run file: the wake (vorticity snapshot ``snapshot``, the last by default,
    with the body) and the CoM, head and tail trajectories."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_prefix = out_prefix or os.path.splitext(path)[0]
    with h5py.File(path, "r") as f:
        cfg = json.loads(f.attrs["config_json"])
        w = f["snapshots/vorticity"][snapshot]
        x = f["snapshots/x"][snapshot]
        x0 = f["snapshots/frame_x0"][snapshot]
        ts = f["snapshots/t"][snapshot]
        com, head, tail = (f[f"series/{k}"][...] for k in ("com", "head", "tail"))
    lx, ly = cfg["box"]
    lim = float(np.percentile(np.abs(w), 99.5)) or 1.0
    fig, ax = plt.subplots(figsize=(8, 8 * ly / lx + 0.6))
    im = ax.imshow(w.T, origin="lower", extent=(x0[0], x0[0] + lx, x0[1], x0[1] + ly),
                   cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(im, ax=ax, shrink=0.8, label="vorticity (U_c / L; clipped at its 99.5th percentile)")
    xb = x0 + np.mod(x - x0, [lx, ly])
    ax.plot(xb[:, 0], xb[:, 1], ".", color="k", ms=1.5)
    ax.set(title=f"vorticity at t = {ts:.2f}, alpha0 = {cfg['alpha0']}, beta = {cfg['beta']}, "
                 f"Re = {cfg['re']:g}", xlabel="x / L", ylabel="y / L", aspect="equal")
    fig.tight_layout()
    wake = out_prefix + "_wake.png"
    fig.savefig(wake, dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    for arr, lab in ((com, "centre of mass"), (head, "head"), (tail, "tail")):
        ax.plot(arr[:, 0], arr[:, 1], lw=1 if lab != "centre of mass" else 2, label=lab)
    ax.set(xlabel="x / L", ylabel="y / L", aspect="equal",
           title=f"trajectories, t = 0 to {float(ts):.2f} (L / U_c)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    traj = out_prefix + "_trajectory.png"
    fig.savefig(traj, dpi=120)
    plt.close(fig)
    return [wake, traj]
