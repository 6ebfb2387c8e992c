"""The active stretch field lambda_a(s, Y, t): the seed's muscle model ([S] eq. 3, 8).

Sinusoidal law, with the typos of [S] eq. 3 corrected as docs/method.md 2.4 explains
(inactive means ``lambda_a = 1``, not 0; the R half-period uses ``|sin|``; the R decay is
measured from the R face)::

    lambda_a = 1 - alpha_L sin+(2 pi t/T)  exp(-(h - Y)/d0)     while sin(2 pi t/T) >= 0
    lambda_a = 1 - alpha_R sin+(-2 pi t/T) exp(-Y/d0)           while sin(2 pi t/T) <  0

on the active segment ``head <= s <= head + delta`` and 1 elsewhere. One face contracts at
a time: the left (Y = h) face in the first half of each period, the right face in the
second ([S]; ``first="right"`` swaps the order, the mirror image of the seed's start).
``alpha_L`` and ``alpha_R`` are traced, so a controller may change them every control
interval.

Constant law (static tests): ``lambda_a = 1 - alpha_L exp(-(h-Y)/d0) - alpha_R exp(-Y/d0)``
on the active segment (with one of the two amplitudes zero it is the one-face profile).

Each law is a small static module, called as ``law(geometry, s, Y, t, alpha_L, alpha_R)
-> lambda_a``: :class:`Sinusoidal` (the seed's) and :class:`Constant`; a new law is one
more class here.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .beam import BeamGeometry
from .grid import _require
from .params import check_range


class Sinusoidal(eqx.Module):
    """The seed's law (module docstring): the faces contract in turn with ``|sin(2 pi t /
    T)|``, the ``first`` face (``"left"`` [S] or ``"right"``) in the first half of each
    `period` T (> 0; [S]: 2)."""

    period: float = eqx.field(static=True, default=2.0)
    first: str = eqx.field(static=True, default="left")

    def __check_init__(self):
        _require(self.period > 0, "period (T)", "> 0", self.period)
        _require(self.first in ("left", "right"), "first", "'left' or 'right'", self.first)

    def __call__(self, geometry: BeamGeometry, s, Y, t, alpha_l, alpha_r):
        """``lambda_a`` at body points ``(s, Y)`` (any shape) at time ``t``."""
        f_l, f_r = face_profiles(geometry, s, Y)
        phase = jnp.sin(2 * jnp.pi * t / self.period)
        if self.first == "right":
            phase = -phase
        return 1 - alpha_l * jnp.maximum(phase, 0) * f_l - alpha_r * jnp.maximum(-phase, 0) * f_r


class Constant(eqx.Module):
    """Both faces held at their amplitudes, ``lambda_a = 1 - alpha_L f_L - alpha_R f_R``
    (static tests); no period."""

    def __call__(self, geometry: BeamGeometry, s, Y, t, alpha_l, alpha_r):
        f_l, f_r = face_profiles(geometry, s, Y)
        return 1 - alpha_l * f_l - alpha_r * f_r


#: The actuation laws a body may use.
LAWS = (Sinusoidal, Constant)


def check_amplitudes(alpha_l, alpha_r) -> None:
    """alpha_L, alpha_R in [0, 1) (a contraction ratio lambda_a = 1 - alpha > 0)."""
    check_range("alpha_L", alpha_l, lo=0, hi=1, hi_open=True)
    check_range("alpha_R", alpha_r, lo=0, hi=1, hi_open=True)


def face_profiles(geometry: BeamGeometry, s, Y):
    """Decay profiles ``(f_L, f_R)`` of the two faces times the active-segment mask."""
    on = (s >= geometry.head - 1e-12) & (s <= geometry.head + geometry.delta + 1e-12)
    d0 = geometry.decay
    f_l = jnp.where(on, jnp.exp(-(geometry.thickness - Y) / d0), 0.0)
    f_r = jnp.where(on, jnp.exp(-Y / d0), 0.0)
    return f_l, f_r
