"""The PID controller rules of [S] section 3.1 on synthetic signals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax.controller import (ControllerConfig, Gains, check_gains, control_update,
                                heading_error, init_controller, pid, position_error,
                                split_bias)
from fishjax.target import Sinusoidal, Straight

AMAX = 0.25


@pytest.mark.parametrize("a0,beta,expect", [
    (0.1, 0.05, (0.075, 0.125)),            # inside the envelope: eq. 8 as is
    (0.24, 0.1, (AMAX - 0.1, AMAX)),        # right side over alpha_max: shifted to the left [S]
    (0.24, -0.1, (AMAX, AMAX - 0.1)),       # mirror
    (0.0, 0.1, (0.0, 0.1)),                 # bias alone: left clipped at 0, right = beta (S7)
    (0.02, -0.1, (0.1, 0.0)),
    (AMAX, 0.0, (AMAX, AMAX)),
])
def test_split_bias(a0, beta, expect):
    al, ar = split_bias(jnp.asarray(a0), jnp.asarray(beta), AMAX)
    np.testing.assert_allclose([al, ar], expect, atol=1e-15)
    # the difference is the bias whenever the envelope allows it
    if 0 <= a0 + beta / 2 <= AMAX and 0 <= a0 - beta / 2 <= AMAX:
        assert abs(float(ar - al) - beta) < 1e-15


def test_pid_proportional_integral_derivative_and_antiwindup():
    out, i = pid(2.0, 0.5, 0.1, 0.03, 0.0, 0.2, 0.0, 1.0, 0.01)
    assert abs(float(out) - (2 * 0.03 + 0.5 * 0.0003 + 0.1 * 0.2)) < 1e-15
    assert abs(float(i) - 0.0003) < 1e-15
    # saturated: clipped and the integral frozen
    out, i = pid(2.0, 0.5, 0.0, 1.0, 0.4, 0.0, 0.0, 1.0, 0.01)
    assert float(out) == 1.0 and float(i) == 0.4
    out, i = pid(2.0, 0.5, 0.0, -1.0, 0.4, 0.0, 0.0, 1.0, 0.01)
    assert float(out) == 0.0 and float(i) == 0.4
    # a constant error integrates until the output saturates, then stops: no windup
    integ, outs = 0.0, []
    for _ in range(400):
        o, integ = pid(0.0, 1.0, 0.0, 1.0, integ, 0.0, 0.0, 0.25, 0.01)
        outs.append(float(o))
    assert max(outs) == 0.25 and float(integ) <= 0.25 + 1e-12
    o, integ = pid(0.0, 1.0, 0.0, -1.0, integ, 0.0, 0.0, 0.25, 0.01)
    assert float(o) < 0.25                       # leaves saturation at once when the error flips


def test_position_error_sign():
    v = jnp.asarray([0.2, 0.0])
    assert float(position_error(jnp.asarray([3.0, 4.0]), v)) == 5.0      # target ahead, moving away
    assert float(position_error(jnp.asarray([-3.0, 4.0]), v)) == -5.0    # swimmer overshot
    assert float(position_error(jnp.asarray([-3.0, 4.0]), jnp.zeros(2))) == 5.0   # stationary


def test_heading_error_sign_and_range():
    h = jnp.asarray([1.0, 0.0])
    assert abs(float(heading_error(jnp.asarray([1.0, -1.0]), h)) - np.pi / 4) < 1e-15   # right: +
    assert abs(float(heading_error(jnp.asarray([1.0, 1.0]), h)) + np.pi / 4) < 1e-15    # left: -
    assert abs(float(heading_error(jnp.asarray([-1.0, -1e-12]), h)) - np.pi) < 1e-9


def _drive(config, gains, com_fn, head_fn, tail_fn, target_fn, t_end):
    st = init_controller(config)
    upd = jax.jit(lambda st, t, c, h, tl, x, v: control_update(config, gains, st, t, c, h, tl, x, v))
    hist = []
    for k in range(int(round(t_end / config.dt_c))):
        t = k * config.dt_c
        x, v = target_fn(t)
        st, (al, ar) = upd(st, t, com_fn(t), head_fn(t), tail_fn(t), x, v)
        hist.append((t, float(st.alpha0), float(st.beta), float(al), float(ar), float(st.e1_bar_prev)))
    return st, np.array(hist)


def test_startup_gating_and_moving_average_derivative():
    cfg = ControllerConfig()
    gains = Gains.from_array(jnp.asarray([0.04, 0.0, 1.0, 0.1, 0.0, 0.0]))
    # the CoM sways at the beat frequency on top of a steady approach to a fixed point target
    T = cfg.period
    com = lambda t: jnp.asarray([0.1 * t, 0.05 * np.sin(2 * np.pi * t / T)])
    st, h = _drive(cfg, gains, com, lambda t: com(t) + jnp.asarray([0.5, 0.0]),
                   lambda t: com(t) - jnp.asarray([0.5, 0.0]),
                   lambda t: (jnp.asarray([5.0, 0.0]), jnp.zeros(2)), 6.0)
    t, a0, beta = h[:, 0], h[:, 1], h[:, 2]
    assert np.all(a0[t < 2] == AMAX) and np.all(beta[t < 4] == 0)
    assert np.any(a0[t >= 2] != AMAX) and np.any(beta[t >= 4] != 0)
    # the one-period moving average of e1 = |r| removes the sway: its slope is -0.1
    e1_bar = h[:, 5]
    slope = np.diff(e1_bar[(t > 2.5)]) / cfg.dt_c
    assert np.max(np.abs(slope + 0.1)) < 2e-3
    # alpha0 = kp e1 + kd d(e1_bar)/dt once the loop is on and unsaturated
    sel = t > 3
    e1 = np.hypot(5 - 0.1 * t[sel], 0.05 * np.sin(np.pi * t[sel]))
    assert np.max(np.abs(a0[sel] - (0.04 * e1 - 0.1))) < 3e-3
    # the objective integrals accumulate |e| dt
    assert abs(float(st.abs_e1) - np.sum([np.hypot(5 - 0.1 * tt, 0.05 * np.sin(np.pi * tt))
                                          for tt in t]) * cfg.dt_c) < 1e-9


def test_heading_loop_turns_toward_the_target():
    cfg = ControllerConfig(t_forward=0.0, t_heading=0.0)
    gains = Gains.from_array(jnp.asarray([0.1, 0.0, 0.0, 0.2, 0.0, 0.0]))
    head, tail = (lambda t: jnp.asarray([0.5, 0.0])), (lambda t: jnp.asarray([-0.5, 0.0]))
    right = lambda t: (jnp.asarray([3.0, -1.0]), jnp.asarray([0.2, 0.0]))
    _, h = _drive(cfg, gains, lambda t: jnp.zeros(2), head, tail, right, 0.5)
    assert np.all(h[:, 2] > 0) and np.all(h[:, 4] > h[:, 3])     # right side stronger: turn right
    left = lambda t: (jnp.asarray([3.0, 1.0]), jnp.asarray([0.2, 0.0]))
    _, h = _drive(cfg, gains, lambda t: jnp.zeros(2), head, tail, left, 0.5)
    assert np.all(h[:, 2] < 0) and np.all(h[:, 3] > h[:, 4])


def test_the_activation_lag_follows_a_step_of_the_outputs_exponentially_and_is_off_by_default():
    # a point target 5 L ahead of a still swimmer: both loops on at once, the position
    # loop's output kp |r| = 0.2 from the first interval, the bias 0; the muscles start
    # at alpha_max (the start-up output)
    gains = Gains.from_array(jnp.asarray([0.04, 0.0, 0.0, 0.0, 0.0, 0.0]))
    still = (lambda t: jnp.zeros(2), lambda t: jnp.asarray([0.5, 0.0]),
             lambda t: jnp.asarray([-0.5, 0.0]), lambda t: (jnp.asarray([5.0, 0.0]), jnp.zeros(2)))
    tau = 0.05
    _, at_once = _drive(ControllerConfig(t_forward=0.0, t_heading=0.0), gains, *still, 0.3)
    cfg = ControllerConfig(t_forward=0.0, t_heading=0.0, activation_time=tau)
    _, lagged = _drive(cfg, gains, *still, 0.3)
    np.testing.assert_allclose(at_once[:, 1:5], [[0.2, 0.0, 0.2, 0.2]] * len(at_once), rtol=1e-12)
    np.testing.assert_array_equal(lagged[:, 1:3], at_once[:, 1:3])   # the outputs themselves
    k = np.arange(1, len(lagged) + 1)
    expected = 0.2 + (AMAX - 0.2) * np.exp(-k * cfg.dt_c / tau)
    np.testing.assert_allclose(lagged[:, 3], expected, rtol=1e-12)
    np.testing.assert_allclose(lagged[:, 4], expected, rtol=1e-12)
    with pytest.raises(ValueError, match=r"^activation_time must be >= 0"):
        ControllerConfig(activation_time=-0.1)


def test_targets():
    x, v = Straight(speed=0.2)(3.0, jnp.asarray([1.0, 0.5]))
    np.testing.assert_allclose(x, [1.6, 0.5])
    np.testing.assert_allclose(v, [0.2, 0.0])
    x, v = Sinusoidal(speed=0.2)(10.0, jnp.zeros(2))
    np.testing.assert_allclose(x, [2.0, 2 * np.sin(0.5 * np.pi)], atol=1e-15)
    np.testing.assert_allclose(v, [0.2, 2 * 0.05 * np.pi * np.cos(0.5 * np.pi)], atol=1e-15)
    x, v = Sinusoidal(speed=0.04, amplitude=0.4)(5.0, jnp.zeros(2))
    np.testing.assert_allclose(x, [0.2, 0.4 * np.sin(0.25 * np.pi)], atol=1e-15)
    np.testing.assert_allclose(v, [0.04, 0.4 * 0.05 * np.pi * np.cos(0.25 * np.pi)], atol=1e-15)


def test_bad_genomes():
    lo, hi = np.zeros(6), np.array([0.5, 0.05, 2, 0.2, 0.02, 1])
    check_gains(np.full((4, 6), 0.01), lo, hi)
    with pytest.raises(ValueError, match=r"^genome must have shape \(N, 6\)"):
        check_gains(np.zeros((4, 5)), lo, hi)
    with pytest.raises(ValueError, match=r"^ki_position must be in \[0.0, 0.05\]"):
        check_gains(np.array([[0.1, 0.5, 0, 0, 0, 0]]), lo, hi)
    with pytest.raises(ValueError, match=r"^kd_heading must be"):
        check_gains(np.array([[0.1, 0, 0, 0, 0, np.nan]]), lo, hi)
    with pytest.raises(ValueError, match=r"^alpha_max must be in \(0, 1\)"):
        ControllerConfig(alpha_max=1.5)
