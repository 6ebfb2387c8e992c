"""How a population of PID genomes is evaluated: ``evaluate(X (N, 6)) -> (F (N, 3),
flags (N,))``, one jitted, vmapped closed-loop rollout per call in this process
(:func:`local_evaluator`, sharded over the devices: :func:`population_sharding`) or in one
pinned worker process per CPU core (:func:`make_population_evaluator`, through
:class:`fishjax.workers.CorePool`).
"""

from __future__ import annotations

import numpy as np

from .tracking import tracking_scene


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

    from .controller import check_gains
    from .population import make_tracking_rollout
    from .runner import jit_rollout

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
    :func:`fishjax.tracking.tracking_scene`), with ``evaluate.dt``, ``.scene``, ``.processes``,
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
    pool = CorePool("fishjax.evaluation:local_evaluator", cfg,
                    [cores[i % len(cores)] for i in range(n)], x64=cfg["dtype"] == "float64")

    def evaluate(X):
        check_gains(X, np.zeros(6), np.full(6, np.inf))
        return pool(X)

    evaluate.dt = dt
    evaluate.scene = scene
    evaluate.processes = n
    evaluate.pids = pool.pids
    evaluate.close = pool.close
    return evaluate
