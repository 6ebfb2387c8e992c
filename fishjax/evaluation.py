"""How a population of PID genomes is evaluated: ``evaluate(X (N, 6), done=None) -> (F (N, 3),
flags (N,))``.

The population is always cut the same way, into batches of ``cfg["batch"]`` genomes (the last
holding the rest), each batch one jitted closed-loop rollout compiled once per batch size,
its genomes vmapped together or run one after another as ``cfg["vectorize"]`` says
(:func:`fishjax.population.make_batch_rollout`; on a CPU by default each genome alone).
Who runs the batches
is the engine: this process (:func:`local_evaluator`, each batch split over the devices:
:func:`population_sharding`) or the workers of a Dask cluster
(:func:`dask_evaluator`): a :class:`LocalWorkers` cluster of worker processes pinned one per
core on this machine (what :func:`make_population_evaluator` starts on a CPU host), or any
cluster given its scheduler's address. Because every engine runs the same batches, the
objectives are the same bits on every engine and any number of workers (same backend and
dtype). ``done(batch)``, when given, is called with a :class:`Batch` as each batch finishes
(:func:`fishjax.optimize.optimize` logs it at once, so that an interrupted generation keeps
its finished batches, and counts it on its progress bar). After each call,
``evaluate.last_failed_at`` (N,) says when each genome's rollout failed: the time at the end
of the control interval in which its health check first failed (NaN where it did not).
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import NamedTuple

import numpy as np

from .controller import check_gains
from .params import use_dtype
from .tracking import tracking_scene


class Batch(NamedTuple):
    """One finished batch, as an evaluator reports it to ``done``: ``rows`` (n,) the indices
    of its genomes in the evaluated ``X``, ``F`` (n, 3), ``flags`` (n,), ``failed_at`` (n,)
    (when each rollout failed, NaN where it did not) and ``worker``, the Dask worker that ran
    it (None in this process)."""

    rows: np.ndarray
    F: np.ndarray
    flags: np.ndarray
    failed_at: np.ndarray
    worker: str | None = None


def check_genomes(X) -> None:
    """Refuse genomes of the wrong shape or with a negative or non-finite gain, naming
    the gain (every evaluator checks before it runs anything)."""
    check_gains(X, np.zeros(6), np.full(6, np.inf))


def batches(X, batch: int) -> list:
    """The rows of ``X`` (N, 6) cut into ``ceil(N / batch)`` batches of ``batch`` rows, the
    last holding the rest: the one way every engine cuts a population (a vmapped batch's
    size changes the last bits of its members' objectives; its place on a worker does not)."""
    X = np.asarray(X, float)
    return [X[k:k + batch] for k in range(0, len(X), batch)]


def population_sharding():
    """The population axis split over every available device (``jax.sharding``): several
    GPUs, several hosts under ``jax.distributed``, or one CPU device per core when
    ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` is set before JAX starts."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    return NamedSharding(Mesh(np.asarray(jax.devices()), ("pop",)), PartitionSpec("pop"))


def local_evaluator(cfg: dict):
    """``evaluate(X (N, 6), done=None) -> (F (N, 3), flags (N,))`` in this process, one
    batch after another (:func:`batches`), each batch split over every device
    (:func:`population_sharding`; a batch is padded to a multiple of the device count; each
    device runs its share as ``cfg["vectorize"]`` says), compiled once per scene.
    ``evaluate.run_batch(B) -> (F, flags, failed_at)`` evaluates one batch as it is."""
    import jax
    import jax.numpy as jnp

    from jax.sharding import PartitionSpec

    from .population import make_batch_rollout
    from .runner import jit_rollout

    scene, dt = tracking_scene(cfg)
    shard = population_sharding()
    batched = make_batch_rollout(scene, cfg["vectorize"])
    if shard.mesh.size > 1:      # each device runs its share of the batch, independently
        shared = PartitionSpec()
        batched = jax.shard_map(batched, mesh=shard.mesh, out_specs=shard.spec,
                                in_specs=(shard.spec, shared, shared, shared, shared),
                                check_vma=False)
    batched = jit_rollout(batched)
    dtype = jnp.dtype(cfg["dtype"])
    scalars = [jnp.asarray(v, dtype) for v in (cfg["re"], dt, cfg["G"], cfg["K0"])]

    def run_batch(B):
        n = len(B)
        pad = (-n) % shard.mesh.size
        Bp = np.concatenate([B, np.repeat(B[-1:], pad, 0)]) if pad else np.asarray(B)
        F, _, status = batched(jax.device_put(jnp.asarray(Bp, dtype), shard), *scalars)
        code = np.asarray(status.code, np.int32)[:n]
        when = np.where(code != 0, np.asarray(status.step, float)[:n] * dt, np.nan)
        return np.asarray(F, float)[:n], code, when

    def evaluate(X, done=None):
        check_genomes(X)
        out, start = [], 0
        for B in batches(X, cfg["batch"]):
            out.append(run_batch(B))
            if done is not None:
                done(Batch(np.arange(start, start + len(B)), *out[-1]))
            start += len(B)
        F, flags, evaluate.last_failed_at = (np.concatenate(a) for a in zip(*out))
        return F, flags

    evaluate.run_batch = run_batch
    evaluate.last_failed_at = np.zeros(0)
    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.workers = 1
    evaluate.close = lambda: None
    return evaluate


def default_workers() -> int:
    """Workers for a population: one per usable core on a CPU-only host with a single JAX
    device, else 1 (one call per batch, split over the GPUs or forced host
    devices)."""
    import jax

    from .workers import usable_cores

    if jax.default_backend() != "cpu" or jax.device_count() > 1:
        return 1
    return len(usable_cores())


def make_population_evaluator(cfg: dict, workers: int | None = None):
    """``evaluate(X (N, 6), done=None) -> (F (N, 3), flags (N,))`` for a run configuration
    (keys in :func:`fishjax.tracking.tracking_scene`), with ``evaluate.dt``, ``.scene``,
    ``.workers`` and ``.close()`` (stops the workers).

    `workers`: None picks :func:`default_workers` (both cores on this CPU); 1 runs the
    batches in this process (:func:`local_evaluator`); N > 1 (CPU hosts only) starts a
    :class:`LocalWorkers` cluster of N worker processes pinned one per core and evaluates
    on it (:func:`dask_evaluator`). Every form gives the same objectives, bit for bit.
    """
    import jax

    n = default_workers() if workers is None else workers
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"workers must be an integer >= 1 (or None for one per core); got {n!r}")
    if n > 1 and jax.default_backend() != "cpu":
        raise ValueError(f"workers must be 1 on a {jax.default_backend().upper()} host (this "
                         f"process holds the devices and shards each batch over them); got "
                         f"{n}: for one worker per GPU start a Dask cluster of them "
                         f"(docs/cluster.md)")
    if n == 1:
        return local_evaluator(cfg)
    tracking_scene(cfg)                  # a bad configuration fails here, before any worker starts
    cluster = LocalWorkers(n)
    evaluate = dask_evaluator(cfg, cluster.client)
    evaluate.close = cluster.close
    evaluate.pids = cluster.pids
    return evaluate


#: Evaluators built on this process when it is a Dask worker, by run configuration: each
#: is compiled once per worker and reused every generation.
_ON_WORKER: dict = {}


def _batch_on_worker(cfg_json: str, B):
    """One batch on a Dask worker: ``(F, flags, failed_at, worker address, seconds inside
    the evaluator)``."""
    import time

    from distributed import get_worker

    evaluate = _ON_WORKER.get(cfg_json)
    if evaluate is None:
        cfg = json.loads(cfg_json)
        use_dtype(cfg["dtype"])
        evaluate = _ON_WORKER[cfg_json] = local_evaluator(cfg)
    t0 = time.perf_counter()
    F, flags, when = evaluate.run_batch(B)
    return F, flags, when, get_worker().address, time.perf_counter() - t0


def dask_evaluator(cfg: dict, client, retries: int = 2, timeout: float | None = None):
    """``evaluate(X (N, 6), done=None) -> (F (N, 3), flags (N,))`` on the workers of a Dask
    ``distributed.Client``: a :class:`LocalWorkers` cluster on this machine, or any cluster
    given its scheduler's address (Slurm or PBS through dask-jobqueue, for example).

    The population's batches (:func:`batches`, ``cfg["batch"]`` genomes each) are dealt out
    in contiguous runs, one run per worker (workers in address order), each batch a task;
    every worker compiles the rollout once (:func:`local_evaluator`) and keeps it for every
    later generation. A batch whose worker dies is run again elsewhere (the scheduler's
    reassignment); one that raises is retried ``retries`` times; a batch that still fails,
    or is not done ``timeout`` seconds after the call began, is flagged
    (:data:`fishjax.runner.WORKER`, objectives :data:`~fishjax.population.PENALTY`) and the
    other batches keep their results. ``done`` hears of the batches a worker finished, in
    the order they finish; a flagged batch is not reported (it is in the returned flags).
    ``evaluate.last_workers`` names the worker that
    evaluated each genome of the last call (or why none did); the run log keeps it
    (:class:`fishjax.optimize.RunLog`); ``evaluate.last_compute_s`` is the longest time a
    worker spent inside its evaluator, summed over its batches (the rest of the call's
    wall time is the engine's: scheduling, transfer). With the same backend and dtype the
    objectives are those of :func:`local_evaluator`, bit for bit, for any number of workers.
    """
    from distributed import as_completed

    from .population import PENALTY
    from .runner import WORKER

    scene, dt = tracking_scene(cfg)
    key = json.dumps(cfg, sort_keys=True)

    def evaluate(X, done=None):
        X = np.asarray(X, float)
        check_genomes(X)
        workers = sorted(client.scheduler_info()["workers"])
        if not workers:
            raise RuntimeError("the Dask cluster has no workers")
        parts = batches(X, cfg["batch"])
        starts = np.cumsum([0] + [len(B) for B in parts])
        owner = [k * len(workers) // len(parts) for k in range(len(parts))]   # contiguous runs
        futures = [client.submit(_batch_on_worker, key, B, workers=[workers[w]],
                                 allow_other_workers=True, retries=retries, pure=False)
                   for B, w in zip(parts, owner)]
        index = {f.key: k for k, f in enumerate(futures)}
        results = [None] * len(parts)
        try:
            for future in as_completed(futures, timeout=timeout):
                k = index[future.key]
                try:
                    results[k] = future.result()
                except Exception as e:  # noqa: BLE001 - a lost batch is flagged, never fatal
                    results[k] = e
                    continue
                if done is not None:
                    done(Batch(np.arange(starts[k], starts[k + 1]), *results[k][:4]))
        except TimeoutError:
            pass
        F, flags, failed_at, where, busy = [], [], [], [], {}
        for future, B, r in zip(futures, parts, results):
            if r is None or isinstance(r, Exception):
                future.cancel()
                why = (f"{type(r).__name__}: {r}" if r is not None
                       else f"not done within the timeout of {timeout} s")
                r = (np.full((len(B), 3), PENALTY), np.full(len(B), WORKER, np.int32),
                     np.full(len(B), np.nan), f"failed ({why})", 0.0)
            f, fl, when, w, seconds = r
            F.append(np.asarray(f, float))
            flags.append(np.asarray(fl, np.int32))
            failed_at.append(np.asarray(when, float))
            where += [w] * len(B)
            busy[w] = busy.get(w, 0.0) + seconds
        evaluate.last_workers = where
        evaluate.last_failed_at = np.concatenate(failed_at)
        evaluate.last_compute_s = max(busy.values())
        return np.concatenate(F), np.concatenate(flags)

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.workers = len(client.scheduler_info()["workers"])
    evaluate.last_workers = []
    evaluate.last_failed_at = np.zeros(0)
    evaluate.close = lambda: None
    return evaluate


class LocalWorkers:
    """A Dask cluster on this machine: a scheduler in this process and `workers` worker
    processes (``dask worker``, one thread each, under a nanny that restarts a worker that
    dies), ``client`` a ``distributed.Client`` on it; ``close()`` (or leaving a ``with``
    block) stops it, and the workers die with this process.

    `pin`: worker ``k`` starts pinned to usable core ``k mod n``
    (:func:`fishjax.workers.pinned_popen`), so JAX sizes its thread pool for one core
    before it starts: unpinned, every worker's XLA threads share every core (two workers
    1.49-1.78x one worker, against 1.74-2.05x pinned: benchmarks/population.py --engines).
    Nothing is pinned on a GPU host. `heap`: the workers start with
    :data:`fishjax.workers.WORKER_MALLOC` (their step's buffers kept on the heap, not
    mapped afresh at every step: 1.4x faster; False: Dask's allocator setting). The
    workers are fresh interpreters, so a script that starts them needs no ``if __name__ ==
    "__main__"`` guard."""

    def __init__(self, workers: int, pin: bool = True, timeout: float = 120.0,
                 heap: bool = True):
        import jax
        from distributed import Client, LocalCluster

        from .workers import pinned_popen, usable_cores, worker_environ

        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1; got {workers!r}")
        pin = pin and jax.default_backend() == "cpu"
        # no dashboard; the scheduler's other HTTP routes (health, metrics) on a free port,
        # not on 8787, where another cluster on the host would make it warn
        self.cluster = LocalCluster(n_workers=0, processes=True, host="127.0.0.1",
                                    dashboard_address=None,
                                    scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        self.client = Client(self.cluster)
        cores, self._procs = usable_cores(), []
        for k in range(workers):
            args = [sys.executable, "-m", "distributed.cli.dask_worker",
                    self.cluster.scheduler_address, "--name", str(k), "--nthreads", "1",
                    "--no-dashboard", "--memory-limit", "0",
                    "--preload", "fishjax.workers", "--preload-nanny", "fishjax.workers"]
            kw = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                      env=worker_environ() if heap else None)
            self._procs.append(pinned_popen(args, cores[k % len(cores)], **kw) if pin
                               else subprocess.Popen(args, **kw))
        try:
            self.client.wait_for_workers(workers, timeout=timeout)
        except Exception:
            self.close()
            raise RuntimeError(f"the {workers} local Dask workers did not start within "
                               f"{timeout} s") from None

    @property
    def pids(self) -> list[int]:
        """The worker processes' ids (the nannies' children), in worker order."""
        info = self.client.run(__import__("os").getpid)
        names = {a: w["name"] for a, w in self.client.scheduler_info()["workers"].items()}
        return [info[a] for a in sorted(info, key=lambda a: int(names[a]))]

    def close(self) -> None:
        self.client.close()
        self.cluster.close()
        for proc in self._procs:
            proc.terminate()
        for proc in self._procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        self._procs = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
