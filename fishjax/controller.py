"""Feedback control of the swimmer: two PID loops on the contraction amplitude and bias
([S] section 3.1, eqs. 8-11; docs/method.md 4.1).

- Amplitude/bias split (eq. 8): ``alpha_R = alpha0 + beta/2``, ``alpha_L = alpha0 - beta/2``
  with ``0 <= alpha0 <= alpha_max`` and ``|beta| <= beta_max``. The part of the bias that
  would push a side above ``alpha_max`` is shifted to the other side [S]; **[R]** by the
  same rule a side that would go below 0 is set to 0 and the other to ``|beta|``.
- PID (eq. 9) with clipping to the output range and an integrator that stops while the
  output is saturated (anti-windup [S]).
- Position loop: ``e1 = |r| sgn(r . v)`` (``|r|`` for a stationary target), ``r = x_t - x_com``
  (eq. 10); its derivative from the one-period moving average (eq. 11).
- Heading loop: ``e2`` = the signed angle from the period-averaged tail-to-head chord to
  ``r``, positive when the target is to the right **[R]**, so positive gains turn the
  swimmer toward it (a positive beta turns right [S]); no filter on its derivative [S].
- Start-up [S]: the forward loop switches on at ``t_forward`` (2) and the heading loop at
  ``t_heading`` (4); before that ``alpha0 = alpha_max`` and ``beta = 0``.
- Activation **[R]**, off by default: with ``activation_time = tau > 0`` the muscles'
  ``(alpha_L, alpha_R)`` follow the controller's with a first-order lag, ``alpha <- alpha
  + (1 - exp(-dt_c / tau)) (alpha_cmd - alpha)`` once per interval, instead of stepping to
  them (the seed's outputs applied at once, zero-order hold).

All functions are pure and work under ``jit``/``vmap``; the controller runs every control
interval ``dt_c`` with zero-order hold in between.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .grid import _require
from .params import check_range

GAIN_NAMES = ("kp_position", "ki_position", "kd_position", "kp_heading", "ki_heading",
              "kd_heading")


class ControllerConfig(eqx.Module):
    """Static controller settings.

    - `alpha_max`: upper bound of alpha0 and of each side, in (0, 1) (**[R]** 0.25, the top
      of the seed's monotonic regime; the seed gives no number).
    - `beta_max`: bias bound (``None`` = alpha_max / 2, "in practice" [S]).
    - `period`: actuation period T (moving-average window), > 0.
    - `dt_c`: control interval, > 0 (**[R]** 0.01 = T/200); the window holds
      ``round(T / dt_c)`` samples.
    - `t_forward`, `t_heading`: switch-on times of the two loops [S: 2 and 4].
    - `activation_time`: the muscles' activation time constant tau (>= 0, in time units);
      **[R]** 0 (default): the outputs step to their new values every interval, as in the
      seed. Muscle does not step: where the outputs jump between their bounds from one
      interval to the next (the sign of ``e1`` flipping abeam of the target, the heading
      loop chattering; docs/tracking_study.md), the body is struck at the control rate.
      Absent from the compiled controller when 0.
    """

    alpha_max: float = eqx.field(static=True, default=0.25)
    beta_max: float | None = eqx.field(static=True, default=None)
    period: float = eqx.field(static=True, default=2.0)
    dt_c: float = eqx.field(static=True, default=0.01)
    t_forward: float = eqx.field(static=True, default=2.0)
    t_heading: float = eqx.field(static=True, default=4.0)
    activation_time: float = eqx.field(static=True, default=0.0)

    def __check_init__(self):
        _require(0 < self.alpha_max < 1, "alpha_max", "in (0, 1)", self.alpha_max)
        if self.beta_max is not None:
            _require(0 <= self.beta_max <= self.alpha_max, "beta_max", "in [0, alpha_max]",
                     self.beta_max)
        _require(self.period > 0, "period", "> 0", self.period)
        _require(0 < self.dt_c <= self.period, "dt_c", "in (0, period]", self.dt_c)
        _require(self.activation_time >= 0, "activation_time", ">= 0", self.activation_time)

    @property
    def bias_max(self) -> float:
        return self.alpha_max / 2 if self.beta_max is None else self.beta_max

    @property
    def window(self) -> int:
        return max(1, int(round(self.period / self.dt_c)))


class Gains(eqx.Module):
    """The six PID gains (traced; the optimiser's genome, in :data:`GAIN_NAMES` order)."""

    kp_position: jax.Array
    ki_position: jax.Array
    kd_position: jax.Array
    kp_heading: jax.Array
    ki_heading: jax.Array
    kd_heading: jax.Array

    @staticmethod
    def from_array(genome) -> "Gains":
        """From a genome (..., 6)."""
        g = jnp.asarray(genome)
        return Gains(*(g[..., i] for i in range(6)))

    def as_array(self):
        return jnp.stack([getattr(self, n) for n in GAIN_NAMES], axis=-1)


def split_bias(alpha0, beta, alpha_max):
    """``(alpha_L, alpha_R)`` from amplitude and bias ([S] eq. 8 with the envelope shift).

    Inputs are assumed already clipped (``0 <= alpha0 <= alpha_max``, ``|beta| <= alpha_max``).
    """
    a_r, a_l = alpha0 + beta / 2, alpha0 - beta / 2
    over_r, over_l = a_r > alpha_max, a_l > alpha_max
    a_r, a_l = (jnp.where(over_r, alpha_max, jnp.where(over_l, alpha_max + beta, a_r)),
                jnp.where(over_l, alpha_max, jnp.where(over_r, alpha_max - beta, a_l)))
    under_r, under_l = a_r < 0, a_l < 0
    a_r, a_l = (jnp.where(under_r, 0.0, jnp.where(under_l, jnp.abs(beta), a_r)),
                jnp.where(under_l, 0.0, jnp.where(under_r, jnp.abs(beta), a_l)))
    return a_l, a_r


def pid(kp, ki, kd, error, integral, derivative, lo, hi, dt):
    """One PID update ([S] eq. 9) with clipping and anti-windup.

    Returns ``(output, integral)``: the output clipped to ``[lo, hi]``; the integral of the
    error advances by ``error dt`` only when the unclipped output with that advance stays
    inside the range.
    """
    trial = integral + error * dt
    raw = kp * error + ki * trial + kd * derivative
    inside = (raw >= lo) & (raw <= hi)
    return jnp.clip(raw, lo, hi), jnp.where(inside, trial, integral)


def position_error(r, v_target):
    """``e1 = |r| sgn(r . v)`` ([S] eq. 10); ``|r|`` for a stationary target (v = 0)."""
    dist = jnp.linalg.norm(r)
    dot = jnp.dot(r, v_target)
    moving = jnp.linalg.norm(v_target) > 0
    return jnp.where(moving, dist * jnp.where(dot >= 0, 1.0, -1.0), dist)


def heading_error(r, chord):
    """Signed angle from the heading ``chord`` to ``r``, positive when r points to the
    right of the heading (clockwise), in (-pi, pi]."""
    return jnp.arctan2(r[0] * chord[1] - r[1] * chord[0], jnp.dot(r, chord))


class ControllerState(eqx.Module):
    """Controller memory. Ring buffers of the last ``window`` samples of ``e1`` and of the
    tail-to-head chord, the number of samples taken, the two integrals, the previous
    filtered ``e1`` and ``e2`` (for the derivatives), the current outputs, the muscles'
    ``alpha_l``, ``alpha_r`` (the outputs split, or lagging them: `activation_time`), and the
    running integrals of ``|e1|`` and ``|e2|`` (the tracking objective)."""

    e1_buf: jax.Array
    chord_buf: jax.Array
    count: jax.Array
    i1: jax.Array
    i2: jax.Array
    e1_bar_prev: jax.Array
    e2_prev: jax.Array
    alpha0: jax.Array
    beta: jax.Array
    alpha_l: jax.Array
    alpha_r: jax.Array
    abs_e1: jax.Array
    abs_e2: jax.Array


def init_controller(config: ControllerConfig, dtype="float64") -> ControllerState:
    z = jnp.zeros((), dtype)
    return ControllerState(e1_buf=jnp.zeros(config.window, dtype),
                           chord_buf=jnp.zeros((config.window, 2), dtype),
                           count=jnp.zeros((), jnp.int32), i1=z, i2=z, e1_bar_prev=z, e2_prev=z,
                           alpha0=jnp.asarray(config.alpha_max, dtype), beta=z,
                           alpha_l=jnp.asarray(config.alpha_max, dtype),
                           alpha_r=jnp.asarray(config.alpha_max, dtype), abs_e1=z, abs_e2=z)


def control_update(config: ControllerConfig, gains: Gains, state: ControllerState, t, com,
                   head, tail, target, target_velocity):
    """One control interval at time ``t``: measure, filter, run both PIDs, hold the outputs.

    **Arguments:** `com`, `head`, `tail`, `target`, `target_velocity`: (2,) arrays.
    **Returns:** ``(state, (alpha_L, alpha_R))``.
    """
    dtc, w = config.dt_c, config.window
    r = target - com
    e1 = position_error(r, target_velocity)
    slot = state.count % w
    e1_buf = state.e1_buf.at[slot].set(e1)
    chord_buf = state.chord_buf.at[slot].set(head - tail)
    filled = jnp.minimum(state.count + 1, w)
    valid = jnp.arange(w) < filled
    e1_bar = jnp.sum(jnp.where(valid, e1_buf, 0.0)) / filled
    chord = jnp.sum(jnp.where(valid[:, None], chord_buf, 0.0), axis=0) / filled
    e2 = heading_error(r, chord)
    first = state.count == 0
    de1 = jnp.where(first, 0.0, (e1_bar - state.e1_bar_prev) / dtc)
    de2 = jnp.where(first, 0.0, (e2 - state.e2_prev) / dtc)
    fwd_on, head_on = t >= config.t_forward, t >= config.t_heading
    a0, i1 = pid(gains.kp_position, gains.ki_position, gains.kd_position, e1, state.i1, de1,
                 0.0, config.alpha_max, dtc)
    bm = config.bias_max
    b, i2 = pid(gains.kp_heading, gains.ki_heading, gains.kd_heading, e2, state.i2, de2, -bm, bm,
                dtc)
    a0 = jnp.where(fwd_on, a0, config.alpha_max)
    i1 = jnp.where(fwd_on, i1, state.i1)
    b = jnp.where(head_on, b, 0.0)
    i2 = jnp.where(head_on, i2, state.i2)
    al, ar = split_bias(a0, b, config.alpha_max)
    if config.activation_time > 0:
        w = 1.0 - np.exp(-dtc / config.activation_time)
        al, ar = state.alpha_l + w * (al - state.alpha_l), state.alpha_r + w * (ar - state.alpha_r)
    new = ControllerState(e1_buf=e1_buf, chord_buf=chord_buf, count=state.count + 1, i1=i1, i2=i2,
                          e1_bar_prev=e1_bar, e2_prev=e2, alpha0=a0, beta=b, alpha_l=al,
                          alpha_r=ar, abs_e1=state.abs_e1 + jnp.abs(e1) * dtc,
                          abs_e2=state.abs_e2 + jnp.abs(e2) * dtc)
    return new, (al, ar)


def check_gains(genome, lower, upper) -> None:
    """A genome (N, 6) inside its bounds, finite; raises ``ValueError`` naming the gain."""
    g = np.asarray(genome, float)
    if g.ndim != 2 or g.shape[1] != 6:
        raise ValueError(f"genome must have shape (N, 6); got {g.shape}")
    for i, name in enumerate(GAIN_NAMES):
        check_range(name, g[:, i], lo=float(lower[i]), hi=float(upper[i]))
