"""How fishjax uses a CPU's cores: a single simulation runs on one core (:func:`one_core`);
a population is evaluated by one Dask worker process pinned to each core
(:class:`fishjax.evaluation.LocalWorkers`, started by :func:`pinned_popen`), each running
its batches of genomes as jitted rollouts, one genome after another
(:func:`fishjax.population.make_batch_rollout`, ``vectorize = 1``).

Why not one process: in JAX 0.10 the CPU FFT runs on one thread even for a batched
transform, and XLA's forced host devices share one thread pool, so a vmapped population
in one process keeps about one core busy (benchmarks/README.md, population table).
Two processes pinned to one core each were measured at 2.3x the vmap(16) throughput
of the flow step. For the quick-preset swimmer two pinned workers
evaluate 8 genomes in 0.47x the time of one process (6.7 s against 14.2 s for t = 0.5).
Within a worker the genomes of a batch run one after another rather than vmapped: a
vmapped batch's fields outgrow the core's cache (at h_E = 1/128 a genome-step costs 2.33 ms
vmapped four at a time against 1.43 ms alone; benchmarks/README.md, "A batch vmapped or
each genome alone"). On a GPU host none of this applies: the population is one vmapped
call, sharded over the devices (:func:`fishjax.evaluation.population_sharding`).

A worker is started with its parent's thread pinned to the worker's core, so the child
inherits the mask before JAX sizes its thread pool (pinned later, a worker whose JAX had
already started keeps a pool of two threads on its one core: measured 1.3-1.5x slower);
this module is also the workers' Dask preload (:func:`dask_setup`), through which each
worker and its nanny die with their parent (Linux ``PR_SET_PDEATHSIG``), so a killed
optimisation leaves no orphans computing.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import threading
import time


def usable_cores() -> list[int]:
    """The cores this process may run on (its affinity mask), sorted."""
    return sorted(os.sched_getaffinity(0))


def _tasks() -> list[int]:
    """The thread ids of this process (Linux), or ``[0]`` (the calling thread) elsewhere."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return [0]


def _idle_jiffies() -> dict[int, int]:
    """Idle time of each core so far (``/proc/stat``, jiffies)."""
    with open("/proc/stat") as fh:
        rows = [r.split() for r in fh if r.startswith("cpu") and r[3].isdigit()]
    return {int(r[0][3:]): int(r[4]) for r in rows}


def idlest_core(cores: list[int], sample_s: float = 0.1, idle=_idle_jiffies) -> int:
    """The core of ``cores`` with the most idle time over ``sample_s`` (``idle()``: each
    core's idle counter, ``/proc/stat`` by default), so that two pinned runs started side by
    side take different cores; the first core where the counters cannot be read."""
    try:
        before = idle()
        time.sleep(sample_s)
        after = idle()
    except (OSError, ValueError, IndexError):
        return cores[0]
    return max(cores, key=lambda c: (after.get(c, 0) - before.get(c, 0), -c))


@contextlib.contextmanager
def one_core(core: int | None = None):
    """Run the body on one core: the calling thread is pinned to ``core`` (default: the
    idlest usable core), and so every thread started inside, XLA's among them; where JAX's
    backend had already started, every thread of this process. Each gets its own mask back
    on exit.

    Why: on a CPU-only host a single simulation is faster on one core. XLA splits each
    loop fusion over its thread pool, but the FFT runs on one thread, and the hand-offs
    between cores for every stencil cost more than they gain: on this project's 2-core
    host the flow step ran 1.4-1.8x faster pinned (benchmarks/README.md, flow
    step table) and the default ``fishjax swim`` scene 1.2x. Entered before JAX starts
    its CPU backend, the pool is sized for one core and the gain is largest; entered
    later, it still holds (the pool's threads then share the core). The threads that
    ``import jax`` starts before the backend are left where they were: pinned with the
    compute thread, one of them spun against XLA's worker there, and a small scene ran up
    to 33x slower (``fishjax validate slab-shear --cells 32``, case c: 276 s, and 14.8 s
    with the calling thread alone, against 11 s for a process pinned from its start;
    one period inside ``one_core``, compile included: 93 s against 8.9 s). The command-line
    ``swim``, ``demo``, ``validate`` and ``report --trajectories`` run inside it unless
    given ``--all-cores``; populations use one pinned worker process per core instead
    (:class:`fishjax.evaluation.LocalWorkers`).

    On a host whose default JAX backend is not the CPU nothing is pinned. Yields the
    core, or ``None`` when nothing was pinned. A process whose CPU backend started inside
    the body keeps a one-thread XLA pool after it (its threads get their masks back).
    """
    cores = usable_cores()
    if core is None:
        core = idlest_core(cores)
    elif core not in cores:
        raise ValueError(f"core must be one of this process's usable cores {cores}; got {core}")
    from jax._src import xla_bridge        # no public test of a started backend

    started = getattr(xla_bridge, "backends_are_initialized", lambda: True)()
    masks = _pin_threads(core, _tasks() if started else [threading.get_native_id()])
    import jax

    if jax.default_backend() != "cpu":
        _restore(masks, set(cores))
        yield None
        return
    try:
        yield core
    finally:
        _restore(masks, set(cores))


def _pin_threads(core: int, tids: list[int]) -> dict:
    """Pin the threads `tids` of this process to ``core``; returns their previous masks."""
    masks = {}
    for tid in tids:
        try:
            masks[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, {core})
        except OSError:  # the thread ended meanwhile
            pass
    return masks


def _restore(masks: dict, default: set) -> None:
    """Give each thread its saved mask; threads started meanwhile get ``default``."""
    for tid in _tasks():
        try:
            os.sched_setaffinity(tid, masks.get(tid, default))
        except OSError:
            pass


#: glibc's allocator settings for a worker process: Dask's nanny starts its worker with
#: ``MALLOC_TRIM_THRESHOLD_ = 65536`` (memory given back to the system early, for
#: dataframe work), which also fixes glibc's threshold above which a buffer is a fresh
#: ``mmap``; the buffers XLA allocates at every step (the FFT's among them) then fault in
#: new pages each time. With these a worker keeps them on its heap: measured on one
#: pinned worker at the quick preset (h_E = 1/128, genomes alone), 1.43 ms per genome-step
#: against 1.94 ms with Dask's setting (benchmarks/README.md, "A batch vmapped or each
#: genome alone"), the same bits. A value already in the environment is kept.
WORKER_MALLOC = {"MALLOC_TRIM_THRESHOLD_": str(2**30), "MALLOC_MMAP_THRESHOLD_": str(2**25)}


def worker_environ() -> dict[str, str]:
    """This process's environment, with each entry of :data:`WORKER_MALLOC` it lacks."""
    return {**WORKER_MALLOC, **os.environ}


def pinned_popen(args: list[str], core: int, **kwargs) -> subprocess.Popen:
    """``subprocess.Popen(args)`` with the child pinned to ``core``: this thread's
    affinity mask is set for the fork and restored, so the child holds the mask before
    its first instruction (before JAX sizes its thread pool)."""
    own = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {core})
    try:
        return subprocess.Popen(args, **kwargs)
    finally:
        os.sched_setaffinity(0, own)


def _die_with_parent() -> None:
    """Ask Linux to kill this process when the thread that started it ends."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def dask_setup(server) -> None:
    """Dask preload hook (``dask worker --preload fishjax.workers --preload-nanny
    fishjax.workers``): the nanny dies with the process that started it, the worker with
    its nanny."""
    _die_with_parent()
