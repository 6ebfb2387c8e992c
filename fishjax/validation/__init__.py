"""Validation cases: exact solutions, convergence orders and invariants.

Each case is a function returning a JSON-ready dict::

    {"case": name, "passed": bool, "metrics": {...}, "bands": {...}, "parameters": {...}}

where every band ``[lo, hi]`` (``None`` = unbounded) applies to the metric of the same
name and ``passed`` is true when every banded metric lies in its band. The test suite
calls the same functions; ``fishjax validate <case>`` prints their result.
"""

from __future__ import annotations


from .registry import CASES, case, run_case

from . import flow_cases as _flow_cases  # noqa: F401  (registers the cases)
from . import solid_cases as _solid_cases  # noqa: F401
from . import coupled_cases as _coupled_cases  # noqa: F401
from . import fsi_cases as _fsi_cases  # noqa: F401
from . import channel_cases as _channel_cases  # noqa: F401
from . import interface_cases as _interface_cases  # noqa: F401

__all__ = ["CASES", "case", "run_case"]
