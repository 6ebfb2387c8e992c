"""Chunked ``lax.scan`` rollouts with in-graph blow-up detection.

A rollout runs ``n_chunks`` chunks of ``every`` steps. After each chunk a ``check``
function inspects the state; the first chunk whose state fails is recorded in a
:class:`Status` (reason code and step), and from then on the rollout keeps the last good
state instead of propagating NaN. This costs one check per chunk, not per step, and works
unchanged under ``vmap``: one diverged member of a batch never touches the others.

The module is ``fishjax.runner``; its :func:`rollout`, :func:`jit_rollout`,
:func:`describe` and :class:`Status` are also ``fishjax.rollout`` etc. at the top level.
"""

from __future__ import annotations

from typing import Any, Callable

import equinox as eqx
import jax
import jax.numpy as jnp

#: Reason codes stored in :attr:`Status.code`.
OK, NONFINITE, CFL, INVERTED, SOLVE, GRADIENT, WORKER = 0, 1, 2, 3, 4, 5, 6
REASONS = {OK: "ok", NONFINITE: "non-finite value", CFL: "CFL number above its bound",
           INVERTED: "inverted element (J <= 0)",
           SOLVE: "solid solve residual above its tolerance",
           GRADIENT: "non-finite gradient of a healthy rollout",
           WORKER: "not evaluated: its batch failed on every worker tried"}


class Status(eqx.Module):
    """Health of a rollout: ``code`` (int32, 0 = healthy, see :data:`REASONS`) and
    ``step``, the step count at the end of the chunk in which the failure was seen."""

    code: jax.Array
    step: jax.Array

    @staticmethod
    def healthy() -> "Status":
        return Status(code=jnp.zeros((), jnp.int32), step=jnp.full((), -1, jnp.int32))

    @property
    def failed(self):
        return self.code != OK


def describe(status: Status, dt: float | None = None) -> str:
    """A human-readable line for a concrete (unbatched) :class:`Status`."""
    code = int(status.code)
    if code == OK:
        return "ok"
    when = f"step {int(status.step)}" + (f" (t = {int(status.step) * dt:.6g})" if dt else "")
    return f"failed at {when}: {REASONS.get(code, code)}"


def first_failure(codes):
    """Combine candidate reason codes (a sequence of int32 scalars, 0 = fine) into the
    first non-zero one."""
    out = jnp.zeros((), jnp.int32)
    for c in reversed(codes):
        out = jnp.where(c != OK, c, out)
    return out


#: Compiler options of :func:`jit_rollout` on a CPU backend. Region-based copy insertion
#: lets XLA drop the copies of loop-carried arrays (the AB2 history) that its default
#: analysis adds to every scan step: measured pinned to one core, the flow step 1.01-1.11x
#: faster at 128^2-512x256 and the h = 0.05 swimmer (exact implicit solve) 1.02x, bitwise
#: the same results (benchmarks/compiler_options.py).
CPU_COMPILER_OPTIONS = {"xla_cpu_copy_insertion_use_region_analysis": True}


def jit_rollout(fun: Callable, **kwargs) -> Callable:
    """``jax.jit(fun, **kwargs)`` with :data:`CPU_COMPILER_OPTIONS` when JAX's default
    backend is the CPU (other backends get plain ``jax.jit``). Use it for functions that
    scan a step, e.g. ``jit_rollout(lambda s: rollout(step, s, params, ...))``."""
    if jax.default_backend() == "cpu":
        kwargs["compiler_options"] = {**CPU_COMPILER_OPTIONS, **kwargs.get("compiler_options", {})}
    return jax.jit(fun, **kwargs)


def rollout(step: Callable[[Any, Any], Any], state, params, n_chunks: int, every: int,
            observe: Callable[[Any, Any], Any] | None = None,
            check: Callable[[Any, Any], jax.Array] | None = None,
            status: Status | None = None):
    """Advance ``state`` by ``n_chunks * every`` steps of ``step(state, params)``.

    **Arguments:**

    - `observe(state, params)`: diagnostics recorded after every chunk (stacked along a
      new leading axis of length ``n_chunks``), or ``None``.
    - `check(state, params)`: int32 reason code (0 = healthy), or ``None`` for no check.
    - `status`: a previous :class:`Status` to continue from.

    A step with a ``refresh`` count and a ``prepare(state, params)`` method (the coupled
    step, :class:`fishjax.coupling.SwimStep`) gets what ``prepare`` returns (the solid
    update's factorisation) as a third argument: made at the start of each chunk and
    again so that none serves more than ``refresh`` steps (a chunk is cut into
    ``ceil(every / refresh)`` runs of as equal length as can be).

    **Returns:** ``(state, status, observations)``.
    """
    status = Status.healthy() if status is None else status
    advance = _advance(step, params, every)

    def chunk(carry, _):
        s, st = carry
        new = advance(s)
        if check is not None:
            code = check(new, params)
            newly = (st.code == OK) & (code != OK)
            st = Status(code=jnp.where(newly, code, st.code),
                        step=jnp.where(newly, _step_count(new), st.step))
            keep = st.code == OK
            new = jax.tree.map(lambda a, b: jnp.where(keep, a, b), new, s)
        obs = None if observe is None else observe(new, params)
        return (new, st), obs

    (state, status), obs = jax.lax.scan(chunk, (state, status), None, length=n_chunks)
    return state, status, obs


def _advance(step, params, every: int):
    """``state -> state`` after `every` steps (see :func:`rollout` for ``refresh``)."""
    refresh = getattr(step, "refresh", None)
    if refresh is None:
        return lambda s: jax.lax.scan(lambda c, _: (step(c, params), None), s, None, length=every)[0]

    def run(s, length):                 # one factorisation for `length` steps
        prepared = step.prepare(s, params)
        return jax.lax.scan(lambda c, _: (step(c, params, prepared), None), s, None, length=length)[0]

    def advance(s):
        for count, length in run_lengths(every, refresh):
            if count == 1:
                s = run(s, length)
            elif count > 1:
                s = jax.lax.scan(lambda c, _: (run(c, length), None), s, None, length=count)[0]
        return s

    return advance


def run_lengths(every: int, refresh: int) -> list[tuple[int, int]]:
    """How a chunk of `every` steps is cut into runs of at most `refresh` steps, each on
    one factorisation: ``[(count, length), ...]``, ``ceil(every / refresh)`` runs in all, of
    as equal length as can be, the longer ones first."""
    runs = -(-every // refresh)
    short, longer = every // runs, every % runs           # `longer` runs of short + 1 steps
    return [(longer, short + 1), (runs - longer, short)]


def step_through(step, state, params, every: int, check: Callable[[Any, Any], jax.Array],
                 observe: Callable[[Any, Any], Any] | None = None):
    """Replay one chunk of :func:`rollout` a step at a time, to find where in it a rollout
    fails: `every` steps of ``step`` from `state` (e.g. a failed rollout's last healthy
    state), on the chunk's factorisation schedule (:func:`run_lengths`), with ``check``
    after every step. Each call is jitted on its own, so the steps are not bitwise those of
    the compiled rollout.

    **Returns:** ``(seen, failing)``: ``seen``, one dict per step taken (``step``, the step
    count; ``code``, the check's reason; and ``observe(state, params)``'s values as floats),
    up to the first that fails; ``failing``, that step's stages (``step.stages(...)``, in
    the order of ``step.STAGES``, for a step that has them,
    :meth:`fishjax.coupling.SwimStep.stages`; else ``{"state": ...}``), or ``None`` if no
    step failed.
    """
    stages = getattr(step, "stages", None)
    stages = jax.jit(stages if stages is not None else
                     lambda s, p, *prepared: {"state": step(s, p, *prepared)})
    after = jax.jit(lambda s: (check(s, params), {} if observe is None else observe(s, params)))
    refresh = getattr(step, "refresh", None)
    lengths = ([every] if refresh is None else
               [n for count, n in run_lengths(every, refresh) for _ in range(count)])
    prepare = None if refresh is None else jax.jit(step.prepare)      # one jit, every run
    seen = []
    for length in lengths:
        prepared = () if prepare is None else (prepare(state, params),)
        for _ in range(length):
            out = stages(state, params, *prepared)
            out = {k: out[k] for k in getattr(step, "STAGES", out)}     # jit sorts the keys
            code, obs = after(out["state"])
            seen.append({"step": int(_step_count(out["state"])), "code": int(code),
                         **{k: float(v) for k, v in obs.items()}})
            if int(code) != OK:
                return seen, out
            state = out["state"]
    return seen, None


def _step_count(state):
    n = getattr(state, "n", None)
    if n is None:
        return jnp.full((), -1, jnp.int32)
    return jnp.asarray(n, jnp.int32)
