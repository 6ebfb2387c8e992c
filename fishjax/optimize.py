"""U-NSGA-III over the six PID gains, with a per-generation HDF5 log that survives
interruption ([S] section 3.2).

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

import contextlib
import json
import math
import os
import sys
import time
import warnings

import h5py
import numpy as np

from .controller import GAIN_NAMES
from .io import label
from .population import OBJECTIVES, PENALTY
from .rollout import REASONS
from .grid import _require
from .params import check_number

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
    "J": (("generation", "genome", "objective", "gain"), "objective's units per gain unit",
          "Jacobian dF_i/dk_j of the objectives (rows as F's columns) w.r.t. the gains "
          "(columns as X's); zero where flagged"),
}


class RunLog:
    """The HDF5 run file: attrs ``config_json`` and ``complete`` (generations logged);
    datasets ``X`` (gen, pop, 6), ``F`` (gen, pop, 3), ``flags`` (gen, pop), ``seconds``
    (gen,), each one generation per chunk and labelled (:data:`RUN_DATASETS`: dimension
    names, ``units``, ``description``, ``columns``).

    `group`: keep the log in this group of the file instead of its root (a refinement in a
    run file, :func:`fishjax.gradients.refine`), created when missing; `jacobian`: log
    ``J`` (gen, pop, 3, 6) too."""

    def __init__(self, path: str, config: dict, pop_size: int, group: str | None = None,
                 jacobian: bool = False):
        self.path, self.config, self.pop = path, config, pop_size
        self.group, self.names = group or "/", ("X", "F", "flags") + (("J",) if jacobian else ())
        if os.path.exists(path) and self._exists():
            self._check()
        else:
            with h5py.File(path, "a" if group else "w") as f:
                node = f.require_group(self.group)
                node.attrs["config_json"] = json.dumps(config, sort_keys=True)
                node.attrs["complete"] = 0
                node.attrs["gain_names"] = json.dumps(GAIN_NAMES)
                for name, shape, dtype in (("X", (pop_size, 6), "f8"), ("F", (pop_size, 3), "f8"),
                                           ("flags", (pop_size,), "i4"), ("seconds", (), "f8"),
                                           ("J", (pop_size, 3, 6), "f8")):
                    if name not in self.names + ("seconds",):
                        continue
                    d = node.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape,
                                            chunks=(1,) + shape, dtype=dtype)
                    label(d, *RUN_DATASETS[name][:3])
                    if len(RUN_DATASETS[name]) > 3:
                        d.attrs["columns"] = json.dumps(RUN_DATASETS[name][3])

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
        if stored != json.loads(json.dumps(self.config, sort_keys=True)):
            diff = sorted(k for k in set(stored) | set(self.config)
                          if stored.get(k) != json.loads(json.dumps(self.config)).get(k))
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

    def append(self, X, F, flags, seconds, J=None):
        with h5py.File(self.path, "a") as f:
            node = f[self.group]
            n = int(node.attrs["complete"])
            values = {"X": X, "F": F, "flags": flags, "seconds": seconds, "J": J}
            for name in self.names + ("seconds",):
                d = node[name]
                d.resize(n + 1, axis=0)
                d[n] = values[name]
            f.flush()
            node.attrs["complete"] = n + 1      # last: a generation counts once fully written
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
    with contextlib.redirect_stdout(sys.stderr):     # pymoo prints its notices; stdout is the result's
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


# --------------------------------------------------------------------------------------
# Presets and the batched evaluator of PID genomes on the coupled swimmer.
# --------------------------------------------------------------------------------------

PRESETS = {
    # end to end on 2 CPU cores in minutes: a smoke-scale optimisation at the coarsest
    # resolution that passes the quasi-static bending check (h_E = 1/64), short runs with
    # the start-up gates scaled down, a small box
    "quick": dict(pop_size=8, n_gen=3, t_end=3.0, t_forward=1.0, t_heading=2.0,
                  box=(3.0, 1.5), cells_per_length=64),
    # the reduced study this CPU runs in about 10 minutes a scene
    # (benchmarks/tracking_study.py): the seed's gates at 2 and 4, five periods of control
    "study": dict(pop_size=8, n_gen=3, t_end=12.0, t_forward=2.0, t_heading=4.0,
                  box=(3.0, 1.5), cells_per_length=64),
    # the seed's scale [S]: population 64, 50 generations, t = 80, gates at 2 and 4
    "paper": dict(pop_size=64, n_gen=50, t_end=80.0, t_forward=2.0, t_heading=4.0,
                  box=(6.0, 6.0), cells_per_length=64),
}


def tracking_setup(preset: str = "quick", **overrides) -> dict:
    """The full run configuration of a preset with overrides (every key documented in
    :func:`make_population_evaluator`)."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}; got {preset!r}")
    cfg = dict(re=500.0, G=1e3, K0=1e4, delta=0.5, period=2.0, alpha_max=0.25, dt_c=0.01,
               target="straight", target_speed=0.2, target_amplitude=2.0,
               target_offset=(1.0, 0.0), kernel="peskin4",
               solid_update="implicit", dtype="float32", dt=None, seed=0, preset=preset)
    cfg.update(PRESETS[preset])
    unknown = set(overrides) - set(cfg)
    if unknown:
        raise ValueError(f"unknown optimisation settings {sorted(unknown)}")
    cfg.update(overrides)
    cfg["box"] = list(cfg["box"])
    cfg["target_offset"] = list(cfg["target_offset"])
    check_tracking_setup(cfg)
    return cfg


def run_setup(path: str, **overrides) -> dict:
    """The run configuration stored in a run file (its preset's settings as the run used
    them, dt included), with overrides; ``ValueError`` for a file that is not a run file."""
    try:
        with h5py.File(path, "r") as f:
            stored = json.loads(f.attrs["config_json"])
    except (OSError, KeyError) as e:
        raise ValueError(f"{path} is not a readable fishjax run file ({e})") from None
    keys = set(tracking_setup(stored.get("preset", "quick"))) - {"preset"}
    return tracking_setup(stored.get("preset", "quick"),
                          **{**{k: stored[k] for k in keys if k in stored}, **overrides})


#: Meaning and allowed values of the run's own settings, for the command line's help (the
#: swimmer's settings are described by :data:`fishjax.swim.FIELD_HELP`).
SETTING_HELP = {
    "pop_size": "population size (an integer >= 3)", "n_gen": "generations (an integer >= 1)",
    "seed": "random seed (an integer >= 0)", "t_end": "rollout length of each genome (> 0)",
    "target": "target path: straight or sinusoidal", "target_speed": "target speed (>= 0)",
    "target_amplitude": "amplitude of the sinusoidal target (>= 0)",
    "alpha_max": "largest contraction amplitude the controllers may set (> 0)",
}


def check_tracking_setup(cfg: dict) -> None:
    """Raise ``ValueError`` naming the first setting outside its range, before any worker
    starts or anything compiles: the run's own settings here, the swimmer's through
    :meth:`fishjax.swim.SwimSetup.check` and the preflight's stability bound on dt."""
    from .swim import preflight

    for name, lo, bounds, integer in (("pop_size", 3, "[]", True),   # one per objective at least
                                      ("n_gen", 1, "[]", True), ("seed", 0, "[]", True),
                                      ("t_end", 0, "()", False), ("dt_c", 0, "()", False),
                                      ("alpha_max", 0, "()", False),
                                      ("target_speed", 0, "[]", False),
                                      ("target_amplitude", 0, "[]", False)):
        check_number(name, cfg[name], lo, None, bounds, integer)
    _require(cfg["target"] in ("straight", "sinusoidal"), "target", "'straight' or 'sinusoidal'",
             cfg["target"])
    setup, swimmer, params = _swim_setup(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # the preflight's advice; its refusal stays
        preflight(setup, swimmer, params)


def population_sharding():
    """The population axis split over every available device (``jax.sharding``): several
    GPUs, several hosts under ``jax.distributed``, or one CPU device per core when
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` is set before JAX starts."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    return NamedSharding(Mesh(np.asarray(jax.devices()), ("pop",)), PartitionSpec("pop"))


def tracking_scene(cfg: dict):
    """The closed-loop scene of a run configuration and its time step: ``(TrackingScene,
    dt)``, dt lowered so that a control interval is a whole number of steps. Builds the
    mesh and operators; compiles nothing.

    Scene keys: `re`, `G`, `K0`, `delta` (0.5 in the seed's optimisation), `period`,
    `alpha_max`, `dt_c`, `t_forward`, `t_heading`, `t_end`, `target`, `target_speed`,
    `target_amplitude`, `target_offset`,
    `box`, `cells_per_length`, `kernel`, `solid_update`, `dtype`, `dt` (None:
    :func:`fishjax.swim.default_dt`).
    """
    from .controller import ControllerConfig
    from .population import TrackingScene

    _, swimmer, params = _swim_setup(cfg)
    steps = max(1, int(math.ceil(cfg["dt_c"] / float(params.dt))))
    ctrl = ControllerConfig(alpha_max=cfg["alpha_max"], period=cfg["period"], dt_c=cfg["dt_c"],
                            t_forward=cfg["t_forward"], t_heading=cfg["t_heading"])
    scene = TrackingScene(swimmer=swimmer, controller=ctrl, target=cfg["target"],
                          target_speed=cfg["target_speed"],
                          target_amplitude=cfg["target_amplitude"],
                          target_offset=tuple(cfg["target_offset"]), t_end=cfg["t_end"],
                          steps_per_control=steps)
    return scene, cfg["dt_c"] / steps


def _swim_setup(cfg: dict):
    """``(SwimSetup, SwimmerConfig, SwimParams)`` of a run configuration's swimmer."""
    from .swim import SwimSetup, build

    setup = SwimSetup(re=cfg["re"], G=cfg["G"], K0=cfg["K0"], period=cfg["period"],
                      delta=cfg["delta"], cells_per_length=cfg["cells_per_length"],
                      box=tuple(cfg["box"]), kernel=cfg["kernel"], dtype=cfg["dtype"],
                      solid_update=cfg["solid_update"], dt=cfg["dt"], alpha0=0.0)
    return (setup,) + build(setup)


def local_evaluator(cfg: dict):
    """``evaluate(X (N, 6)) -> (F (N, 3), flags (N,))`` in this process: one jitted,
    vmapped call per population, sharded over every device (:func:`population_sharding`),
    compiled once per scene and N."""
    import jax
    import jax.numpy as jnp

    from .controller import check_gains
    from .population import make_tracking_rollout
    from .rollout import jit_rollout

    scene, dt = tracking_scene(cfg)
    batched = jit_rollout(jax.vmap(make_tracking_rollout(scene), in_axes=(0, None, None, None, None)))
    shard = population_sharding()
    dtype = jnp.dtype(cfg["dtype"])

    def evaluate(X):
        check_gains(X, np.zeros(6), np.full(6, np.inf))
        n = len(X)
        pad = (-n) % shard.mesh.size
        Xp = np.concatenate([X, np.repeat(X[-1:], pad, 0)]) if pad else np.asarray(X)
        F, _, status = batched(jax.device_put(jnp.asarray(Xp, dtype), shard),
                               jnp.asarray(cfg["re"], dtype), jnp.asarray(dt, dtype),
                               jnp.asarray(cfg["G"], dtype), jnp.asarray(cfg["K0"], dtype))
        return np.asarray(F, float)[:n], np.asarray(status.code, np.int32)[:n]

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.processes = 1
    evaluate.close = lambda: None
    return evaluate


def default_processes() -> int:
    """Worker processes for a population: one per usable core on a CPU-only host with a
    single JAX device, else 1 (one vmapped call, sharded over the GPUs or forced host
    devices)."""
    import jax

    from .workers import usable_cores

    if jax.default_backend() != "cpu" or jax.device_count() > 1:
        return 1
    return len(usable_cores())


def make_population_evaluator(cfg: dict, processes: int | None = None):
    """``evaluate(X (N, 6)) -> (F (N, 3), flags (N,))`` for a run configuration (keys in
    :func:`tracking_scene`), with ``evaluate.dt``, ``.scene``, ``.processes``,
    ``.close()`` (stops the workers) and, with workers, ``.pids``.

    `processes`: None picks :func:`default_processes` (both cores on this CPU); 1 is one
    vmapped call in this process (:func:`local_evaluator`); N > 1 starts N worker
    processes pinned one per core (:class:`fishjax.workers.CorePool`), each running its
    share as one vmapped call. Every form gives the same objectives.
    """
    from .controller import check_gains
    from .workers import CorePool, usable_cores

    n = default_processes() if processes is None else processes
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"processes must be an integer >= 1 (or None for one per core); got {n!r}")
    if n == 1:
        return local_evaluator(cfg)
    scene, dt = tracking_scene(cfg)
    cores = usable_cores()
    pool = CorePool(cfg, [cores[i % len(cores)] for i in range(n)])

    def evaluate(X):
        check_gains(X, np.zeros(6), np.full(6, np.inf))
        return pool(X)

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.processes = n
    evaluate.pids = pool.pids
    evaluate.close = pool.close
    return evaluate
