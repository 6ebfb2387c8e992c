"""The eq. 15 travelling-wave fit and the swimming-frame midline."""

import numpy as np
import pytest

from fishjax.gait import (COEFFICIENTS, SEED_FIT, envelope_curve, fit_travelling_wave,
                          reverse_x, seed_envelope, swimming_frame, travelling_wave)


def _samples(coef, noise=0.0, n_x=41, n_t=20, seed=0):
    x, t = np.meshgrid(np.linspace(0, 1, n_x), np.arange(n_t) / n_t)
    y = travelling_wave(coef, x, t)
    return x, t, y + noise * np.random.default_rng(seed).normal(size=y.shape)


def test_fit_recovers_the_seed_coefficients_from_noisy_samples():
    coef = [SEED_FIT[k] for k in COEFFICIENTS]
    fit = fit_travelling_wave(*_samples(coef, noise=0.003))
    for k, want in SEED_FIT.items():
        assert fit[k] == pytest.approx(want, abs=0.01), k
    assert fit["rms"] == pytest.approx(0.003, rel=0.1)      # the residual is the noise


def test_fit_reports_the_canonical_branch_of_a_sign_flipped_wave():
    """(-env) sin(theta + pi) is the same curve: phi comes back in [0, pi), env flipped."""
    a, b, c, k, w, phi = (SEED_FIT[n] for n in COEFFICIENTS)
    fit = fit_travelling_wave(*_samples([-a, -b, -c, k, w, phi + np.pi]))
    assert fit["phi"] == pytest.approx(phi, abs=1e-6)
    assert fit["a"] == pytest.approx(a, abs=1e-6)
    assert envelope_curve(fit, 1.0) == pytest.approx(a + b + c, abs=1e-6)


def test_reverse_x_is_the_same_curve_from_the_other_end_and_flips_the_wave():
    """eq. 15 in x' = 1 - x: the same y at every (x, t), k of the other sign (the wave's
    direction in the body is unchanged, its sign in x flips), twice reversed the original;
    the seed's envelope read from either end agrees at mid-body and swaps head and tail."""
    coef = [SEED_FIT[k] for k in COEFFICIENTS]
    x, t = np.meshgrid(np.linspace(0, 1, 41), np.arange(20) / 20)
    rev = reverse_x(coef)
    np.testing.assert_allclose(travelling_wave(rev, 1.0 - x, t), travelling_wave(coef, x, t),
                               atol=1e-12)
    assert rev[3] == pytest.approx(-0.4) and 0 <= rev[5] < np.pi
    np.testing.assert_allclose(reverse_x(rev), coef, atol=1e-12)
    head, mid, tail = seed_envelope([0.0, 0.5, 1.0], "head")
    assert (head, mid, tail) == pytest.approx((0.07, 0.2125, 0.28), abs=1e-12)
    np.testing.assert_allclose(seed_envelope([0.0, 0.5, 1.0], "tail"), [tail, mid, head],
                               atol=1e-12)
    with pytest.raises(ValueError, match="x_from"):
        seed_envelope(0.5, "middle")


def test_swimming_frame_removes_translation_and_rotation():
    """A straight body at any position and heading has zero lateral deflection and x from
    0 (head) to L (tail); a rigid rotation of a wavy body leaves (x, y) unchanged."""
    s = np.linspace(0, 1, 21)
    coef = [SEED_FIT[k] for k in COEFFICIENTS]
    t = np.arange(10)[:, None] / 10
    body = np.stack([-s + 0 * t, travelling_wave(coef, s, t)], -1)  # head at x = 0, swims +x
    rot = lambda p, a: p @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    x0, y0 = swimming_frame(body)
    x1, y1 = swimming_frame(rot(body, 0.7) + np.array([3.0, -2.0]))
    np.testing.assert_allclose(x1, x0, atol=1e-12)
    np.testing.assert_allclose(y1, y0, atol=1e-12)
    xs, ys = swimming_frame(np.stack([-s, 0 * s], -1)[None].repeat(3, 0) + 5.0)
    np.testing.assert_allclose(xs[0], s, atol=1e-12)
    assert np.abs(ys).max() < 1e-12


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_turning_recovers_radius_rate_and_sign_through_a_beat(direction):
    """CoM on a circle of radius 2 at speed 0.1 with a tail-beat wiggle: 1/R = 0.5, positive
    for a clockwise (right) turn, negative for an anticlockwise one."""
    from fishjax.gait import turning

    t = np.arange(0, 20, 0.02)
    R, speed = 2.0, 0.1
    th = np.pi / 2 - direction * speed / R * t
    com = R * np.stack([np.cos(th), np.sin(th)], 1)
    fwd = -direction * np.stack([-np.sin(th), np.cos(th)], 1)
    wig = 0.02 * np.sin(np.pi * t)[:, None] * np.stack([-fwd[:, 1], fwd[:, 0]], 1)
    out = turning(t, com + 0.5 * wig, com + 0.5 * fwd + wig, com - 0.5 * fwd - wig, period=2.0)
    assert out["curvature"] == pytest.approx(direction / R, rel=2e-3)
    assert out["curvature_circle"] == pytest.approx(direction / R, rel=2e-3)
    assert out["turn_rate"] == pytest.approx(direction * speed / R, rel=2e-3)
    assert out["speed"] == pytest.approx(speed, rel=2e-3)


def test_velocity_from_vorticity_inverts_the_curl_of_a_shear_mode():
    """u = (sin(2 pi y / ly), 0) has omega = -(2 pi/ly) cos(2 pi y / ly); the inversion gives u."""
    import jax.numpy as jnp

    from fishjax.diagnostics import velocity_from_vorticity
    from fishjax.grid import Grid

    grid = Grid(32, 16, 2.0, 1.0)
    X, Y = grid.centres()
    k = 2 * np.pi / grid.ly
    u = np.asarray(velocity_from_vorticity(jnp.asarray(-k * np.cos(k * Y)), grid))
    np.testing.assert_allclose(u[0], np.sin(k * Y), atol=1e-12)
    np.testing.assert_allclose(u[1], 0.0, atol=1e-12)
