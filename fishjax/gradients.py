"""Gradients of the three objectives with respect to the six PID gains, through the
closed-loop rollout, and what they say about a front (docs/gradients.md).

- :func:`make_objective_jacobian`: ``(F (3,), J (3, 6), status)`` of one genome, forward
  mode (``jax.jacfwd``, six tangents carried along one forward pass) or reverse mode
  (``jax.jacrev``, three cotangents through a checkpointed forward pass); a population's
  Jacobians are one call (:func:`jacobian_evaluator`: vmapped, or on a CPU each genome
  alone, as the run's rollouts). A member
  whose rollout failed, or whose Jacobian is not finite, is flagged
  (:data:`fishjax.runner.GRADIENT`) and its Jacobian zeroed; its batch-mates are
  untouched.
- :func:`pareto_stationarity`: the smallest norm of a convex combination of the three
  (bound-projected, normalised) gradients, ``min_{lam in simplex} |sum_i lam_i g_i|``:
  zero at a Pareto-stationary genome; otherwise ``-sum lam_i g_i`` lowers all three
  objectives at once (the multiple-gradient descent direction).
- :func:`refine`: optax steps with gradient clipping on the normalised gains
  ``z = (k - lower) / (upper - lower)``, projected back into ``[0, 1]^6`` after every
  step: Adam on a weighted sum or an augmented Chebyshev scalarisation, or plain steps
  along the common descent direction; every member of a batch refined by one batched
  Jacobian call per step, resumable through :class:`fishjax.optimize.RunLog`
  (:func:`refine_run` on a run file's front).

Normalisation: gradients are taken in ``z`` and of ``F_i / F0_i`` (the objectives relative
to a reference value per genome, by default the starting objectives), so that the six
gains and the three objectives (length, energy per length, energy) weigh alike.
"""

from __future__ import annotations

import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from .grid import _require
from .population import TrackingScene, make_tracking_rollout, over_genomes
from .runner import GRADIENT, OK, Status

MODES = ("forward", "reverse")
METHODS = ("mgd", "weighted", "chebyshev")
#: Weight of the sum term of the augmented Chebyshev scalarisation (``rho`` below).
CHEBYSHEV_RHO = 0.05


#: Bytes of per-interval checkpoints reverse mode may keep before :func:`default_checkpoint`
#: switches to two levels.
CHECKPOINT_BUDGET = 2 ** 30


def default_checkpoint(scene: TrackingScene, dtype="float32") -> int:
    """Reverse mode's checkpoint policy for `scene`: ``1`` (the state at every control
    interval: the fastest, measured 4.6x the forward rollout at t = 12) while those states
    fit in :data:`CHECKPOINT_BUDGET`, else two levels with segments of about
    ``sqrt(n_control)`` intervals (about ``2 sqrt(n_control)`` stored states and one more
    forward pass: 5.5x, an eighth of the memory at t = 12; benchmarks/README.md)."""
    from .coupling import SwimParams, init_swim_state
    from .material import Material

    one, zero = jnp.ones((), dtype), jnp.zeros((), dtype)
    base = SwimParams(re=one, dt=one, material=Material(G=one, K0=one), alpha_l=zero,
                      alpha_r=zero)
    state = jax.eval_shape(lambda: init_swim_state(scene.swimmer, base, dtype=dtype))
    nbytes = sum(np.prod(a.shape) * a.dtype.itemsize for a in jax.tree.leaves(state))
    if scene.n_control * nbytes <= CHECKPOINT_BUDGET:
        return 1
    return max(1, int(round(np.sqrt(scene.n_control))))


def make_objective_jacobian(scene: TrackingScene, mode: str = "forward",
                            checkpoint: int | None = None, dtype="float32"):
    """``jac(genome (6,), re, dt, G, K0) -> (F (3,), J (3, 6), status)``, ``J[i, j] = dF_i /
    dk_j`` in the objectives' units per gain unit.

    `mode`: ``"forward"`` (``jax.jacfwd``; memory of a forward rollout with six tangents)
    or ``"reverse"`` (``jax.jacrev`` through the rollout checkpointed by `checkpoint`:
    ``None`` picks :func:`default_checkpoint` for states of `dtype`; see
    :func:`fishjax.population.make_tracking_rollout`). Pure and vmappable over every
    argument. ``status`` is the rollout's; a healthy rollout with a non-finite Jacobian
    gets code :data:`~fishjax.runner.GRADIENT` at its last step. A flagged member's ``J``
    is zero.
    """
    _require(mode in MODES, "mode", f"one of {MODES}", mode)
    if mode == "reverse" and checkpoint is None:
        checkpoint = default_checkpoint(scene, dtype)
    run = make_tracking_rollout(scene, checkpoint if mode == "reverse" else None)
    n_steps = scene.n_control * scene.steps_per_control

    def objectives(genome, re, dt, G, K0):
        F, _, status = run(genome, re, dt, G, K0)
        return F, (F, status)

    differentiate = jax.jacfwd if mode == "forward" else jax.jacrev

    def jac(genome, re, dt, G, K0):
        J, (F, st) = differentiate(objectives, has_aux=True)(genome, re, dt, G, K0)
        bad_grad = ~st.failed & ~jnp.all(jnp.isfinite(J))
        status = Status(code=jnp.where(bad_grad, GRADIENT, st.code),
                        step=jnp.where(bad_grad, n_steps, st.step))
        return F, jnp.where(status.code == OK, J, 0.0), status

    return jac


def jacobian_evaluator(cfg: dict, mode: str = "forward", checkpoint: int | None = None):
    """``jacobian(X (N, 6)) -> (F (N, 3), J (N, 3, 6), flags (N,))`` for a run configuration
    (:func:`fishjax.tracking.tracking_setup`): one jitted call per N genomes, which it
    vmaps or runs one after another as the run's ``vectorize`` says
    (:func:`fishjax.population.make_batch_rollout`, as the run's rollouts), compiled once
    per N; ``jacobian.dt``, ``.scene``, ``.mode`` say what it runs."""
    from .evaluation import check_genomes
    from .tracking import tracking_scene
    from .runner import jit_rollout

    scene, dt = tracking_scene(cfg)
    dtype = jnp.dtype(cfg["dtype"])
    batched = jit_rollout(over_genomes(make_objective_jacobian(scene, mode, checkpoint, dtype),
                                       cfg["vectorize"]))

    def jacobian(X):
        check_genomes(X)
        F, J, status = batched(jnp.asarray(X, dtype), *(jnp.asarray(v, dtype) for v in
                                                        (cfg["re"], dt, cfg["G"], cfg["K0"])))
        return np.asarray(F, float), np.asarray(J, float), np.asarray(status.code, np.int32)

    jacobian.dt, jacobian.scene, jacobian.mode = dt, scene, mode
    return jacobian


# ---- what the gradients say about a front ----------------------------------------------


def normalised_jacobian(F, J, lower, upper, F_ref=None):
    """``d(F_i / F_ref_i) / dz_j`` (..., 3, 6) from ``J = dF/dk`` (..., 3, 6), with ``z`` the
    gains scaled to ``[0, 1]`` by their bounds and ``F_ref`` (default ``|F|``) the scale of
    each objective."""
    F = np.asarray(F, float)
    ref = np.abs(F) if F_ref is None else np.asarray(F_ref, float)
    span = np.asarray(upper, float) - np.asarray(lower, float)
    return np.asarray(J, float) * span / np.maximum(ref, np.finfo(float).tiny)[..., :, None]


def project_on_bounds(G, z, tol: float = 1e-9):
    """Gradients G (..., k, 6) with the components removed whose descent direction
    ``-G`` would leave ``[0, 1]^6`` at ``z`` (..., 6): at a lower bound a positive
    component, at an upper bound a negative one."""
    G = np.array(G, float)
    z = np.asarray(z, float)[..., None, :]
    leave = ((z <= tol) & (G > 0)) | ((z >= 1 - tol) & (G < 0))
    G[np.broadcast_to(leave, G.shape)] = 0.0
    return G


def min_norm_combination(G):
    """The point of smallest norm in the convex hull of the rows of G (k, n), exactly:
    every face of the simplex is tried (``2^k - 1`` small linear solves).

    **Returns:** ``(lam (k,), d (n,))`` with ``d = lam @ G``, ``lam >= 0``, ``sum lam = 1``.
    """
    G = np.asarray(G, float)
    k = len(G)
    best = (None, None, np.inf)
    for mask in range(1, 2 ** k):
        idx = [i for i in range(k) if mask >> i & 1]
        A = G[idx] @ G[idx].T
        m = len(idx)
        kkt = np.block([[A, np.ones((m, 1))], [np.ones((1, m)), np.zeros((1, 1))]])
        rhs = np.r_[np.zeros(m), 1.0]
        sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0][:m]
        if np.any(sol < -1e-12):
            continue
        lam = np.zeros(k)
        lam[idx] = np.clip(sol, 0, None) / np.sum(np.clip(sol, 0, None))
        d = lam @ G
        if d @ d < best[2] - 1e-15:
            best = (lam, d, d @ d)
    return best[0], best[1]


def pareto_stationarity(X, F, J, lower, upper):
    """Pareto stationarity of each genome (N, 6) from its objectives (N, 3) and Jacobian
    (N, 3, 6): ``norm`` (N,), the smallest norm of a convex combination of the three
    normalised gradients projected on the bounds (:func:`normalised_jacobian`,
    :func:`project_on_bounds`); ``lam`` (N, 3) its weights; ``direction`` (N, 6) the common
    descent direction ``-sum lam_i g_i`` in normalised gains; ``gradient_norms`` (N, 3)."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    z = (np.asarray(X, float) - lower) / (upper - lower)
    G = project_on_bounds(normalised_jacobian(F, J, lower, upper), z)
    out = {"norm": [], "lam": [], "direction": []}
    for g in G:
        lam, d = min_norm_combination(g)
        out["norm"].append(float(np.linalg.norm(d)))
        out["lam"].append(lam)
        out["direction"].append(-d)
    out = {k: np.asarray(v) for k, v in out.items()}
    out["gradient_norms"] = np.linalg.norm(G, axis=-1)
    return out


# ---- refinement -----------------------------------------------------------------------


def scalarised_gradient(method: str, F, Gz, F_ref, weights, ideal):
    """The descent gradient in ``z`` (N, 6) of each member for `method`, from its objectives
    F (N, 3) and ``Gz = dF/dz`` (N, 3, 6), already projected on the bounds.

    - ``"weighted"``: ``s = sum_i w_i F_i / F_ref_i``;
    - ``"chebyshev"``: ``s = max_i w_i (F_i - ideal_i) / F_ref_i + rho sum_i w_i F_i /
      F_ref_i`` (augmented Chebyshev, ``rho =`` :data:`CHEBYSHEV_RHO`; the max's
      subgradient at its active term);
    - ``"mgd"``: the min-norm element of the convex hull of ``Gz_i / F_ref_i``
      (:func:`min_norm_combination`), a direction that lowers all three objectives.

    `weights` (N, 3) or (3,); `ideal` (3,) (Chebyshev only).
    """
    scaled = Gz / F_ref[:, :, None]
    w = np.broadcast_to(np.asarray(weights, float), F.shape)
    if method == "weighted":
        return np.einsum("ni,nij->nj", w, scaled)
    if method == "chebyshev":
        active = np.argmax(w * (F - ideal) / F_ref, axis=1)
        coef = CHEBYSHEV_RHO * w
        coef[np.arange(len(F)), active] += w[np.arange(len(F)), active]
        return np.einsum("ni,nij->nj", coef, scaled)
    return np.stack([min_norm_combination(g)[1] for g in scaled])


def scalarised_value(method: str, F, F_ref, weights, ideal):
    """The scalarised objective of :func:`scalarised_gradient` (..., ) at objectives F
    (..., 3); for ``"mgd"`` the weighted sum (what a step along the common descent
    direction lowers with every weight)."""
    rel = np.asarray(F, float) / F_ref
    w = np.asarray(weights, float)
    if method == "chebyshev":
        return (np.max(w * (np.asarray(F, float) - ideal) / F_ref, axis=-1)
                + CHEBYSHEV_RHO * np.sum(w * rel, axis=-1))
    return np.sum(w * rel, axis=-1)


def ray_weights(F, ideal):
    """Per-member weights ``w_i ~ 1 / (F_i - ideal_i)`` (normalised to sum 1): the
    Chebyshev weights for which a member lies on the ray from the ideal point, so that each
    member of a front is refined toward the ideal point along its own direction."""
    gap = np.maximum(np.asarray(F, float) - ideal, 1e-12)
    w = 1.0 / gap
    return w / w.sum(axis=1, keepdims=True)


def check_refine_settings(method: str, steps: int, learning_rate: float, clip: float) -> None:
    """``ValueError`` naming the first refinement setting outside its range."""
    from .params import check_number

    _require(method in METHODS, "method", f"one of {METHODS}", method)
    check_number("steps", steps, 0, None, "[]", integer=True)
    check_number("learning_rate", learning_rate, 0, None, "()")
    check_number("clip", clip, 0, None, "()")


def references(F0, flags0, weights=None):
    """``(F_ref (N, 3), ideal (3,), weights (N, 3))`` of a refinement from its starting
    objectives: ``F_ref = |F0|``, the ideal point 0.99 times the healthy members' minima,
    the weights given or :func:`ray_weights` (flagged members: ``F_ref = 1``)."""
    bad = (np.asarray(flags0) != 0)[:, None]
    F0 = np.asarray(F0, float)
    F_ref = np.where(bad, 1.0, np.abs(F0))
    ideal = 0.99 * np.min(np.where(bad, np.inf, F0), axis=0)
    w = ray_weights(np.where(bad, F_ref, F0), ideal) if weights is None else weights
    return F_ref, ideal, np.broadcast_to(np.asarray(w, float), F0.shape).copy()


def refine(jacobian, X0, lower, upper, method: str = "mgd", steps: int = 10,
           learning_rate: float = 0.02, clip: float = 1.0, weights=None, log=None,
           progress: bool = False):
    """Refine the genomes X0 (N, 6) by projected Adam on their normalised gains.

    **Arguments:**

    - `jacobian(X) -> (F, J, flags)` (:func:`jacobian_evaluator`), called once per step with
      all N members.
    - `method`: one of :data:`METHODS` (:func:`scalarised_gradient`); objectives are scaled
      by the starting ones, the ideal point is 0.99 times the starting minima.
    - `weights`: (3,) or (N, 3) for ``weighted``/``chebyshev``; ``None``:
      :func:`ray_weights` of the starting objectives.
    - `learning_rate`, `clip`: the step (Adam's for the scalarisations; for ``mgd`` plain
      gradient steps along the common descent direction) and the global-norm clip of each
      member's gradient (optax), in normalised gains: no step is longer than
      ``learning_rate * clip`` for ``mgd``, about ``learning_rate`` per gain for Adam.
    - `log`: a :class:`fishjax.optimize.RunLog` with a Jacobian dataset; steps already in
      it are replayed without simulating (their logged objectives and Jacobians drive the
      same optimiser updates), new ones appended once complete.

    **Returns:** dict of ``X`` (steps + 1, N, 6), ``F`` (steps + 1, N, 3), ``J``
    (steps + 1, N, 3, 6) and ``flags`` (steps + 1, N) of every step (a member flagged at a
    step goes back to its last healthy genome and stays there), and the ``weights`` (N, 3),
    ``F_ref`` (N, 3) and ``ideal`` (3,) it used, ``best`` (N,), each member's best step
    (:func:`best_steps`), and ``best_F``, ``dominates`` (:func:`best_outcome`).
    """
    import optax
    from tqdm import tqdm

    check_refine_settings(method, steps, learning_rate, clip)
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    X0 = np.asarray(X0, float)
    n = len(X0)
    z = (X0 - lower) / (upper - lower)
    _require(bool(np.all((z >= 0) & (z <= 1))), "X0", "inside the gain bounds", X0)
    # Adam's per-gain scaling would turn a common descent direction into one that is not
    # (it keeps only its signs' pattern): along that direction plain steps, which shrink
    # as the member nears Pareto stationarity (and vanish at a stationary start)
    opt = optax.chain(optax.clip_by_global_norm(clip),
                      optax.sgd(learning_rate) if method == "mgd" else optax.adam(learning_rate))
    # one optimiser per member: its own moments and its own clip
    init, update = jax.vmap(opt.init), jax.jit(jax.vmap(opt.update))
    opt_state = init(jnp.zeros_like(jnp.asarray(z)))
    done = log.generations() if log is not None else []
    hist = {"X": [], "F": [], "J": [], "flags": []}
    frozen = np.zeros(n, bool)
    z_good = z
    F_ref = ideal = w = None
    bar = tqdm(total=steps + 1, initial=0, desc=f"refine ({method})", unit="step",
               disable=not progress)
    for k in range(steps + 1):
        X = lower + z * (upper - lower)
        if k < len(done):
            X_log, F, flags, J = done[k]
            if not np.array_equal(X_log, X):
                raise ValueError(f"refinement step {k} does not replay (settings or versions "
                                 f"changed); the file was left untouched")
        else:
            t0 = time.time()
            F, J, flags = jacobian(X)
            if log is not None:
                log.append(X, F, flags, time.time() - t0, J=J)
        for name, value in (("X", X), ("F", F), ("J", J), ("flags", flags)):
            hist[name].append(np.asarray(value))
        bar.update(1)
        newly = (np.asarray(flags) != 0) & ~frozen
        frozen |= newly
        z = np.where(newly[:, None], z_good, z)     # back to its last healthy genome
        z_good = np.where(frozen[:, None], z_good, z)
        if k == 0:
            F_ref, ideal, w = references(F, flags, weights)
        if k == steps:
            break
        Gz = project_on_bounds(np.asarray(J) * (upper - lower), z)
        g = scalarised_gradient(method, np.asarray(F), Gz, F_ref, w, ideal)
        g[frozen] = 0.0
        updates, opt_state = update(jnp.asarray(g), opt_state)
        z = np.where(frozen[:, None], z, np.clip(z + np.asarray(updates, float), 0.0, 1.0))
    bar.close()
    out = {k: np.stack(v) for k, v in hist.items()}
    out["weights"], out["F_ref"], out["ideal"] = w, F_ref, ideal
    out["best"] = best_steps(method, out)
    out["best_F"], out["dominates"] = best_outcome(out)
    return out


def best_outcome(out: dict):
    """``(best_F (N, 3), dominates (N,))``: each member's objectives at its best step and
    whether they dominate its start (healthy, nowhere worse, somewhere better)."""
    members = np.arange(out["F"].shape[1])
    best, start = out["F"][out["best"], members], out["F"][0]
    ok = out["flags"][out["best"], members] == 0
    return best, ok & np.all(best <= start, axis=1) & np.any(best < start, axis=1)


def best_steps(method: str, out: dict):
    """Each member's best step (N,) of a refinement: the lowest scalarised objective
    (:func:`scalarised_value`) among its healthy steps; for ``"mgd"`` among the healthy
    steps whose objectives are nowhere above the start's (step 0 always qualifies)."""
    F, ok = out["F"], out["flags"] == 0
    value = scalarised_value(method, F, out["F_ref"], out["weights"], out["ideal"])
    if method == "mgd":
        ok &= np.all(F <= F[:1], axis=-1)
    ok[0] = True
    return np.argmin(np.where(ok, value, np.inf), axis=0)


def front(path: str):
    """Indices (into the run's flattened evaluations), genomes and objectives of the
    feasible non-dominated members of a run file, trivial ones included."""
    from .optimize import load_run, non_dominated

    _, X, F, flags = load_run(path)
    ok = np.where(flags == 0)[0]
    idx = ok[non_dominated(F[ok])]
    return idx, X[idx], F[idx]


def refine_run(path: str, method: str = "mgd", steps: int = 10, learning_rate: float = 0.02,
               clip: float = 1.0, mode: str = "forward", group: str = "refine",
               progress: bool = True) -> dict:
    """Refine the front of a run file (:func:`front`) with :func:`refine` on the run's own
    scene and append every step to the group `group` of the file (resumable: a rerun with
    the same settings replays the logged steps and goes on; other settings raise
    ``ValueError`` and leave the file untouched).

    **Returns:** a summary: members, steps, how many members' best steps
    (:func:`best_steps`) dominate their start, how many are flagged at the end, the
    Jacobians computed (steps + 1 per member; one costs about 7 forward rollouts,
    docs/gradients.md) and the best steps' objectives.
    """
    import h5py

    from .optimize import DEFAULT_LOWER, DEFAULT_UPPER, RunLog
    from .tracking import run_setup

    check_refine_settings(method, steps, learning_rate, clip)
    _require(mode in MODES, "mode", f"one of {MODES}", mode)
    cfg = run_setup(path)
    with h5py.File(path, "r") as f:
        stored = json.loads(f.attrs["config_json"])
    lower = stored.get("lower", list(DEFAULT_LOWER))
    upper = stored.get("upper", list(DEFAULT_UPPER))
    idx, X0, _ = front(path)
    if len(idx) == 0:
        raise ValueError(f"{path} has no feasible evaluated genome to refine")
    meta = {"method": method, "steps": steps, "learning_rate": learning_rate, "clip": clip,
            "mode": mode, "members": idx.tolist(), "lower": lower, "upper": upper}
    log = RunLog(path, meta, len(idx), group=group, jacobian=True)
    jacobian = jacobian_evaluator(cfg, mode)
    out = refine(jacobian, X0, lower, upper, method=method, steps=steps,
                 learning_rate=learning_rate, clip=clip, log=log, progress=progress)
    return {"run": path, "group": group, "members": len(idx), "steps": steps,
            "dominating_start": int(out["dominates"].sum()),
            "flagged": int(np.sum(out["flags"][-1] != 0)),
            "jacobians": int((steps + 1) * len(idx)), "best_F": out["best_F"].tolist()}


def load_refinement(path: str, group: str = "refine") -> dict | None:
    """A refinement logged in a run file by :func:`refine_run` as :func:`refine` returns it
    (the steps logged so far), with its settings as ``config`` and the run's evaluation
    indices of its members as ``members``; ``None`` when the file has no such group."""
    import h5py

    with h5py.File(path, "r") as f:
        if group not in f:
            return None
        node = f[group]
        n = int(node.attrs["complete"])
        cfg = json.loads(node.attrs["config_json"])
        out = {k: node[k][:n] for k in ("X", "F", "J", "flags")}
    if n == 0:
        return None
    out["F_ref"], out["ideal"], out["weights"] = references(out["F"][0], out["flags"][0])
    out["best"] = best_steps(cfg["method"], out)
    out["best_F"], out["dominates"] = best_outcome(out)
    out["config"], out["members"] = cfg, np.asarray(cfg["members"])
    return out
