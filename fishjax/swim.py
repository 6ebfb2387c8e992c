"""Free-swimming and fixed-bias scenes: build, preflight, run in chunks, write HDF5.

A :class:`SwimSetup` holds every user-facing parameter of a run (``fishjax swim`` flags
or a TOML file map onto its fields one to one). :func:`run_swim` runs it chunk by chunk
with a progress bar, appending time series and snapshots to an HDF5 file as it goes, so
an interrupted run keeps what it finished and can be continued with ``restart``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings

import h5py
import jax
import jax.numpy as jnp
import numpy as np

from . import fluid
from .actuation import Actuation
from .beam import BeamGeometry, make_beam_mesh
from .coupling import (SwimmerConfig, SwimParams, SwimState, init_swim_state,
                       make_swim_step, observe, swim_check)
from .diagnostics import vorticity
from .io import label
from .grid import Grid, _require
from .kernels import KERNELS
from .material import Material
from .params import allowed_range, check_number, check_range
from .rollout import Status, describe, jit_rollout, rollout
from .solid import max_frequency
from .solid_update import SOLID_UPDATES, Explicit, ImplicitCG, from_name


@dataclasses.dataclass
class SwimSetup:
    """Every parameter of a swimming run (defaults: the seed's Fig. 3 swimmer, [S]/[R]).

    Physics: `re` (500 [S]), `G` (1e3 [S]), `K0` (1e4 [S]), `alpha0` (0.15 [S]), `beta`
    (bias; alpha_R = alpha0 + beta/2, alpha_L = alpha0 - beta/2 with the envelope shift of
    [S] eq. 8, see :meth:`alphas`),
    `period` T (2 [S]), `first_face` that contracts (``"left"`` [S], or ``"right"``: the
    mirror start), `delta` (0.4 [S]), `thickness` h (0.05 [R]; the seed's midline
    implies about 0.03, docs/free_swimming.md; use 108 cells per length with it).
    Numerics: `cells_per_length` (1/h_E, 64 [R]: passes the quasi-static bending check,
    docs/validation.md), `box` (lx, ly) in body lengths, `kernel`, `solid_update`
    (``"implicit"`` [R], or ``"explicit"``: :class:`~fishjax.coupling.SwimmerConfig`),
    `cg_iterations` (``None``: :func:`cg_iterations_for` the time step), `dt` (``None``:
    :func:`default_dt`), `dtype`, fringe `fringe_width` (fraction) and `fringe_strength`.
    Run: `t_end` (>= `snapshot_every`; the run ends at the multiple of `snapshot_every`
    nearest to it), `snapshot_every` (time between vorticity snapshots), `chunk` (time per
    rollout chunk, the resolution of the time series), `out` (HDF5 path).
    """

    re: float = 500.0
    G: float = 1e3
    K0: float = 1e4
    alpha0: float = 0.15
    beta: float = 0.0
    period: float = 2.0
    first_face: str = "left"
    delta: float = 0.4
    thickness: float = 0.05
    cells_per_length: int = 64
    box: tuple = (4.0, 2.0)
    kernel: str = "peskin4"
    solid_update: str = "implicit"
    cg_iterations: int | None = None
    dt: float | None = None
    dtype: str = "float32"
    fringe_width: float = 0.1
    fringe_strength: float = 20.0
    t_end: float = 10.0
    snapshot_every: float = 0.5
    chunk: float = 0.02
    out: str = "fishjax-out/swim.h5"

    def check(self) -> None:
        """Raise ``ValueError`` naming the first field outside its allowed range (by the
        name the user gave it), before anything is built or compiled."""
        for name, kind, lo, hi, bounds in _RANGES:
            value = getattr(self, name)
            if value is None and name in ("dt", "cg_iterations"):
                continue
            if kind is str:
                ok = isinstance(value, str) and (value in lo if lo else bool(value))
                _require(ok, name, f"one of {lo}" if lo else "a file path", value)
            else:
                check_number(name, value, lo, hi, bounds, integer=kind is int)
        _require(isinstance(self.box, (tuple, list)) and len(self.box) == 2, "box",
                 "two lengths (lx, ly)", self.box)
        for length in self.box:
            _require(isinstance(length, (int, float)) and not isinstance(length, bool), "box",
                     "two positive numbers", self.box)
            check_range("box", float(length), lo=self.thickness, lo_open=True,
                        allowed=f"two lengths > thickness ({self.thickness:g})")

    def alphas(self) -> tuple[float, float]:
        """(alpha_L, alpha_R) from alpha0 and beta by the seed's split with its envelope
        shift (:func:`fishjax.controller.split_bias`; no alpha_max in free swimming): a side
        that would go below zero is set to 0 and the other to |beta| ([S] eq. 8, S7)."""
        from .controller import split_bias

        a_l, a_r = split_bias(self.alpha0, self.beta, 1.0)   # float32 unless x64 is on
        return float(a_l), float(a_r)


#: What each :class:`SwimSetup` field means, for the command line's help (units: body
#: length L, velocity U_c, time L/U_c, stress rho_f U_c^2).
FIELD_HELP = {
    "re": "Reynolds number", "G": "shear modulus", "K0": "bulk-like modulus",
    "alpha0": "contraction amplitude of the active faces",
    "beta": "left/right bias: alpha_R = alpha0 + beta/2, alpha_L = alpha0 - beta/2",
    "period": "actuation period T", "first_face": "the face that contracts first",
    "delta": "active length (L)", "thickness": "beam thickness h (L; the seed does not state it)",
    "cells_per_length": "grid cells per body length, 1/h_E", "box": "box size LX LY (L)",
    "kernel": "Eulerian-Lagrangian transfer kernel",
    "solid_update": "solid sub-problem of the coupled step",
    "cg_iterations": "CG iterations of implicit-cg, by default from dt",
    "dt": "time step, by default from the solid's highest frequency within the flow's limits",
    "dtype": "floating-point precision", "fringe_width": "fringe width (fraction of the box)",
    "fringe_strength": "fringe relaxation rate (1/time)", "t_end": "run length",
    "snapshot_every": "time between vorticity snapshots",
    "chunk": "time between time-series samples", "out": "HDF5 output file",
}


def field_help(name: str) -> str:
    """``meaning (default D; allowed)`` for a :class:`SwimSetup` field."""
    default = {f.name: f.default for f in dataclasses.fields(SwimSetup)}[name]
    rng = {r[0]: r[1:] for r in _RANGES}.get(name)
    if rng is None:
        allowed = "two lengths > thickness" if name == "box" else None
    elif rng[0] is str:
        allowed = f"one of {', '.join(rng[1])}" if rng[1] else None
    else:
        allowed = ("an integer " if rng[0] is int else "") + allowed_range(*rng[1:])
    shown = " ".join(f"{v:g}" for v in default) if isinstance(default, tuple) else default
    parts = ([] if default is None else [f"default {shown}"]) + ([allowed] if allowed else [])
    return f"{FIELD_HELP[name]} ({'; '.join(parts)})"


#: Allowed values of the fields of :class:`SwimSetup`: (name, type, lo or the choices, hi,
#: which ends are closed). Geometry that depends on other fields (delta, the head) is
#: checked by :class:`~fishjax.beam.BeamGeometry`.
_RANGES = (("re", float, 0, None, "()"), ("G", float, 0, None, "()"),
           ("K0", float, 0, None, "[]"), ("alpha0", float, 0, 1, "[)"),
           ("beta", float, -1, 1, "()"), ("period", float, 0, None, "()"),
           ("first_face", str, ("left", "right"), None, ""),
           ("delta", float, 0, 0.9, "(]"), ("thickness", float, 0, 1, "()"),
           ("cells_per_length", int, 8, None, "[]"),
           ("kernel", str, tuple(KERNELS), None, ""),
           ("solid_update", str, SOLID_UPDATES, None, ""),
           ("cg_iterations", int, 1, None, "[]"), ("dt", float, 0, None, "()"),
           ("dtype", str, ("float32", "float64"), None, ""),
           ("fringe_width", float, 0, 0.5, "()"),
           ("fringe_strength", float, 0, None, "()"), ("t_end", float, 0, None, "()"),
           ("snapshot_every", float, 0, None, "()"), ("chunk", float, 0, None, "()"),
           ("out", str, None, None, ""))


def build(setup: SwimSetup):
    """``(config, params)`` of a setup; raises ``ValueError`` on bad input."""
    setup.check()
    n = setup.cells_per_length
    lx, ly = setup.box
    grid = Grid(int(round(lx * n / 2)) * 2, int(round(ly * n / 2)) * 2, float(lx), float(ly))
    geom = BeamGeometry(thickness=setup.thickness, delta=setup.delta)
    n_across = max(int(np.ceil(geom.thickness / geom.decay - 1e-9)),
                   int(round(geom.thickness * n / 0.8)))
    mesh = make_beam_mesh(geom, int(round(1.25 * n)), n_across)
    fringe = fluid.Fringe(width=setup.fringe_width, strength=setup.fringe_strength)
    update = from_name(setup.solid_update, 1)     # the CG count is set below, from dt
    config = SwimmerConfig(flow=fluid.FlowConfig(grid, viscous="explicit", fringe=fringe),
                           mesh=mesh, actuation=Actuation("sinusoidal", setup.period,
                                                          setup.first_face),
                           kernel=setup.kernel, solid_update=update)
    omega = max_frequency(mesh, Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0)))
    dt = setup.dt
    if dt is None:
        dt = default_dt(config, setup.re, setup.G, setup.K0, omega)
    if isinstance(update, ImplicitCG):
        n_cg = setup.cg_iterations
        config = dataclasses.replace(config, solid_update=ImplicitCG(
            cg_iterations_for(dt * omega) if n_cg is None else n_cg))
    al, ar = setup.alphas()
    params = SwimParams(re=jnp.asarray(setup.re), dt=jnp.asarray(dt),
                        material=Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0)),
                        alpha_l=jnp.asarray(al), alpha_r=jnp.asarray(ar))
    return config, params


#: Largest ``dt * omega_max`` the preflight allows for the explicit coupled step at
#: ``G <= ELASTIC_G_REF``. Measured (benchmarks/stability.py, h_E = 1/64): the smallest limit
#: over G in {1e2, 1e3} x K0 in {1e3, 1e4, 1e5} is 0.54 (G = 1e3, K0 = 1e3); the seed's
#: G = 1e3, K0 = 1e4 is stable at 0.6 and unstable at 0.87 in float64; G = 1e2 reaches the
#: solid-only limit sqrt(2).
ELASTIC_DT_OMEGA = 0.55
#: Above this shear modulus the coupled limit falls faster than 1/omega_max (G = 1e4 is
#: unstable even at dt omega_max = 0.15); the preflight then scales its bound by
#: ``ELASTIC_G_REF / G``, a conservative guess between the measured points.
ELASTIC_G_REF = 1e3
#: Above this Reynolds number less viscous damping lowers the limit (measured over t <= 1:
#: 1.36 at Re = 50, 0.87 at 500, 0.46 at 5000, where even 0.42 diverges by t = 1.8); the
#: bound is scaled by ``sqrt(ELASTIC_RE_REF / Re)``, steeper than the measured trend.
ELASTIC_RE_REF = 500.0


def elastic_dt_omega(G: float, re: float) -> float:
    """The preflight's largest ``dt * omega_max`` for shear modulus G and Reynolds number
    Re (see ELASTIC_DT_OMEGA, ELASTIC_G_REF, ELASTIC_RE_REF; benchmarks/stability.py)."""
    return (ELASTIC_DT_OMEGA * min(1.0, ELASTIC_G_REF / G)
            * min(1.0, (ELASTIC_RE_REF / re) ** 0.5))


#: ``dt * omega_max`` of the default time step with the implicit solid update. Measured
#: (benchmarks/work_precision.py, seed's swimmer, h_E = 1/64, float64): the mean strain
#: energy is within 2% of its plateau for dt omega_max in [7.4, 14.7] and rises 5% at 29;
#: below it the body's sub-kernel modes are no longer damped (+7% at 3.7, +14% at 1.8).
IMPLICIT_DT_OMEGA = 8.0
#: Below this ``dt * omega_max`` the implicit update leaves sub-kernel modes alive; the
#: preflight warns.
IMPLICIT_MIN_DT_OMEGA = 4.0
#: Conjugate-gradient iterations per unit of ``dt * omega_max`` (the system
#: ``I + dt^2 K`` has condition number ``1 + (dt omega_max)^2``). Measured: at 7.4, 12
#: iterations agree with 25 to 0.2% in E and 6 are 45% off; at 14.7, 25 agree with 50 to
#: 0.1% in E but not in U (19%), so 3 per unit.
CG_PER_DT_OMEGA = 3.0


def cg_iterations_for(dt_omega: float) -> int:
    """Conjugate-gradient iterations for the implicit solid update at ``dt * omega_max``:
    ``max(8, ceil(CG_PER_DT_OMEGA * dt omega_max))``."""
    return max(8, int(np.ceil(CG_PER_DT_OMEGA * dt_omega)))


def stable_dt(config: SwimmerConfig, re: float, G: float, K0: float, u_max: float = 1.0,
              omega: float | None = None) -> float:
    """Preflight estimate of the largest stable dt of the coupled step: the smallest of
    the advective limit ``0.3 h / u_max``, the explicit-viscosity limit ``Re h^2 / 8`` and,
    for the explicit solid update only, the elastic limit ``elastic_dt_omega(G, Re) /
    omega_max`` (``omega``: the lumped-mass beam's highest frequency, found by power
    iteration when not given). The implicit updates are stable for any dt on the solid
    side."""
    dt = fluid.stable_dt(config.flow, umax=u_max, re=re, cfl=0.3)
    if isinstance(config.solid_update, Explicit):
        if omega is None:
            omega = max_frequency(config.mesh, Material(G=jnp.asarray(G), K0=jnp.asarray(K0)))
        dt = min(dt, elastic_dt_omega(G, re) / omega)
    return dt


def default_dt(config: SwimmerConfig, re: float, G: float, K0: float, omega: float) -> float:
    """The time step a run gets when none is given: ``0.8 x`` :func:`stable_dt` for the
    explicit solid update; for the implicit ones ``IMPLICIT_DT_OMEGA / omega_max``, at
    most ``0.8 x`` the flow's limits. The implicit updates are stable far above it (up to
    the flow's limits), but the coupling's splitting error in U grows with dt
    (benchmarks/coupled_step.py: at h_E = 1/64, U -24% at dt = 1e-3, -62% at 2e-3 against
    dt = 2.5e-4), and below it the body's sub-kernel modes are no longer damped."""
    limit = 0.8 * stable_dt(config, re, G, K0, omega=omega)
    return limit if isinstance(config.solid_update, Explicit) else min(limit, IMPLICIT_DT_OMEGA / omega)


#: Fewest grid cells across the thickness at which the coupled body reaches its solid-only
#: curvature within 5% in quiescent fluid (both kernels; benchmarks/coupled_bending.py).
MIN_CELLS_ACROSS = 3.2


def preflight(setup: SwimSetup, config: SwimmerConfig, params: SwimParams, strict=True):
    """Raise ``ValueError`` (``strict``) or warn when dt exceeds the stable estimate; warn
    when the grid has fewer than :data:`MIN_CELLS_ACROSS` cells across the thickness, and,
    with the implicit solid update, when ``dt omega_max < IMPLICIT_MIN_DT_OMEGA`` or
    `cg_iterations` is below :func:`cg_iterations_for` it."""
    across = setup.thickness * setup.cells_per_length
    if across < MIN_CELLS_ACROSS - 1e-9:
        need = int(np.ceil(MIN_CELLS_ACROSS / setup.thickness / 2)) * 2
        warnings.warn(f"cells_per_length = {setup.cells_per_length} gives {across:.2g} cells across "
                      f"the thickness h = {setup.thickness:g}; the body bends as the muscle model "
                      f"says only from {MIN_CELLS_ACROSS} (cells_per_length >= {need})")
    omega = max_frequency(config.mesh, Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0)))
    limit = stable_dt(config, setup.re, setup.G, setup.K0, omega=omega)
    dt = float(params.dt)
    if not isinstance(config.solid_update, Explicit):
        if dt * omega < IMPLICIT_MIN_DT_OMEGA:
            warnings.warn(f"dt = {dt:.3g} gives dt omega_max = {dt * omega:.2g} < "
                          f"{IMPLICIT_MIN_DT_OMEGA:g}: the implicit solid update no longer damps "
                          f"the body's sub-kernel modes and the strain energy carries them "
                          f"(+7% at 3.7, docs/method.md 3.4); dt >= {IMPLICIT_MIN_DT_OMEGA / omega:.3g} "
                          f"is better")
    if isinstance(config.solid_update, ImplicitCG):
        need = cg_iterations_for(dt * omega)
        if config.solid_update.iterations < need:
            warnings.warn(f"cg_iterations = {config.solid_update.iterations} is below the {need} that "
                          f"dt omega_max = {dt * omega:.2g} needs; the solid update is not converged")
    if dt > limit:
        msg = (f"dt = {dt:.3g} is above the estimated stable limit {limit:.3g} of this scene "
               f"(CFL and viscous limits, and elastic 1/omega_max for the explicit solid "
               f"update); lower dt or pass "
               f"--allow-unstable-dt to run anyway")
        if strict:
            raise ValueError(msg)
        warnings.warn(msg)
    return limit


# --------------------------------------------------------------------------------------
# HDF5: series appended per chunk, snapshots, and the full state for restarts.
# --------------------------------------------------------------------------------------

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


def _append(group, name, arr, info=None):
    arr = np.asarray(arr)
    if name not in group:
        d = group.create_dataset(name, data=arr, maxshape=(None,) + arr.shape[1:],
                                 chunks=(max(1, min(len(arr), 256)),) + arr.shape[1:])
        if info is not None:
            label(d, *info)
    else:
        d = group[name]
        d.resize(d.shape[0] + len(arr), axis=0)
        d[-len(arr):] = arr


def _leaf_names(tree) -> list[str]:
    """Dataset names of a pytree's leaves from their paths, e.g. ``state.flow.u``."""
    paths = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [jax.tree_util.keystr(p, simple=True, separator=".") for p, _ in paths]


def _save_state(f, state: SwimState, status: Status):
    """The full state for a restart, one dataset per leaf named by its path
    (``state.flow.u``, ``state.x``, ..., ``status.code``)."""
    if "state" in f:
        del f["state"]
    g = f.create_group("state")
    tree = {"state": state, "status": status}
    for name, leaf in zip(_leaf_names(tree), jax.tree.leaves(tree)):
        g.create_dataset(name, data=np.asarray(leaf))


def load_state(path, config: SwimmerConfig, params: SwimParams):
    """The last saved :class:`SwimState` and :class:`Status` of a run file."""
    template = {"state": init_swim_state(config, params), "status": Status.healthy()}
    names = _leaf_names(template)
    want, treedef = jax.tree.flatten(template)
    with h5py.File(path, "r") as f:
        g = f["state"]
        leaves = [g[n][...] if n in g else None for n in names]
    if any(a is None or a.shape != b.shape for a, b in zip(leaves, want)):
        raise ValueError(f"restart must hold a state of this scene; {path} does not (saved by "
                         f"another version or for another grid or body)")
    tree = jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves])
    return tree["state"], tree["status"]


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
    names = {f.name for f in dataclasses.fields(SwimSetup)}
    cfg["box"] = tuple(cfg["box"])
    return SwimSetup(**{k: v for k, v in cfg.items() if k in names})


def _continue(setup: SwimSetup, restart: str) -> SwimSetup:
    """The stored setup of ``restart`` with `setup`'s run length and output; ``ValueError``
    naming both values when `setup` asks for anything else to change (``dt = None`` asks
    for nothing)."""
    stored = stored_setup(restart)
    for f in dataclasses.fields(SwimSetup):
        new, old = getattr(setup, f.name), getattr(stored, f.name)
        if f.name in RESTART_MAY_CHANGE or (f.name in ("dt", "cg_iterations") and new is None):
            continue
        if (tuple(new) if f.name == "box" else new) != old:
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
            f.attrs["fishjax_version"] = _version()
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
                _append(series, k, obs[k], SERIES_INFO[k])
            for k, v in (("t", state.flow.n * params.dt), ("vorticity", vorticity(state.flow.u, grid)),
                         ("x", state.x), ("frame_x0", state.flow.x0)):
                _append(snaps, k, np.asarray(v)[None], SNAPSHOT_INFO[k])
            _save_state(f, state, status)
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


def _version():
    from . import __version__
    return __version__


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
    cfg["box"] = tuple(cfg["box"])
    setup = SwimSetup(**cfg)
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
