"""HDF5 output: parameters as attributes, time series as resizable datasets.

Layout (following Dedalus/CF practice)::

    file.h5
      attrs: fishjax_version, jax_version, created, config_json, plus scalar parameters
      /time        (T,)              dimension scale for every time series
      /series/<n>  (T, ...)          one dataset per diagnostic, chunked one record per chunk
"""

from __future__ import annotations

import datetime
import json

import h5py
import jax
import numpy as np


def _attr(value):
    if isinstance(value, (str, int, float, bool, np.generic)):
        return value
    return json.dumps(value)


def label(dataset, dims, units: str, description: str):
    """Make a dataset explain itself: its dimensions' labels (one name per axis) and
    ``units`` and ``description`` attributes. Returns the dataset."""
    for axis, name in zip(dataset.dims, dims):
        axis.label = name
    dataset.attrs["units"] = units
    dataset.attrs["description"] = description
    return dataset


def write_series(path, config: dict, time, series: dict, compression="gzip") -> None:
    """Write one run: ``config`` (JSON-able dict, also flattened into attributes),
    ``time`` (T,) and ``series`` name -> array (T, ...)."""
    from . import __version__

    time = np.asarray(time)
    with h5py.File(path, "w") as f:
        f.attrs["fishjax_version"] = __version__
        f.attrs["jax_version"] = jax.__version__
        f.attrs["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat()
        f.attrs["config_json"] = json.dumps(config)
        for k, v in config.items():
            f.attrs[k] = _attr(v)
        t = f.create_dataset("time", data=time)
        t.make_scale("time")
        g = f.create_group("series")
        for name, arr in series.items():
            arr = np.asarray(arr)
            chunks = (1,) + arr.shape[1:] if arr.ndim > 1 else None
            d = g.create_dataset(name, data=arr, chunks=chunks,
                                 compression=compression if arr.ndim > 1 else None)
            d.dims[0].label = "t"
            d.dims[0].attach_scale(t)


def read_series(path) -> tuple[dict, np.ndarray, dict]:
    """Read back ``(config, time, series)`` written by :func:`write_series`."""
    with h5py.File(path, "r") as f:
        config = json.loads(f.attrs["config_json"])
        time = f["time"][...]
        series = {k: f["series"][k][...] for k in f["series"]}
    return config, time, series
