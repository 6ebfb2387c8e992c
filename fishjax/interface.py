"""The jump-corrected constraint: an immersed-interface correction of the bilinear
kernel's interpolation at the coupling points (``SwimmerConfig(jump_correction=True)``;
docs/method.md 3.6).

The coupling points lie on rows parallel to the body's faces (a station of the periodic
strip, a line of nodes along the beam: :func:`rows`). A row carries a line force
``F = lam dV / ds`` (force per unit length; ``ds`` the points' spacing along it), and the
flow's velocity is continuous across it with a kink: its tangential part's normal
derivative jumps by ``[du_t/dn] = -Re F . tau`` (the viscous jump condition of a singular
force; the normal part of ``F`` jumps the pressure, not the velocity gradient). The
bilinear kernel's spreading puts that kink into the discrete field exactly (the discrete
Laplacian of a kink function ``max(0, d)`` is the kernel's weights at the kink), but its
interpolation reads the kinked field as if it were linear between the nodes:

    I[u](X) = u(X) + [du_t/dn] m tau,    m = sum_j w_j(X) max(0, d_j),

``d_j`` the distance of node j from the row along its normal (``m = theta (1 - theta) h``
for a row ``theta h`` above a grid line). So the fluid at a point moves with ``I[u] +
C (lam . tau) tau``, where ``C = Re m dV / ds`` (a time) is the point's compliance, and
the implicit solid update holds the point to that velocity
(:class:`~fishjax.solid_update.Implicit`: the coupling points' mass ``dV`` becomes
``dV (1 - a tau tau^T)`` with ``a = C / (dt + C)``). On the slab in oscillatory shear the
fluid's error outside the layer falls 5-8x at 64 cells (docs/validation.md).

Only the two face rows are corrected, the fluid's side of the interface: the rows inside
hold the fictitious fluid, where the correction would only let it slip past the body (on
the slab it makes every error larger, docs/validation.md). Only each face row's own kink
is corrected: a neighbouring row's kink is linear on a point's bilinear stencil when the
rows are at least one cell apart, which :func:`check_rows` asks for. The rows' end points
(the beam's head and tail faces, which are not rows) carry no correction.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

from .grid import Grid, _require
from .mesh import FEMesh, coupling_subset


def _layout(mesh: FEMesh, stride: tuple[int, int]):
    """The coupling subset's node indices (Nc,) and their (stations kept, nodes kept per
    station) shape."""
    index, _ = coupling_subset(mesh, stride)
    n_s = len(np.unique(index // mesh.per_station))
    return index, (n_s, index.size // n_s)


@functools.lru_cache(maxsize=16)
def rows(mesh: FEMesh, stride: tuple[int, int]):
    """The rows of the coupling subset (numpy): for each coupling point the positions in
    the subset of its neighbours along its row, `prev` and `next` (Nc,), the reference
    offset `wrap` (Nc, 2) that closes a periodic row (``x[next] - x[prev] + wrap`` is the
    chord between them), and `face` (Nc,), True on the two face rows but at their open
    ends (the points that carry the correction). A periodic strip's rows are its
    stations; a beam's run along the body, one per node kept across its thickness."""
    index, shape = _layout(mesh, stride)
    grid = np.arange(index.size).reshape(shape)
    face = np.zeros(shape, bool)
    if mesh.station_wraps:                       # rows = stations, periodic along them
        prev, nxt = np.roll(grid, 1, axis=1), np.roll(grid, -1, axis=1)
        face[[0, -1]] = True
    else:                                        # rows across the stations, open ends
        prev = np.concatenate([grid[:1], grid[:-1]])
        nxt = np.concatenate([grid[1:], grid[-1:]])
        face[1:-1, [0, -1]] = True
    prev, nxt = prev.ravel(), nxt.ravel()
    X = mesh.X[index]
    chord = X[nxt] - X[prev]
    wrap = np.zeros_like(chord)
    if mesh.station_wraps:
        period = mesh.period
        wrap[:, 0] = -period * np.round(chord[:, 0] / period)
    return prev, nxt, wrap, face.ravel()


def check_rows(mesh: FEMesh, stride: tuple[int, int], grid: Grid) -> None:
    """Refuse a subset whose neighbouring rows are less than one cell apart (in the
    reference shape): their kinks would fall inside each other's stencils."""
    index, shape = _layout(mesh, stride)
    X = mesh.X[index].reshape(shape + (2,))
    across = np.diff(X, axis=0 if mesh.station_wraps else 1)
    gap = float(np.min(np.linalg.norm(across, axis=-1))) / max(grid.hx, grid.hy)
    _require(gap >= 1.0 - 1e-9, "coupling_stride",
             "a subset whose rows are at least one grid cell apart for jump_correction (rows "
             f"{gap:.2f} cells apart; a coarser stride across the body, a finer grid, or "
             "jump_correction false)", stride)


def compliance(mesh: FEMesh, stride: tuple[int, int], grid: Grid, points, x0, re, area,
               free=None):
    """``(C, tau)``: each coupling point's compliance ``C = Re m dV / ds`` (Nc,; zero off
    the face rows) and its row's unit tangent (Nc, 2) (module docstring), at the points'
    positions `points` (Nc, 2) on the grid whose node (0, 0) sits at `x0`; `area` (Nc,)
    the points' areas, `re` the Reynolds number; `free` (Nc, 1), 0 at held points (no
    correction there)."""
    return row_compliance(rows(mesh, stride), grid, points, x0, re, area, free)


def row_compliance(row, grid: Grid, points, x0, re, area, free=None):
    """:func:`compliance` of points whose rows are `row`, ``(prev, next, wrap, face)`` as
    :func:`rows` gives them (an elastic body's coupling subset, or a rigid
    :class:`~fishjax.rigid.PointCloud`'s ``rows``)."""
    prev, nxt, wrap, face = row
    chord = points[nxt] - points[prev] + jnp.asarray(wrap, points.dtype)
    square = jnp.sum(chord**2, axis=-1)
    length = jnp.sqrt(jnp.where(square > 0, square, 1.0))    # a point its own neighbour: 1
    tau = chord / length[:, None]
    normal = jnp.stack([-tau[:, 1], tau[:, 0]], 1)
    h = jnp.asarray([grid.hx, grid.hy], points.dtype)
    xi = (points - x0) / h
    f = xi - jnp.floor(xi)                                 # (Nc, 2) position in the cell
    w = jnp.stack([1 - f, f], -1)                          # (Nc, 2 axes, 2 nodes)
    r = (jnp.stack([-f, 1 - f], -1)) * h[None, :, None]    # node offsets along each axis
    d = (r[:, 0, :, None] * normal[:, 0, None, None]
         + r[:, 1, None, :] * normal[:, 1, None, None])    # (Nc, 2, 2) normal distances
    m = jnp.sum(w[:, 0, :, None] * w[:, 1, None, :] * jnp.maximum(d, 0.0), axis=(1, 2))
    c = re * m * area / (0.5 * length) * jnp.asarray(face, points.dtype)
    if free is not None:
        c = c * free[:, 0]
    return c, tau


def jump_mass(c, tau, dt):
    """(Nc, 2, 2) ``1 - a tau tau^T`` with ``a = C / (dt + C)``: the factor that the
    jump-corrected constraint puts on each coupling point's mass and multiplier
    (:class:`~fishjax.solid_update.Implicit`; a rigid point's direct forcing,
    :func:`fishjax.rigid.make_rigid_step`, becomes ``lam^{n+1} = J (lam^n + (V - u*_l) /
    dt)``: its fluid moves with ``u*_l + dt (lam^{n+1} - lam^n) + C lam_t^{n+1} tau = V``)."""
    a = c / (dt + c)
    eye = jnp.eye(2, dtype=tau.dtype)
    return eye - a[:, None, None] * tau[:, :, None] * tau[:, None, :]


def correct_multiplier(row, grid: Grid, points, x0, re, area, dt, lam):
    """``J lam`` (Np, 2), ``J = jump_mass(C, tau, dt)`` from the compliance of points whose
    rows are `row` (:func:`row_compliance`): the direct-forcing multiplier ``lam = lam^n +
    (V - u*_l) / dt`` of a rigid point made the jump-corrected one."""
    c, tau = row_compliance(row, grid, points, x0, re, area)
    return jnp.einsum("lij,lj->li", jump_mass(c, tau, dt), lam)
