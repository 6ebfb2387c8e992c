"""How the periodic box moves with a body (docs/method.md 3.3): a small static module on
:class:`~fishjax.coupling.SwimmerConfig` (``frame=Follow()``) that gives the box velocity
``U^{n+1}`` from ``U^n`` and the body's node velocities. The flow equations are exact for
any ``U(t)`` (the frame terms of :mod:`fishjax.fluid`); the choice only keeps the body near
the box centre and the advective CFL number low. A new frame is one more class here.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .grid import _require


class Follow(eqx.Module):
    """The box follows the body's centre-of-mass velocity low-passed with time constant
    `tau`, ``dU/dt = (u_com - U) / tau`` (forward Euler); `tau` ``None``: the actuation
    period (a body without actuation must give one)."""

    tau: float | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.tau is not None:
            _require(self.tau > 0, "frame tau", "> 0", self.tau)

    def __call__(self, frame_u, v, dv, dt, period):
        """``U^{n+1}`` from ``U^n`` (2,), node velocities `v` (Nl, 2) with areas `dv` (Nl,)
        and the actuation `period` (used when `tau` is None)."""
        tau = period if self.tau is None else self.tau
        u_com = jnp.sum(dv[:, None] * v, axis=0) / jnp.sum(dv)
        return frame_u + dt / tau * (u_com - frame_u)


class Fixed(eqx.Module):
    """The box stays where it is, ``U = 0`` (nothing of the body is read)."""

    def __call__(self, frame_u, v, dv, dt, period):
        return frame_u


#: The frames a scene may use.
FRAMES = (Follow, Fixed)
