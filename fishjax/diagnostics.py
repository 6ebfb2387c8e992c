"""Flow diagnostics on the half-staggered grid. All are pure functions of node fields.

Integrals use the grid's cell area as the quadrature weight (the trapezoid rule, exact
for trigonometric polynomials resolved by the grid).
"""

from __future__ import annotations

import jax.numpy as jnp

from .fluid import curl, divergence
from .grid import Grid
from .runner import CFL, NONFINITE, first_failure


def vorticity(u, grid: Grid):
    """Vorticity ``dv/dx - du/dy`` at the cell centres, (nx, ny), 1/time."""
    return curl(u, grid)


def kinetic_energy(u, grid: Grid):
    """Total kinetic energy ``(1/2) sum |u|^2 hx hy`` (per unit depth, density 1)."""
    return 0.5 * jnp.sum(u * u, axis=(-3, -2, -1)) * grid.cell_area


def momentum(u, grid: Grid):
    """Total momentum ``sum u hx hy``, shape (2,)."""
    return jnp.sum(u, axis=(-2, -1)) * grid.cell_area


def max_cfl(u, frame_u, dt, grid: Grid):
    """Maximum advective CFL number ``max(|u - U|_x dt/hx + |u - U|_y dt/hy)``."""
    a = jnp.abs(u - frame_u[:, None, None])
    return jnp.max(a[0] * dt / grid.hx + a[1] * dt / grid.hy)


def max_divergence(u, grid: Grid):
    """``max |D u|`` at the centres (1/time)."""
    return jnp.max(jnp.abs(divergence(u, grid)))


def enstrophy(u, grid: Grid):
    """``(1/2) sum omega^2 hx hy``."""
    w = curl(u, grid)
    return 0.5 * jnp.sum(w * w) * grid.cell_area


def flow_check(grid: Grid, cfl_max: float = 1.0):
    """Rollout health check for a flow state: non-finite velocity or CFL above ``cfl_max``."""

    def check(state, params):
        c = max_cfl(state.u, state.frame_u, params.dt, grid)
        return first_failure([jnp.where(jnp.isfinite(c), 0, NONFINITE),
                              jnp.where(c > cfl_max, CFL, 0)])

    return check


def velocity_from_vorticity(omega, grid: Grid):
    """The zero-mean periodic velocity whose (spectral) curl is ``omega`` (nx, ny):
    ``psi = -lap^{-1} omega``, ``u = (d psi/dy, -d psi/dx)``, on the points where
    ``omega`` lives. Returns (2, nx, ny). A post-processing diagnostic (e.g. the wake of
    stored vorticity snapshots), not a solver operator."""
    kx = 2 * jnp.pi * jnp.fft.fftfreq(grid.nx, grid.hx)[:, None]
    ky = 2 * jnp.pi * jnp.fft.rfftfreq(grid.ny, grid.hy)[None, :]
    k2 = kx**2 + ky**2
    psi = jnp.fft.rfft2(omega) / jnp.where(k2 == 0, 1.0, k2)
    psi = jnp.where(k2 == 0, 0.0, psi)
    s = grid.shape
    return jnp.stack([jnp.fft.irfft2(1j * ky * psi, s=s), jnp.fft.irfft2(-1j * kx * psi, s=s)])
