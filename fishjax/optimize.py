"""U-NSGA-III over the six PID gains, with a per-generation HDF5 log that survives
interruption ([S] section 3.2; design/conventions.md B1).

The optimiser (pymoo's ``UNSGA3``, Das-Dennis reference directions, SBX + polynomial
mutation) runs in ask/tell form; each generation's population is evaluated by one call
of ``evaluate(X) -> (F, flags)``, padded to a fixed batch so a jitted evaluator compiles
once. A member with a non-zero flag (a diverged simulation) is infeasible (``G = 1``).

Resume: pymoo's algorithm object cannot be pickled here, so a rerun of the same command
re-creates the algorithm from the same seed and *replays* the logged generations (ask,
check that the asked genomes equal the logged ones, tell the logged objectives) without
simulating them, then goes on. A generation is logged only after its evaluation is
complete, so a run killed at any moment loses at most the generation in progress and
repeats none that finished. A log whose configuration or genomes do not match raises
``ValueError`` and is never overwritten.
"""

from __future__ import annotations

import json
import math
import os
import time

import h5py
import numpy as np

from .controller import GAIN_NAMES

#: Default gain bounds **[R]** (design/method.md 3.3; the seed gives none), in GAIN_NAMES order.
DEFAULT_LOWER = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
DEFAULT_UPPER = (0.5, 0.05, 2.0, 0.2, 0.02, 1.0)


def reference_directions(pop_size: int):
    """Das-Dennis directions for 3 objectives with the most points not above pop_size."""
    from pymoo.util.ref_dirs import get_reference_directions

    p = 1
    while math.comb(p + 3, 2) <= pop_size:
        p += 1
    return get_reference_directions("das-dennis", 3, n_partitions=p)


class RunLog:
    """The HDF5 run file: attrs ``config_json`` and ``complete`` (generations logged);
    datasets ``X`` (gen, pop, 6), ``F`` (gen, pop, 3), ``flags`` (gen, pop), ``seconds``
    (gen,), each one generation per chunk."""

    def __init__(self, path: str, config: dict, pop_size: int):
        self.path, self.config, self.pop = path, config, pop_size
        if os.path.exists(path):
            self._check()
        else:
            with h5py.File(path, "w") as f:
                f.attrs["config_json"] = json.dumps(config, sort_keys=True)
                f.attrs["complete"] = 0
                f.attrs["gain_names"] = json.dumps(GAIN_NAMES)
                for name, shape, dtype in (("X", (pop_size, 6), "f8"), ("F", (pop_size, 3), "f8"),
                                           ("flags", (pop_size,), "i4"), ("seconds", (), "f8")):
                    f.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape,
                                     chunks=(1,) + shape, dtype=dtype)

    def _check(self):
        try:
            with h5py.File(self.path, "r") as f:
                stored = json.loads(f.attrs["config_json"])
                _ = int(f.attrs["complete"]), f["X"].shape, f["F"].shape
        except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
            raise ValueError(f"{self.path} is not a readable fishjax run file ({e}); "
                             f"it was left untouched") from None
        if stored != json.loads(json.dumps(self.config, sort_keys=True)):
            diff = sorted(k for k in set(stored) | set(self.config)
                          if stored.get(k) != json.loads(json.dumps(self.config)).get(k))
            raise ValueError(f"{self.path} was written by a different configuration (differs in "
                             f"{diff}); it was left untouched: use another --out or the same settings")

    def generations(self):
        """The logged generations as a list of ``(X, F, flags)``."""
        with h5py.File(self.path, "r") as f:
            n = int(f.attrs["complete"])
            return [(f["X"][k], f["F"][k], f["flags"][k]) for k in range(n)]

    def append(self, X, F, flags, seconds):
        with h5py.File(self.path, "a") as f:
            n = int(f.attrs["complete"])
            for name, arr in (("X", X), ("F", F), ("flags", flags), ("seconds", seconds)):
                d = f[name]
                d.resize(n + 1, axis=0)
                d[n] = arr
            f.flush()
            f.attrs["complete"] = n + 1      # last: a generation counts once fully written
            f.flush()


def optimize(evaluate, out: str, pop_size: int = 64, n_gen: int = 50, seed: int = 0,
             lower=DEFAULT_LOWER, upper=DEFAULT_UPPER, config: dict | None = None,
             progress: bool = True):
    """Run (or resume) U-NSGA-III; returns ``(X, F, flags)`` of the final population.

    **Arguments:**

    - `evaluate(X)`: genomes (pop_size, 6) -> objectives (pop_size, 3) and int flags
      (pop_size,) (0 = healthy). Always called with exactly ``pop_size`` rows.
    - `out`: the HDF5 run file (created, or resumed when it exists).
    - `config`: everything else that defines the run (scene, preset), stored and checked.
    """
    from pymoo.algorithms.moo.unsga3 import UNSGA3
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem
    from pymoo.problems.static import StaticProblem
    from tqdm import tqdm

    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.shape != (6,) or upper.shape != (6,) or np.any(upper <= lower):
        raise ValueError(f"gain bounds must be 6 pairs with upper > lower; got {lower}, {upper}")
    meta = {**(config or {}), "pop_size": pop_size, "seed": seed, "lower": lower.tolist(),
            "upper": upper.tolist(), "algorithm": "UNSGA3"}
    log = RunLog(out, meta, pop_size)
    done = log.generations()
    problem = Problem(n_var=6, n_obj=3, n_ieq_constr=1, xl=lower, xu=upper)
    algo = UNSGA3(reference_directions(pop_size), pop_size=pop_size, n_offsprings=pop_size)
    algo.setup(problem, termination=("n_gen", n_gen), seed=seed)

    def tell(pop, F, flags):
        G = np.where(flags[: len(F)] != 0, 1.0, -1.0)[:, None]
        Evaluator().eval(StaticProblem(problem, F=F, G=G), pop)
        algo.tell(infills=pop)

    for k, (X_log, F_log, flags_log) in enumerate(done):
        pop = algo.ask()
        X = pop.get("X")
        if X.shape[0] > pop_size or not np.array_equal(X, X_log[: X.shape[0]]):
            raise ValueError(f"{out}: generation {k} does not replay (pymoo version or settings "
                             f"changed); the file was left untouched")
        tell(pop, F_log[: X.shape[0]], flags_log)
    bar = tqdm(total=n_gen, initial=len(done), desc="U-NSGA-III", unit="gen", disable=not progress)
    while algo.has_next():
        pop = algo.ask()
        X = pop.get("X")
        n = X.shape[0]
        Xp = np.concatenate([X, np.repeat(X[-1:], pop_size - n, 0)]) if n < pop_size else X
        t0 = time.time()
        F, flags = evaluate(Xp)
        F, flags = np.asarray(F, float), np.asarray(flags, np.int32)
        log.append(Xp, F, flags, time.time() - t0)
        tell(pop, F[:n], flags)
        bar.update(1)
    bar.close()
    final = algo.pop
    return final.get("X"), final.get("F"), np.asarray(final.get("G")[:, 0] > 0, np.int32)
