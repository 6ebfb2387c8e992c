"""How a population of PID genomes is evaluated: ``evaluate(X (N, 6)) -> (F (N, 3),
flags (N,))``, one jitted, vmapped closed-loop rollout per call in this process
(:func:`local_evaluator`, sharded over the devices: :func:`population_sharding`), in one
pinned worker process per CPU core (:func:`make_population_evaluator`, through
:class:`fishjax.workers.CorePool`), or on a Dask cluster, local or on many machines
(:func:`dask_evaluator`).
"""

from __future__ import annotations

import json

import numpy as np

from .controller import check_gains
from .tracking import tracking_scene


def check_genomes(X) -> None:
    """Refuse genomes of the wrong shape or with a negative or non-finite gain, naming
    the gain (every evaluator checks before it runs anything)."""
    check_gains(X, np.zeros(6), np.full(6, np.inf))


def population_sharding():
    """The population axis split over every available device (``jax.sharding``): several
    GPUs, several hosts under ``jax.distributed``, or one CPU device per core when
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` is set before JAX starts."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    return NamedSharding(Mesh(np.asarray(jax.devices()), ("pop",)), PartitionSpec("pop"))


def local_evaluator(cfg: dict):
    """``evaluate(X (N, 6)) -> (F (N, 3), flags (N,))`` in this process: one jitted,
    vmapped call per population, sharded over every device (:func:`population_sharding`),
    compiled once per scene and N."""
    import jax
    import jax.numpy as jnp

    from .population import make_tracking_rollout
    from .runner import jit_rollout

    scene, dt = tracking_scene(cfg)
    batched = jit_rollout(jax.vmap(make_tracking_rollout(scene), in_axes=(0, None, None, None, None)))
    shard = population_sharding()
    dtype = jnp.dtype(cfg["dtype"])

    def evaluate(X):
        check_genomes(X)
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
    :func:`fishjax.tracking.tracking_scene`), with ``evaluate.dt``, ``.scene``, ``.processes``,
    ``.close()`` (stops the workers) and, with workers, ``.pids``.

    `processes`: None picks :func:`default_processes` (both cores on this CPU); 1 is one
    vmapped call in this process (:func:`local_evaluator`); N > 1 starts N worker
    processes pinned one per core (:class:`fishjax.workers.CorePool`), each running its
    share as one vmapped call. Every form gives the same objectives.
    """
    from .workers import CorePool, usable_cores

    n = default_processes() if processes is None else processes
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"processes must be an integer >= 1 (or None for one per core); got {n!r}")
    if n == 1:
        return local_evaluator(cfg)
    scene, dt = tracking_scene(cfg)
    cores = usable_cores()
    pool = CorePool("fishjax.evaluation:local_evaluator", cfg,
                    [cores[i % len(cores)] for i in range(n)], x64=cfg["dtype"] == "float64")

    def evaluate(X):
        check_genomes(X)
        return pool(X)

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.processes = n
    evaluate.pids = pool.pids
    evaluate.close = pool.close
    return evaluate


#: Evaluators built on this process when it is a Dask worker, by run configuration: each
#: is compiled once per worker (and batch size) and reused every generation.
_ON_WORKER: dict = {}


def _batch_on_worker(cfg_json: str, X):
    """One batch on a Dask worker: ``(F, flags, worker address, seconds inside the
    evaluator)``."""
    import time

    from distributed import get_worker

    evaluate = _ON_WORKER.get(cfg_json)
    if evaluate is None:
        cfg = json.loads(cfg_json)
        if cfg["dtype"] == "float64":
            import jax

            jax.config.update("jax_enable_x64", True)
        evaluate = _ON_WORKER[cfg_json] = local_evaluator(cfg)
    t0 = time.perf_counter()
    F, flags = evaluate(X)
    return F, flags, get_worker().address, time.perf_counter() - t0


def dask_evaluator(cfg: dict, client, retries: int = 2, timeout: float | None = None):
    """``evaluate(X (N, 6)) -> (F (N, 3), flags (N,))`` on the workers of a Dask
    ``distributed.Client``: a :class:`~distributed.LocalCluster` on this machine
    (:func:`local_cluster`), or any cluster given its scheduler's address (Slurm or PBS
    through dask-jobqueue, for example).

    The population is split into one contiguous batch per worker (``numpy.array_split``,
    workers in address order), each batch one vmapped rollout (:func:`local_evaluator`)
    compiled once per worker and kept there for every later generation. A batch whose
    worker dies is run again elsewhere (the scheduler's reassignment); one that raises is
    retried ``retries`` times; a batch that still fails, or takes longer than ``timeout``
    seconds, is flagged (:data:`fishjax.runner.WORKER`, objectives
    :data:`~fishjax.population.PENALTY`) and the other batches keep their results.
    ``evaluate.last_workers`` names the worker that evaluated each genome of the last call
    (or why none did); the run log keeps it (:class:`fishjax.optimize.RunLog`);
    ``evaluate.last_compute_s`` is the longest time a worker spent inside its evaluator
    (the rest of the call's wall time is the engine's: scheduling, transfer). With the
    same backend and dtype the objectives are those of :func:`local_evaluator`.
    """
    from .population import PENALTY
    from .runner import WORKER

    scene, dt = tracking_scene(cfg)
    key = json.dumps(cfg, sort_keys=True)

    def evaluate(X):
        X = np.asarray(X, float)
        check_genomes(X)
        workers = sorted(client.scheduler_info()["workers"])
        if not workers:
            raise RuntimeError("the Dask cluster has no workers")
        shares = [s for s in np.array_split(X, len(workers)) if len(s)]
        futures = [client.submit(_batch_on_worker, key, share, workers=[w],
                                 allow_other_workers=True, retries=retries, pure=False)
                   for w, share in zip(workers, shares)]
        F, flags, where, compute = [], [], [], [0.0]
        for future, share in zip(futures, shares):
            try:
                f, fl, w, seconds = future.result(timeout=timeout)
                compute.append(seconds)
            except Exception as e:  # noqa: BLE001 - a lost batch is flagged, never fatal
                future.cancel()
                f = np.full((len(share), 3), PENALTY)
                fl = np.full(len(share), WORKER, np.int32)
                w = f"failed ({type(e).__name__}: {e})"
            F.append(np.asarray(f, float))
            flags.append(np.asarray(fl, np.int32))
            where += [w] * len(share)
        evaluate.last_workers = where
        evaluate.last_compute_s = max(compute)
        return np.concatenate(F), np.concatenate(flags)

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.processes = len(client.scheduler_info()["workers"])
    evaluate.last_workers = []
    evaluate.close = lambda: None
    return evaluate


def local_cluster(workers: int, pin: bool = True):
    """A ``distributed.Client`` on a new :class:`~distributed.LocalCluster` of `workers`
    single-threaded worker processes (no dashboard); ``client.close()`` and
    ``client.cluster.close()`` stop it.

    `pin`: each worker (worker ``k`` of the cluster, also when restarted after a crash)
    pins its process to usable core ``k mod n`` (:func:`fishjax.workers.pin_process`)
    before JAX starts, as the worker pool does: unpinned, every worker's XLA threads
    share every core, and two workers gave 1.45-1.49x one worker against 1.94-2.05x
    pinned (benchmarks/population.py --engines). Nothing is pinned on a GPU host."""
    from distributed import Client, LocalCluster
    from distributed.diagnostics.plugin import WorkerPlugin

    from .workers import pin_process, usable_cores

    if not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1; got {workers!r}")

    class PinToCore(WorkerPlugin):
        def setup(self, worker):
            cores = usable_cores()
            pin_process(cores[int(worker.name) % len(cores)])

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    client = Client(cluster)
    if pin:
        client.register_plugin(PinToCore())
    return client
