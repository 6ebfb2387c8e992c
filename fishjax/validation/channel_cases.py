"""The Turek & Hron (2006) channel in the periodic box: a cylinder with a bar behind it,
rigid walls and a ramped parabolic inflow (docs/validation.md, "Turek-Hron channel").

The benchmark's channel is ``[0, 2.5] x [0, 0.41]`` (SI units: m, s; fluid density 1000,
kinematic viscosity 1e-3), the cylinder of radius 0.05 centred at (0.2, 0.2), the bar
``0.35 x 0.02`` from the cylinder's back to x = 0.6 along y = 0.2, the inflow
``1.5 U (y (0.41 - y)) / 0.205^2`` ramped by ``(1 - cos(pi t / 2)) / 2`` over the first
2 s, no slip on the walls, a free outflow at x = 2.5. In fishjax's box it becomes:

- the box ``lx x ly`` with the channel from ``x = inlet`` to ``inlet + 2.5`` and from
  ``y = 0`` to 0.41; above it a band of rigid points ``wall_cells`` cells thick, which
  through the periodic y wrap is the top wall on its lower face and the bottom wall on its
  upper face;
- one :class:`~fishjax.fluid.InflowFringe` ahead of the inlet (the flow held to the ramped
  profile) and behind the outlet (a smooth sponge back to it);
- the cylinder and bar as one rigid body of points held at rest by the multiplier
  (:mod:`fishjax.rigid`), the walls a second one; the force on the first is the
  benchmark's drag and lift (per unit depth, times the fluid density).

The solver's unit of mass is the fluid's, so its forces are multiplied by
:data:`FLUID_DENSITY` to compare with the published newtons; its ``re`` is the inverse
kinematic viscosity in these units, 1000 (``U D / nu = 100`` at U = 1).
"""

from __future__ import annotations

import functools
import time

import jax.numpy as jnp
import numpy as np

from .. import fluid
from ..diagnostics import flow_check
from ..grid import Grid, _require
from ..kernels import kernel_from_name
from ..rigid import (PointCloud, RigidConfig, RigidParams, body_loads, disk_face_points,
                     disk_points, init_rigid_state, join_rows, make_rigid_step,
                     rectangle_points)
from ..runner import describe, jit_rollout, rollout
from .registry import case, result

CHANNEL = (2.5, 0.41)
CYLINDER_CENTRE, CYLINDER_RADIUS = (0.2, 0.2), 0.05
BAR_END, BAR_THICKNESS = 0.6, 0.02
FLUID_DENSITY = 1000.0
VISCOSITY = 1e-3
#: Turek & Hron (2006), rigid test CFD2 (mean inflow 1 m/s, Re = 100, steady): drag and
#: lift on cylinder and bar (N/m).
CFD2_REFERENCE = {"mean_velocity": 1.0, "drag": 136.7, "lift": 10.53}
#: Turek & Hron (2006), rigid test CFD3 (mean inflow 2 m/s, Re = 200, periodic shedding):
#: the (mean, amplitude, frequency in Hz) of drag and lift (N/m). The frequency both are
#: published with is the lift's (the shedding's); the drag's own oscillation is not checked.
CFD3_REFERENCE = {"mean_velocity": 2.0, "drag": (439.45, 5.6183, 4.3956),
                  "lift": (-11.893, 437.81, 4.3956)}


def _check_retraction(retraction: float, h: float) -> None:
    """Refuse a face retraction (m) that is negative or would thin the bar by half or more,
    naming the limit in m and in cells of `h`."""
    _require(0 <= retraction < 0.25 * BAR_THICKNESS, "retraction",
             f">= 0 and below a quarter of the bar's thickness ({0.25 * BAR_THICKNESS} m, "
             f"{0.25 * BAR_THICKNESS / h:g} cells of {h:g} m)", retraction)


def obstacle_points(spacing: float, offset=(0.0, 0.0), bar: bool = True,
                    retraction: float = 0.0, faces: bool = False):
    """The cylinder and the bar behind it as one cloud ``(points, dV)``: the disk on rings
    (:func:`~fishjax.rigid.disk_points`), the bar as a cell-centred grid from where it
    leaves the circle to ``x = 0.6``; the weights sum to the union's area up to the thin
    lens between the circle and the bar's flat end (below 2e-7 m^2). ``bar=False``: the
    cylinder alone (Schafer & Turek's 1996 channel, there 2.2 long). `retraction` (m):
    every face moved inward by it (radius and bar half-thickness less it, the bar's end at
    ``0.6 - retraction``), the correction for a kernel that widens the body by as much.
    `faces`: the disk's face ring alone with the ring as its row
    (:func:`~fishjax.rigid.disk_face_points`; the face points where the bar joins it are
    not on a face), and ``(points, dV, rows)`` returned, for the jump-corrected
    constraint."""
    _check_retraction(retraction, spacing)
    (cx, cy) = CYLINDER_CENTRE
    r, half = CYLINDER_RADIUS - retraction, 0.5 * BAR_THICKNESS - retraction
    disk = (disk_face_points if faces else disk_points)(r, spacing, centre=(cx, cy))
    shift = lambda cloud: (cloud[0] + np.asarray(offset),) + tuple(cloud[1:])
    if not bar:
        return shift(disk)
    bar = rectangle_points((cx + np.sqrt(r**2 - half**2), cy - half),
                           (BAR_END - retraction, cy + half), spacing)
    union = (np.concatenate([disk[0], bar[0]]), np.concatenate([disk[1], bar[1]]))
    if faces:
        union += (join_rows(_bar_end_off_face(disk, (cx, cy), half), bar),)
    return shift(union)


def _bar_end_off_face(ring, centre, half: float):
    """The cylinder's face ring ``(points, dV, rows)`` with the points where the bar of
    half-thickness `half` joins it (``x > cx``, ``|y - cy| <= half``) no longer face
    points: the bar covers them, so no fluid borders them there."""
    prev, nxt, wrap, face = ring[2]
    x, y = (ring[0] - np.asarray(centre)).T
    return (*ring[:2], (prev, nxt, wrap, face & ~((x > 0) & (np.abs(y) <= half))))


#: The inflow fringe's relaxation rate (1/s) in the channel scenes. The benchmark's inlet
#: is a Dirichlet profile, which the fringe reaches as the rate grows; measured on the
#: channel with the cylinder alone (Re = 100, 20 cells per D, bilinear; docs/validation.md
#: "The inflow fringe"): at 200 the peak lift is 8% and the mean drag 2.8% below their
#: values at 5000, which are within 0.3% of those at 25000. 5000 since 2026-12-24 (FSI2
#: comes inside its frequency band with it, CFD2 within 0.4% at 40 cells); the tables made
#: before, at 200, say so.
FRINGE_STRENGTH = 5000.0
_FRINGE_OPTION = (float, f"the inflow fringe's rate in 1/s (default {FRINGE_STRENGTH:g})")
_RE_OPTION = (float, "the Reynolds number U D / nu (default: the test's; another one changes "
                     "the viscosity, the results still compared with the test's)")
#: The options of the rigid channel cases.
_RIGID_OPTIONS = {
    "cells_per_diameter": (int, "grid cells per cylinder diameter (h = 0.1 m / this)"),
    "kernel": (str, "bilinear (default), peskin4 or roma3"),
    "t_end": (float, "final time in s (the inflow ramps up over the first 2 s)"),
    "fringe_strength": _FRINGE_OPTION,
    "retraction": (float, "every rigid face moved into its body by this many cells (default 0)"),
    "placement": (float, "the whole scene moved up by this many cells against the grid, in "
                         "[0, 1] (default 0)"),
    "jump_correction": (bool, "the cylinder's face jump-corrected (bilinear kernel)")}


def _check_placement(placement: float) -> None:
    """Refuse a placement (cells) outside [0, 1]."""
    _require(0 <= placement <= 1, "placement",
             "in [0, 1] cells (a whole cell moves the scene with the grid)", placement)


def channel_corner(fringe: fluid.InflowFringe) -> np.ndarray:
    """(2,) where the benchmark's channel origin (its inlet on the lower wall) sits in the
    box: ``(inlet, placement h)`` (:func:`channel_box`)."""
    return np.array([fringe.inlet, fringe.channel[0]])


def channel_box(cells_per_diameter: int, mean_velocity: float, ramp_time: float = 2.0,
                inlet: float = 0.1, outflow_ramp: float = 0.5, wall_cells: int = 5,
                strength: float = FRINGE_STRENGTH, retraction: float = 0.0,
                placement: float = 0.0):
    """The box of the Turek-Hron scenes at ``h = 0.1 / cells_per_diameter``: ``(grid,
    fringe, walls, h)`` with the channel from ``x = inlet``, the
    :class:`~fishjax.fluid.InflowFringe` of rate `strength` (1/s) ahead of it and behind
    it, and the wall band ``(points, dV)`` of cell-centred points about ``h`` apart above
    ``y = 0.41``, its two faces moved into the band by `retraction` cells (``h`` each).
    `placement` (cells): the channel moved up by ``placement h`` against the grid, from
    ``y = placement h`` (the wall band's points above ``ly`` wrap round the periodic box),
    to test how a result depends on where the faces sit in their cells; the bodies in it
    move with it (:func:`channel_scene`, :func:`fsi_scene`)."""
    _require(isinstance(cells_per_diameter, int) and cells_per_diameter >= 4,
             "cells_per_diameter", "an integer >= 4", cells_per_diameter)
    _require(wall_cells >= 2, "wall_cells", ">= 2", wall_cells)
    _require(strength > 0, "fringe_strength", "> 0 (1/s)", strength)
    _check_placement(placement)
    h = 2 * CYLINDER_RADIUS / cells_per_diameter
    length, height = CHANNEL
    even = lambda x: 2 * int(np.ceil(x / (2 * h) - 1e-9))
    nx, ny = even(inlet + length + outflow_ramp), even(height + wall_cells * h)
    grid = Grid(nx, ny, nx * h, ny * h)
    lift = placement * h
    fringe = fluid.InflowFringe(inlet=inlet, outlet=inlet + length,
                                ramp_length=grid.lx - inlet - length, channel=(lift, lift + height),
                                mean_velocity=mean_velocity, ramp_time=ramp_time,
                                strength=strength)
    band = rectangle_points((0.0, lift + height + retraction * h),
                            (grid.lx, lift + grid.ly - retraction * h), h)
    return grid, fringe, band, h


def channel_scene(cells_per_diameter: int = 20, kernel: str = "bilinear",
                  mean_velocity: float = 1.0, bar: bool = True, retraction: float = 0.0,
                  placement: float = 0.0, jump_correction: bool = False,
                  **box) -> RigidConfig:
    """The rigid Turek-Hron scene (module docstring): cylinder and bar (or, ``bar=False``,
    the cylinder alone) as body 0, the walls as body 1, Lagrangian points about ``h``
    apart, every face moved into its body by `retraction` in units of ``h``, the whole
    scene up by `placement` cells; `jump_correction`: the cylinder as its face ring,
    jump-corrected (:func:`obstacle_points` ``faces``; the bar's and walls' points keep the
    kernel's constraint); `box`: :func:`channel_box`'s options."""
    grid, fringe, walls, h = channel_box(cells_per_diameter, mean_velocity,
                                         retraction=retraction, placement=placement, **box)
    obstacle = obstacle_points(h, offset=channel_corner(fringe), bar=bar,
                               retraction=retraction * h, faces=jump_correction)
    return channel_config(grid, fringe, obstacle, walls, kernel=kernel,
                          jump_correction=jump_correction)


def channel_config(grid: Grid, fringe: fluid.InflowFringe, *bodies, kernel: str = "bilinear",
                   jump_correction: bool = False) -> RigidConfig:
    """The rigid channel's :class:`~fishjax.rigid.RigidConfig` on :func:`channel_box`'s
    `grid` and `fringe` (explicit viscosity): `bodies`, ``(points, dV)`` pairs or ``(points,
    dV, rows)`` triples, body ``k`` the ``k``-th (:meth:`~fishjax.rigid.PointCloud.join`),
    held by the kernel named `kernel`."""
    return RigidConfig(flow=fluid.FlowConfig(grid, viscous="explicit", fringe=fringe),
                       body=PointCloud.join(*bodies), kernel=kernel_from_name(kernel),
                       jump_correction=jump_correction)


def run_channel(config: RigidConfig, t_end: float, cfl: float = 0.25, sample_every: float = 0.01,
                dtype: str = "float32", viscosity: float = VISCOSITY, observe=None):
    """Start from rest and run to `t_end` with ``dt = cfl h / (1.5 U)`` at kinematic
    `viscosity` (m^2/s); returns ``(times, forces (T, 2) on the obstacle in N/m, status,
    dt, wall_s)``, or with `observe(state) -> array` its samples (T, ...) for the forces."""
    grid, fringe = config.flow.grid, config.flow.fringe
    dt = cfl * min(grid.hx, grid.hy) / (1.5 * fringe.mean_velocity)
    every = max(1, int(round(sample_every / dt)))
    n_chunks = int(round(t_end / (every * dt)))
    params = RigidParams(re=jnp.asarray(1.0 / viscosity), dt=jnp.asarray(dt), velocity=jnp.zeros(2))
    state = init_rigid_state(config, params, dtype=dtype)
    check = flow_check(grid, cfl_max=1.0)
    obs = ((lambda s, p: FLUID_DENSITY * body_loads(config, s)[0][0]) if observe is None
           else lambda s, p: observe(s))
    t0 = time.perf_counter()
    _, status, forces = jit_rollout(lambda s: rollout(
        make_rigid_step(config), s, params, n_chunks, every, obs,
        lambda s, p: check(s.flow, p.flow_params())))(state)
    forces = np.asarray(forces, float)
    return dt * every * np.arange(1, n_chunks + 1), forces, status, dt, time.perf_counter() - t0


@case("turek-hron-cfd2", "Turek & Hron's rigid channel test CFD2 (Re = 100, steady): drag and "
      "lift on the cylinder with its bar, walls and parabolic inflow in the periodic box",
      _RIGID_OPTIONS)
def turek_hron_cfd2(cells_per_diameter: int = 20, kernel: str = "bilinear", t_end: float = 8.0,
                    fringe_strength: float = FRINGE_STRENGTH, retraction: float = 0.0,
                    placement: float = 0.0, jump_correction: bool = False):
    """Drag and lift averaged over the last second against Turek & Hron's 136.7 and
    10.53 N/m; ``drift``: the largest relative change of the two between the means over
    the second-last and the last second (the run is long enough when it is small). Bands:
    drag and lift within 5%. `retraction`: every rigid face moved inward by that many
    cells; `placement`: the scene moved up by that many cells; `jump_correction`: the
    cylinder's face jump-corrected (:func:`channel_scene`)."""
    ref = CFD2_REFERENCE
    config = channel_scene(cells_per_diameter, kernel, mean_velocity=ref["mean_velocity"],
                           strength=fringe_strength, retraction=retraction,
                           placement=placement, jump_correction=jump_correction)
    times, forces, status, dt, wall = run_channel(config, t_end)
    last, before = times > t_end - 1.0, (times > t_end - 2.0) & (times <= t_end - 1.0)
    drag, lift = forces[last].mean(0)
    prev = forces[before].mean(0)
    metrics = {"drag": drag, "lift": lift,
               "drag_error": drag / ref["drag"] - 1, "lift_error": lift / ref["lift"] - 1,
               "drift": float(np.max(np.abs(forces[last].mean(0) / prev - 1))),
               "status": describe(status, dt), "wall_s": wall}
    _blank_if_failed(metrics, status)
    bands = {"drag_error": [-0.05, 0.05], "lift_error": [-0.05, 0.05]}
    grid = config.flow.grid
    return result("turek-hron-cfd2", metrics, bands,
                  {"re_d": ref["mean_velocity"] * 2 * CYLINDER_RADIUS / VISCOSITY,
                   "cells_per_diameter": cells_per_diameter, "h": config.flow.grid.hx,
                   "kernel": kernel, "fringe_strength": fringe_strength,
                   "retraction": retraction, "placement": placement,
                   "jump_correction": jump_correction, "t_end": t_end, "dt": dt,
                   "grid": [grid.nx, grid.ny], "box": [grid.lx, grid.ly],
                   "points": len(config.body.weights),
                   "reference": {"drag": ref["drag"], "lift": ref["lift"]}})


def _blank_if_failed(metrics: dict, status) -> None:
    """A run stopped by its health check (``status``) has no flow in its statistics'
    windows: every metric but ``status`` (which says when and why) and ``wall_s`` becomes
    NaN, so that the case fails its bands instead of reporting numbers of a dead run."""
    if int(status.code) != 0:
        metrics.update({k: float("nan") for k in metrics if k not in ("status", "wall_s")})


def oscillation(t, y):
    """Mean, amplitude (half the peak-to-peak) and frequency (from upward crossings of the
    mean, whole cycles only) of a sampled signal."""
    z = y - np.mean(y)
    up = np.where((z[:-1] < 0) & (z[1:] >= 0))[0]
    tc = t[up] - z[up] * (t[up + 1] - t[up]) / (z[up + 1] - z[up])
    if len(tc) < 3:
        return float(np.mean(y)), 0.5 * float(y.max() - y.min()), float("nan")
    w = (t >= tc[0]) & (t <= tc[-1])
    return (float(np.mean(y[w])), 0.5 * float(y[w].max() - y[w].min()),
            (len(tc) - 1) / float(tc[-1] - tc[0]))


@case("turek-hron-cfd3", "Turek & Hron's rigid channel test CFD3 (Re = 200, periodic "
      "shedding): mean, amplitude and frequency of drag and lift on the cylinder with its "
      "bar, the flow that drives FSI3's bar",
      {**_RIGID_OPTIONS, "window": (float, "statistics over the last this many s"),
       "re_d": _RE_OPTION})
def turek_hron_cfd3(cells_per_diameter: int = 20, kernel: str = "bilinear", t_end: float = 20.0,
                    window: float = 2.0, fringe_strength: float = FRINGE_STRENGTH,
                    re_d: float = 200.0, retraction: float = 0.0, placement: float = 0.0,
                    jump_correction: bool = False):
    """Drag and lift over the last `window` seconds (mean, amplitude as half the
    peak-to-peak, frequency from whole cycles) against :data:`CFD3_REFERENCE`; ``drift``:
    the relative change of the lift amplitude from the window before (the shedding is
    saturated when it is small). Bands: the lift's frequency within 3% and amplitude within
    10%, the drag mean within 5% (FSI3's bands, so that a miss there can be told apart
    from one in the flow that drives the bar). `re_d` and `retraction` (cells) are the
    knobs of the shedding-threshold sweep (docs/validation.md, CFD3): the viscosity
    ``U D / re_d``, and the faces of cylinder, bar and walls moved inward; `placement`: the
    scene moved up by that many cells; `jump_correction`: the cylinder's face
    jump-corrected (:func:`channel_scene`)."""
    _require(t_end > 2 * window > 0, "t_end, window", "t_end > 2 window > 0 (s)", (t_end, window))
    _require(re_d > 0, "re_d", "> 0", re_d)
    ref = CFD3_REFERENCE
    config = channel_scene(cells_per_diameter, kernel, mean_velocity=ref["mean_velocity"],
                           strength=fringe_strength, retraction=retraction,
                           placement=placement, jump_correction=jump_correction)
    nu = ref["mean_velocity"] * 2 * CYLINDER_RADIUS / re_d
    times, forces, status, dt, wall = run_channel(config, t_end, sample_every=1e-3, viscosity=nu)
    last = times > t_end - window
    before = (times > t_end - 2 * window) & ~last
    metrics = {"status": describe(status, dt), "wall_s": wall}
    for j, name in enumerate(("drag", "lift")):
        mean, amp, freq = oscillation(times[last], forces[last, j])
        metrics.update({f"{name}_mean": mean, f"{name}_amplitude": amp,
                        f"{name}_frequency": freq,
                        f"{name}_mean_error": mean / ref[name][0] - 1,
                        f"{name}_amplitude_error": amp / ref[name][1] - 1})
    metrics["lift_frequency_error"] = metrics["lift_frequency"] / ref["lift"][2] - 1
    previous = oscillation(times[before], forces[before, 1])[1]
    metrics["drift"] = metrics["lift_amplitude"] / previous - 1 if previous > 0 else float("nan")
    _blank_if_failed(metrics, status)
    bands = {"lift_frequency_error": [-0.03, 0.03], "lift_amplitude_error": [-0.1, 0.1],
             "drag_mean_error": [-0.05, 0.05]}
    grid = config.flow.grid
    return result("turek-hron-cfd3", metrics, bands,
                  {"re_d": re_d, "retraction": retraction, "placement": placement,
                   "jump_correction": jump_correction, "cells_per_diameter": cells_per_diameter,
                   "h": grid.hx, "kernel": kernel,
                   "fringe_strength": fringe_strength, "t_end": t_end, "window": window,
                   "dt": dt, "grid": [grid.nx, grid.ny],
                   "reference": {"drag": ref["drag"], "lift": ref["lift"]}})


#: Turek & Hron (2006) FSI tests (SI units, fluid density 1000): mean inflow, density ratio,
#: the solid's shear modulus (Poisson ratio 0.4: Lame lambda = 4 mu), and the published
#: mean, amplitude and frequency (Hz) of the tip's displacement and of drag and lift (N/m).
FSI_TESTS = {
    "fsi2": {"mean_velocity": 1.0, "rho_r": 10.0, "mu_s": 0.5e6, "t_end": 20.0, "window": 4.0,
             "ux": (-14.58e-3, 12.44e-3, 3.8), "uy": (1.23e-3, 80.6e-3, 2.0),
             "drag": (208.83, 73.75, 3.8), "lift": (0.88, 234.2, 2.0)},
    "fsi3": {"mean_velocity": 2.0, "rho_r": 1.0, "mu_s": 2.0e6, "t_end": 12.0, "window": 2.0,
             "ux": (-2.69e-3, 2.53e-3, 10.9), "uy": (1.48e-3, 34.38e-3, 5.3),
             "drag": (457.3, 22.66, 10.9), "lift": (2.22, 149.78, 5.3)},
}
#: The flapping bar speeds the flow past it up to about twice the inflow's peak 1.5 U, so
#: the FSI scenes' advective dt limit is CFL 0.25 at that speed. FSI2 (where it binds) at
#: CFL 0.25 of 1.5 U itself reaches the step's CFL bound 0.5 (``|u_x| + |u_y|`` of 3 U)
#: once its flutter is large, at t = 5.7 s on 15 cells per diameter.
FLOW_SPEED_FACTOR = 2.0
#: The bar: from where it leaves the cylinder to x = 0.6.
BAR_START = CYLINDER_CENTRE[0] + np.sqrt(CYLINDER_RADIUS**2 - (0.5 * BAR_THICKNESS) ** 2)
BAR_LENGTH = float(BAR_END - BAR_START)
#: Turek & Hron's static solid tests: the bar alone, clamped where it meets the cylinder,
#: under gravity 2 m/s^2 (density 1000, Poisson ratio 0.4); displacement (u_x, u_y) of the
#: tip's centre (m). CSM2's shear modulus is FSI3's bar's.
CSM_TESTS = {"csm1": {"mu_s": 0.5e6, "tip": (-7.187e-3, -66.10e-3)},
             "csm2": {"mu_s": 2.0e6, "tip": (-0.469e-3, -16.97e-3)}}
CSM_DENSITY, CSM_GRAVITY = 1000.0, 2.0


def _spec(tests: dict, test: str) -> dict:
    """The entry `test` of a table of published tests, refused by name if unknown."""
    _require(test in tests, "test", f"one of {tuple(tests)}", test)
    return tests[test]


def bar_material(mu_s: float, stiffening: float = 1.0):
    """The bar's neo-Hookean material for the benchmark's shear modulus `mu_s` (Pa), in
    the solver's units (per fluid density): ``G = mu_s / rho_f`` and ``K0 = 4 G`` (the
    benchmark's Saint Venant-Kirchhoff solid at Poisson ratio 0.4 has Lame lambda = 4 mu;
    the two laws agree to first order in the strain), both times `stiffening`."""
    from ..material import Material

    G = stiffening * mu_s / FLUID_DENSITY
    return Material(G=jnp.asarray(G, float), K0=jnp.asarray(4 * G, float))


def bar_mesh(n_along: int, n_across: int, thickness: float = BAR_THICKNESS):
    """The bar as a :class:`~fishjax.beam.BeamMesh` with about `n_along` x `n_across`
    elements: its head face (the free end) at the origin, its tail face (the clamped end)
    at ``x = BAR_LENGTH``; `thickness` (m), the benchmark's 0.02 unless thinned."""
    from ..beam import BeamGeometry, make_beam_mesh

    return make_beam_mesh(BeamGeometry(length=BAR_LENGTH, thickness=thickness,
                                       delta=0.9 * BAR_LENGTH, head=0.0), n_along, n_across)


@case("turek-hron-csm", "Turek & Hron's static solid tests CSM1 and CSM2: the clamped bar "
      "under gravity, tip displacement on three meshes",
      {"test": (str, "'csm1' or 'csm2'")})
def turek_hron_csm(test: str = "csm2", across=(4, 8, 16)):
    """The bar alone (no fluid), clamped at its cylinder end, under the dead load
    ``rho_s g`` per unit area (lumped on the nodes), solved to equilibrium
    (:func:`~fishjax.solid.solve_equilibrium`) on meshes of ``across`` elements through
    the thickness with square elements; :func:`bar_material` against the benchmark's
    Saint Venant-Kirchhoff solid, whose strains here are at most about 3% (CSM1).
    Band: u_y within 2% and u_x within 5% on the finest mesh (u_x is the bar's
    shortening, second order in the deflection)."""
    from ..solid import solve_equilibrium

    spec = _spec(CSM_TESTS, test)
    material = bar_material(spec["mu_s"])
    tips = []
    for m in across:
        mesh = bar_mesh(int(round(BAR_LENGTH * m / BAR_THICKNESS)), m)
        X = np.asarray(mesh.X)
        loads = np.zeros_like(X)
        loads[:, 1] = -CSM_DENSITY / FLUID_DENSITY * CSM_GRAVITY * np.asarray(mesh.area)
        x, _ = solve_equilibrium(mesh, material, None, clamped=np.asarray(mesh.tail_face),
                                 loads=loads)
        tips.append(mesh.midline(np.asarray(x))[0] - mesh.midline(X)[0])
    tips = np.asarray(tips)
    ref = np.asarray(spec["tip"])
    err = tips[-1] / ref - 1
    metrics = {"ux": tips[-1, 0], "uy": tips[-1, 1], "ux_error": err[0], "uy_error": err[1],
               "uy_error_by_mesh": tips[:, 1] / ref[1] - 1,
               "ux_error_by_mesh": tips[:, 0] / ref[0] - 1}
    return result("turek-hron-csm", metrics,
                  {"uy_error": [-0.02, 0.02], "ux_error": [-0.05, 0.05]},
                  {"test": test, "across": list(across), "mu_s": spec["mu_s"],
                   "density": CSM_DENSITY, "gravity": CSM_GRAVITY, "reference": list(ref)})


def fsi_scene(test: str = "fsi3", cells_per_diameter: int = 20, kernel: str = "peskin4",
              solid_update: str = "implicit", spacing: float = 0.8, dt: float | None = None,
              refresh: int | None = None, coupling_stride: tuple = (1, 1),
              viscosity: float = VISCOSITY, retraction: float = 0.0, placement: float = 0.0,
              jump_correction: bool = False, rigid_jump: bool = False, dtype: str = "float32",
              **box):
    """An FSI test of Turek & Hron in the box: ``(config, params, state, dt)``. The bar is
    a passive neo-Hookean :class:`~fishjax.beam.BeamMesh` (nodes about ``spacing h``
    apart, its free end the beam's head face at x = 0.6, its other end face clamped) of
    :func:`bar_material`; the cylinder and the walls are the obstacles (bodies 0 and 1).
    Default dt:
    ``8 / omega_max`` of the bar (the implicit update; 0.4 / omega_max explicit), at most
    ``0.25 h / (FLOW_SPEED_FACTOR 1.5 U)``. `coupling_stride`: the bar's multiplier points
    (:class:`~fishjax.coupling.SwimmerConfig`; ``(1, 1)`` every node); `viscosity`: the
    fluid's kinematic viscosity (m^2/s, the test's 1e-3 by default). `retraction` (cells):
    the correction of CFD3's rigid faces (:func:`channel_scene`) carried over: the cylinder's
    radius and the walls' faces moved inward by ``retraction h``, and the bar thinned by as
    much on each face, to ``t' = 0.02 - 2 retraction h``, with its bending stiffness and its
    mass per length kept: its moduli times ``(0.02 / t')^3`` and its excess density
    ``rho_r - 1`` times ``0.02 / t'`` (at ``rho_r = 1`` the fluid that fills the rest has
    the bar's own density). Its free end stays at x = 0.6, where the tip is measured.
    `placement` (cells): the whole scene moved up by ``placement h`` against the grid
    (:func:`channel_box`); `jump_correction`: the bar's face rows held by the jump-corrected
    constraint (:mod:`fishjax.interface`; bilinear, implicit, a `coupling_stride`; the
    cylinder and walls keep the kernel's), the elements across the bar then rounded up to
    whole strides; `rigid_jump`: the cylinder as its face ring, the face
    jump-corrected too but where the bar joins it (as :func:`obstacle_points` ``faces``;
    needs `jump_correction`; the walls keep the kernel's); `dtype`: the state's."""
    from ..coupling import SwimmerConfig, SwimParams, init_swim_state, place_body
    from ..frame import Fixed
    from ..solid import max_frequency
    from ..solid_update import from_name

    spec = _spec(FSI_TESTS, test)
    grid, fringe, walls, h = channel_box(cells_per_diameter, spec["mean_velocity"],
                                         retraction=retraction, placement=placement, **box)
    corner = channel_corner(fringe)
    delta = retraction * h
    _check_retraction(delta, h)
    thickness = BAR_THICKNESS - 2 * delta
    thinning = BAR_THICKNESS / thickness
    across = max(3, int(round(thickness / (spacing * h))))
    if jump_correction:             # whole strides across: no face row a node from the next
        across = -(-across // coupling_stride[1]) * coupling_stride[1]
    mesh = bar_mesh(max(4, int(round(BAR_LENGTH / (spacing * h)))), across, thickness)
    _require(jump_correction or not rigid_jump, "rigid_jump",
             "false unless jump_correction is true", rigid_jump)
    centre = corner + CYLINDER_CENTRE
    cylinder = (disk_face_points if rigid_jump else disk_points)(CYLINDER_RADIUS - delta, h,
                                                                 centre=centre)
    if rigid_jump:
        cylinder = _bar_end_off_face(cylinder, centre, 0.5 * thickness)
    rho_r = 1.0 + (spec["rho_r"] - 1.0) * thinning
    neutral = spec["rho_r"] == 1.0
    config = SwimmerConfig(flow=fluid.FlowConfig(grid, viscous="explicit", fringe=fringe),
                           mesh=mesh, actuation=None, kernel=kernel_from_name(kernel),
                           neutral=neutral, frame=Fixed(),
                           solid_update=from_name(solid_update, refresh=refresh),
                           obstacles=PointCloud.join(cylinder, walls),
                           clamped=tuple(int(i) for i in mesh.tail_face),
                           coupling_stride=tuple(coupling_stride),
                           jump_correction=jump_correction)
    material = bar_material(spec["mu_s"], stiffening=thinning**3)
    if dt is None:
        omega = max_frequency(mesh, material, density=rho_r)
        dt = min((8.0 if solid_update != "explicit" else 0.4) / omega,
                 0.25 * h / (FLOW_SPEED_FACTOR * 1.5 * spec["mean_velocity"]))
    inertia = {} if neutral else {"rho_r": jnp.asarray(rho_r),
                                  "froude": jnp.asarray(0.0), "gravity": jnp.zeros(2)}
    params = SwimParams(re=jnp.asarray(1.0 / viscosity), dt=jnp.asarray(dt), material=material,
                        **inertia)
    x0 = place_body(mesh, head=corner + (BAR_END, CYLINDER_CENTRE[1]))
    return config, params, init_swim_state(config, params, x0=x0, dtype=dtype), dt


def turek_hron_fsi(test: str = "fsi3", cells_per_diameter: int = 20, kernel: str = "peskin4",
                   solid_update: str = "implicit", t_end: float | None = None,
                   window: float | None = None, dt: float | None = None,
                   refresh: int | None = None, spacing: float = 0.8,
                   coupling_stride: tuple = (1, 1), fringe_strength: float = FRINGE_STRENGTH,
                   re_d: float | None = None, retraction: float = 0.0, placement: float = 0.0,
                   jump_correction: bool = False, rigid_jump: bool = False):
    """Tip point A (the middle of the bar's free end; reference (0.6, 0.2)) and the loads
    on cylinder and bar over the last `window` seconds: mean, amplitude and frequency of
    its displacement ``(u_x, u_y)``, and of drag and lift ``F = rho_f (-sum lam dV +
    d/dt sum_bar V dV)`` (the multiplier's force on the fluid reversed, plus the rate of
    the bar's fictitious-fluid momentum; the derivative by central differences of the
    samples). `t_end` and `window` default to the test's (:data:`FSI_TESTS`: FSI3 12 and
    2 s, its flutter saturated by about 4 s; FSI2 20 and 4 s, its flutter still growing at
    8 s). Bands: frequencies within 3%, displacement amplitudes within 10%, drag mean
    within 5%. `re_d`: the Reynolds number ``U D / nu`` (default the test's, 200 for FSI3
    and 100 for FSI2; another changes the viscosity, the results still compared with the
    test's). `retraction` (cells): every face moved inward, the bar thinned with its bending
    stiffness and mass per length kept; `placement` (cells): the scene moved up against the
    grid; `coupling_stride` and `jump_correction`: the bar's constraint, `rigid_jump` the
    cylinder's (:func:`fsi_scene`)."""
    import jax

    from ..coupling import body_multiplier_force, make_swim_step, obstacle_loads, swim_check

    spec = _spec(FSI_TESTS, test)
    t_end = spec["t_end"] if t_end is None else t_end
    window = spec["window"] if window is None else window
    _require(t_end > 0, "t_end", "> 0 (s)", t_end)
    _require(0 < window <= t_end, "window", f"in (0, t_end = {t_end}] (s)", window)
    velocity_scale = spec["mean_velocity"] * 2 * CYLINDER_RADIUS
    re_d = velocity_scale / VISCOSITY if re_d is None else re_d
    _require(re_d > 0, "re_d", "> 0", re_d)
    config, params, state, dt = fsi_scene(test, cells_per_diameter, kernel, solid_update,
                                          spacing, dt, refresh, coupling_stride,
                                          viscosity=velocity_scale / re_d,
                                          retraction=retraction, placement=placement,
                                          jump_correction=jump_correction,
                                          rigid_jump=rigid_jump, strength=fringe_strength)
    mesh = config.mesh
    dv = jnp.asarray(mesh.area, state.x.dtype)
    obs = lambda s, p: {"tip": mesh.midline(s.x)[0],
                        "force": obstacle_loads(config, s)[0][0]
                        - body_multiplier_force(config, s),
                        "momentum": jnp.sum(s.v * dv[:, None], 0)}
    sample = 1e-3 * (2.0 if test == "fsi2" else 1.0)
    every = max(1, int(round(sample / dt)))
    n_chunks = int(round(t_end / (every * dt)))
    t0 = time.perf_counter()
    _, status, o = jit_rollout(lambda s: rollout(make_swim_step(config), s, params, n_chunks,
                                                 every, obs, swim_check(config)))(state)
    o = jax.tree.map(lambda a: np.asarray(a, float), o)
    wall = time.perf_counter() - t0
    times = dt * every * np.arange(1, n_chunks + 1)
    force = FLUID_DENSITY * (o["force"] + np.gradient(o["momentum"], times, axis=0))
    A0 = channel_corner(config.flow.fringe) + (BAR_END, CYLINDER_CENTRE[1])
    disp = o["tip"] - A0
    sel = times > t_end - window
    metrics = {"status": describe(status, dt), "wall_s": wall}
    for name, series in (("ux", disp[:, 0]), ("uy", disp[:, 1]), ("drag", force[:, 0]),
                         ("lift", force[:, 1])):
        mean, amp, freq = oscillation(times[sel], series[sel])
        ref = spec[name]
        metrics.update({f"{name}_mean": mean, f"{name}_amplitude": amp, f"{name}_frequency": freq,
                        f"{name}_amplitude_error": amp / ref[1] - 1,
                        f"{name}_frequency_error": freq / ref[2] - 1})
    metrics["drag_mean_error"] = metrics["drag_mean"] / spec["drag"][0] - 1
    _blank_if_failed(metrics, status)
    bands = {"uy_frequency_error": [-0.03, 0.03], "ux_frequency_error": [-0.03, 0.03],
             "uy_amplitude_error": [-0.1, 0.1], "ux_amplitude_error": [-0.1, 0.1],
             "drag_mean_error": [-0.05, 0.05]}
    grid = config.flow.grid
    return result(f"turek-hron-{test}", metrics, bands,
                  {"test": test, "cells_per_diameter": cells_per_diameter, "h": grid.hx,
                   "kernel": kernel, "solid_update": solid_update, "dt": dt, "t_end": t_end,
                   "spacing": spacing, "refresh": config.solid_update.refresh,
                   "coupling_stride": list(config.coupling_stride), "window": window,
                   "fringe_strength": fringe_strength, "re_d": re_d,
                   "retraction": retraction, "placement": placement, "grid": [grid.nx, grid.ny],
                   "nodes": mesh.n_nodes, "jump_correction": jump_correction,
                   "rigid_jump": rigid_jump,
                   "rho_r": spec["rho_r"], "G": spec["mu_s"] / FLUID_DENSITY,
                   "reference": {k: spec[k] for k in ("ux", "uy", "drag", "lift")}})


_FSI_OPTIONS = {
    "cells_per_diameter": (int, "grid cells per cylinder diameter (h = 0.1 m / this)"),
    "kernel": (str, "peskin4 (default), bilinear or roma3"),
    "solid_update": (str, "implicit (default) or explicit"),
    "t_end": (float, "final time in s (default 12 for FSI3, 20 for FSI2)"),
    "window": (float, "statistics over the last this many s (default 2 for FSI3, 4 for FSI2)"),
    "dt": (float, "time step in s (default 8 / omega_max of the bar, implicit update, at most "
                  "CFL 0.25 at twice the inflow's peak)"),
    "refresh": (int, "steps per factorisation of the implicit update (default 11)"),
    "spacing": (float, "the bar's node spacing in grid cells (default 0.8)"),
    "fringe_strength": _FRINGE_OPTION, "re_d": _RE_OPTION,
    "retraction": (float, "every face moved into its body by this many cells, the bar thinned "
                          "with its bending stiffness and mass per length kept (default 0)"),
    "placement": _RIGID_OPTIONS["placement"],
    "coupling_stride": (tuple, "the bar's multiplier on every ALONG-th station and WITHIN-th "
                               "node (default 1 1: every node)"),
    "jump_correction": (bool, "the bar's faces held by the jump-corrected constraint "
                              "(bilinear, implicit, a coupling stride: 2 2)"),
    "rigid_jump": (bool, "the cylinder's face jump-corrected too (with jump_correction)")}
for _test, _what in (("fsi3", "rho_r = 1, Re = 200"), ("fsi2", "rho_r = 10, Re = 100")):
    case(f"turek-hron-{_test}", f"Turek & Hron's {_test.upper()} ({_what}): the elastic bar's "
         "tip displacement, drag and lift against the published means, amplitudes and "
         "frequencies", _FSI_OPTIONS)(functools.partial(turek_hron_fsi, _test))
