"""Eulerian-Lagrangian transfer kernels: interpolation and spreading (method.md 1.3).

``delta_h(x) = phi(x/hx) phi(y/hy) / (hx hy)`` with

- ``"bilinear"``: ``phi(r) = max(0, 1 - |r|)``, support 2 cells (Yu & Shao 2007, the seed's
  method);
- ``"peskin4"``: Peskin's 4-point cosine kernel ``phi(r) = (1 + cos(pi r / 2)) / 4`` for
  ``|r| <= 2``, support 4 cells (smoother, wider).

Interpolation ``I[u]_l = sum_ij u_ij phi phi`` and spreading
``S[lam]_ij = sum_l lam_l dV_l phi phi / (hx hy)`` use the same weights at the same points,
so they are adjoint, ``sum_ij S[lam]_ij . u_ij hx hy = sum_l lam_l . I[u]_l dV_l`` (power is
transferred exactly), and both kernels are partitions of unity, so
``sum_ij S[lam]_ij hx hy = sum_l lam_l dV_l`` (momentum is transferred exactly).

Points are given in the grid's frame as ``xi = (X - x0) / h`` in cell units; indices wrap
periodically.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .grid import Grid

KERNELS = {"bilinear": 2, "peskin4": 4}


def _phi(kind: str, r):
    if kind == "bilinear":
        return jnp.maximum(0.0, 1.0 - jnp.abs(r))
    return jnp.where(jnp.abs(r) <= 2.0, 0.25 * (1.0 + jnp.cos(0.5 * jnp.pi * r)), 0.0)


class Stencil(eqx.Module):
    """Kernel weights and wrapped indices of a set of points, shared by interpolation and
    spreading. `ix`: (Nl, W), `iy`: (Nl, W) int32; `wx`, `wy`: (Nl, W)."""

    ix: jnp.ndarray
    iy: jnp.ndarray
    wx: jnp.ndarray
    wy: jnp.ndarray


def stencil(kind: str, grid: Grid, points, x0) -> Stencil:
    """Weights of the Lagrangian ``points`` (Nl, 2), in absolute coordinates, on the grid
    whose node (0, 0) sits at ``x0`` (2,)."""
    width = KERNELS[kind]
    xi = (points - x0) / jnp.asarray([grid.hx, grid.hy], points.dtype)
    base = jnp.floor(xi).astype(jnp.int32) - (width // 2 - 1)           # (Nl, 2)
    k = jnp.arange(width, dtype=jnp.int32)
    idx = base[:, None, :] + k[None, :, None]                            # (Nl, W, 2)
    w = _phi(kind, xi[:, None, :] - idx.astype(points.dtype))
    return Stencil(ix=idx[..., 0] % grid.nx, iy=idx[..., 1] % grid.ny, wx=w[..., 0], wy=w[..., 1])


def interpolate(st: Stencil, u):
    """``I[u]`` at the points: node field (2, nx, ny) -> (Nl, 2)."""
    vals = u[:, st.ix[:, :, None], st.iy[:, None, :]]                  # (2, Nl, W, W)
    w = st.wx[:, :, None] * st.wy[:, None, :]
    return jnp.einsum("cluv,luv->lc", vals, w)


def spread(st: Stencil, grid: Grid, lam, dv):
    """``S[lam]``: point force densities (Nl, 2) with quadrature weights ``dv`` (Nl,) ->
    node force density (2, nx, ny)."""
    w = st.wx[:, :, None] * st.wy[:, None, :] * (dv / grid.cell_area)[:, None, None]
    vals = lam.T[:, :, None, None] * w[None]                            # (2, Nl, W, W)
    ix = jnp.broadcast_to(st.ix[:, :, None], w.shape)
    iy = jnp.broadcast_to(st.iy[:, None, :], w.shape)
    return jnp.zeros((2, grid.nx, grid.ny), lam.dtype).at[:, ix, iy].add(vals)
