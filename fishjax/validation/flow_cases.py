"""Validation of the periodic flow solver (docs/validation.md: exact solutions and invariants)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import fluid
from ..diagnostics import momentum
from ..grid import Grid
from ..runner import jit_rollout
from .registry import case, fitted_order, result

TWO_PI = 2 * np.pi


def _advance(config, state, params, n_steps, frame_of_t=None):
    """``n_steps`` flow steps; ``frame_of_t(t) -> (2,)`` sets ``U`` before each step."""
    step = fluid.make_flow_step(config)

    def body(i, s):
        if frame_of_t is not None:
            s = fluid.FlowState(u=s.u, n_prev=s.n_prev, x0=s.x0,
                                frame_u=frame_of_t(s.n * params.dt), frame_u_prev=s.frame_u_prev,
                                n=s.n)
        return step(s, params)

    return jit_rollout(lambda s: jax.lax.fori_loop(0, n_steps, body, s))(state)


def _tgv(X, Y, t, re):
    """Taylor-Green velocity (2, ...) at time t for viscosity 1/re (exact)."""
    f = np.exp(-2 * t / re)
    return np.stack([np.sin(X) * np.cos(Y), -np.cos(X) * np.sin(Y)]) * f


def _rel_err(u, exact):
    return float(np.max(np.abs(np.asarray(u) - exact)) / np.max(np.abs(exact)))


def _tgv_run(n, re, t_end, n_steps, viscous, dtype, mean=(0.0, 0.0), frame_u=(0.0, 0.0),
             frame_of_t=None):
    """Taylor-Green plus a uniform ``mean`` velocity, in a frame moving with ``frame_u``
    (or with ``frame_of_t(t)``)."""
    grid = Grid(n, n, TWO_PI, TWO_PI)
    config = fluid.FlowConfig(grid, viscous=viscous)
    X, Y = grid.nodes()
    u0 = jnp.asarray(_tgv(X, Y, 0.0, re) + np.asarray(mean)[:, None, None], dtype)
    params = fluid.FlowParams(re=jnp.asarray(re, dtype), dt=jnp.asarray(t_end / n_steps, dtype))
    f0 = frame_u if frame_of_t is None else frame_of_t(0.0)
    state = fluid.init_flow_state(config, u0, params, frame_u=f0)
    return grid, _advance(config, state, params, n_steps, frame_of_t)


@case("taylor-green", "Taylor-Green decay: spatial and temporal order against the exact solution",
      {"re": (float, "Reynolds number (viscosity 1/re)"),
       "viscous": (str, "'crank-nicolson' or 'explicit'")})
def taylor_green(re: float = 10.0, t_end: float = 1.0, grids=(16, 32, 64),
                 viscous: str = "crank-nicolson", cfl: float = 0.2, dtype="float64"):
    """Errors at ``t_end`` over ``grids`` with ``dt = cfl h`` (space and time refined together,
    both second order), and over ``dt`` on the middle grid against a ``dt/16`` reference.
    Also the error predicted by the five-point Laplacian symbol alone,
    ``exp(-8 sin^2(h/2)/h^2 t/re)`` against ``exp(-2 t/re)``, which the measured error must
    match: the advection and projection add no error of their own for this flow."""
    errs, hs, preds = [], [], []
    for n in grids:
        h = TWO_PI / n
        n_steps = int(np.ceil(t_end / (cfl * h)))
        grid, s = _tgv_run(n, re, t_end, n_steps, viscous, dtype)
        X, Y = grid.nodes()
        errs.append(_rel_err(s.u, _tgv(X, Y, t_end, re)))
        hs.append(h)
        rate = 8 * np.sin(h / 2) ** 2 / h**2
        preds.append(abs(np.exp(-(rate - 2) * t_end / re) - 1))
    n_mid = grids[len(grids) // 2]
    base = int(np.ceil(t_end / (cfl * TWO_PI / n_mid)))
    _, ref = _tgv_run(n_mid, re, t_end, 16 * base, viscous, dtype)
    terrs, dts = [], []
    for m in (1, 2, 4):
        _, s = _tgv_run(n_mid, re, t_end, m * base, viscous, dtype)
        terrs.append(_rel_err(s.u, np.asarray(ref.u)))
        dts.append(t_end / (m * base))
    metrics = {"spatial_order": fitted_order(hs, errs), "temporal_order": fitted_order(dts, terrs),
               "max_rel_error": errs[-1], "predicted_rel_error": preds[-1],
               "error_over_prediction": errs[-1] / preds[-1], "errors": errs,
               "temporal_errors": terrs}
    bands = {"spatial_order": [1.8, 2.2], "temporal_order": [1.8, 2.2],
             "error_over_prediction": [0.9, 1.1]}
    params = {"re": re, "t_end": t_end, "grids": list(grids), "viscous": viscous, "cfl": cfl,
              "dtype": str(dtype), "box": "2pi x 2pi"}
    return result("taylor-green", metrics, bands, params)


@case("taylor-green-moving", "Taylor-Green in a moving frame U0 = (0.7, 0.3), constant and "
      "time-dependent, against the lab-frame exact solution")
def taylor_green_moving(re: float = 10.0, t_end: float = 1.0, grids=(16, 32, 64),
                        frame=(0.7, 0.3), cfl: float = 0.2, dtype="float64"):
    """The lab-frame flow ``u = U0 + TGV(x - U0 t, t)`` computed three ways: in the frame
    moving with ``U0`` (which must reproduce the plain TGV plus ``U0``), in the lab frame
    (``U = 0``), and in a frame with ``U(t) = U0 + (0.3 sin 2t, -0.2 cos 3t)``. Each is
    compared with the exact solution at its own node positions ``x0(t) + xi``."""
    U0 = np.asarray(frame)

    def wobble(t):
        return jnp.stack([U0[0] + 0.3 * jnp.sin(2 * t), U0[1] - 0.2 * jnp.cos(3 * t)])

    errs = {"frame": [], "lab": [], "varying": []}
    rest_diff, hs = [], []
    for n in grids:
        h = TWO_PI / n
        hs.append(h)
        n_steps = int(np.ceil(t_end / (cfl * h)))
        run = lambda **kw: _tgv_run(n, re, t_end, n_steps, "crank-nicolson", dtype, **kw)
        runs = {"frame": run(mean=U0, frame_u=U0), "lab": run(mean=U0),
                "varying": run(mean=U0, frame_of_t=wobble)}
        for name, (grid, s) in runs.items():
            X, Y = grid.nodes()
            x0 = np.asarray(s.x0)
            exact = U0[:, None, None] + _tgv(X + x0[0] - U0[0] * t_end,
                                             Y + x0[1] - U0[1] * t_end, t_end, re)
            errs[name].append(_rel_err(s.u, exact))
        _, rest = run()
        rest_diff.append(float(np.max(np.abs(np.asarray(runs["frame"][1].u) - U0[:, None, None]
                                             - np.asarray(rest.u)))))
    metrics = {f"{k}_order": fitted_order(hs, v) for k, v in errs.items()}
    metrics.update({f"{k}_rel_error": v[-1] for k, v in errs.items()})
    metrics["frame_minus_rest"] = max(rest_diff)
    bands = {"frame_order": [1.8, 2.2], "lab_order": [1.8, 2.2], "varying_order": [1.8, 2.2],
             "frame_minus_rest": [0.0, 1e-10]}
    params = {"re": re, "t_end": t_end, "grids": list(grids), "frame": list(frame), "cfl": cfl,
              "dtype": str(dtype)}
    return result("taylor-green-moving", metrics, bands, params)


def _mode_phase(field, k):
    """Phase (radians) of the ``sin(k y)`` Fourier mode of a (nx, ny) field along y."""
    c = np.fft.rfft(np.asarray(field).mean(axis=0))[k]
    return float(np.angle(c))


@case("shear-wave", "Advected shear wave u = A sin(k(y - V0 t)): phase error of the central "
      "advection after one box transit")
def shear_wave(k: int = 4, ppw=(16, 32, 64), v0: float = 1.0, amplitude: float = 0.1,
               re: float = 100.0, cfl: float = 0.02, dtype="float64"):
    """Lab frame: the nonlinear term reduces to ``V0 du/dy`` exactly, so the discrete mode
    travels at ``V0 sin(kh)/(kh)``; the measured phase lag after ``t = 2 pi / V0`` must
    match that semi-discrete prediction and fall at second order. In the frame moving
    with ``(0, V0)`` the wave does not move on the grid and the phase error is round-off.

    The band first proposed for this case (below 1% of a wavelength at 16 points per wavelength)
    is not reachable by any second-order central scheme on this problem: the transit is
    ``k`` wavelengths long, and the lag is ``k (1 - sin(kh)/(kh))`` wavelengths, 10% at 16
    points per wavelength for k = 4. The metric ``ppw_for_1pct`` reports what it takes."""
    t_end = TWO_PI / v0
    lags, preds, hs, frame_err = [], [], [], 0.0
    for m in ppw:
        n = m * k
        grid = Grid(8, n, TWO_PI, TWO_PI)
        h = grid.hy
        X, Y = grid.nodes()
        u0 = jnp.asarray(np.stack([amplitude * np.sin(k * Y), np.full_like(Y, v0)]), dtype)
        config = fluid.FlowConfig(grid)
        n_steps = int(np.ceil(t_end / (cfl * h / v0)))
        params = fluid.FlowParams(re=jnp.asarray(re, dtype), dt=jnp.asarray(t_end / n_steps, dtype))
        for frame in ((0.0, 0.0), (0.0, v0)):
            s = _advance(config, fluid.init_flow_state(config, u0, params, frame_u=frame),
                         params, n_steps)
            # the exact wave at this frame's node positions is sin(k(y + y0 - V0 t)) = sin(k y)
            # because the transit is a whole box length; any phase is numerical.
            lag = _mode_phase(s.u[0], k) - _mode_phase(u0[0], k)
            lag = (lag + np.pi) % TWO_PI - np.pi
            if frame[1] == 0.0:
                lags.append(lag / TWO_PI)
                preds.append(k * (1 - np.sin(k * h) / (k * h)) * v0 * t_end / TWO_PI)
                hs.append(h)
            else:
                frame_err = max(frame_err, abs(lag) / TWO_PI)
    order = fitted_order(hs, lags)
    # points per wavelength at which the fitted lag reaches 1% of a wavelength
    ppw_1pct = ppw[0] * (lags[0] / 0.01) ** (1 / order)
    metrics = {"phase_error_wavelengths": dict(zip(map(str, ppw), lags)),
               "predicted_wavelengths": dict(zip(map(str, ppw), preds)),
               "phase_error_16ppw": lags[0], "lag_over_prediction": lags[0] / preds[0],
               "phase_order": order, "co_moving_phase_error": frame_err, "ppw_for_1pct": ppw_1pct}
    bands = {"lag_over_prediction": [0.98, 1.02], "phase_order": [1.8, 2.2],
             "co_moving_phase_error": [0.0, 1e-10]}
    params = {"k": k, "ppw": list(ppw), "v0": v0, "amplitude": amplitude, "re": re, "cfl": cfl,
              "dtype": str(dtype), "t_end": t_end}
    return result("shear-wave", metrics, bands, params)


@case("projection", "FFT projection: divergence at round-off, idempotence, D = -G^T, null modes")
def projection(nx: int = 64, ny: int = 48, lx: float = 3.0, ly: float = 2.0, seed: int = 0,
               dtype="float64"):
    """Random fields on a non-square box with ``hx != hy``. ``divergence`` is
    ``max|D P w| / max|D w|``; ``idempotence`` is ``max|P P w - P w| / max|P w|``;
    ``adjoint`` is ``|<D w, c> + <w, G c>| / (|D w| |c|)``; the checkerboard
    ``(-1)^(i+j)`` velocity mode is invisible to ``D`` and passes unchanged."""
    grid = Grid(nx, ny, lx, ly)
    rng = np.random.default_rng(seed)
    w = jnp.asarray(rng.standard_normal((2, nx, ny)), dtype)
    c = jnp.asarray(rng.standard_normal((nx, ny)), dtype)
    pw, _ = fluid.project(w, grid)
    dw = fluid.divergence(w, grid)
    div = float(jnp.max(jnp.abs(fluid.divergence(pw, grid))) / jnp.max(jnp.abs(dw)))
    idem = float(jnp.max(jnp.abs(fluid.project(pw, grid)[0] - pw)) / jnp.max(jnp.abs(pw)))
    adj = float(abs(jnp.sum(dw * c) + jnp.sum(w * fluid.gradient(c, grid)))
                / (jnp.linalg.norm(dw) * jnp.linalg.norm(c)))
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    checker = jnp.asarray(np.stack([(-1.0) ** (i + j), 0 * i]), dtype)
    chk = float(jnp.max(jnp.abs(fluid.project(checker, grid)[0] - checker)))
    # spectral and stencil projections are the same operator
    spec, _ = fluid.project_spectral(jnp.fft.rfft2(w), grid, w.dtype)
    spec_vs_stencil = float(jnp.max(jnp.abs(jnp.fft.irfft2(spec, s=grid.shape) - pw)))
    tol = 1e-12 if np.dtype(dtype) == np.float64 else 1e-5
    metrics = {"divergence": div, "idempotence": idem, "adjoint": adj,
               "checkerboard_change": chk, "spectral_vs_stencil": spec_vs_stencil}
    bands = {k: [0.0, tol] for k in metrics}
    params = {"nx": nx, "ny": ny, "lx": lx, "ly": ly, "seed": seed, "dtype": str(dtype)}
    return result("projection", metrics, bands, params)


def random_solenoidal(grid: Grid, seed: int = 0, kmax: int = 4, amplitude: float = 1.0,
                      dtype="float64"):
    """A smooth random divergence-free node field with zero mean, (2, nx, ny)."""
    rng = np.random.default_rng(seed)
    X, Y = grid.nodes()
    psi = np.zeros(grid.shape)
    for kx in range(-kmax, kmax + 1):
        for ky in range(1, kmax + 1):
            a, b = rng.standard_normal(2) / (kx * kx + ky * ky)
            ph = TWO_PI * (kx * X / grid.lx + ky * Y / grid.ly)
            psi += a * np.cos(ph) + b * np.sin(ph)
    d = lambda f, ax, h: (np.roll(f, -1, ax) - np.roll(f, 1, ax)) / (2 * h)
    u = np.stack([d(psi, 1, grid.hy), -d(psi, 0, grid.hx)])
    u = amplitude * u / np.abs(u).max()
    return fluid.project(jnp.asarray(u, dtype), grid)[0]


@case("momentum", "Total momentum of a forced-free rollout is conserved to round-off")
def momentum_conservation(n: int = 64, re: float = 200.0, n_steps: int = 400,
                          frame=(0.4, -0.2), dtype="float64"):
    """Random solenoidal flow with a non-zero mean, advected in a moving frame with the
    conservative form (no body force, no fringe). ``drift`` is the largest change of the
    total momentum relative to ``sum |u| h^2``."""
    grid = Grid(n, n, 1.0, 1.0)
    config = fluid.FlowConfig(grid)
    u0 = random_solenoidal(grid, dtype=dtype) + jnp.asarray([0.3, 0.1], dtype)[:, None, None]
    dt = 0.2 * grid.hx
    params = fluid.FlowParams(re=jnp.asarray(re, dtype), dt=jnp.asarray(dt, dtype))
    s0 = fluid.init_flow_state(config, u0, params, frame_u=frame)
    s1 = _advance(config, s0, params, n_steps)
    m0, m1 = momentum(s0.u, grid), momentum(s1.u, grid)
    scale = float(jnp.sum(jnp.abs(s0.u)) * grid.cell_area)
    drift = float(jnp.max(jnp.abs(m1 - m0))) / scale
    metrics = {"drift": drift, "momentum_initial": m0, "momentum_final": m1,
               "kinetic_energy_ratio": float(jnp.sum(s1.u**2) / jnp.sum(s0.u**2))}
    bands = {"drift": [0.0, 1e-12 if np.dtype(dtype) == np.float64 else 1e-5]}
    params = {"n": n, "re": re, "n_steps": n_steps, "dt": dt, "frame": list(frame),
              "dtype": str(dtype)}
    return result("momentum", metrics, bands, params)
