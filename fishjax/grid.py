"""The doubly periodic Eulerian grid and its half-staggered layout.

Layout ("half-staggered", [S] citing Yu & Shao 2007): both velocity components live on
the cell vertices (nodes) ``x_i = i*hx, y_j = j*hy``; the pressure (and every other
scalar produced by the discrete divergence, e.g. vorticity) lives on the cell centres
``((i+1/2)*hx, (j+1/2)*hy)`` and is stored at array index ``[i, j]``.

Why this layout rather than MAC: the immersed body exchanges velocity and force with
the grid through one kernel evaluated at one set of points. With collocated nodal
velocities the two components share the same interpolation weights, so interpolation
and spreading are exact adjoints with a single gather/scatter. The projection is still
exact to round-off (see :mod:`fishjax.fluid`), and on a periodic grid the MAC and
half-staggered schemes have the same cost (one FFT pair per projection).

Node arrays have shape ``(nx, ny)`` (scalars) or ``(2, nx, ny)`` (vectors); axis ``-2``
is x and axis ``-1`` is y.
"""

from __future__ import annotations

import functools

import equinox as eqx
import numpy as np


def _require(cond: bool, name: str, allowed: str, value) -> None:
    if not cond:
        raise ValueError(f"{name} must be {allowed}; got {value!r}")


class Grid(eqx.Module):
    """A uniform doubly periodic grid of ``nx x ny`` cells on a box ``lx x ly``.

    **Arguments:**

    - `nx`, `ny`: number of cells (= nodes) in x and y; even and >= 4, so that the
      checkerboard null mode of the half-staggered projection is well defined.
    - `lx`, `ly`: box lengths (> 0), in units of the body length L.
    """

    nx: int = eqx.field(static=True)
    ny: int = eqx.field(static=True)
    lx: float = eqx.field(static=True)
    ly: float = eqx.field(static=True)

    def __check_init__(self):
        for name, n in (("nx", self.nx), ("ny", self.ny)):
            _require(isinstance(n, (int, np.integer)) and n >= 4 and n % 2 == 0,
                     name, "an even integer >= 4", n)
        for name, length in (("lx", self.lx), ("ly", self.ly)):
            _require(np.isfinite(length) and length > 0, name, "a finite length > 0", length)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.nx, self.ny)

    @property
    def hx(self) -> float:
        return self.lx / self.nx

    @property
    def hy(self) -> float:
        return self.ly / self.ny

    @property
    def cell_area(self) -> float:
        return self.hx * self.hy

    def nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates ``(X, Y)``, each ``(nx, ny)``, in the grid's own frame."""
        return _mesh(self.nx, self.ny, self.hx, self.hy, 0.0)

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates ``(X, Y)``, each ``(nx, ny)``."""
        return _mesh(self.nx, self.ny, self.hx, self.hy, 0.5)

    def angles(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete wave angles ``theta = k h`` on the ``rfft2`` layout, shapes ``(nx, 1)``
        and ``(1, ny//2+1)``, in radians."""
        tx = 2 * np.pi * np.fft.fftfreq(self.nx)[:, None]
        ty = 2 * np.pi * np.fft.rfftfreq(self.ny)[None, :]
        return tx, ty


@functools.lru_cache(maxsize=64)
def _mesh(nx, ny, hx, hy, offset):
    x = (np.arange(nx) + offset) * hx
    y = (np.arange(ny) + offset) * hy
    X, Y = np.meshgrid(x, y, indexing="ij")
    X.setflags(write=False)
    Y.setflags(write=False)
    return X, Y
