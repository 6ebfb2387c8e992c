"""Populations on a real Dask cluster (fishjax.evaluation.LocalWorkers: a scheduler here and
two pinned worker processes)."""

import os
import signal
import socket
import threading
import time
import warnings

import h5py
import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from fishjax.evaluation import LocalWorkers, dask_evaluator, local_evaluator  # noqa: E402
from fishjax.optimize import optimize  # noqa: E402
from fishjax.runner import WORKER  # noqa: E402
from fishjax.workers import WORKER_MALLOC  # noqa: E402
from fishjax.tracking import tracking_setup  # noqa: E402

CFG = dict(t_end=0.05, cells_per_length=16, box=[2.0, 1.0], dtype="float64", pop_size=4,
           batch=2, jump_correction=False)
X = np.array([[0.1, 0, 0, 0.1, 0, 0], [0.3, 0.01, 0.5, 0.05, 0, 0.2],
              [0.2, 0, 1, 0, 0, 0.5], [0.05, 0.02, 0.2, 0.1, 0.01, 0.1]])


@pytest.fixture(scope="module")
def client():
    # the workers compile afresh (no persistent cache), so that a worker can be killed
    # while it compiles
    cache = os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    try:
        cluster = LocalWorkers(2)
    finally:
        if cache is not None:
            os.environ["JAX_COMPILATION_CACHE_DIR"] = cache
    yield cluster.client
    cluster.close()


@pytest.mark.slow
def test_batches_per_worker_give_the_local_objectives_and_survive_a_killed_worker(client):
    """Batches of two genomes, one per worker: bit for bit the objectives of this process
    (which runs the same batches), each batch on its own worker, and every finished
    batch reported to ``done``. A worker killed while it compiles loses only its batch,
    which runs again elsewhere with the same result."""
    cfg = tracking_setup("quick", **CFG)
    ev = dask_evaluator(cfg, client)
    reported = []
    F, flags = ev(X, done=reported.append)
    np.testing.assert_array_equal(F, local_evaluator(cfg)(X)[0])
    assert list(flags) == [0, 0, 0, 0] and len(reported) == 2
    for batch in reported:                                   # each batch as it finished
        np.testing.assert_array_equal(batch.F, F[batch.rows])
        assert batch.worker == ev.last_workers[batch.rows[0]] and len(batch.rows) == 2
    assert sorted(np.concatenate([b.rows for b in reported])) == [0, 1, 2, 3]
    assert len(set(ev.last_workers[:2])) == 1 and len(set(ev.last_workers)) == 2

    cfg2 = tracking_setup("quick", **{**CFG, "t_end": 0.06})   # a new program to compile
    ev2 = dask_evaluator(cfg2, client)
    pids = client.run(os.getpid)
    victim = sorted(pids)[1]
    out = {}
    thread = threading.Thread(target=lambda: out.update(r=ev2(X)))
    thread.start()
    time.sleep(3.0)                                          # both workers are compiling
    os.kill(pids[victim], signal.SIGKILL)
    thread.join(timeout=240)
    F2, flags2 = out["r"]
    assert list(flags2) == [0, 0, 0, 0]
    np.testing.assert_array_equal(F2, local_evaluator(cfg2)(X)[0])
    assert victim not in ev2.last_workers                    # its batch ran elsewhere
    # every worker, the restarted one too, keeps its step's buffers on the heap
    trim = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
    assert len(trim) == 2 and set(trim.values()) == {WORKER_MALLOC["MALLOC_TRIM_THRESHOLD_"]}


@pytest.mark.slow
def test_a_batch_past_its_timeout_is_flagged_and_a_run_logs_its_workers(client, tmp_path):
    """A batch that does not finish within the timeout is flagged (code WORKER) with the
    penalty objectives, not an exception; an optimisation on the cluster logs which worker
    evaluated each genome, and resumed on another engine (this process) it gives the run
    of that engine alone, bit for bit: every generation and the final front."""
    cfg = tracking_setup("quick", **{**CFG, "t_end": 0.07})
    F, flags = dask_evaluator(cfg, client, timeout=0.01)(X)
    assert list(flags) == [WORKER] * 4 and np.all(F == 1e6)
    ev = dask_evaluator(tracking_setup("quick", **CFG), client)
    out = str(tmp_path / "run.h5")
    optimize(ev, out, pop_size=4, n_gen=1, seed=3, config=CFG, progress=False)
    with h5py.File(out) as f:
        workers = [w.decode() for w in f["worker"][0]]
        assert f["worker"].attrs["description"].startswith("the Dask worker")
    assert all(w.startswith("tcp://") for w in workers) and len(set(workers)) == 2
    local = local_evaluator(tracking_setup("quick", **CFG))
    X2, F2, _ = optimize(local, out, pop_size=4, n_gen=2, seed=3, config=CFG, progress=False)
    alone = str(tmp_path / "alone.h5")
    X3, F3, _ = optimize(local, alone, pop_size=4, n_gen=2, seed=3, config=CFG, progress=False)
    with h5py.File(out) as f, h5py.File(alone) as g:
        assert int(f.attrs["complete"]) == 2 and f["worker"].shape[0] == 1
        for name in ("X", "F", "flags"):
            np.testing.assert_array_equal(f[name][:], g[name][:])
    np.testing.assert_array_equal(X2, X3)
    np.testing.assert_array_equal(F2, F3)


@pytest.mark.slow
def test_a_cluster_starts_without_a_port_warning_beside_another():
    """Two optimisations on one host: with port 8787 (the scheduler's default HTTP port)
    taken, a new LocalWorkers' scheduler serves its routes on a free port and warns of
    nothing."""
    held = socket.socket()
    try:
        held.bind(("127.0.0.1", 8787))
        held.listen()
    except OSError:                          # taken already, by another cluster: as good
        pass
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)
            cluster = LocalWorkers(1, pin=False)
        try:
            assert cluster.cluster.scheduler.http_server.port != 8787
            assert list(cluster.client.run(lambda: 1).values()) == [1]
        finally:
            cluster.close()
    finally:
        held.close()
