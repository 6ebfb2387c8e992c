"""Swimming gait: the midline's lateral deflection in the swimming frame and the seed's
travelling-wave fit ([S] eq. 15, Fig. 3b; the seed's claim S2, docs/validation.md).

The seed fits the midline of a quasi-steady swimmer by

    y(x, t) = (a x^2 + b x + c) sin[2 pi (k x + omega t) + phi]          ([S] eq. 15)

with x the distance from the head along the swimming direction and, as the seed's
coefficients must be read, t in periods (omega = 1.0 for T = 2), y the lateral
deflection about the mean swimming line. The seed does not say which end is x = 0: read
from the head, its k = 0.4 and omega = 1 make a wave that runs from the tail to the head
(toward smaller x), which cannot drive the forward swimming and thrust wake it reports;
read from the tail (x = 0 at the tail of a body facing +x), the same wave runs from head to
tail. :func:`reverse_x` rewrites a fit in the other reading and :func:`seed_envelope`
gives the seed's envelope at stations from the head under either; the two readings agree
at mid-body (0.21 at s = 0.5) and swap head (0.07 or 0.28) and tail.

:func:`swimming_frame` builds (x, y) from snapshots of the body; :func:`fit_travelling_wave` fits eq. 15 by a grid over (k, phi)
with the envelope (a, b, c) solved by linear least squares at each grid point, then a
Gauss-Newton polish of all six coefficients.
"""

from __future__ import annotations

import numpy as np

COEFFICIENTS = ("a", "b", "c", "k", "omega", "phi")
SEED_FIT = {"a": -1.27, "b": 0.92, "c": 0.07, "k": 0.4, "omega": 1.0, "phi": 0.5}


def swimming_frame(midlines, heads=None):
    """Midlines (n_t, n_s, 2), head first, in the frame of the mean swimming line.

    The x axis is the direction of the mean head-minus-tail chord over the samples, the
    origin the mean head position projected on it, so x is the distance from the mean
    head position along the swimming direction and y the lateral deflection about the
    mean line (the mean of y over all samples is removed). Returns ``(x, y)``, each
    (n_t, n_s).
    """
    m = np.asarray(midlines, float)
    chord = np.mean(m[:, 0] - m[:, -1], axis=0)
    e = chord / np.linalg.norm(chord)
    n = np.array([-e[1], e[0]])
    rel = m - np.mean(m[:, 0], axis=0)
    x = -(rel @ e)                                     # grows from head to tail
    y = rel @ n
    return x, y - y.mean()


def travelling_wave(coef, x, t):
    """[S] eq. 15 at (x, t); ``coef`` = (a, b, c, k, omega, phi), t in periods."""
    a, b, c, k, w, phi = coef
    return (a * x**2 + b * x + c) * np.sin(2 * np.pi * (k * x + w * t) + phi)


def reverse_x(coef):
    """The same curve as eq. 15 with ``coef`` = (a, b, c, k, omega, phi), written in
    x' = 1 - x (the other end of the body as origin): (a, 2 a + b -> -(2 a + b),
    a + b + c, -k, omega, phi + 2 pi k), phi brought to [0, pi) by the envelope's sign as
    in :func:`fit_travelling_wave`. Returns a coefficient array."""
    a, b, c, k, w, phi = map(float, coef)
    return _canonical(np.array([a, -(2 * a + b), a + b + c, -k, w, phi + 2 * np.pi * k]))


def _canonical(coef):
    """The same curve with phi in [0, pi): ``(-env) sin(theta + pi) = env sin(theta)``."""
    coef = np.array(coef, float)
    if coef[5] % (2 * np.pi) >= np.pi:
        coef[:3], coef[5] = -coef[:3], coef[5] - np.pi
    coef[5] = coef[5] % (2 * np.pi)
    return coef


def seed_envelope(s, x_from: str = "head"):
    """The seed's fitted amplitude ``|a x^2 + b x + c|`` (Fig. 3b: a = -1.27, b = 0.92,
    c = 0.07) at stations ``s`` (fractions of the body length from the head), with the
    seed's x read from the head (``x_from="head"``: x = s, the frame of
    :func:`swimming_frame`) or from the tail (``"tail"``: x = 1 - s). Head / mid-body /
    tail: 0.07 / 0.2125 / 0.28 read from the head, 0.28 / 0.2125 / 0.07 from the tail."""
    if x_from not in ("head", "tail"):
        raise ValueError(f"seed_envelope: x_from must be 'head' or 'tail', got {x_from!r}")
    s = np.asarray(s, float)
    return np.abs(envelope_curve(SEED_FIT, s if x_from == "head" else 1.0 - s))


def _envelope_fit(x, t, y, k, w, phi):
    theta = np.sin(2 * np.pi * (k * x + w * t) + phi)
    A = np.stack([x**2 * theta, x * theta, theta], -1).reshape(-1, 3)
    abc, *_ = np.linalg.lstsq(A, y.ravel(), rcond=None)
    r = y.ravel() - A @ abc
    return abc, float(r @ r)


def fit_travelling_wave(x, t, y, omega=1.0, k_range=(-2.0, 2.0), n_grid=161,
                        polish: bool = True) -> dict:
    """Least-squares fit of [S] eq. 15 to samples ``y(x, t)`` (arrays of one shape,
    t in periods).

    The grid fixes ``omega`` (the actuation frequency) and searches k in ``k_range`` and
    phi in [0, 2 pi); the polish then frees all six coefficients. Because
    ``(-env) sin(theta + pi) = env sin(theta)``, phi is reported in [0, pi) (the seed's
    0.5 is) with the envelope's sign to match. With k, omega > 0 the wave travels toward
    smaller x. Returns the coefficients, ``rms`` (of the residual),
    ``rel_rms`` (over the rms of y) and the envelope ``a x^2 + b x + c`` at x = 0, 0.5, 1.
    """
    x, t, y = (np.asarray(v, float) for v in np.broadcast_arrays(x, t, y))
    best = None
    for k in np.linspace(*k_range, n_grid):
        for phi in np.linspace(0, 2 * np.pi, 48, endpoint=False):
            abc, res = _envelope_fit(x, t, y, k, omega, phi)
            if best is None or res < best[0]:
                best = (res, np.array([*abc, k, omega, phi]))
    coef = best[1]
    if polish:
        coef = _gauss_newton(coef, x.ravel(), t.ravel(), y.ravel())
    coef = _canonical(coef)
    r = y - travelling_wave(coef, x, t)
    out = dict(zip(COEFFICIENTS, map(float, coef)))
    out["rms"] = float(np.sqrt(np.mean(r**2)))
    out["rel_rms"] = out["rms"] / float(np.sqrt(np.mean(y**2)))
    out["envelope"] = {str(s): float(coef[0] * s**2 + coef[1] * s + coef[2]) for s in (0.0, 0.5, 1.0)}
    return out


def _gauss_newton(coef, x, t, y, iterations: int = 30):
    """Levenberg-damped Gauss-Newton on the six coefficients (forward-difference
    Jacobian; the model is smooth and six-dimensional)."""
    coef = np.array(coef, float)
    mu = 1e-3

    def resid(c):
        return y - travelling_wave(c, x, t)

    r = resid(coef)
    for _ in range(iterations):
        J = np.stack([(resid(coef + d) - r) / 1e-7 for d in 1e-7 * np.eye(6)], -1)
        H = J.T @ J
        step = np.linalg.solve(H + mu * np.diag(np.diag(H) + 1e-12), -J.T @ r)
        trial = coef + step
        rt = resid(trial)
        if rt @ rt < r @ r:
            coef, r, mu = trial, rt, mu / 3
        else:
            mu *= 10
    return coef


def envelope_curve(coef_or_fit, x):
    """``a x^2 + b x + c`` of a fit dict or coefficient sequence."""
    if isinstance(coef_or_fit, dict):
        a, b, c = coef_or_fit["a"], coef_or_fit["b"], coef_or_fit["c"]
    else:
        a, b, c = coef_or_fit[:3]
    return a * np.asarray(x) ** 2 + b * np.asarray(x) + c


def run_gait(path: str, periods: float = 1.0) -> dict:
    """Eq. 15 fitted to the last ``periods`` actuation periods of a ``fishjax swim`` file
    (its midline snapshots; store them densely, e.g. ``snapshot_every = T / 20``).

    Returns the fit (see :func:`fit_travelling_wave`) plus ``samples`` (snapshots used), the
    measured ``tail_amplitude`` (half the peak-to-peak lateral excursion of the tail) and
    ``amplitude``, the same at fractions of the body length from the head (compare with
    :func:`seed_envelope`: 0.07, 0.22, 0.24, 0.21, 0.05, 0.28 read from the head), and
    ``from_tail``, the fit's coefficients in the seed's other reading (:func:`reverse_x`).
    """
    from .analysis import last_snapshots

    setup, config, snaps = last_snapshots(path, periods)
    period = setup.period
    mid = config.mesh.midline(snaps["x"])
    if mid.shape[0] < 8:
        raise ValueError(f"run_gait: {mid.shape[0]} snapshots in the last {periods} periods; "
                         "rerun with a smaller snapshot_every (at most T/8)")
    x, y = swimming_frame(mid)
    fit = fit_travelling_wave(x / config.mesh.geometry.length, (snaps["t"] / period)[:, None], y)
    fit["samples"] = int(mid.shape[0])
    fit["tail_amplitude"] = float(0.5 * np.ptp(y[:, -1]))
    s = np.linspace(0, 1, y.shape[1])                 # the midline stations, head to tail
    amp = 0.5 * np.ptp(y, axis=0)
    fit["amplitude"] = {f"{q:g}": float(np.interp(q, s, amp)) for q in (0, 0.25, 0.36, 0.5, 0.75, 1)}
    coef = [fit[name] for name in COEFFICIENTS]
    fit["from_tail"] = dict(zip(COEFFICIENTS, map(float, reverse_x(coef))))
    return fit


def turning(t, com, head, tail, period: float, t_from: float | None = None) -> dict:
    """Turning figures of a run ([S] Fig. 4; the seed's claims S6-S7, docs/validation.md).

    The CoM and the tail-to-head chord are averaged over one period (a moving average, so
    the beat is removed); over ``t >= t_from`` (default: after the first two periods):

    - `turn_rate`: d(heading)/dt of the averaged chord, rad per time unit;
    - `curvature`: d(heading)/ds along the averaged CoM path (s its arc length), i.e. the
      signed path curvature 1/R; `curvature_circle`: 1/R of a least-squares circle through
      the averaged CoM, with the same sign;
    - `speed`: mean speed of the averaged CoM;
    - `heading`: the averaged chord's mean heading (rad, clockwise from +x, unwrapped).

    Sign: **positive means a right (clockwise) turn**, so that the seed's "beta > 0 turns
    right" reads as 1/R > 0 for beta > 0.
    """
    from .solid import fit_circle

    t, com = np.asarray(t, float), np.asarray(com, float)
    chord = np.asarray(head, float) - np.asarray(tail, float)
    w = max(1, int(round(period / float(np.median(np.diff(t))))))
    avg = lambda a: np.stack([np.convolve(a[:, i], np.ones(w) / w, "valid") for i in range(2)], 1)
    tc = np.convolve(t, np.ones(w) / w, "valid")
    c, ch = avg(com), avg(chord)
    keep = tc >= (2 * period if t_from is None else t_from)
    if keep.sum() < 3:
        raise ValueError(f"turning: fewer than 3 averaged samples after t_from; run longer than "
                         f"{(2 * period if t_from is None else t_from) + period:g}")
    tc, c, ch = tc[keep], c[keep], ch[keep]
    heading = -np.unwrap(np.arctan2(ch[:, 1], ch[:, 0]))        # clockwise positive
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    rate = float(np.polyfit(tc, heading, 1)[0])
    curv = float(np.polyfit(s, heading, 1)[0]) if s[-1] > 0 else float("nan")
    k_circ, _ = fit_circle(c) if len(c) >= 3 else (float("nan"), None)
    return {"turn_rate": rate, "curvature": curv, "heading": float(np.mean(heading)),
            "curvature_circle": float(np.sign(rate) * k_circ),
            "speed": float(s[-1] / (tc[-1] - tc[0]))}
