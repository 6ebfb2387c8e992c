"""U-NSGA-III over the six PID gains, with a per-generation HDF5 log that survives
interruption ([S] section 3.2).

The optimiser (pymoo's ``UNSGA3``, Das-Dennis reference directions, SBX + polynomial
mutation) runs in ask/tell form; each generation's population is evaluated by one call
of ``evaluate(X) -> (F, flags)``, padded to a fixed batch so a jitted evaluator compiles
once. A member with a non-zero flag (a diverged simulation) is infeasible (``G = 1``).

Resume: pymoo's algorithm object cannot be pickled here, so a rerun of the same command
re-creates the algorithm from the same seed and *replays* the logged generations (ask,
check that the asked genomes equal the logged ones, tell the logged objectives) without
simulating them, then goes on. A generation counts once its evaluation is complete; until
then each batch an evaluator reports finished (:class:`fishjax.evaluation.Batch`) is kept
in the file's ``partial`` group, and the resumed run evaluates only the batches that are
not there. A run killed at any moment so loses at most the batches in flight and repeats
none that finished, and its objectives are those of an uninterrupted run, bit for bit
(the remaining batches are cut as they were). A log whose configuration or genomes do not
match raises ``ValueError`` and is never overwritten.
"""

from __future__ import annotations

import contextlib
import inspect
import json
import math
import os
import sys
import time

import h5py
import numpy as np

from .controller import GAIN_NAMES
from .io import VERSION, label
from .population import OBJECTIVES, PENALTY
from .runner import REASONS

#: Axis labels of the three objectives ([S] eqs. 12-14).
OBJECTIVE_LABELS = ("tracking error e (L + rad)", "cost of transport C_ot (rho_f U_c^2 L)",
                    "strain energy E (rho_f U_c^2 L^2)")

#: Default gain bounds **[R]** (docs/method.md 4.3; the seed gives none), in GAIN_NAMES order.
DEFAULT_LOWER = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
DEFAULT_UPPER = (0.5, 0.05, 2.0, 0.2, 0.02, 1.0)


def reference_directions(pop_size: int):
    """Das-Dennis directions for 3 objectives with the most points not above pop_size."""
    from pymoo.util.ref_dirs import get_reference_directions

    p = 1
    while math.comb(p + 3, 2) <= pop_size:
        p += 1
    return get_reference_directions("das-dennis", 3, n_partitions=p)


def seeded_tournament(pop, P, random_state=None, **kwargs):
    """U-NSGA-III's binary tournament (pymoo's ``comp_by_rank_and_ref_line_dist``) with
    every tie drawn from the algorithm's seeded generator: pymoo 0.6.2 breaks a tie
    between two equally infeasible genomes (two failed rollouts) with a fresh unseeded
    one (pymoo issue 794, fixed after 0.6.2), so a run with failures did not replay on
    resume. Pairs with an infeasible
    member: the smaller constraint violation wins, a tie by a draw; the rest go to pymoo's
    rule, which then draws what it drew before (a run with no such tie replays as it did).
    `P` (n, 2) index pairs -> winners (n, 1)."""
    from pymoo.algorithms.moo.unsga3 import comp_by_rank_and_ref_line_dist

    cv = pop.get("CV")[:, 0]
    infeasible = (cv[P[:, 0]] > 0) | (cv[P[:, 1]] > 0)
    S = np.empty(len(P), int)
    a, b = P[infeasible, 0], P[infeasible, 1]
    win = np.where(cv[a] < cv[b], a, b)
    tie = cv[a] == cv[b]
    win[tie] = np.where(random_state.random(tie.sum()) < 0.5, a[tie], b[tie])
    S[infeasible] = win
    if (~infeasible).any():
        S[~infeasible] = comp_by_rank_and_ref_line_dist(pop, P[~infeasible],
                                                        random_state=random_state, **kwargs)[:, 0]
    return S[:, None]


#: The run file's datasets: name -> (dimension labels, units, meaning[, column names]).
RUN_DATASETS = {
    "X": (("generation", "genome", "gain"), "see columns (PID gains of the two loops)",
          "the genomes evaluated", GAIN_NAMES),
    "F": (("generation", "genome", "objective"),
          "tracking error: L (plus rad, as the seed); C_ot: rho_f U_c^2 L; E: rho_f U_c^2 L^2",
          f"the objectives, minimised; {PENALTY:g} for a failed rollout", OBJECTIVES),
    "flags": (("generation", "genome"), "1",
              "rollout health code: " + ", ".join(f"{k} = {v}" for k, v in REASONS.items())),
    "seconds": (("generation",), "s", "wall time of the generation's evaluation"),
    "worker": (("generation", "genome"), "1",
               "the Dask worker that evaluated the genome, or why none did (fishjax.evaluation."
               "dask_evaluator; absent for the other evaluators)"),
    "failed_at": (("generation", "genome"), "L/U_c",
                  "when the genome's rollout failed: the end of the control interval in which "
                  "its check first saw the failure of `flags` (NaN: healthy, or not evaluated)"),
    "J": (("generation", "genome", "objective", "gain"), "objective's units per gain unit",
          "Jacobian dF_i/dk_j of the objectives (rows as F's columns) w.r.t. the gains "
          "(columns as X's); zero where flagged"),
}


#: How far (a fraction of each gain's range) a resumed run's regenerated genomes may lie
#: from the logged ones: the last bits of pymoo's arithmetic move with the NumPy build (a
#: file logged before the NumPy of 2026-12-21 replays to 7e-18), anything larger is a
#: different run. The logged genomes are then the ones the run continues from.
REPLAY_ATOL = 1e-12


def _interrupted(node):
    """The kept batches of the generation in progress in a run's HDF5 group `node` (its
    ``partial`` group, :meth:`RunLog.save_batch`), or None where none is kept or the one
    kept was left by a generation logged since."""
    part = node.get("partial")
    return part if part is not None and int(part.attrs["generation"]) == int(
        node.attrs["complete"]) else None


class RunLog:
    """The HDF5 run file: attrs ``config_json`` and ``complete`` (generations logged);
    datasets ``X`` (gen, pop, 6), ``F`` (gen, pop, 3), ``flags`` (gen, pop), ``seconds``
    (gen,), and from the evaluators that give them ``failed_at`` and ``worker`` (gen, pop),
    each one generation per chunk and labelled (:data:`RUN_DATASETS`: dimension
    names, ``units``, ``description``, ``columns``). A generation being evaluated keeps its
    finished batches in the subgroup ``partial`` (:meth:`save_batch`, :meth:`partial`),
    removed once the generation is logged.

    `group`: keep the log in this group of the file instead of its root (a refinement in a
    run file, :func:`fishjax.gradients.refine`), created when missing; `jacobian`: log
    ``J`` (gen, pop, 3, 6) too; `before`: as :func:`optimize`'s, for resuming a file written
    before some of `config`'s settings existed."""

    def __init__(self, path: str, config: dict, pop_size: int, group: str | None = None,
                 jacobian: bool = False, before: dict | None = None):
        self.path, self.config, self.pop = path, config, pop_size
        self.before = json.loads(json.dumps(before or {}, sort_keys=True))
        self.group, self.names = group or "/", ("X", "F", "flags") + (("J",) if jacobian else ())
        if os.path.exists(path) and self._exists():
            self._check()
        else:
            with h5py.File(path, "a" if group else "w") as f:
                node = f.require_group(self.group)
                node.attrs["config_json"] = json.dumps(config, sort_keys=True)
                node.attrs["complete"] = 0
                node.attrs["gain_names"] = json.dumps(GAIN_NAMES)
                node.attrs["fishjax_version"] = VERSION
                for name, shape, dtype in (("X", (pop_size, 6), "f8"), ("F", (pop_size, 3), "f8"),
                                           ("flags", (pop_size,), "i4"), ("seconds", (), "f8"),
                                           ("J", (pop_size, 3, 6), "f8")):
                    if name not in self.names + ("seconds",):
                        continue
                    d = node.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape,
                                            chunks=(1,) + shape, dtype=dtype)
                    label(d, *RUN_DATASETS[name])

    def _exists(self) -> bool:
        if self.group == "/":
            return True
        try:
            with h5py.File(self.path, "r") as f:
                return self.group in f
        except OSError as e:
            raise ValueError(f"{self.path} is not a readable HDF5 file ({e}); it was left "
                             f"untouched") from None

    def _check(self):
        try:
            with h5py.File(self.path, "r") as f:
                node = f[self.group]
                stored = json.loads(node.attrs["config_json"])
                _ = int(node.attrs["complete"]), [node[n].shape for n in self.names]
        except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
            raise ValueError(f"{self.path} is not a readable fishjax run file ({e}); "
                             f"it was left untouched") from None
        # a setting the file predates counts as the value it had then (`before`)
        stored = {**self.before, **stored}
        config = {**self.before, **json.loads(json.dumps(self.config, sort_keys=True))}
        if stored != config:
            diff = sorted(k for k in set(stored) | set(config) if stored.get(k) != config.get(k))
            where = "" if self.group == "/" else f" (group {self.group})"
            raise ValueError(f"{self.path}{where} was written by a different configuration "
                             f"(differs in {diff}); it was left untouched: use another --out "
                             f"or the same settings")

    def generations(self):
        """The logged generations as a list of ``(X, F, flags)`` (``(X, F, flags, J)`` with
        a Jacobian)."""
        with h5py.File(self.path, "r") as f:
            node = f[self.group]
            n = int(node.attrs["complete"])
            return [tuple(node[name][k] for name in self.names) for k in range(n)]

    def replay(self, X):
        """The genomes to evaluate the next generation with: `X` (pop, 6), or the logged
        genomes of its interrupted evaluation where one is kept (:meth:`save_batch`) and
        they lie within :data:`REPLAY_ATOL` of `X`, so that the run continues from them to
        the last bit. Refuses (``ValueError``) kept genomes farther off."""
        with h5py.File(self.path, "r") as f:
            part = _interrupted(f[self.group])
            if part is None:
                return X
            kept, gen = part["X"][...], int(part.attrs["generation"])
        span = np.subtract(self.config.get("upper", DEFAULT_UPPER),
                           self.config.get("lower", DEFAULT_LOWER))
        if kept.shape != np.shape(X) or not np.allclose(kept, X, rtol=0,
                                                        atol=REPLAY_ATOL * span):
            raise ValueError(f"{self.path}: the interrupted generation {gen} "
                             f"does not replay (pymoo version or settings changed); the file "
                             f"was left untouched")
        return kept

    def partial(self):
        """The finished batches of the generation being evaluated (whose genomes
        :meth:`replay` gives): a dict of ``finished`` (pop,) bool and, where finished,
        ``F``, ``flags``, ``failed_at``, ``worker`` (None for a batch of this process), with
        ``seconds`` spent on them; nothing finished when no interrupted evaluation of this
        generation is kept."""
        out = {"finished": np.zeros(self.pop, bool), "F": np.full((self.pop, 3), np.nan),
               "flags": np.zeros(self.pop, np.int32), "failed_at": np.full(self.pop, np.nan),
               "worker": [None] * self.pop, "seconds": 0.0}
        with h5py.File(self.path, "r") as f:
            part = _interrupted(f[self.group])
            if part is None:
                return out
            out.update(finished=part["finished"][...], F=part["F"][...],
                       flags=part["flags"][...], failed_at=part["failed_at"][...],
                       worker=[w.decode() or None for w in part["worker"][...]],
                       seconds=float(part.attrs["seconds"]))
        return out

    def save_batch(self, X, rows, F, flags, failed_at, worker, seconds):
        """Keep one finished batch (genomes ``X[rows]``) of the generation being evaluated,
        `seconds` its evaluation's wall time so far."""
        with h5py.File(self.path, "a") as f:
            node = f[self.group]
            gen = int(node.attrs["complete"])
            part = node.get("partial")
            if part is not None and int(part.attrs["generation"]) != gen:
                del node["partial"]             # left by a generation logged since
                part = None
            if part is None:
                part = node.create_group("partial")
                part["X"] = X
                part.create_dataset("F", data=np.full((self.pop, 3), np.nan))
                part.create_dataset("flags", data=np.zeros(self.pop, np.int32))
                part.create_dataset("failed_at", data=np.full(self.pop, np.nan))
                part.create_dataset("worker", shape=(self.pop,), dtype=h5py.string_dtype())
                part.create_dataset("finished", data=np.zeros(self.pop, bool))
                part.attrs["generation"] = gen
            rows = np.asarray(rows)
            part["F"][rows] = F
            part["flags"][rows] = flags
            part["failed_at"][rows] = failed_at
            part["worker"][rows] = [worker or ""] * len(rows)
            f.flush()
            part["finished"][rows] = True       # last: a batch counts once fully written
            part.attrs["seconds"] = seconds
            f.flush()

    def append(self, X, F, flags, seconds, J=None, workers=None, failed_at=None):
        """Log one generation; `workers`: the worker of each genome (a ``worker`` dataset
        of strings), `failed_at`: when each genome's rollout failed (``failed_at``, NaN
        where it did not); each created on first use, its earlier generations blank."""
        with h5py.File(self.path, "a") as f:
            node = f[self.group]
            n = int(node.attrs["complete"])
            values = {"X": X, "F": F, "flags": flags, "seconds": seconds, "J": J,
                      "worker": workers, "failed_at": failed_at}
            names = self.names + ("seconds",)
            for name, dtype, fill in (("worker", h5py.string_dtype(), None),
                                      ("failed_at", "f8", np.nan)):
                if values[name] is None:
                    continue
                if name not in node:
                    d = node.create_dataset(name, shape=(n, self.pop), maxshape=(None, self.pop),
                                            dtype=dtype, chunks=(1, self.pop), fillvalue=fill)
                    label(d, *RUN_DATASETS[name])
                names += (name,)
            for name in names:
                d = node[name]
                d.resize(n + 1, axis=0)
                d[n] = values[name]
            f.flush()
            node.attrs["complete"] = n + 1      # last: a generation counts once fully written
            f.flush()
            if "partial" in node:
                del node["partial"]

    def evaluate(self, evaluate, X, bar):
        """Evaluate and log the next generation, genomes `X` (pop, 6), with `evaluate` (as
        :func:`optimize`'s): the batches an interrupted evaluation of it kept are not run
        again, each batch that finishes is kept at once (:meth:`save_batch`), and the whole
        generation is then logged (:meth:`append`) with its failure times and workers where
        the evaluator gives them. `bar`: a tqdm bar counting genomes (``disable=True`` to
        show none). `X` is first :meth:`replay`-ed. Returns ``(F, flags)``."""
        X = self.replay(X)
        kept = self.partial()
        todo = np.flatnonzero(~kept["finished"])
        bar.update(self.pop - len(todo))
        t0 = time.time() - kept["seconds"]

        def report(batch):
            rows = todo[batch.rows]
            self.save_batch(X, rows, batch.F, batch.flags, batch.failed_at, batch.worker,
                            time.time() - t0)
            bar.update(len(rows))

        F, flags, when, workers = kept["F"], kept["flags"], kept["failed_at"], kept["worker"]
        timed = len(todo) < self.pop        # the kept batches came with their failure times
        if len(todo):
            streams = "done" in inspect.signature(evaluate).parameters
            F[todo], flags[todo] = (evaluate(X[todo], done=report) if streams
                                    else evaluate(X[todo]))
            if getattr(evaluate, "last_failed_at", None) is not None:
                when[todo], timed = evaluate.last_failed_at, True
            for k, w in zip(todo, getattr(evaluate, "last_workers", None) or ()):
                workers[k] = w
        named = any(w is not None for w in workers)     # "": evaluated in this process
        self.append(X, F, flags, time.time() - t0,
                    workers=[w or "" for w in workers] if named else None,
                    failed_at=when if timed else None)
        return F, flags


def optimize(evaluate, out: str, pop_size: int = 64, n_gen: int = 50, seed: int = 0,
             lower=DEFAULT_LOWER, upper=DEFAULT_UPPER, config: dict | None = None,
             progress: bool = True, before: dict | None = None):
    """Run (or resume) U-NSGA-III; returns ``(X, F, flags)`` of the final population.

    **Arguments:**

    - `evaluate(X)`: genomes (pop_size, 6) -> objectives (pop_size, 3) and int flags
      (pop_size,) (0 = healthy). Called with the generation's ``pop_size`` rows (padded
      to it), or on resume with the rows of the batches the log does not keep. An evaluator
      with a ``done`` parameter (every one of :mod:`fishjax.evaluation`) is called as
      ``evaluate(X, done=callback)`` and reports each finished batch
      (:class:`fishjax.evaluation.Batch`): the batch is logged at once (a resumed run
      evaluates only the rest of its generation, as ``evaluate(X[rows])``) and counted on
      the progress bar. An evaluator's
      ``last_failed_at`` (when each genome's rollout failed) and ``last_workers``, where it
      has them, are logged beside the flags.
    - `out`: the HDF5 run file (created, or resumed when it exists).
    - `config`: everything else that defines the run (scene, preset), stored and checked.
    - `before`: the values settings added to `config` since a run file was written had
      before they existed (:data:`fishjax.tracking.BEFORE_SETTING`): a file without such a
      setting resumes when `config` gives it that value, and is refused otherwise.
    """
    from pymoo.algorithms.moo.unsga3 import UNSGA3
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem
    from pymoo.operators.selection.tournament import TournamentSelection
    from pymoo.problems.static import StaticProblem
    from tqdm import tqdm

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.shape != (6,) or upper.shape != (6,) or np.any(upper <= lower):
        raise ValueError(f"gain bounds must be 6 pairs with upper > lower; got {lower}, {upper}")
    meta = {**(config or {}), "pop_size": pop_size, "seed": seed, "lower": lower.tolist(),
            "upper": upper.tolist(), "algorithm": "UNSGA3"}
    log = RunLog(out, meta, pop_size, before=before)
    done = log.generations()
    problem = Problem(n_var=6, n_obj=3, n_ieq_constr=1, xl=lower, xu=upper)
    with contextlib.redirect_stdout(sys.stderr):     # pymoo prints its notices; stdout is the result's
        algo = UNSGA3(reference_directions(pop_size), pop_size=pop_size, n_offsprings=pop_size,
                      selection=TournamentSelection(func_comp=seeded_tournament))
        algo.setup(problem, termination=("n_gen", n_gen), seed=seed)

    def tell(pop, F, flags):
        G = np.where(flags[: len(F)] != 0, 1.0, -1.0)[:, None]
        Evaluator().eval(StaticProblem(problem, F=F, G=G), pop)
        algo.tell(infills=pop)

    for k, (X_log, F_log, flags_log) in enumerate(done):
        pop = algo.ask()
        X = pop.get("X")
        if X.shape[0] > pop_size or not np.allclose(X, X_log[: X.shape[0]], rtol=0,
                                                    atol=REPLAY_ATOL * (upper - lower)):
            raise ValueError(f"{out}: generation {k} does not replay (pymoo version or settings "
                             f"changed); the file was left untouched")
        pop.set("X", X_log[: X.shape[0]])           # the genomes as logged, to the last bit
        tell(pop, F_log[: X.shape[0]], flags_log)
    bar = tqdm(total=n_gen * pop_size, initial=len(done) * pop_size, unit="genome",
               disable=not progress)
    gen = len(done)
    while algo.has_next():
        bar.set_description(f"U-NSGA-III generation {gen + 1}/{n_gen}")
        pop = algo.ask()
        X = pop.get("X")
        n = X.shape[0]
        Xp = np.concatenate([X, np.repeat(X[-1:], pop_size - n, 0)]) if n < pop_size else X
        Xp = log.replay(Xp)
        pop.set("X", Xp[:n])                        # an interrupted generation's, as logged
        F, flags = log.evaluate(evaluate, Xp, bar)
        tell(pop, F[:n], flags)
        gen += 1
        bar.update(gen * pop_size - bar.n)      # exact at each generation's end
    bar.close()
    final = algo.pop
    return final.get("X"), final.get("F"), np.asarray(final.get("G")[:, 0] > 0, np.int32)


def non_dominated(F):
    """Boolean mask of the non-dominated rows of ``F`` (N, M), minimisation (pymoo's
    non-dominated sorting; equal rows do not dominate each other)."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    F = np.asarray(F, float)
    mask = np.zeros(len(F), bool)
    if len(F):
        mask[NonDominatedSorting().do(F, only_non_dominated_front=True)] = True
    return mask


def load_run(path):
    """``(config, X (N, 6), F (N, 3), flags (N,))`` of every complete generation logged in
    a run file (:class:`RunLog`), generations concatenated."""
    with h5py.File(path, "r") as f:
        n = int(f.attrs["complete"])
        cfg = json.loads(f.attrs["config_json"])
        X, F, flags = f["X"][:n], f["F"][:n], f["flags"][:n]
    return cfg, X.reshape(-1, 6), F.reshape(-1, 3), flags.reshape(-1)


def progress(path) -> str:
    """Where a run file stands, in words: its complete generations and the genomes of the
    generation in progress that are kept (:meth:`RunLog.save_batch`)."""
    with h5py.File(path, "r") as f:
        n, pop = int(f.attrs["complete"]), f["X"].shape[1]
        part = _interrupted(f)
        kept = 0 if part is None else int(part["finished"][...].sum())
    return f"{n} complete generations of {pop} genomes; {kept} of generation {n} kept"


def load_failures(path) -> list[dict]:
    """Every flagged genome of a run file's complete generations, in order:
    ``{"generation", "genome", "reason", "t"}``, `t` the time its rollout failed
    (``failed_at``; ``None`` where the file predates that dataset or no rollout ran)."""
    with h5py.File(path, "r") as f:
        n = int(f.attrs["complete"])
        flags = f["flags"][:n]
        when = f["failed_at"][:n] if "failed_at" in f else np.full(flags.shape, np.nan)
    return [{"generation": int(g), "genome": int(k),
             "reason": REASONS.get(int(flags[g, k]), str(flags[g, k])),
             "t": None if np.isnan(when[g, k]) else float(when[g, k])}
            for g, k in zip(*np.nonzero(flags))]
