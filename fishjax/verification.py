"""How far a run's objectives are from converged: its front re-evaluated at a finer setting.

An optimisation runs at the largest time step whose open-loop speed and strain energy stay
within 2% of a small-dt reference (``T / 5000`` for the default swimmer), but the closed
loop amplifies the body's yaw error: one controller's tracking error is 11.6% higher at
``T / 5000`` than at ``T / 32000`` (docs/method.md 3.4), and a generation replayed at
another dt keeps its best genomes but reorders the rest. So the numbers of a front are
quoted from a re-evaluation at a smaller dt. :func:`verify_run` does that on a run file's
front (``fishjax verify RUN``): the members at ``dt / dt_factor`` (and, with `overrides`,
another grid or dtype), logged in the file's group ``verify/<setting>`` (resumable batch by
batch, as the run), with :func:`agreement`: each objective's median ratio and rank
correlation against the run's values, and whether the two settings keep the same
non-dominated members.
"""

from __future__ import annotations

import json

import numpy as np

from .grid import _require

OBJECTIVES = ("e", "C_ot", "E")


def pick_members(F, count: int | None = None) -> np.ndarray:
    """The order in which a front's members are re-evaluated, `F` (n, 3) their objectives:
    the lowest e, C_ot and E first, then the others by e; the first `count` of them
    (None: all n)."""
    F = np.asarray(F, float)
    firsts = [int(np.argmin(F[:, j])) for j in range(F.shape[1])]
    order = list(dict.fromkeys(firsts + [int(k) for k in np.argsort(F[:, 0], kind="stable")]))
    return np.asarray(order[:count], int)


def agreement(F0, flags0, F, flags) -> dict:
    """How objectives re-evaluated at another setting (``F`` (n, 3), ``flags`` (n,)) agree
    with the first ones (``F0``, ``flags0``), over the genomes healthy in both: each
    objective's median ratio (new / first) and Spearman rank correlation, and the
    non-dominated sets of the two (their sizes and how many genomes they share): whether an
    optimiser would have kept the same genomes. With fewer than 3 such genomes only their
    count (too few to rank)."""
    from .optimize import non_dominated

    both = (np.asarray(flags0) == 0) & (np.asarray(flags) == 0)
    if both.sum() < 3:
        return {"healthy_in_both": int(both.sum())}
    a, b = np.asarray(F0, float)[both], np.asarray(F, float)[both]
    rank = lambda v: np.argsort(np.argsort(v, kind="stable"), kind="stable")
    spearman = [float(np.corrcoef(rank(a[:, j]), rank(b[:, j]))[0, 1]) for j in range(3)]
    fa, fb = non_dominated(a), non_dominated(b)
    return {"healthy_in_both": int(both.sum()),
            "median_ratio": dict(zip(OBJECTIVES, np.median(b / a, axis=0).tolist())),
            "spearman": dict(zip(OBJECTIVES, spearman)),
            "front_sizes": [int(fa.sum()), int(fb.sum())], "front_shared": int(np.sum(fa & fb))}


def verify_run(path: str, dt_factor: float = 4.0, overrides: dict | None = None,
               count: int | None = None, workers: int | None = 1,
               progress: bool = True) -> dict:
    """Re-evaluate the feasible non-dominated members of the run file at `path`
    (:func:`fishjax.gradients.front`; the first `count` of :func:`pick_members`, None: all)
    with the run's own settings but the time step divided by `dt_factor` (> 0; 1 repeats the
    run's setting) and `overrides` (other settings, e.g. ``{"cells_per_length": 192}``),
    on `workers` processes (:func:`fishjax.evaluation.make_population_evaluator`; None: one
    per core), the members cut into at most the run's batch size and at least one batch per
    worker.

    Logged in the group ``verify/<setting>`` of the file (a :class:`~fishjax.optimize.RunLog`
    of one generation: the members' ``X``, ``F``, ``flags``, ``failed_at``), so an
    interrupted verification resumes with the batches it finished and a finished one is read
    back at once; the same group with other members refuses (``ValueError``, file untouched).

    **Returns:** a summary: the group, the members (indices into the run's evaluations),
    both time steps, the wall time, each member's objectives in the run and here and their
    relative change, how many are flagged here, and :func:`agreement`.
    """
    import h5py

    from .evaluation import default_workers, make_population_evaluator
    from .gradients import front
    from .optimize import RunLog
    from .tracking import run_setup, tracking_scene

    overrides = dict(overrides or {})
    _require(isinstance(dt_factor, (int, float)) and np.isfinite(dt_factor) and dt_factor > 0,
             "dt_factor", "a finite number > 0 (the run's dt over the verification's)", dt_factor)
    _require("dt" not in overrides, "overrides", "settings other than dt (give dt_factor)",
             overrides)
    _require(count is None or (isinstance(count, int) and count >= 1), "count",
             "an integer >= 1, or None for the whole front", count)
    run_dt = tracking_scene(run_setup(path))[1]
    cfg = run_setup(path, **overrides, dt=run_dt / dt_factor)
    cfg["dt"] = tracking_scene(cfg)[1]          # lowered to a whole number of steps per dt_c
    idx, X, F_run = front(path)
    if len(idx) == 0:
        raise ValueError(f"{path} has no feasible evaluated genome to verify")
    pick = pick_members(F_run, count)
    idx, X, F_run = idx[pick], X[pick], F_run[pick]
    n_workers = default_workers() if workers is None else workers
    cfg["batch"] = min(cfg["batch"], -(-len(idx) // max(1, n_workers)))   # a batch per worker
    setting = {"dt": cfg["dt"], **overrides}
    group = "verify/" + ",".join(f"{k}={json.dumps(v)}" for k, v in sorted(setting.items()))
    with h5py.File(path, "r") as f:
        if group in f and json.loads(f[group].attrs["config_json"])["members"] != idx.tolist():
            raise ValueError(f"{path}: {group} holds a verification of other members (the "
                             f"front has changed since, or another count); delete that group "
                             f"to verify this front at this setting")
    log = RunLog(path, {"members": idx.tolist(), "setting": setting, "run_dt": run_dt}, len(idx),
                 group=group)
    if not log.generations():
        from tqdm import tqdm

        evaluate = make_population_evaluator(cfg, workers=workers)
        try:
            with tqdm(total=len(idx), unit="genome", desc="fishjax verify",
                      disable=not progress) as bar:
                log.evaluate(evaluate, X, bar)
        finally:
            evaluate.close()
    _, F, flags = log.generations()[0]
    with h5py.File(path, "r") as f:
        seconds = float(f[group]["seconds"][0])
    ok = flags == 0
    change = np.where(ok[:, None], F / F_run - 1.0, np.nan)
    return {"run": path, "group": group, "members": idx.tolist(), "run_dt": run_dt,
            "dt": cfg["dt"], "overrides": overrides, "wall_s": seconds,
            "flagged": int(np.sum(~ok)), "F_run": F_run.tolist(), "F": F.tolist(),
            "change": change.tolist(),
            "agreement": agreement(F_run, np.zeros(len(idx)), F, flags)}


def load_verifications(path: str) -> list[dict]:
    """Every finished verification logged in a run file by :func:`verify_run`: its group,
    setting, members, wall time and :func:`agreement` with the run's objectives (an empty
    list when there is none)."""
    import h5py

    from .optimize import load_run

    _, _, F_all, _ = load_run(path)
    out = []
    with h5py.File(path, "r") as f:
        groups = f["verify"] if "verify" in f else {}
        for name in sorted(groups):
            node = groups[name]
            if int(node.attrs["complete"]) < 1:
                continue
            meta = json.loads(node.attrs["config_json"])
            members = np.asarray(meta["members"], int)
            F, flags = node["F"][0], node["flags"][0]
            out.append({"group": f"verify/{name}", "setting": meta["setting"],
                        "run_dt": meta["run_dt"], "members": members.tolist(),
                        "wall_s": float(node["seconds"][0]), "flagged": int(np.sum(flags != 0)),
                        "agreement": agreement(F_all[members], np.zeros(len(members)), F,
                                               flags)})
    return out
