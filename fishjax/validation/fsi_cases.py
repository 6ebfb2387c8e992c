"""Dynamic elastic FSI against an exact solution: the slab in oscillatory shear
(docs/validation.md, "Elastic slab in oscillatory shear").

An elastic layer ``y0 <= y <= y1`` spans the x period of a doubly periodic box
``0.5 x 1``; a body force ``f = (F0 sin(2 pi y) sin(omega t), 0)`` drives the whole box (the
fictitious fluid inside the layer included). The problem is x-independent and linear:
neo-Hookean simple shear has the shear stress ``G gamma`` exactly (its normal stress
``G gamma^2`` has no gradient along x and goes into the pressure), so with ``xi`` the
layer's displacement and ``v`` the velocity::

    rho(y) dv/dt = d/dy [ mu dv/dy + chi(y) G dxi/dy ] + f(y, t),     dxi/dt = v,

``rho = rho_r`` in the layer and 1 outside, ``chi`` the layer's indicator, ``mu = 1/Re``.
The viscous term acts inside the layer too: fishjax's fictitious-domain model keeps the
fictitious fluid's stress there (it drops that term of the seed's eq. 6, docs/method.md
3.1), so its body is a Kelvin-Voigt solid with the fluid's viscosity, and that is the
model checked here (:func:`slab_amplitude` also gives the purely elastic layer, for the
size of the difference). The time-periodic solution is ``v = Im(v^(y) e^{i omega t})``,
in each layer a particular part ``C sin(2 pi y)`` plus two exponentials, the four
constants fixed by continuity of ``v`` and of the traction ``kappa dv^/dy`` (``kappa =
mu`` in the fluid, ``mu + G / (i omega)`` in the layer) at ``y0`` and ``y1``.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .. import fluid
from ..coupling import SwimmerConfig, SwimParams, init_swim_state, make_swim_step, swim_check
from ..grid import Grid, _require
from ..frame import Fixed
from ..kernels import kernel_from_name
from ..material import Material, internal_forces
from ..mesh import share_to_subset
from ..runner import describe, jit_rollout, rollout
from ..scene import default_dt
from ..solid import max_frequency
from ..solid_update import from_name
from ..strip import make_strip_mesh
from .registry import case, result

#: The four (rho_r, G, Re) of the benchmark: a soft light layer, a stiff one at Re = 100,
#: and two heavy ones.
SLAB_PARAMETERS = {"a": (1.0, 1.0, 10.0), "b": (1.0, 100.0, 100.0), "c": (2.0, 10.0, 10.0),
                   "d": (2.0, 1.0, 100.0)}
SLAB_BOX = (0.5, 1.0)
SLAB_FACES = (0.30, 0.55)
#: samples of the velocity per period; the error is taken over the last period
SAMPLES_PER_PERIOD = 50


def slab_amplitude(y, rho_r: float, G: float, re: float, faces=SLAB_FACES, omega=2 * np.pi,
                   f0: float = 1.0, fictitious_viscosity: bool = True):
    """Complex amplitude ``v^(y)`` of the time-periodic velocity ``v = Im(v^ e^{i omega
    t})`` at heights `y` (any shape, taken modulo 1). ``fictitious_viscosity=False``:
    the purely elastic layer (no viscous stress inside it)."""
    y0, y1 = faces
    mu = 1.0 / re
    kap_s = (mu if fictitious_viscosity else 0.0) + G / (1j * omega)
    layers = [(kap_s, rho_r, y0, y1), (mu + 0j, 1.0, y1, y0 + 1.0)]       # layer, then fluid

    def parts(layer, y):
        """Value and derivative at y: (particular, row for the constants A, B)."""
        kap, rho, ya, yb = layer
        k = np.sqrt(1j * omega * rho / kap)
        c = f0 / (kap * (4 * np.pi**2 + k**2))
        ea, eb = np.exp(-k * (y - ya)), np.exp(k * (y - yb))
        return (c * np.sin(2 * np.pi * y), np.array([ea, eb]),
                2 * np.pi * c * np.cos(2 * np.pi * y), np.array([-k * ea, k * eb]), kap)

    # unknowns (A_s, B_s, A_f, B_f): v and kappa v' continuous at y1 and at y0 + 1 = y0
    M, r = np.zeros((4, 4), complex), np.zeros(4, complex)
    for row, (ys, yf) in enumerate(((y1, y1), (y0, y0 + 1.0))):
        ps, rs, dps, drs, ks = parts(layers[0], ys)
        pf, rf, dpf, drf, kf = parts(layers[1], yf)
        M[2 * row, :2], M[2 * row, 2:], r[2 * row] = rs, -rf, pf - ps
        M[2 * row + 1, :2], M[2 * row + 1, 2:] = ks * drs, -kf * drf
        r[2 * row + 1] = kf * dpf - ks * dps
    coef = np.linalg.solve(M, r)
    y = np.mod(np.asarray(y, float) - y0, 1.0) + y0                # into [y0, y0 + 1)
    inside = y <= y1
    out = np.empty(y.shape, complex)
    for i, (layer, mask) in enumerate(((layers[0], inside), (layers[1], ~inside))):
        p, rows, _, _, _ = parts(layer, y[mask])
        out[mask] = p + coef[2 * i] * rows[0] + coef[2 * i + 1] * rows[1]
    return out


def slab_scene(parameters: str = "a", cells: int = 64, kernel: str = "peskin4",
               solid_update: str = "explicit", spacing: float = 0.8, dt: float | None = None,
               dtype: str = "float64", coupling_stride: tuple = (1, 1),
               jump_correction: bool = False):
    """The slab scene: ``(config, params, state, every)`` started on the exact periodic
    state at t = 0, `every` steps between the :data:`SAMPLES_PER_PERIOD` samples.

    - `cells`: grid cells per box height (the box is ``cells/2 x cells``).
    - `spacing`: Lagrangian node spacing in grid cells (0.8: the swimmer's).
    - `coupling_stride`: the multiplier's points (:class:`~fishjax.coupling.SwimmerConfig`;
      stations run across the layer, a station's nodes along x).
    - `jump_correction`: the jump-corrected constraint (:mod:`fishjax.interface`).
    - `dt`: default ``0.4 / omega_max`` for the explicit update, ``4 / omega_max`` for the
      implicit one with the multiplier on every node and, at a coupling stride, the
      swimmer's own (:func:`fishjax.scene.default_dt`: the forcing period over
      ``STEPS_PER_PERIOD``, 2e-4, at most ``MAX_DT_OMEGA / omega_max``); rounded down so
      that a sample interval is a whole number of steps.
    """
    _require(parameters in SLAB_PARAMETERS, "parameters", f"one of {tuple(SLAB_PARAMETERS)}",
             parameters)
    _require(isinstance(cells, int) and cells >= 8 and cells % 2 == 0, "cells",
             "an even integer >= 8", cells)
    _require(spacing > 0, "spacing", "> 0", spacing)
    rho_r, G, re = SLAB_PARAMETERS[parameters]
    lx, ly = SLAB_BOX
    grid = Grid(cells // 2, cells, lx, ly)
    h = ly / cells
    y0, y1 = SLAB_FACES
    mesh = make_strip_mesh(lx, y0, y1, max(3, int(round(lx / (spacing * h)))),
                           max(1, int(round((y1 - y0) / (spacing * h)))))
    neutral = rho_r == 1.0
    config = SwimmerConfig(flow=fluid.FlowConfig(grid, body_force=True, force_frequency=1.0),
                           mesh=mesh, actuation=None, kernel=kernel_from_name(kernel), neutral=neutral,
                           frame=Fixed(), solid_update=from_name(solid_update),
                           coupling_stride=tuple(coupling_stride),
                           jump_correction=jump_correction)
    material = Material(G=jnp.asarray(G), K0=jnp.asarray(10 * G))
    sample = 1.0 / SAMPLES_PER_PERIOD
    if dt is None:
        omega = max_frequency(mesh, material)
        if solid_update != "explicit" and tuple(coupling_stride) != (1, 1):
            dt = default_dt(config, re, G, 10 * G, omega, period=1.0)
        else:
            dt = (0.4 if solid_update == "explicit" else 4.0) / omega
    every = int(np.ceil(sample / dt - 1e-9))
    dt = sample / every
    _, Yn = grid.nodes()
    force = np.stack([np.sin(2 * np.pi * Yn), np.zeros_like(Yn)])
    params = SwimParams(re=jnp.asarray(re), dt=jnp.asarray(dt), material=material,
                        force=jnp.asarray(force, dtype),
                        **({} if neutral else {"rho_r": jnp.asarray(rho_r),
                                               "froude": jnp.asarray(0.0),
                                               "gravity": jnp.zeros(2)}))
    amp = lambda y: slab_amplitude(y, rho_r, G, re)
    xi0 = -amp(mesh.X[:, 1]).real / (2 * np.pi)                  # Im(v^ / (i omega)) at t = 0
    x0 = mesh.X + np.stack([xi0, np.zeros_like(xi0)], 1)
    u0 = np.stack([amp(Yn).imag, np.zeros_like(Yn)])
    state = init_swim_state(config, params, x0=x0, u0=u0, dtype=dtype)
    dv = jnp.asarray(mesh.area, dtype)
    force0 = internal_forces(mesh, state.x, material, None)
    if not neutral:                                  # lam = f_e - (rho_r - 1) dv/dt
        dvdt = 2 * np.pi * amp(mesh.X[:, 1]).real
        dvdt = jnp.asarray(np.stack([dvdt, 0 * dvdt], 1), dtype)
        force0 = force0 - (rho_r - 1) * dv[:, None] * dvdt
    index, area = config.coupling_points()
    lam0 = (force0 / dv[:, None] if index is None else
            share_to_subset(mesh, config.coupling_stride, np.asarray(force0)) / area[:, None])
    v0 = jnp.asarray(np.stack([amp(mesh.X[:, 1]).imag, np.zeros(mesh.n_nodes)], 1), dtype)
    state = eqx.tree_at(lambda s: (s.v, s.lam), state, (v0, lam0.astype(dtype)))
    return config, params, state, every


@case("slab-shear", "An elastic slab in oscillatory shear against its exact time-periodic "
      "solution: L-inf velocity error over the third period",
      {"parameters": (str, "one of a, b, c, d: (rho_r, G, Re) = (1, 1, 10), (1, 100, 100), "
                      "(2, 10, 10), (2, 1, 100)"),
       "cells": (int, "grid cells per box height (even, >= 8)"),
       "kernel": (str, "peskin4 or bilinear"),
       "solid_update": (str, "explicit or implicit"),
       "dt": (float, "time step (default: 0.4 / omega_max explicit, 4 / omega_max implicit on "
                     "every node, the swimmer's T / 5000 at a coupling stride)"),
       "coupling_stride": (tuple, "the multiplier on every ACROSS-th row and ALONG-th node "
                           "of a row (default 1 1)"),
       "jump_correction": (bool, "the jump-corrected constraint (bilinear, implicit, a "
                           "stride across: 2 1)")})
def slab_shear(parameters: str = "a", cells: int = 64, kernel: str = "peskin4",
               solid_update: str = "explicit", spacing: float = 0.8, dt: float | None = None,
               periods: int = 3, coupling_stride: tuple = (1, 1), jump_correction: bool = False):
    """Started on the exact periodic state, run `periods` periods; ``error``: the largest
    ``|u_x - v|`` over the grid nodes and the last period's samples, over the largest
    ``|v|``; ``fluid_error`` the same over the nodes outside the layer (the fictitious
    fluid inside it excluded); ``body_error`` the same for the nodes' velocities;
    ``error_y`` where the fluid error peaks and ``error_from_face`` its distance to the
    nearer face in cells.
    Band: ``error`` below 1% at 64 cells, scaled at first order to other grids
    (``0.01 * 64 / cells``)."""
    config, params, state, every = slab_scene(parameters, cells, kernel, solid_update, spacing, dt,
                                              coupling_stride=tuple(coupling_stride),
                                              jump_correction=jump_correction)
    grid, mesh = config.flow.grid, config.mesh
    obs = lambda s, p: {"t": s.n * p.dt, "u": s.flow.u[0], "uy": jnp.max(jnp.abs(s.flow.u[1])),
                        "v": s.v[:, 0]}
    step = make_swim_step(config)
    n_chunks = periods * SAMPLES_PER_PERIOD
    t0 = time.perf_counter()
    _, status, o = jit_rollout(lambda s: rollout(step, s, params, n_chunks, every, obs,
                                                 swim_check(config)))(state)
    o = jax.tree.map(np.asarray, o)
    wall = time.perf_counter() - t0
    rho_r, G, re = SLAB_PARAMETERS[parameters]
    _, Yn = grid.nodes()
    y = Yn[0]
    last = slice(n_chunks - SAMPLES_PER_PERIOD, n_chunks)
    t = o["t"][last][:, None]
    phase = np.exp(2j * np.pi * t)
    v_grid = (slab_amplitude(y, rho_r, G, re)[None] * phase).imag            # (T, ny)
    v_body = (slab_amplitude(mesh.X[:, 1], rho_r, G, re)[None] * phase).imag  # (T, Nn)
    scale = np.abs(v_grid).max()
    err = np.abs(o["u"][last] - v_grid[:, None, :]).max(axis=(0, 1))        # (ny,)
    j = int(np.argmax(err))
    h = grid.hy
    outside = (y < SLAB_FACES[0]) | (y > SLAB_FACES[1])
    metrics = {"error": float(err.max() / scale),
               "fluid_error": float(err[outside].max() / scale),
               "body_error": float(np.abs(o["v"][last] - v_body).max() / scale),
               "error_y": float(y[j]),
               "error_from_face": float(min(abs(y[j] - f) for f in SLAB_FACES) / h),
               "max_uy": float(o["uy"].max() / scale), "v_max": float(scale),
               "status": describe(status, float(params.dt)), "wall_s": wall}
    bands = {"error": [0.0, 0.01 * 64 / cells]}        # 1% at 64 cells, scaled at first order
    return result("slab-shear", metrics, bands,
                  {"parameters": parameters, "rho_r": rho_r, "G": G, "K0": 10 * G, "re": re,
                   "cells": cells, "kernel": kernel, "solid_update": solid_update,
                   "spacing": spacing, "dt": float(params.dt), "periods": periods,
                   "nodes": mesh.n_nodes, "coupling_stride": list(coupling_stride),
                   "jump_correction": jump_correction})
