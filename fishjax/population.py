"""Closed-loop rollouts of PID genomes and their three objectives ([S] eqs. 12-14), as one
pure function that ``vmap`` turns into a batched population evaluation.

A rollout runs ``n_control`` control intervals; in each, the controller measures the
swimmer (CoM, head, tail) against the target, sets ``(alpha_L, alpha_R)`` (zero-order
hold) and the coupled step advances ``steps_per_control`` times. Health is checked every
control interval with :func:`fishjax.runner.rollout`: a diverged member is frozen, flagged
with its step, and reported with objectives :data:`PENALTY` so an optimiser treats it as
infeasible; the other members of its batch are untouched.

Objectives, minimised:

- tracking error ``e = |e1|_mean + |e2|_mean`` (length and radians mixed, as in [S]);
- cost of transport ``C_ot = E_f / d``, ``E_f = int P_f dt`` (the work of the multiplier
  on the fluid, :class:`~fishjax.coupling.Accumulators`), ``d = int |<u>_T| dt`` with
  ``<u>_T`` the one-period moving average of the mass-weighted body velocity;
- mean strain energy ``E = (1/t) int E dt``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .controller import ControllerConfig, Gains, control_update, init_controller
from .target import Sinusoidal, Straight
from .coupling import (SwimmerConfig, SwimParams, init_swim_state, make_swim_step, observe,
                       swim_check)
from .grid import _require
from .material import Material
from .runner import Status, rollout

PENALTY = 1e6
OBJECTIVES = ("tracking_error", "cost_of_transport", "strain_energy")


class TrackingScene(eqx.Module):
    """Static description of a tracking task.

    - `swimmer`: the coupled :class:`~fishjax.coupling.SwimmerConfig`.
    - `controller`: :class:`~fishjax.controller.ControllerConfig`.
    - `target`: the path, a :mod:`fishjax.target` module owning its speed (and amplitude):
      ``Straight(speed)`` or ``Sinusoidal(speed, amplitude)``.
    - `target_offset`: start of the target relative to the swimmer's initial CoM
      (**[R]** (1, 0): [S] only implies that the target starts ahead).
    - `t_end`: run length; `steps_per_control`: coupled steps per control interval.
    """

    swimmer: SwimmerConfig
    controller: ControllerConfig
    target: Straight | Sinusoidal = eqx.field(static=True, default=Straight())
    target_offset: tuple = eqx.field(static=True, default=(1.0, 0.0))
    t_end: float = eqx.field(static=True, default=80.0)
    steps_per_control: int = eqx.field(static=True, default=400)

    def __check_init__(self):
        _require(isinstance(self.target, (Straight, Sinusoidal)), "target",
                 "Straight(speed) or Sinusoidal(speed, amplitude) (fishjax.target)", self.target)
        _require(self.t_end > 0, "t_end", "> 0", self.t_end)
        _require(self.steps_per_control >= 1, "steps_per_control", ">= 1", self.steps_per_control)

    @property
    def n_control(self) -> int:
        return max(1, int(round(self.t_end / self.controller.dt_c)))


def make_tracking_rollout(scene: TrackingScene, checkpoint: int | None = None,
                          health: bool = False, keep_state: bool = False, record=None):
    """``run(genome (6,), re, dt, G, K0) -> (objectives (3,), diagnostics, status)``.

    Pure and vmappable over every argument; ``dt`` must equal
    ``controller.dt_c / steps_per_control`` for the control clock to match the flow's.

    `checkpoint`: what reverse mode keeps of the forward pass (no effect on a forward
    evaluation or on forward mode; :func:`scan_checkpointed`): ``None``, every step's
    residuals; ``1``, the state at each control interval; ``K > 1``, the state every K
    intervals, and those of one segment while it is differentiated.

    `health`: also record, at the end of every control interval, what the health check
    looks at (diagnostics ``j_min``, the smallest element Jacobian; ``cfl``; and
    ``solve_residual``, the largest relative residual of the solid solve so far), and the
    body's largest node speed ``node_speed`` and multiplier ``multiplier`` (``|lam|``, force
    per unit area); each (n_control,); absent from the compiled rollout when False.

    `keep_state`: also return, as diagnostics ``state`` and ``controller``, the final
    :class:`~fishjax.coupling.SwimState` (a failed rollout's last healthy one, at the end
    of the control interval before the one that failed) and controller state, to look at
    or to step on from.

    `record`: ``record(state, params) -> dict`` of arrays, evaluated at the end of every
    control interval (``params`` that interval's :class:`~fishjax.coupling.SwimParams`);
    diagnostics ``recorded`` holds each entry stacked over the intervals, ``(n_control,
    ...)`` (the body's nodes ``lambda s, p: {"x": s.x, "v": s.v}``: its motion at the
    control rate). Absent from the compiled rollout when None.
    """
    if checkpoint is not None:
        _require(isinstance(checkpoint, int) and checkpoint >= 1, "checkpoint",
                 "None or an integer >= 1", checkpoint)
    cfg, ctrl = scene.swimmer, scene.controller
    mesh = cfg.mesh
    step = make_swim_step(cfg)
    check = swim_check(cfg)
    watch = observe(cfg) if health else None
    w = ctrl.window

    def run(genome, re, dt, G, K0):
        gains = Gains.from_array(genome)
        base = SwimParams(re=re, dt=dt, material=Material(G=G, K0=K0),
                          alpha_l=jnp.asarray(0.0), alpha_r=jnp.asarray(0.0))
        state = init_swim_state(cfg, base, dtype=jnp.result_type(dt))
        dv = jnp.asarray(mesh.area, state.x.dtype)
        m = jnp.sum(dv)
        com0 = jnp.sum(dv[:, None] * state.x, 0) / m
        start = com0 + jnp.asarray(scene.target_offset, state.x.dtype)

        def interval(carry, k):
            s, cs, st, ubuf, d = carry
            t = k * ctrl.dt_c
            com = jnp.sum(dv[:, None] * s.x, 0) / m
            head = jnp.mean(s.x[mesh.head_face], 0)
            tail = jnp.mean(s.x[mesh.tail_face], 0)
            xt, vt = scene.target(t, start)
            cs, (al, ar) = control_update(ctrl, gains, cs, t, com, head, tail, xt, vt)
            p = SwimParams(re=re, dt=dt, material=base.material, alpha_l=al, alpha_r=ar)
            s, st, _ = rollout(step, s, p, 1, scene.steps_per_control, None, check, st)
            u_com = jnp.sum(dv[:, None] * s.v, 0) / m
            ubuf = ubuf.at[k % w].set(u_com)
            filled = jnp.minimum(k + 1, w)
            avg = jnp.sum(ubuf, 0) / filled
            d = d + jnp.linalg.norm(avg) * ctrl.dt_c
            seen = {} if watch is None else {
                **{k: v for k, v in watch(s, p).items() if k in ("j_min", "cfl", "solve_residual")},
                "node_speed": jnp.max(jnp.linalg.norm(s.v, axis=1)),
                "multiplier": jnp.max(jnp.linalg.norm(s.lam, axis=1))}
            if record is not None:
                seen = {**seen, "recorded": record(s, p)}
            return (s, cs, st, ubuf, d), (com, xt, al, ar, seen)

        zero = jnp.zeros((), state.x.dtype)
        carry0 = (state, init_controller(ctrl, state.x.dtype), Status.healthy(),
                  jnp.zeros((w, 2), state.x.dtype), zero)
        (s, cs, st, _, d), (com, xt, al, ar, seen) = scan_checkpointed(
            interval, carry0, scene.n_control, checkpoint)
        t_end = scene.n_control * ctrl.dt_c
        obj = jnp.stack([(cs.abs_e1 + cs.abs_e2) / t_end,
                         s.acc.work_fluid / jnp.maximum(d, jnp.finfo(d.dtype).tiny),
                         s.acc.strain / t_end])
        obj = jnp.where(st.failed | ~jnp.all(jnp.isfinite(obj)), PENALTY, obj)
        diag = {"com": com, "target": xt, "alpha_l": al, "alpha_r": ar, "path_length": d,
                "work": s.acc.work_fluid, "work_body": s.acc.work, **seen,
                **({"state": s, "controller": cs} if keep_state else {})}
        return obj, diag, st

    return run


def make_batch_rollout(scene: TrackingScene, vectorize: int | None = None, **options):
    """``run(genomes (n, 6), re, dt, G, K0) -> (objectives (n, 3), diagnostics, status)``:
    :func:`make_tracking_rollout`'s rollout (with its `options`) for every genome of a
    batch, the scalars shared.

    `vectorize`: how the batch's genomes share a compiled program. ``None``: the backend's
    choice, 1 on a CPU and 0 elsewhere; ``0``: one vmapped call of all ``n``; ``k > 1``:
    ``ceil(n / k)`` vmapped calls of ``k`` genomes in sequence (``jax.lax.map``); ``1``: the genomes one after another, none vmapped, so that each
    genome's objectives are the bits of its own rollout whatever batch it is in. On a CPU
    a vmapped batch costs more per genome once its fields outgrow the core's cache (the
    batched FFT above all): on one pinned worker at the quick preset (h_E = 1/128), 1.43 ms
    per genome-step alone against 2.33 ms vmapped four at a time (benchmarks/README.md, "A
    batch vmapped or each genome alone"); an accelerator wants the whole batch in one call.
    """
    return over_genomes(make_tracking_rollout(scene, **options), vectorize)


def over_genomes(member, vectorize: int | None):
    """``run(genomes (n, 6), *shared)`` from ``member(genome (6,), *shared)``, the genomes
    batched as `vectorize` says (:func:`make_batch_rollout`): a batch of rollouts, or of
    their Jacobians (:func:`fishjax.gradients.jacobian_evaluator`)."""
    if vectorize is None:
        vectorize = 1 if jax.default_backend() == "cpu" else 0
    _require(isinstance(vectorize, int) and vectorize >= 0, "vectorize",
             "an integer >= 0 (0: the whole batch in one vmapped call) or None (the backend's "
             "choice)", vectorize)

    def run(genomes, *shared):
        one = lambda g: member(g, *shared)
        if vectorize == 0:
            return jax.vmap(one)(genomes)
        return jax.lax.map(one, genomes, batch_size=vectorize if vectorize > 1 else None)

    return run


def scan_checkpointed(body, carry, n: int, checkpoint: int | None):
    """``jax.lax.scan(body, carry, jnp.arange(n))`` with what reverse mode stores chosen by
    `checkpoint` (see :func:`make_tracking_rollout`).

    With ``checkpoint = K > 1`` the first ``(n // K) K`` iterations run as ``n // K``
    rematerialised segments of K rematerialised iterations (two-level checkpointing:
    about ``n / K + K`` stored carries and one extra forward pass), the rest one level deep.
    """
    ks = jnp.arange(n)
    if checkpoint is None:
        return jax.lax.scan(body, carry, ks)
    one = jax.checkpoint(body, prevent_cse=False)
    m = n // checkpoint if checkpoint > 1 else 0
    if m == 0:
        return jax.lax.scan(one, carry, ks)
    segment = jax.checkpoint(lambda c, kk: jax.lax.scan(one, c, kk), prevent_cse=False)
    carry, ys = jax.lax.scan(segment, carry, ks[: m * checkpoint].reshape(m, checkpoint))
    ys = jax.tree.map(lambda a: a.reshape((m * checkpoint,) + a.shape[2:]), ys)
    if m * checkpoint < n:
        carry, rest = jax.lax.scan(one, carry, ks[m * checkpoint:])
        ys = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), ys, rest)
    return carry, ys
