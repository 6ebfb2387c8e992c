"""Validation of the coupled FD/active-strain step: invariants (momentum, power) and the
cylinder at Re = 100 (docs/validation.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .. import fluid
from ..actuation import Constant, Sinusoidal
from ..beam import BeamGeometry, make_beam_mesh
from ..coupling import (SwimmerConfig, SwimParams, init_swim_state, make_swim_step,
                        observe, swim_check)
from ..grid import Grid
from ..frame import Follow
from ..kernels import kernel_from_name
from ..material import Material, total_energy
from ..runner import describe, jit_rollout, rollout
from ..solid import solve_equilibrium
from ..solid_update import from_name
from .registry import case, result


def small_scene(n_per: int = 32, box=(2.0, 1.0), kernel: str = "peskin4", n_across: int = 3,
                period: float = 0.5, advection: str = "conservative", fringe=None,
                constant: bool = False, frame=Follow(), delta: float = 0.4,
                solid_update: str = "explicit", cg_iterations: int = 25):
    """A small coupled scene for invariant checks (the beam of the seed, coarse grid);
    the seed's actuation law of `period`, or ``constant``;
    `frame` a :mod:`fishjax.frame` module, `kernel` and `solid_update` by name
    (:func:`fishjax.kernels.kernel_from_name`, :func:`fishjax.solid_update.from_name`)."""
    grid = Grid(int(box[0] * n_per), int(box[1] * n_per), *box)
    mesh = make_beam_mesh(BeamGeometry(delta=delta), int(1.25 * n_per), n_across)
    flow = fluid.FlowConfig(grid, viscous="explicit", advection=advection, fringe=fringe)
    return SwimmerConfig(flow=flow, mesh=mesh, actuation=Constant() if constant else Sinusoidal(period),
                         kernel=kernel_from_name(kernel), frame=frame,
                         solid_update=from_name(solid_update, cg_iterations),
                         coupling_stride=(1, 1), jump_correction=False)


def _params(re=500.0, dt=2e-5, alpha=(0.15, 0.15), G=1e3, K0=1e4):
    return SwimParams(re=jnp.asarray(re), dt=jnp.asarray(dt),
                      material=Material(G=jnp.asarray(G), K0=jnp.asarray(K0)),
                      alpha_l=jnp.asarray(alpha[0]), alpha_r=jnp.asarray(alpha[1]))


def run_scene(config, params, state, n_chunks, every):
    step = make_swim_step(config)
    return jit_rollout(lambda s: rollout(step, s, params, n_chunks, every, observe(config),
                                     swim_check(config)))(state)


@case("swim-momentum", "A neutrally buoyant swimmer started from rest keeps the total momentum "
      "at zero to round-off")
def swim_momentum(n_steps: int = 2000, dt: float = 2e-5):
    """Total momentum ``sum u h^2`` over the whole box (real plus fictitious fluid) with
    rho_r = 1, no fringe, actuated (alpha_L = alpha_R = 0.15, T = 0.5) from rest; relative to
    the momentum scale ``sum |u| h^2`` at the end."""
    config = small_scene()
    params = _params(dt=dt)
    _, status, obs = run_scene(config, params, init_swim_state(config, params), 20, n_steps // 20)
    mom = np.asarray(obs["fluid_momentum"])
    scale = float(np.asarray(obs["kinetic_energy"]).max()) ** 0.5 * np.sqrt(config.flow.grid.lx * config.flow.grid.ly)
    metrics = {"momentum_drift": float(np.abs(mom).max() / scale), "status": describe(status, dt),
               "tail_speed_scale": scale}
    return result("swim-momentum", metrics, {"momentum_drift": [0.0, 1e-12]},
                  {"n_steps": n_steps, "dt": dt, "grid": "64 x 32 on 2 x 1", "kernel": "peskin4"})


@case("power-balance", "Power of the multiplier on the fluid = dK/dt + viscous dissipation, "
      "period-averaged")
def power_balance(periods: float = 1.0, dt: float = 1e-5, n_per: int = 32,
                  solid_update: str = "explicit", cg_iterations: int = 25):
    """Skew-symmetric advection (energy-neutral), no fringe, rho_r = 1, from rest. Over the
    run, the work the multiplier does on the fluid, ``W_f = int P_f dt`` with ``P_f = sum
    lam . I[u] dV`` (accumulated every step), must equal ``K(t) - K(0) + int eps dt``,
    ``eps = -(1/Re) sum u . L u h^2`` (the dissipation of the discrete Laplacian), sampled
    every chunk and integrated by the trapezoid rule. Also reported: the interface loss
    ``(W - W_f) / W`` with ``W = int sum lam . V dV`` taken at the body's velocity, the
    energy the step dissipates where the body does not move with the fluid."""
    config = small_scene(n_per=n_per, advection="skew", solid_update=solid_update,
                         cg_iterations=cg_iterations)
    params = _params(dt=dt)
    grid = config.flow.grid
    n_chunks = 100
    every = int(round(periods * config.actuation.period / dt / n_chunks))
    step = make_swim_step(config)
    obs0 = observe(config)

    def obs(s, p):
        d = obs0(s, p)
        d["dissipation"] = -jnp.sum(s.flow.u * fluid.laplacian(s.flow.u, grid)) * grid.cell_area / p.re
        return d

    s0 = init_swim_state(config, params)
    _, status, o = jit_rollout(lambda s: rollout(step, s, params, n_chunks, every, obs,
                                             swim_check(config)))(s0)
    o = jax.tree.map(np.asarray, o)
    t = np.concatenate([[0.0], o["t"]])
    eps = np.concatenate([[0.0], o["dissipation"]])
    dissipated = float(np.sum(0.5 * (eps[1:] + eps[:-1]) * np.diff(t)))
    work, work_fluid = float(o["work"][-1]), float(o["work_fluid"][-1])
    gained = float(o["kinetic_energy"][-1]) + dissipated
    metrics = {"work_body": work, "work_fluid": work_fluid, "kinetic_plus_dissipated": gained,
               "fluid_mismatch": abs(work_fluid - gained) / abs(work_fluid),
               "interface_loss": (work - work_fluid) / abs(work), "status": describe(status, dt)}
    return result("power-balance", metrics, {"fluid_mismatch": [0.0, 0.01]},
                  {"periods": periods, "dt": dt, "n_per": n_per, "advection": "skew",
                   "kernel": config.kernel.name, "solid_update": solid_update})


@case("relaxation", "An elastic body released from a bent shape in still fluid: total energy "
      "decreases monotonically")
def relaxation(dt: float = 2e-5, t_end: float = 0.5, n_per: int = 32,
               solid_update: str = "explicit", cg_iterations: int = 25):
    """The beam is bent by a constant contraction (Newton, solid only), then released with
    no actuation in fluid at rest. Total energy = fluid kinetic energy (the fictitious fluid
    inside the body included) + elastic energy, sampled every chunk."""
    config = small_scene(n_per=n_per, constant=True, frame=Follow(tau=0.5),
                         solid_update=solid_update, cg_iterations=cg_iterations)
    mesh, geom = config.mesh, config.mesh.geometry
    params = _params(dt=dt, alpha=(0.0, 0.0))
    lam = Constant()(geom, mesh.iso.s, mesh.iso.Y, 0.0, 0.1, 0.0)
    xb, _ = solve_equilibrium(mesh, params.material, lam)
    grid = config.flow.grid
    x0 = xb - xb.mean(0) + np.array([grid.lx / 2, grid.ly / 2])
    s0 = init_swim_state(config, params, x0=x0)
    step = make_swim_step(config)
    ones = jnp.ones_like(jnp.asarray(mesh.iso.w))
    obs = lambda s, p: {"fluid": observe(config)(s, p)["kinetic_energy"],
                        "elastic": total_energy(mesh, s.x, p.material, ones)}
    n_chunks = 50
    _, status, o = jit_rollout(lambda s: rollout(step, s, params, n_chunks,
                                             int(round(t_end / dt / n_chunks)), obs,
                                             swim_check(config)))(s0)
    e = np.asarray(o["fluid"]) + np.asarray(o["elastic"])
    e_start = float(total_energy(mesh, s0.x, params.material, ones))
    e = np.concatenate([[e_start], e])
    rises = np.diff(e)
    metrics = {"largest_rise": float(max(rises.max(), 0.0) / e_start),
               "energy_left": float(e[-1] / e_start),
               "elastic_left": float(np.asarray(o["elastic"])[-1] / e_start),
               "status": describe(status, dt)}
    bands = {"largest_rise": [0.0, 1e-9], "energy_left": [0.0, 0.99]}
    return result("relaxation", metrics, bands, {"dt": dt, "t_end": t_end, "n_per": n_per,
                                                 "alpha_bent": 0.1, "solid_update": solid_update})


@case("cylinder-re100", "Flow past a fixed cylinder at Re = 100 held by the multiplier: "
      "Strouhal number and mean drag against the spread of published results",
      {"d_over_h": (int, "cells per diameter"), "lx": (float, "box length / D"),
       "ly": (float, "box width / D"), "t_end": (float, "final time (D/U)")})
def cylinder_re100(d_over_h: int = 20, lx: float = 32.0, ly: float = 16.0, t_end: float = 200.0,
                   kernel: str = "bilinear"):
    """A fixed cylinder (diameter 1, the seed's bilinear kernel, points filling the disk) at
    x = lx/4 in a periodic box with a fringe on the x-edges relaxing to the free stream.
    Statistics over the second half of the run. Bands (the spread of published results, docs/validation.md): St in
    [0.160, 0.175], mean C_D in [1.30, 1.46] (body-fitted to immersed-boundary spread; a
    diffuse interface sits high in C_D)."""
    from ..rigid import cylinder_scene, run_cylinder, shedding_metrics

    config = cylinder_scene(d_over_h, lx, ly, x_c=lx / 4, kernel=kernel_from_name(kernel))
    times, forces, status, dt = run_cylinder(config, t_end=t_end)
    m = shedding_metrics(times, forces, t_from=0.5 * t_end)
    m["status"] = describe(status, dt)
    bands = {"strouhal": [0.160, 0.175], "cd_mean": [1.30, 1.46]}
    return result("cylinder-re100", m, bands,
                  {"re": 100.0, "d_over_h": d_over_h, "lx": lx, "ly": ly, "t_end": t_end,
                   "kernel": kernel, "dt": dt, "statistics_from": 0.5 * t_end})
