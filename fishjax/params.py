"""Checks of user input that run before anything is traced or compiled.

Every check names the parameter and its allowed range. Values that are JAX tracers
(inside ``jit``/``vmap``/``grad``) are skipped: they were checked when first built.
"""

from __future__ import annotations

import jax
import numpy as np


def _concrete(value):
    """The value as a numpy array, or ``None`` when it is a tracer."""
    if isinstance(value, jax.core.Tracer):
        return None
    try:
        return np.asarray(value)
    except Exception:  # abstract values under eqx transforms
        return None


def check_range(name: str, value, lo=None, hi=None, lo_open=False, hi_open=False,
                allowed: str | None = None) -> None:
    """Raise ``ValueError`` unless every element of ``value`` is finite and in the range.

    ``lo``/``hi`` are bounds (``None`` = unbounded); ``*_open`` excludes the bound.
    """
    v = _concrete(value)
    if v is None or v.dtype == object:
        return
    if allowed is None:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        allowed = f"in {left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"
    ok = np.all(np.isfinite(v))
    if lo is not None:
        ok &= np.all(v > lo) if lo_open else np.all(v >= lo)
    if hi is not None:
        ok &= np.all(v < hi) if hi_open else np.all(v <= hi)
    if not ok:
        shown = v.item() if v.size == 1 else v
        raise ValueError(f"{name} must be {allowed}; got {shown!r}")


def allowed_range(lo=None, hi=None, bounds: str = "[]") -> str:
    """A range in words: ``> 0``, ``>= 8``, ``in [0, 1)`` or ``finite``."""
    if hi is None:
        return f"{'>' if bounds[0] == '(' else '>='} {lo:g}" if lo is not None else "finite"
    if lo is None:
        return f"{'<' if bounds[1] == ')' else '<='} {hi:g}"
    return f"in {bounds[0]}{lo:g}, {hi:g}{bounds[1]}"


def check_number(name: str, value, lo=None, hi=None, bounds: str = "[]",
                 integer: bool = False) -> None:
    """Raise ``ValueError`` unless ``value`` is one finite real number (an integer when
    ``integer``) within ``lo``/``hi`` (``None`` = unbounded), ``bounds`` saying which ends
    are closed (``"[]"``, ``"[)"``, ``"(]"``, ``"()"``): for user input, which may be of any
    type. The message words the range as ``> 0``, ``>= 8`` or ``in [0, 1)``."""
    lo_open, hi_open = bounds[0] == "(", bounds[1] == ")"
    allowed = allowed_range(lo, hi, bounds)
    real = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if integer and not (real and float(value).is_integer()):
        raise ValueError(f"{name} must be an integer {allowed}; got {value!r}")
    if not (real and np.isfinite(value)):
        raise ValueError(f"{name} must be a finite number {allowed}; got {value!r}")
    check_range(name, value, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, allowed=allowed)


def check_positive(name: str, value, allowed: str | None = None) -> None:
    """``value > 0`` (and finite), elementwise."""
    check_range(name, value, lo=0, lo_open=True, allowed=allowed or "> 0")


def cast_floats(tree, dtype):
    """Floating leaves of ``tree`` cast to ``dtype`` (parameters follow the state's dtype)."""
    import jax.numpy as jnp

    def cast(a):
        a = jnp.asarray(a)
        return a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a

    return jax.tree.map(cast, tree)


def check_dtype(dtype) -> None:
    """Refuse a float64 `dtype` while JAX's 64-bit mode is off: JAX would make every array
    of the run float32 and only warn. The fix the message names: turn the mode on first
    (``jax.config.update("jax_enable_x64", True)`` or ``JAX_ENABLE_X64=1``; the command
    line does so itself for ``--dtype float64``)."""
    if np.dtype(dtype) == np.float64 and not jax.config.read("jax_enable_x64"):
        raise ValueError("dtype must be float32 while JAX's 64-bit mode is off (float64 would "
                         "run as float32): call jax.config.update('jax_enable_x64', True) or "
                         "set JAX_ENABLE_X64=1 first; got float64")


def use_dtype(dtype) -> None:
    """Turn JAX's 64-bit mode on (process-wide) for a float64 run, before anything of it is
    built; nothing for any other `dtype`. The command line calls it for ``--dtype float64``
    and for a run file that ran in float64."""
    if dtype is not None and np.dtype(dtype) == np.float64:
        jax.config.update("jax_enable_x64", True)


def check_known(what: str, keys, allowed) -> None:
    """Raise ``ValueError`` for keys not in ``allowed``, naming each with the nearest
    valid name (``what``: e.g. "config keys of fishjax swim")."""
    import difflib

    unknown = sorted(set(keys) - set(allowed))
    if unknown:
        hints = []
        for k in unknown:
            near = difflib.get_close_matches(k, list(allowed), n=1, cutoff=0.6)
            hints.append(f"{k!r} (did you mean {near[0]!r}?)" if near else repr(k))
        raise ValueError(f"{what} must be among {sorted(allowed)}; unknown: {', '.join(hints)}")
