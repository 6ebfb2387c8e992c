"""How fishjax uses the CPU's cores: one_core for a single simulation."""

import os
import sys

import jax.numpy as jnp
import pytest

from fishjax.workers import idlest_core, _tasks, one_core, pinned_popen, usable_cores


def _masks():
    out = {}
    for t in _tasks():
        try:
            out[t] = os.sched_getaffinity(t)
        except OSError:
            pass
    return out


def test_one_core_pins_every_thread_and_gives_the_masks_back():
    before = _masks()
    with one_core() as core:
        assert core in before[os.getpid()]
        assert all(m == {core} for m in _masks().values())
        assert float(jnp.arange(4.0).sum()) == 6.0
    after = _masks()
    assert {t: after[t] for t in before if t in after} == {t: before[t] for t in before if t in after}


def test_one_core_refuses_a_core_outside_the_mask():
    with pytest.raises(ValueError, match=r"^core must be one of this process's usable cores"):
        with one_core(10**6):
            pass


@pytest.mark.skipif(len(usable_cores()) < 2, reason="needs two cores")
def test_idlest_avoids_a_core_kept_busy():
    busy = usable_cores()[0]
    spin = pinned_popen([sys.executable, "-c", "while True: pass"], busy)
    try:
        assert idlest_core(usable_cores(), sample_s=0.5) != busy
    finally:
        spin.kill()
        spin.wait()
