"""How fishjax uses a CPU's cores: a single simulation runs on one core (:func:`one_core`);
a population is evaluated by one worker process pinned to each core, each running its
share of the genomes as one jitted, vmapped rollout (:class:`CorePool`).

Why not one process: in JAX 0.10 the CPU FFT runs on one thread even for a batched
transform, and XLA's forced host devices share one thread pool, so a vmapped population
in one process keeps about one core busy (benchmarks/README.md, population table).
Two processes pinned to one core each were measured at 2.3x the vmap(16) throughput
of the flow step. For the quick-preset swimmer two pinned workers
evaluate 8 genomes in 0.47x the time of one process (6.7 s against 14.2 s for t = 0.5);
on one core, vmap beat ``lax.map`` for this scene (7.1 s against 9.0 s for 4 genomes),
unlike the flow step alone, so each worker vmaps its share. On a GPU host none of this
applies: the population is one vmapped call, sharded over the devices
(:func:`fishjax.evaluation.population_sharding`).

A worker is started with its parent's thread pinned to the worker's core, so the child
inherits the mask before JAX sizes its thread pool; it dies with its parent (Linux
``PR_SET_PDEATHSIG``, and end of file on its pipe elsewhere), so a killed optimisation
leaves no orphans computing.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import subprocess
import sys
import time

import numpy as np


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
    """Run the body on one core: every thread of this process is pinned to ``core``
    (default: the idlest usable core) and given back its own mask on exit.

    Why: on a CPU-only host a single simulation is faster on one core. XLA splits each
    loop fusion over its thread pool, but the FFT runs on one thread, and the hand-offs
    between cores for every stencil cost more than they gain: on this project's 2-core
    host the flow step ran 1.4-1.8x faster pinned (benchmarks/README.md, flow
    step table) and the default ``fishjax swim`` scene 1.2x. Entered before JAX starts
    its CPU backend, the pool is sized for one core and the gain is largest; entered
    later, it still holds (the pool's threads then share the core). The command-line
    ``swim``, ``demo``, ``validate`` and ``report --trajectories`` run inside it unless
    given ``--all-cores``; populations use :class:`CorePool` instead (one pinned process
    per core).

    On a host whose default JAX backend is not the CPU nothing is pinned. Yields the
    core, or ``None`` when nothing was pinned. A process whose CPU backend started inside
    the body keeps a one-thread XLA pool after it (its threads get their masks back).
    """
    cores = usable_cores()
    if core is None:
        core = idlest_core(cores)
    elif core not in cores:
        raise ValueError(f"core must be one of this process's usable cores {cores}; got {core}")
    masks = _pin_threads(core)
    import jax

    if jax.default_backend() != "cpu":
        _restore(masks, set(cores))
        yield None
        return
    try:
        yield core
    finally:
        _restore(masks, set(cores))


def pin_process(core: int) -> int | None:
    """Pin every thread of this process to ``core`` for good, and with them the threads
    they start (XLA's pool among them): for a worker process that exists to run on one
    core, such as a Dask worker of :func:`fishjax.evaluation.local_cluster`. On a host
    whose JAX backend is not the CPU the masks are given back; returns the core, or
    ``None`` when nothing stays pinned."""
    cores = usable_cores()
    _pin_threads(core)
    import jax

    if jax.default_backend() != "cpu":
        _restore({}, set(cores))
        return None
    return core


def _pin_threads(core: int) -> dict:
    """Pin every thread of this process to ``core``; returns their previous masks."""
    masks = {}
    for tid in _tasks():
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
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def serve(requests, replies) -> None:
    """Worker loop (``python -m fishjax.workers FD``): read ``(factory, argument, x64)``,
    build ``evaluate = factory(argument)`` (``factory`` named ``"module:function"``), then
    answer each pickled ``X`` with ``("ok", evaluate(X))`` until ``None`` or end of file; a
    failure is answered ``("error", message)``."""
    _die_with_parent()
    import importlib

    import jax

    def reply(obj):
        pickle.dump(obj, replies)
        replies.flush()

    try:
        factory, argument, x64 = pickle.load(requests)
        if x64:
            jax.config.update("jax_enable_x64", True)
        module, name = factory.split(":")
        evaluate = getattr(importlib.import_module(module), name)(argument)
        reply(("ready", None))
        while (X := pickle.load(requests)) is not None:
            reply(("ok", evaluate(X)))
    except (EOFError, BrokenPipeError):
        return
    except Exception as e:  # reported to the parent, which raises it
        reply(("error", f"{type(e).__name__}: {e}"))


class CorePool:
    """``pool(X (N, ...)) -> (F, flags)`` over one worker process per core.

    Each worker builds its own ``evaluate = factory(argument)`` (``factory`` named
    ``"module:function"``, importable in a fresh process; ``argument`` picklable; ``x64``
    turns on double precision there first), which maps a share of the rows of X to a
    pair of arrays with one row each. The pool knows nothing of what it runs: the
    population evaluator (:func:`fishjax.evaluation.make_population_evaluator`) passes
    ``"fishjax.evaluation:local_evaluator"`` and the run configuration.

    Workers are plain subprocesses (``python -m fishjax.workers``), so a script or a
    notebook needs no ``if __name__ == "__main__"`` guard. The rows are split into
    contiguous shares (``numpy.array_split``), one per worker; calls with the same N
    compile nothing new after the first. ``close()``, garbage collection or the parent's
    exit stops the workers.
    """

    def __init__(self, factory: str, argument, cores: list[int], x64: bool = False):
        if len(cores) < 1:
            raise ValueError(f"cores must name at least one core; got {cores}")
        self._procs, self._replies = [], []
        for core in cores:
            r, w = os.pipe()
            proc = pinned_popen([sys.executable, "-m", "fishjax.workers", str(w)], core,
                                stdin=subprocess.PIPE, pass_fds=(w,))
            os.close(w)
            self._procs.append(proc)
            self._replies.append(os.fdopen(r, "rb"))
            pickle.dump((factory, argument, x64), proc.stdin)
            proc.stdin.flush()
        for k in range(len(self._procs)):
            self._receive(k)

    def _receive(self, k: int):
        try:
            kind, value = pickle.load(self._replies[k])
        except EOFError:
            self.close()
            raise RuntimeError("a population worker process died (out of memory?)") from None
        if kind == "error":
            self.close()
            raise RuntimeError(f"a population worker failed: {value}")
        return value

    def __len__(self) -> int:
        return len(self._procs)

    @property
    def pids(self) -> list[int]:
        """The workers' process ids."""
        return [p.pid for p in self._procs]

    def __call__(self, X):
        X = np.asarray(X, float)
        shares = [s for s in np.array_split(X, len(self._procs)) if len(s)]
        for proc, share in zip(self._procs, shares):
            pickle.dump(share, proc.stdin)
            proc.stdin.flush()
        out = [self._receive(k) for k in range(len(shares))]
        return (np.concatenate([F for F, _ in out]), np.concatenate([f for _, f in out]))

    def close(self) -> None:
        for proc, replies in zip(self._procs, self._replies):
            try:
                pickle.dump(None, proc.stdin)
                proc.stdin.close()
            except (OSError, ValueError):
                pass
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
            replies.close()
        self._procs, self._replies = [], []

    def __del__(self):
        self.close()


if __name__ == "__main__":
    serve(sys.stdin.buffer, os.fdopen(int(sys.argv[1]), "wb"))
