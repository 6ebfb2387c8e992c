"""Eulerian-Lagrangian transfer kernels: interpolation and spreading (docs/method.md 1.3).

``delta_h(x) = phi(x/hx) phi(y/hy) / (hx hy)``, each kernel one :class:`Kernel` subclass:

- :class:`Bilinear` (``"bilinear"``): ``phi(r) = max(0, 1 - |r|)``, support 2 cells
  (Yu & Shao 2007, the seed's method);
- :class:`Roma3` (``"roma3"``): the 3-point kernel of Roma, Peskin & Berger (1999),
  ``(1 + sqrt(1 - 3 r^2)) / 3`` for ``|r| <= 1/2`` and ``(5 - 3|r| - sqrt(1 - 3 (1 -
  |r|)^2)) / 6`` for ``1/2 <= |r| <= 3/2``, support 3 cells: zero first moment and ``sum
  phi^2 = 1/2`` at every position (no grid locking), narrower than Peskin-4;
- :class:`Peskin4` (``"peskin4"``): Peskin's 4-point cosine kernel ``phi(r) = (1 + cos(pi
  r / 2)) / 4`` for ``|r| <= 2``, support 4 cells (smoother, wider; its first moment is
  not zero, up to 0.021 cells).

Interpolation ``I[u]_l = sum_ij u_ij phi phi`` and spreading
``S[lam]_ij = sum_l lam_l dV_l phi phi / (hx hy)`` use the same weights at the same points,
so they are adjoint, ``sum_ij S[lam]_ij . u_ij hx hy = sum_l lam_l . I[u]_l dV_l`` (power is
transferred exactly), and both kernels are partitions of unity, so
``sum_ij S[lam]_ij hx hy = sum_l lam_l dV_l`` (momentum is transferred exactly).

Points are given in the grid's frame as ``xi = (X - x0) / h`` in cell units; indices wrap
periodically.

Implementation: each point reads (or writes) one ``(2, W, W)`` window of the field, a
single gather (scatter-add) of windows rather than of ``2 W^2`` separate elements. The
windows start at the point's wrapped base cell on a field extended by ``W - 1`` periodic
cells on the high side of each axis; spreading folds that extension back. Measured on
the h = 0.05 swimmer (h_E = 1/64, one core), stencil + interpolation + spreading took
0.08 ms against 0.19 ms with element-wise gathers and scatters.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from .grid import Grid, _require


class Kernel(eqx.Module):
    """A transfer kernel: its 1D weight ``phi(r)`` (``r`` in cells) and support `width`
    (cells); `name` is how the command line and the result files call it. A new kernel
    is one more subclass here and one more entry in :data:`KERNELS`."""

    name: ClassVar[str]
    width: ClassVar[int]

    def phi(self, r):
        raise NotImplementedError


class Bilinear(Kernel):
    """``phi(r) = max(0, 1 - |r|)``: the seed's (Yu & Shao 2007), 2 cells."""

    name: ClassVar[str] = "bilinear"
    width: ClassVar[int] = 2

    def phi(self, r):
        return jnp.maximum(0.0, 1.0 - jnp.abs(r))


class Roma3(Kernel):
    """Roma, Peskin & Berger (1999), 3 cells: zero first moment, ``sum phi^2 = 1/2``."""

    name: ClassVar[str] = "roma3"
    width: ClassVar[int] = 3

    def phi(self, r):
        a = jnp.abs(r)
        inner = (1.0 + jnp.sqrt(jnp.maximum(0.0, 1.0 - 3.0 * a**2))) / 3.0
        outer = (5.0 - 3.0 * a - jnp.sqrt(jnp.maximum(0.0, 1.0 - 3.0 * (1.0 - a) ** 2))) / 6.0
        return jnp.where(a <= 0.5, inner, jnp.where(a <= 1.5, outer, 0.0))


class Peskin4(Kernel):
    """Peskin's cosine kernel ``(1 + cos(pi r / 2)) / 4``, 4 cells."""

    name: ClassVar[str] = "peskin4"
    width: ClassVar[int] = 4

    def phi(self, r):
        return jnp.where(jnp.abs(r) <= 2.0, 0.25 * (1.0 + jnp.cos(0.5 * jnp.pi * r)), 0.0)


#: The kernels by name (``--kernel`` on the command line, ``SwimSetup.kernel``).
KERNELS = {k.name: k for k in (Bilinear, Roma3, Peskin4)}


def kernel_from_name(name: str) -> Kernel:
    """The kernel called `name` (:data:`KERNELS`)."""
    _require(name in KERNELS, "kernel", f"one of {tuple(KERNELS)}", name)
    return KERNELS[name]()


def check_kernel(kernel) -> None:
    """Refuse anything but a :class:`Kernel` instance, naming the choices."""
    _require(isinstance(kernel, Kernel), "kernel", "a fishjax.kernels.Kernel: Bilinear(), "
             "Roma3() or Peskin4() (by name: kernel_from_name)", kernel)


_SCATTER = jax.lax.ScatterDimensionNumbers(update_window_dims=(1, 2, 3), inserted_window_dims=(),
                                           scatter_dims_to_operand_dims=(1, 2))
#: Kernels of at most this many nodes per axis spread node by node into the flat field;
#: wider ones scatter whole windows into a field extended by ``W - 1`` and fold it back.
#: Measured in the coupled step on one CPU core (float32): with node-by-node gathers, the
#: default swimmer's step (bilinear, 243 points, h_E = 1/128) is 8% faster than with both
#: transfers windowed, and the h = 0.05 body's (Peskin-4, 405 points, 1/64) unchanged but
#: 20-30% slower when its 16-node windows are also spread node by node.
NODEWISE_MAX_WIDTH = 2


class Stencil(eqx.Module):
    """Kernel weights of a set of points, shared by interpolation and spreading, built once
    per step by :func:`stencil`. `base`: (Nl, 2) int32 wrapped index of each window's first
    node; `wx`, `wy`: (Nl, W) the 1D weights along x and y; `flat`: (Nl, W, W) int32 the
    flat index ``i ny + j`` of every window node on the periodic (nx, ny) grid."""

    base: jax.Array
    wx: jax.Array
    wy: jax.Array
    flat: jax.Array

    @property
    def width(self) -> int:
        return self.wx.shape[-1]


def stencil(kernel: Kernel, grid: Grid, points, x0) -> Stencil:
    """`kernel`'s weights of the Lagrangian ``points`` (Nl, 2), in absolute coordinates, on
    the grid whose node (0, 0) sits at ``x0`` (2,)."""
    width = kernel.width
    xi = (points - x0) / jnp.asarray([grid.hx, grid.hy], points.dtype)
    base = jnp.floor(xi + 0.5 * (width % 2)).astype(jnp.int32) - (width - 1) // 2   # (Nl, 2)
    k = jnp.arange(width, dtype=jnp.int32)
    w = kernel.phi(xi[:, None, :] - (base[:, None, :] + k[None, :, None]).astype(points.dtype))
    base = base % jnp.asarray([grid.nx, grid.ny], jnp.int32)
    ix, iy = (base[:, 0:1] + k) % grid.nx, (base[:, 1:2] + k) % grid.ny         # (Nl, W)
    return Stencil(base=base, wx=w[..., 0], wy=w[..., 1],
                   flat=ix[:, :, None] * grid.ny + iy[:, None, :])


def interpolate(weights: Stencil, u):
    """``I[u]`` at the points: node field (2, nx, ny) -> (Nl, 2)."""
    windows = u.reshape(2, -1)[:, weights.flat]                              # (2, Nl, W, W)
    return jnp.einsum("cluv,lu,lv->lc", windows, weights.wx, weights.wy)


def spread(weights: Stencil, grid: Grid, lam, dv):
    """``S[lam]``: point force densities (Nl, 2) with quadrature weights ``dv`` (Nl,) ->
    node force density (2, nx, ny)."""
    w, nx, ny = weights.width, grid.nx, grid.ny
    amp = (lam * (dv / grid.cell_area)[:, None]).T                             # (2, Nl)
    upd = amp[:, :, None, None] * weights.wx[None, :, :, None] * weights.wy[None, :, None, :]
    if w <= NODEWISE_MAX_WIDTH:
        z = jnp.zeros((2, nx * ny), lam.dtype)
        return z.at[:, weights.flat].add(upd, mode="promise_in_bounds").reshape(2, nx, ny)
    z = jnp.zeros((2, nx + w - 1, ny + w - 1), lam.dtype)
    z = jax.lax.scatter_add(z, weights.base, jnp.moveaxis(upd, 0, 1), _SCATTER,
                            mode="promise_in_bounds")
    # fold the extension back: slices and zero pads that XLA fuses into one pass
    pad = lambda a, px, py: jnp.pad(a, ((0, 0), (0, px), (0, py)))
    e = w - 1
    return (z[:, :nx, :ny] + pad(z[:, nx:, :ny], nx - e, 0) + pad(z[:, :nx, ny:], 0, ny - e)
            + pad(z[:, nx:, ny:], nx - e, ny - e))
