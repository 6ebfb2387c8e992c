"""How fishjax uses the CPU's cores: one_core for a single simulation."""

import os

import jax.numpy as jnp
import pytest

from fishjax.workers import idlest_core, _tasks, one_core


def _masks():
    out = {}
    for t in _tasks():
        try:
            out[t] = os.sched_getaffinity(t)
        except OSError:
            pass
    return out


def test_one_core_pins_every_thread_and_gives_the_masks_back():
    """With JAX's backend started (it is, after the first line), every thread."""
    assert float(jnp.arange(4.0).sum()) == 6.0
    before = _masks()
    with one_core() as core:
        assert core in before[os.getpid()]
        assert all(m == {core} for m in _masks().values())
        assert float(jnp.arange(4.0).sum()) == 6.0
    after = _masks()
    assert {t: after[t] for t in before if t in after} == {t: before[t] for t in before if t in after}


def test_one_core_before_the_backend_pins_the_calling_thread_and_what_starts_inside():
    """In a fresh process: the calling thread and the threads JAX starts inside are
    pinned, the threads ``import jax`` started before are left as they were, and every
    mask comes back on exit."""
    import subprocess
    import sys

    code = """
import os, jax.numpy as jnp
from fishjax.workers import one_core, _tasks
mask = lambda: {t: os.sched_getaffinity(t) for t in _tasks()}
before = mask()
with one_core() as core:
    assert float(jnp.arange(4.0).sum()) == 6.0
    inside = mask()
assert inside[os.getpid()] == {core}
assert all(inside[t] == {core} for t in inside if t not in before), inside
assert all(inside[t] == before[t] for t in before if t != os.getpid() and t in inside)
after = mask()
assert all(after[t] == before[t] for t in before if t in after)
print("ok", len(before), len(inside))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("ok"), out.stderr


def test_one_core_refuses_a_core_outside_the_mask():
    with pytest.raises(ValueError, match=r"^core must be one of this process's usable cores"):
        with one_core(10**6):
            pass


def test_idlest_avoids_a_core_kept_busy():
    """Core 0 kept busy (its idle counter barely moves), core 1 idle: core 1 is chosen, and
    with the loads swapped core 0; unreadable counters fall back to the first core."""
    samples = iter([{0: 100, 1: 100}, {0: 101, 1: 150}, {0: 100, 1: 100}, {0: 160, 1: 102}])
    assert idlest_core([0, 1], sample_s=0.0, idle=lambda: next(samples)) == 1
    assert idlest_core([0, 1], sample_s=0.0, idle=lambda: next(samples)) == 0

    def unreadable():
        raise OSError("no /proc/stat")
    assert idlest_core([3, 1], sample_s=0.0, idle=unreadable) == 3
