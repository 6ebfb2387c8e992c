"""Figures of a swimming run: speed, strain energy, cost of transport (:func:`swim_metrics`,
from the time series) and the wake type (:func:`wake_metrics`, from the vorticity
snapshots of a run file)."""

from __future__ import annotations

import json

import h5py
import jax.numpy as jnp
import numpy as np

from .scene import build, setup_from_dict


def swim_metrics(series: dict, period: float, last_periods: int = 2) -> dict:
    """Swimming figures from time series (docs/method.md 3.5, [S] eqs. 13-14):

    - `U`: mean CoM speed over the last ``last_periods`` periods (net displacement / time);
    - `E_mean`: ``(1/t) int E dt``; `P_mean`: ``E_f / t`` with ``E_f = int P_f dt`` the work
      of the multiplier on the fluid; `E_f_body` the same at the body's velocity and
      `interface_loss` ``1 - E_f / E_f_body`` (:class:`~fishjax.coupling.Accumulators`);
    - `path_length` ``d = int |<u>_T| dt`` of the one-period moving average of the CoM
      velocity, and `C_ot = E_f / d`.

    A failed run's frozen tail (repeated times) is ignored; with fewer than two samples
    every figure is NaN. A figure that is undefined (NaN) says why in ``notes``.
    """
    t = np.asarray(series["t"])
    n = len(t) if len(t) < 2 or np.all(np.diff(t) > 0) else int(np.argmax(np.diff(t) <= 0)) + 1
    series = {k: np.asarray(v)[:n] for k, v in series.items()}   # drop a failed run's frozen tail
    t, com, ucom = series["t"], series["com"], series["u_com"]
    t_end = float(t[-1])
    if n < 2 or t_end <= 0:
        return {"t_end": t_end, **{k: float("nan") for k in (
            "U", "E_mean", "E_f", "E_f_body", "interface_loss", "P_mean", "path_length", "C_ot",
            "work_positive")}, "notes": {"all": "fewer than two samples in the run"}}
    dt_s = float(np.median(np.diff(t)))
    w = max(1, int(round(period / dt_s)))
    out = {"t_end": t_end}
    k = min(len(t) - 1, w * last_periods)
    out["U"] = float(np.linalg.norm(com[-1] - com[-1 - k]) / (t[-1] - t[-1 - k])) if k > 0 else float("nan")
    if len(ucom) >= w:
        kernel = np.ones(w) / w
        avg = np.stack([np.convolve(ucom[:, i], kernel, mode="valid") for i in range(2)], 1)
        d = float(np.sum(np.linalg.norm(avg, axis=1)) * dt_s)
    else:
        d = float("nan")
    ef, ef_body = float(series["work_fluid"][-1]), float(series["work"][-1])
    out.update({"E_mean": float(series["strain_integral"][-1]) / t_end, "E_f": ef,
                "E_f_body": ef_body, "interface_loss": 1 - ef / ef_body if ef_body else float("nan"),
                "P_mean": ef / t_end, "path_length": d,
                "C_ot": ef / d if d and d > 0 else float("nan"),
                "work_positive": float(series["work_pos"][-1])})
    notes = {}
    if len(ucom) < w:
        notes["path_length"] = notes["C_ot"] = (
            f"undefined before one actuation period ({period:g}): the path length follows the "
            f"one-period moving average of the CoM velocity; the run has {t_end:g}")
    elif not d > 0:
        notes["C_ot"] = "undefined: the body did not move (path length 0)"
    if k == 0:
        notes["U"] = "undefined: fewer than two samples"
    if notes:
        out["notes"] = notes
    return out


def last_snapshots(path: str, periods: float = 1.0, fields=("t", "x")):
    """``(setup, config, snapshots)`` of a run file: its :class:`SwimSetup`, the scene
    rebuilt from it, and the snapshot datasets ``fields`` (``t``, ``x``, ``vorticity``,
    ``frame_x0``) of the last ``periods`` actuation periods."""
    with h5py.File(path, "r") as f:
        cfg = json.loads(f.attrs["config_json"])
        t = f["snapshots/t"][...]
        keep = np.nonzero(t > t[-1] - periods * cfg["period"] + 1e-9)[0]
        window = slice(keep[0], keep[-1] + 1)
        snaps = {k: f["snapshots"][k][window] for k in fields}
    setup = setup_from_dict(cfg)
    return setup, build(setup)[0], snaps


def wake_metrics(path: str, periods: float = 1.0, behind=(0.2, 1.2), half_width: float = 0.2) -> dict:
    """Wake type of a run ([S] Fig. 3a; the seed's claim S1, docs/validation.md), from the vorticity
    snapshots of the last ``periods`` periods.

    The velocity is recovered from each snapshot (:func:`~fishjax.diagnostics.velocity_from_vorticity`)
    and sampled in a band behind the tail, ``behind`` body lengths downstream along the
    mean swimming direction ``e`` and ``|lateral| <= half_width``. Returns:

    - `axial_velocity`: the mean of ``u . e`` there. A thrust (reverse von Karman) wake is
      a jet, ``< 0``; a drag wake follows the body, ``> 0``;
    - `vorticity_left`, `vorticity_right`: mean vorticity on the left and right halves of
      the band. A reverse von Karman street has ``left < 0 < right`` (clockwise vortices on
      the swimmer's left), a drag street the opposite;
    - `speed`: the CoM speed over the same window, for scale.
    """
    from .diagnostics import velocity_from_vorticity

    _, config, snaps = last_snapshots(path, periods, ("t", "x", "vorticity", "frame_x0"))
    t, xs, w, x0 = snaps["t"], snaps["x"], snaps["vorticity"], snaps["frame_x0"]
    grid, mesh = config.flow.grid, config.mesh
    head = xs[:, mesh.head_face].mean(1)
    tail = xs[:, mesh.tail_face].mean(1)
    e = (head - tail).mean(0)
    e /= np.linalg.norm(e)
    n = np.array([-e[1], e[0]])                          # the swimmer's left
    d = np.linspace(*behind, 21)
    lat = np.linspace(-half_width, half_width, 17)
    axial, left, right = [], [], []
    for k in range(len(w)):
        u = np.asarray(velocity_from_vorticity(jnp.asarray(w[k]), grid))
        pts = tail[k] - d[:, None, None] * e + lat[None, :, None] * n     # (21, 17, 2)
        sample = lambda f: _bilinear_centres(f, grid, pts - x0[k])
        axial.append(np.mean(sample(u[0]) * e[0] + sample(u[1]) * e[1]))
        om = sample(w[k])
        left.append(om[:, lat > 0].mean())
        right.append(om[:, lat < 0].mean())
    com = np.einsum("tnd,n->td", xs, mesh.area) / mesh.area.sum()
    dt_w = t[-1] - t[0]
    speed = float(np.linalg.norm(com[-1] - com[0]) / dt_w) if dt_w > 0 else float("nan")
    return {"axial_velocity": float(np.mean(axial)), "vorticity_left": float(np.mean(left)),
            "vorticity_right": float(np.mean(right)), "speed": speed,
            "reverse_karman": bool(np.mean(axial) < 0 and np.mean(left) < 0 < np.mean(right))}


def _bilinear_centres(f, grid, q):
    """Periodic bilinear interpolation of a centre field ``f`` (nx, ny) at box coordinates
    ``q`` (..., 2) (relative to the grid origin)."""
    gx = np.mod(q[..., 0] / grid.hx - 0.5, grid.nx)
    gy = np.mod(q[..., 1] / grid.hy - 0.5, grid.ny)
    i, j = np.floor(gx).astype(int), np.floor(gy).astype(int)
    a, b = gx - i, gy - j
    i1, j1 = (i + 1) % grid.nx, (j + 1) % grid.ny
    return ((1 - a) * (1 - b) * f[i, j] + a * (1 - b) * f[i1, j]
            + (1 - a) * b * f[i, j1] + a * b * f[i1, j1])
