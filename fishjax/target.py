"""The target the controllers track ([S] eqs. 16-17): a small static module on
:class:`~fishjax.population.TrackingScene` (``target=Straight(speed=0.2)``), owning its
own parameters, called as ``target(t, start) -> (position (2,), velocity (2,))`` with
``start`` (2,) where it is at ``t = 0``. A new path is one more class here (and a name in
:data:`TARGETS` for the command line).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .grid import _require


class Straight(eqx.Module):
    """Along +x at `speed` v (>= 0): ``x = x0 + v t``, ``y = y0`` ([S] eq. 16)."""

    speed: float = eqx.field(static=True, default=0.2)

    def __check_init__(self):
        _require(self.speed >= 0, "target_speed", ">= 0", self.speed)

    def __call__(self, t, start):
        start = jnp.asarray(start)
        v = self.speed
        return start + jnp.stack([v * t, 0.0 * t]), jnp.stack([v, 0.0 * v])


class Sinusoidal(eqx.Module):
    """``x = x0 + v t``, ``y = y0 + A sin(omega t)`` ([S] eq. 17: A = 2, omega = 0.05 pi):
    `speed` v (>= 0), `amplitude` A (>= 0), `omega` (> 0)."""

    speed: float = eqx.field(static=True, default=0.2)
    amplitude: float = eqx.field(static=True, default=2.0)
    omega: float = eqx.field(static=True, default=0.05 * float(jnp.pi))

    def __check_init__(self):
        _require(self.speed >= 0, "target_speed", ">= 0", self.speed)
        _require(self.amplitude >= 0, "target_amplitude", ">= 0", self.amplitude)
        _require(self.omega > 0, "target omega", "> 0", self.omega)

    def __call__(self, t, start):
        start = jnp.asarray(start)
        v, a, w = self.speed, self.amplitude, self.omega
        pos = start + jnp.stack([v * t, a * jnp.sin(w * t)])
        return pos, jnp.stack([v + 0.0 * t, a * w * jnp.cos(w * t)])


#: The paths by their names in a run configuration (``target = "straight"``).
TARGETS = {"straight": Straight, "sinusoidal": Sinusoidal}


def target_from_config(cfg: dict):
    """The target of a run configuration: ``cfg["target"]`` names the path,
    ``cfg["target_speed"]`` and (sinusoidal) ``cfg["target_amplitude"]`` its parameters."""
    _require(cfg["target"] in TARGETS, "target", f"one of {tuple(TARGETS)}", cfg["target"])
    if cfg["target"] == "straight":
        return Straight(speed=cfg["target_speed"])
    return Sinusoidal(speed=cfg["target_speed"], amplitude=cfg["target_amplitude"])
