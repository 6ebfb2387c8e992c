"""The registry of validation cases and the common result format."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np


@dataclass(frozen=True)
class Case:
    name: str
    summary: str
    fn: Callable[..., dict]
    options: dict  # CLI option name -> (type, help)


CASES: dict[str, Case] = {}


def case(name: str, summary: str, options: dict | None = None):
    """Register ``fn(**options) -> dict`` as validation case ``name``."""

    def register(fn):
        CASES[name] = Case(name, summary, fn, options or {})
        return fn

    return register


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.generic, np.ndarray)) or hasattr(x, "__array__"):
        a = np.asarray(x)
        return a.item() if a.ndim == 0 else a.tolist()
    return x


def result(name: str, metrics: dict, bands: dict, parameters: dict) -> dict:
    """Assemble a case result; ``passed`` = every banded metric inside its band."""
    metrics, bands, parameters = _plain(metrics), _plain(bands), _plain(parameters)

    def inside(value, band):
        lo, hi = band
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        return (lo is None or value >= lo) and (hi is None or value <= hi)

    passed = all(inside(metrics[k], b) for k, b in bands.items())
    return {"case": name, "passed": bool(passed), "metrics": metrics, "bands": bands,
            "parameters": parameters}


def run_case(name: str, **options) -> dict:
    """Run a registered case by name."""
    if name not in CASES:
        raise ValueError(f"unknown validation case {name!r}; known: {sorted(CASES)}")
    return CASES[name].fn(**options)


def fitted_order(hs, errors) -> float:
    """Least-squares slope of ``log(error)`` against ``log(h)``."""
    return float(np.polyfit(np.log(np.asarray(hs, float)), np.log(np.asarray(errors, float)), 1)[0])
