"""A swimming run and its HDF5 file: :func:`run_swim` runs a :class:`~fishjax.scene.SwimSetup`
chunk by chunk with a progress bar, appending time series and snapshots to the file as it
goes, so an interrupted run keeps what it finished and can be continued with ``restart``
(the stored setup is checked, and a different one refused, before anything compiles).
"""

from __future__ import annotations

import dataclasses
import json
import os

import h5py
import jax
import numpy as np

from .analysis import swim_metrics
from .coupling import (SwimmerConfig, SwimParams, SwimState, init_swim_state,
                       make_swim_step, observe, swim_check)
from .diagnostics import vorticity
from .io import VERSION, append_rows, label, load_tree, save_tree
from .params import check_range
from .runner import Status, describe, jit_rollout, rollout
from .scene import SwimSetup, build, preflight, setup_from_dict


#: Every time series of a run file: name -> (dimension labels, units, meaning), in
#: fishjax's units (lengths in body lengths L, velocities in U_c, time in L/U_c, stresses
#: in rho_f U_c^2, energies per unit depth in rho_f U_c^2 L^2); written as the datasets'
#: ``dims`` labels and ``units``/``description`` attributes.
SERIES_INFO = {
    "t": (("t",), "L/U_c", "time of the sample"),
    "com": (("t", "xy"), "L", "centre of mass (x, y) in the lab frame"),
    "u_com": (("t", "xy"), "U_c", "centre-of-mass velocity"),
    "head": (("t", "xy"), "L", "mean position of the head face"),
    "tail": (("t", "xy"), "L", "mean position of the tail face"),
    "strain_energy": (("t",), "rho_f U_c^2 L^2", "the seed's strain energy E (eq. 14)"),
    "power": (("t",), "rho_f U_c^3 L", "multiplier power at the body's velocity, sum lam . V dV"),
    "work": (("t",), "rho_f U_c^2 L^2", "time integral of power"),
    "work_pos": (("t",), "rho_f U_c^2 L^2", "time integral of the positive part of power"),
    "work_fluid": (("t",), "rho_f U_c^2 L^2", "work of the multiplier on the fluid, int sum lam . I[u] dV dt"),
    "strain_integral": (("t",), "rho_f U_c^2 L^2 L/U_c", "time integral of strain_energy"),
    "solve_residual": (("t",), "1", "largest relative residual of the solid solve so far"),
    "fluid_momentum": (("t", "xy"), "rho_f U_c L^2", "total momentum of the box's fluid"),
    "kinetic_energy": (("t",), "rho_f U_c^2 L^2", "kinetic energy of the box's fluid"),
    "j_min": (("t",), "1", "smallest element Jacobian det F"),
    "cfl": (("t",), "1", "largest |u - U| dt / h"),
}
SERIES = tuple(SERIES_INFO)
#: The snapshot datasets: name -> (dimension labels, units, meaning).
SNAPSHOT_INFO = {
    "t": (("snapshot",), "L/U_c", "time of the snapshot"),
    "vorticity": (("snapshot", "x", "y"), "U_c/L", "vorticity at the cell centres, grid frame"),
    "x": (("snapshot", "node", "xy"), "L", "FE node positions, lab frame"),
    "frame_x0": (("snapshot", "xy"), "L", "lab position of the grid's node (0, 0)"),
}


def load_state(path, config: SwimmerConfig, params: SwimParams):
    """The last saved :class:`SwimState` and :class:`Status` of a run file."""
    template = {"state": init_swim_state(config, params), "status": Status.healthy()}
    with h5py.File(path, "r") as f:
        return tuple(load_tree(f["state"], template, f"restart ({path})").values())


#: The fields a restart may change: how long the run goes on, and where it writes.
RESTART_MAY_CHANGE = ("t_end", "out")


def stored_setup(path: str) -> SwimSetup:
    """The :class:`SwimSetup` a run file was written with; ``ValueError`` for a file that
    is missing, unreadable or not a ``fishjax swim`` run file."""
    try:
        with h5py.File(path, "r") as f:
            cfg = json.loads(f.attrs["config_json"])
            f["state"]
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"restart must be a fishjax swim run file; got {path!r} ({e})") from None
    return setup_from_dict(cfg)


def _continue(setup: SwimSetup, restart: str) -> SwimSetup:
    """The stored setup of ``restart`` with `setup`'s run length and output; ``ValueError``
    naming both values when `setup` asks for anything else to change (``dt = None`` asks
    for nothing)."""
    stored = stored_setup(restart)
    for f in dataclasses.fields(SwimSetup):
        new, old = getattr(setup, f.name), getattr(stored, f.name)
        if f.name in RESTART_MAY_CHANGE or (f.name in ("dt", "cg_iterations") and new is None):
            continue
        if (tuple(new) if f.name in ("box", "coupling_stride") else new) != old:
            raise ValueError(f"{f.name} = {new!r} differs from {old!r} stored in {restart}; a "
                             f"restart continues the stored run (only {', '.join(RESTART_MAY_CHANGE)} "
                             f"may change)")
    return dataclasses.replace(stored, t_end=setup.t_end, out=setup.out)


def _writable(path: str, overwrite: bool) -> None:
    """Refuse an existing `path` unless `overwrite`; refuse an unwritable folder."""
    if os.path.exists(path) and not overwrite:
        raise ValueError(f"out must be a new file; {path!r} exists (pass --overwrite to "
                         f"replace it, or --restart {path} to continue it)")
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as e:
        raise ValueError(f"out must be in a writable folder; got {path!r} ({e})") from None
    if not os.access(folder, os.W_OK):
        raise ValueError(f"out must be in a writable folder; got {path!r}")


def run_swim(setup: SwimSetup, restart: str | None = None, progress: bool = True,
             strict_dt: bool = True, overwrite: bool = False) -> dict:
    """Run a swimming scene and write ``setup.out`` (HDF5); returns the summary dict.

    With ``restart`` (a run file) the run continues from its last snapshot with the
    parameters stored there (:func:`stored_setup`); `setup` may change only
    :data:`RESTART_MAY_CHANGE`. It writes into ``setup.out``: the restart file itself, or
    a copy of it at a new path. An existing ``setup.out`` is never replaced unless
    ``overwrite`` (or it is the file being continued). Every refusal comes before anything
    is compiled or written."""
    from tqdm import tqdm

    setup.check()
    if restart:
        setup = _continue(setup, restart)
    check_range("t_end", setup.t_end, lo=setup.snapshot_every,
                allowed=f">= snapshot_every ({setup.snapshot_every})")
    same_file = bool(restart) and os.path.abspath(restart) == os.path.abspath(setup.out)
    if not same_file:
        _writable(setup.out, overwrite)
    config, params = build(setup)
    preflight(setup, config, params, strict=strict_dt)
    dt = float(params.dt)
    per_snap = max(1, int(round(setup.snapshot_every / setup.chunk)))
    every = max(1, int(round(setup.snapshot_every / (per_snap * dt))))
    n_snaps = max(1, int(round(setup.t_end / setup.snapshot_every)))
    step = make_swim_step(config)
    advance = jit_rollout(lambda s, st: rollout(step, s, params, per_snap, every, observe(config),
                                            swim_check(config), st))
    grid = config.flow.grid
    cfg = dataclasses.asdict(setup)
    cfg["dt"] = dt
    if restart:
        state, status = load_state(restart, config, params)
        state = jax.tree.map(lambda a, b: a.astype(b.dtype),
                             state, init_swim_state(config, params, dtype=setup.dtype))
        if not same_file:
            import shutil
            shutil.copyfile(restart, setup.out)
    else:
        state, status = init_swim_state(config, params, dtype=setup.dtype), Status.healthy()
        with h5py.File(setup.out, "w") as f:
            f.attrs["fishjax_version"] = VERSION
            label(f.create_dataset("mesh_X", data=config.mesh.X), ("node", "xy"), "L",
                  "reference FE node positions (head at the origin, facing +x)")
            label(f.create_dataset("mesh_area", data=config.mesh.area), ("node",), "L^2",
                  "lumped nodal areas")
    with h5py.File(setup.out, "a") as f:                 # a restart records its new run length
        f.attrs["config_json"] = json.dumps(cfg)
        for k, v in cfg.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, (tuple, list)) or v is None else v
    done = int(state.flow.n) // (per_snap * every)
    with h5py.File(setup.out, "a") as f:
        series = f.require_group("series")
        snaps = f.require_group("snapshots")
        bar = tqdm(total=n_snaps, initial=done, desc="swim", unit="snapshot", disable=not progress)
        for _ in range(done, n_snaps):
            state, status, obs = advance(state, status)
            for k in SERIES:
                append_rows(series, k, obs[k], SERIES_INFO[k])
            for k, v in (("t", state.flow.n * params.dt), ("vorticity", vorticity(state.flow.u, grid)),
                         ("x", state.x), ("frame_x0", state.flow.x0)):
                append_rows(snaps, k, np.asarray(v)[None], SNAPSHOT_INFO[k])
            save_tree(f, "state", {"state": state, "status": status})
            f.attrs["status"] = describe(status, dt)
            f.flush()
            bar.update(1)
            bar.set_postfix(t=f"{float(obs['t'][-1]):.2f}", status=describe(status))
            if bool(status.failed):
                break
        bar.close()
        summary = swim_metrics({k: series[k][...] for k in SERIES}, setup.period)
        summary["status"] = describe(status, dt)
        summary["dt"] = dt
        f.attrs["summary_json"] = json.dumps(summary)
    return summary
