"""A swimming scene from its user-level description: the parameters (:class:`SwimSetup`),
the factory that builds the low-level configuration and traced parameters from them
(:func:`build`), the time-step policy (:func:`default_dt`, :func:`stable_dt`) and the
preflight that refuses or warns before anything compiles (:func:`preflight`).

Both the single-run layer (:mod:`fishjax.swim`) and the closed-loop population layer
(:mod:`fishjax.tracking`) build their swimmer here.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax.numpy as jnp
import numpy as np

from . import fluid
from .actuation import Sinusoidal
from .beam import BeamGeometry, make_beam_mesh
from .coupling import SwimmerConfig, SwimParams
from .grid import Grid, _require
from .kernels import KERNELS, kernel_from_name
from .material import Material
from .params import allowed_range, check_dtype, check_number, check_range
from .solid import max_frequency
from .solid_update import SOLID_UPDATES, Explicit, ImplicitCG, from_name


@dataclasses.dataclass
class SwimSetup:
    """Every parameter of a swimming run (defaults: the seed's Fig. 3 swimmer with the
    calibrated thickness, at h_E = 1/192 with the jump-corrected constraint, where U is 3%
    and E 3% from their grid-converged values, [S]/[R]).

    Physics: `re` (500 [S]), `G` (1e3 [S]), `K0` (1e4 [S]), `alpha0` (0.15 [S]), `beta`
    (bias; alpha_R = alpha0 + beta/2, alpha_L = alpha0 - beta/2 with the envelope shift of
    [S] eq. 8, see :meth:`alphas`),
    `period` T (2 [S]), `first_face` that contracts (``"left"`` [S], or ``"right"``: the
    mirror start), `delta` (0.4 [S]), `thickness` h (0.025 [R]: the seed does not state
    it; calibrated against its midline envelope and speeds, docs/free_swimming.md).
    Numerics: `cells_per_length` (1/h_E, 192 [R]: with the bilinear kernel, the
    multiplier at stride 2 x 2 and the jump correction, U -3%, E +3% from the limits of a
    grid study to 1/384, docs/free_swimming.md; without the correction U -9%; the
    cheapest setting that passes the quasi-static bending check, and the coarsest the
    correction takes for this body, is 128: U -6.5%, E +7%), `box` (lx, ly) in body
    lengths, `kernel` (``"bilinear"`` [R]: the fluid sees the body within 0.3 cells of its
    faces, Peskin-4 0.6 cells beyond them, docs/validation.md), `solid_update`
    (``"implicit"`` [R], or ``"explicit"``: :class:`~fishjax.coupling.SwimmerConfig`),
    `cg_iterations` (``None``: :func:`cg_iterations_for` the time step), `tangent_refresh`
    (steps one factorisation of the implicit system serves, ``None``: :func:`refresh_for`
    the time step and omega_max; :class:`~fishjax.solid_update.Implicit`), `coupling_stride` (the
    multiplier on every (stations, nodes)-th node, ``(2, 2)`` [R]; ``(1, 1)``: every node;
    :class:`~fishjax.coupling.SwimmerConfig`), `jump_correction` (``True`` [R]: the
    jump-corrected constraint of :mod:`fishjax.interface`, which needs the bilinear
    kernel, the implicit update, a stride and face rows a cell apart; ``False``: the
    kernel's interpolation, every run before 2026-12-24), `dt` (``None``:
    :func:`default_dt`), `dtype`, fringe `fringe_width` (fraction) and `fringe_strength`.
    Run: `t_end` (>= `snapshot_every`; the run ends at the multiple of `snapshot_every`
    nearest to it), `snapshot_every` (time between vorticity snapshots), `chunk` (time per
    rollout chunk, the resolution of the time series), `out` (HDF5 path).

    ``SwimSetup(**H005)`` is the h = 0.05 swimmer every study before the calibration ran.
    """

    re: float = 500.0
    G: float = 1e3
    K0: float = 1e4
    alpha0: float = 0.15
    beta: float = 0.0
    period: float = 2.0
    first_face: str = "left"
    delta: float = 0.4
    thickness: float = 0.025
    cells_per_length: int = 192
    box: tuple = (4.0, 2.0)
    kernel: str = "bilinear"
    solid_update: str = "implicit"
    cg_iterations: int | None = None
    tangent_refresh: int | None = None
    coupling_stride: tuple = (2, 2)
    jump_correction: bool = True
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
            if value is None and name in ("dt", "cg_iterations", "tangent_refresh"):
                continue
            if kind is str:
                ok = isinstance(value, str) and (value in lo if lo else bool(value))
                _require(ok, name, f"one of {lo}" if lo else "a file path", value)
            else:
                check_number(name, value, lo, hi, bounds, integer=kind is int)
        check_dtype(self.dtype)
        _require(isinstance(self.box, (tuple, list)) and len(self.box) == 2, "box",
                 "two lengths (lx, ly)", self.box)
        for length in self.box:
            _require(isinstance(length, (int, float)) and not isinstance(length, bool), "box",
                     "two positive numbers", self.box)
            check_range("box", float(length), lo=self.thickness, lo_open=True,
                        allowed=f"two lengths > thickness ({self.thickness:g})")
        st = self.coupling_stride
        _require(isinstance(st, (tuple, list)) and len(st) == 2
                 and all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in st),
                 "coupling_stride", "two integers >= 1 (stations, nodes within a station)", st)
        _require(tuple(st) == (1, 1) or self.solid_update == "implicit", "coupling_stride",
                 f"1 1 unless solid_update is implicit (the default 2 2 is the implicit "
                 f"update's; solid_update = {self.solid_update!r} needs coupling_stride 1 1)", st)
        _require(isinstance(self.jump_correction, bool), "jump_correction", "true or false",
                 self.jump_correction)
        _require(not self.jump_correction or (self.kernel == "bilinear" and tuple(st) != (1, 1)
                                              and self.solid_update == "implicit"),
                 "jump_correction", "false unless kernel is bilinear, solid_update implicit "
                 f"and coupling_stride not 1 1 (kernel {self.kernel!r}, solid_update "
                 f"{self.solid_update!r}, coupling_stride {tuple(st)}); set it false for "
                 "those", self.jump_correction)

    def alphas(self) -> tuple[float, float]:
        """(alpha_L, alpha_R) from alpha0 and beta by the seed's split with its envelope
        shift (:func:`fishjax.controller.split_bias`; no alpha_max in free swimming): a side
        that would go below zero is set to 0 and the other to |beta| ([S] eq. 8, S7)."""
        from .controller import split_bias

        a_l, a_r = split_bias(self.alpha0, self.beta, 1.0)   # float32 unless x64 is on
        return float(a_l), float(a_r)


#: The h = 0.05 swimmer at h_E = 1/64 with the Peskin-4 kernel at every node: fishjax's
#: default until the calibrated body replaced it (2026-12-20), and the body of every
#: study and result file written before then unless it says otherwise
#: (``SwimSetup(**H005)``, ``tracking_setup(preset, **H005)``, or ``--config
#: benchmarks/configs/h005.toml``). Its top speed (about 0.05) is a quarter of the
#: calibrated body's, and its U at 1/64 is not grid-converged (docs/free_swimming.md).
H005 = dict(thickness=0.05, cells_per_length=64, kernel="peskin4", coupling_stride=(1, 1),
            jump_correction=False)


#: Fields added after run files were written, with the value every run had before the
#: field existed, where that is not today's default (the multiplier sat on every node, and
#: the constraint was the kernel's interpolation).
BEFORE_FIELD = {"coupling_stride": (1, 1), "jump_correction": False}


def setup_from_dict(cfg: dict) -> SwimSetup:
    """The :class:`SwimSetup` of a stored configuration (a run file's JSON: its pairs come
    back as lists, fields it predates take their values of then (:data:`BEFORE_FIELD`),
    other fields it lacks their defaults, keys that are not fields are dropped)."""
    names = {f.name for f in dataclasses.fields(SwimSetup)}
    cfg = {k: (tuple(v) if k in ("box", "coupling_stride") else v)
           for k, v in {**BEFORE_FIELD, **cfg}.items() if k in names}
    return SwimSetup(**cfg)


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
    "tangent_refresh": "steps one factorisation of the implicit solid system serves, by "
                       "default from dt and the body's stiffest mode",
    "coupling_stride": "the multiplier on every ALONG-th station and WITHIN-th node of a station (1 1: every node)",
    "jump_correction": "hold the body to the flow's velocity corrected for the kink of its "
                       "rows' force (bilinear kernel, a coupling stride)",
    "dt": "time step, by default T / 5000 at a coupling stride, 8 / omega_max with every "
          "node coupled, within the flow's limits (fishjax.scene.default_dt)",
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
        allowed = {"box": "two lengths > thickness",
                   "coupling_stride": "two integers >= 1"}.get(name)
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
           ("cg_iterations", int, 1, None, "[]"), ("tangent_refresh", int, 1, None, "[]"),
           ("dt", float, 0, None, "()"),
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
    update = from_name(setup.solid_update, 1)     # the CG count and refresh: below, from dt
    config = SwimmerConfig(flow=fluid.FlowConfig(grid, viscous="explicit", fringe=fringe),
                           mesh=mesh, actuation=Sinusoidal(setup.period, setup.first_face),
                           kernel=kernel_from_name(setup.kernel), solid_update=update,
                           coupling_stride=tuple(setup.coupling_stride),
                           jump_correction=setup.jump_correction)
    omega = max_frequency(mesh, Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0)))
    dt = setup.dt
    if dt is None:
        dt = default_dt(config, setup.re, setup.G, setup.K0, omega, setup.period)
    if isinstance(update, ImplicitCG):
        n_cg = setup.cg_iterations
        config = dataclasses.replace(config, solid_update=ImplicitCG(
            cg_iterations_for(dt * omega) if n_cg is None else n_cg))
    if update.refresh is not None:
        refresh = setup.tangent_refresh
        config = dataclasses.replace(config, solid_update=dataclasses.replace(
            update, refresh=refresh_for(dt, omega) if refresh is None else refresh))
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
#: Below this ``dt * omega_max`` the implicit update with the multiplier on every node
#: leaves sub-kernel modes alive; the preflight warns. With the multiplier on a subset of
#: the nodes those modes relax instead of being held (docs/method.md 3.4), and a smaller dt
#: is only more accurate: the soft slab of fishjax.validation.fsi_cases (case a, G = 1,
#: stride 2 x 1, 64 cells) is 2.8% off its exact solution at 4 / omega_max and 0.44% at
#: T / 5000 (dt omega_max = 0.12).
IMPLICIT_MIN_DT_OMEGA = 4.0
#: Time (units L/U_c) one factorisation of the implicit system serves by default
#: (:func:`refresh_for`); the preflight warns above twice it. Measured on the seed's
#: swimmer at h_E = 1/64, alpha0 = 0.25 (t = 8, against a factorisation every step): U
#: -0.3% at 0.0052, -0.6% at 0.010, -1.0% at 0.021 (docs/method.md 3.4).
IMPLICIT_REFRESH_TIME = 0.005
#: Steps per factorisation at most ``REFRESH_DT_OMEGA / (dt omega_max)`` by default
#: (:func:`refresh_for`): in the subset scheme the uncoupled nodes have no mass, and the
#: lagged tangent's error there is damped less as ``dt omega_max`` grows. Measured (the
#: default swimmer, benchmarks/coupled_step.py refresh-calibrated and the stability maps,
#: docs/method.md 3.4): runs blew up at ``refresh x dt omega_max`` = 148, 222 (G = 1e4,
#: K0 = 1e3 at dt = 8e-4) and 276 (alpha0 = 0.2, h_E = 1/192, dt = 5e-4) and were clean at
#: 111 and 74 (the first) and 110 (the second).
REFRESH_DT_OMEGA = 100.0
#: The default dt with the multiplier on a subset of the nodes is ``T / STEPS_PER_PERIOD``
#: (:func:`default_dt`; 4e-4 at the seed's T = 2). Measured on the default swimmer
#: (benchmarks/coupled_step.py calibrated, t = 8, U and E over t = 4-8 against dt = 6.25e-5
#: on the same grid): U +1.3% and +1.7% (alpha0 = 0.15, 0.2) at h_E = 1/128, +0.3% and
#: +0.4% at 1/192, E within 0.2%; U +2.2% and +2.6% at dt = 5e-4 at 1/128.
STEPS_PER_PERIOD = 5000
#: The largest ``dt * omega_max`` of that default, for stiff bodies. With one refinement
#: per solve (h_E = 1/128, t = 0-4; benchmarks/coupled_step.py stability-calibrated and
#: docs/method.md 3.4) the nearly incompressible bodies (K0 = 1e5) at G = 100 and 1e3 ran
#: clean up to 87.6, while G = 1e4, K0 = 1e5 is on its edge at 80 (non-finite by t = 0.1
#: in two runs of three, with 1 or 7 steps per factorisation; clean with 2) and clean at
#: 60, so the default and twice it stay at or below 60.
MAX_DT_OMEGA = 30.0
#: Conjugate-gradient iterations per unit of ``dt * omega_max`` (the system
#: ``I + dt^2 K`` has condition number ``1 + (dt omega_max)^2``). Measured: at 7.4, 12
#: iterations agree with 25 to 0.2% in E and 6 are 45% off; at 14.7, 25 agree with 50 to
#: 0.1% in E but not in U (19%), so 3 per unit.
CG_PER_DT_OMEGA = 3.0


def refresh_for(dt: float, omega: float) -> int:
    """Steps one factorisation of the implicit system serves by default:
    ``max(1, min(round(IMPLICIT_REFRESH_TIME / dt), floor(REFRESH_DT_OMEGA / (dt omega_max))))``."""
    return max(1, min(int(round(IMPLICIT_REFRESH_TIME / dt)),
                      int(np.floor(REFRESH_DT_OMEGA / (dt * omega) + 1e-9))))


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


def default_dt(config: SwimmerConfig, re: float, G: float, K0: float, omega: float,
               period: float) -> float:
    """The time step a run gets when none is given, at most ``0.8 x`` :func:`stable_dt`
    (the flow's advective and viscous limits, and the elastic one of the explicit update):

    - the explicit solid update: ``0.8 x`` :func:`stable_dt`;
    - the implicit ones with the multiplier at every node: ``IMPLICIT_DT_OMEGA /
      omega_max``. The coupling's splitting error in U grows fast with dt there
      (benchmarks/coupled_step.py, the h = 0.05 body at h_E = 1/64: U -24% at dt = 1e-3,
      -62% at 2e-3 against dt = 2.5e-4);
    - the implicit ones with the multiplier on a subset of the nodes (the default swimmer):
      the swimming period's ``T / STEPS_PER_PERIOD``, at most ``MAX_DT_OMEGA / omega_max``
      (stiff bodies); soft bodies get it too, however small ``dt omega_max`` is then (the
      floor :data:`IMPLICIT_MIN_DT_OMEGA` is the every-node scheme's)."""
    limit = 0.8 * stable_dt(config, re, G, K0, omega=omega)
    if isinstance(config.solid_update, Explicit):
        return limit
    if tuple(config.coupling_stride) == (1, 1):
        return min(limit, IMPLICIT_DT_OMEGA / omega)
    return min(limit, period / STEPS_PER_PERIOD, MAX_DT_OMEGA / omega)


#: Fewest grid cells across the thickness at which the coupled body reaches its solid-only
#: curvature within 5% in quiescent fluid (both kernels; benchmarks/coupled_bending.py).
MIN_CELLS_ACROSS = 3.2


def preflight(setup: SwimSetup, config: SwimmerConfig, params: SwimParams, strict=True):
    """Raise ``ValueError`` (``strict``) or warn when dt exceeds the stable estimate; warn
    when the grid has fewer than :data:`MIN_CELLS_ACROSS` cells across the thickness, and,
    with the implicit solid update, when ``dt omega_max < IMPLICIT_MIN_DT_OMEGA`` with the
    multiplier on every node, when one
    factorisation serves over twice :data:`IMPLICIT_REFRESH_TIME`, or when `cg_iterations` is
    below :func:`cg_iterations_for` it."""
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
        if dt * omega < IMPLICIT_MIN_DT_OMEGA and tuple(config.coupling_stride) == (1, 1):
            warnings.warn(f"dt = {dt:.3g} gives dt omega_max = {dt * omega:.2g} < "
                          f"{IMPLICIT_MIN_DT_OMEGA:g}: the implicit solid update no longer damps "
                          f"the body's sub-kernel modes and the strain energy carries them "
                          f"(+7% at 3.7, docs/method.md 3.4); dt >= {IMPLICIT_MIN_DT_OMEGA / omega:.3g} "
                          f"is better")
    refresh = config.solid_update.refresh
    if refresh is not None and refresh > max(1, 2 * refresh_for(dt, omega)):
        warnings.warn(f"tangent_refresh = {refresh} steps of dt = {dt:.3g} is over twice the "
                      f"default {refresh_for(dt, omega)} for this dt and body: the lagged "
                      f"tangent's error in U grows with the time one factorisation serves (-1% "
                      f"at 0.021 time units) and with refresh x dt omega_max (the subset "
                      f"coupling blew up at 276: docs/method.md 3.4)")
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
