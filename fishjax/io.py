"""HDF5 input and output shared by every file fishjax writes: self-describing datasets
(:func:`label`: dimension names, units, meaning, column names), rows appended to
resizable datasets (:func:`append_rows`), pytrees stored one dataset per leaf named by
its path and read back against a template (:func:`save_tree`, :func:`load_tree`), and the
fishjax version (:data:`VERSION`). The files: a swimming run (:mod:`fishjax.swim`), an
optimisation run log (:class:`fishjax.optimize.RunLog`), and the flow-only series of
:func:`write_series`.

Layout of :func:`write_series` (following Dedalus/CF practice)::

    file.h5
      attrs: fishjax_version, jax_version, created, config_json, plus scalar parameters
      /time        (T,)              dimension scale for every time series
      /series/<n>  (T, ...)          one dataset per diagnostic, chunked one record per chunk
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json

import h5py
import jax
import numpy as np

try:
    #: The installed fishjax's version, written into every file it makes.
    VERSION = importlib.metadata.version("fishjax")
except importlib.metadata.PackageNotFoundError:      # run from a source tree, not installed
    VERSION = "unknown"


def _attr(value):
    if isinstance(value, (str, int, float, bool, np.generic)):
        return value
    return json.dumps(value)


def label(dataset, dims, units: str, description: str, columns=None):
    """Make a dataset explain itself: its dimensions' labels (one name per axis),
    ``units`` and ``description`` attributes, and (``columns``) the names of its last
    axis's entries as a JSON list. Returns the dataset."""
    for axis, name in zip(dataset.dims, dims):
        axis.label = name
    dataset.attrs["units"] = units
    dataset.attrs["description"] = description
    if columns is not None:
        dataset.attrs["columns"] = json.dumps(list(columns))
    return dataset


def append_rows(group, name: str, arr, info=None):
    """Append ``arr`` (k, ...) along the first axis of ``group[name]``, created resizable
    (and labelled with ``info = (dims, units, description)``) on first use."""
    arr = np.asarray(arr)
    if name not in group:
        d = group.create_dataset(name, data=arr, maxshape=(None,) + arr.shape[1:],
                                 chunks=(max(1, min(len(arr), 256)),) + arr.shape[1:])
        if info is not None:
            label(d, *info)
    else:
        d = group[name]
        d.resize(d.shape[0] + len(arr), axis=0)
        d[-len(arr):] = arr


def leaf_names(tree) -> list[str]:
    """Dataset names of a pytree's leaves from their paths, e.g. ``state.flow.u``."""
    paths = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [jax.tree_util.keystr(p, simple=True, separator=".") for p, _ in paths]


def save_tree(f, name: str, tree) -> None:
    """Store ``tree`` in group ``name`` of ``f`` (replaced if present), one dataset per
    leaf named by its path (:func:`leaf_names`)."""
    if name in f:
        del f[name]
    g = f.create_group(name)
    for leaf_name, leaf in zip(leaf_names(tree), jax.tree.leaves(tree)):
        g.create_dataset(leaf_name, data=np.asarray(leaf))


def load_tree(group, template, what: str):
    """The pytree stored by :func:`save_tree` in ``group``, with ``template``'s structure,
    leaf names and shapes; ``ValueError`` naming ``what`` when a leaf is missing or has
    another shape (a file of another version, grid or body)."""
    import jax.numpy as jnp

    want, treedef = jax.tree.flatten(template)
    leaves = [group[n][...] if n in group else None for n in leaf_names(template)]
    bad = [n for n, a, b in zip(leaf_names(template), leaves, want)
           if a is None or a.shape != np.shape(b)]
    if bad:
        raise ValueError(f"{what} must hold a state of this scene; it does not ({bad[0]} is "
                         f"missing or of another shape: saved by another version or for "
                         f"another grid or body)")
    return jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves])


def write_series(path, config: dict, time, series: dict, compression="gzip") -> None:
    """Write one run: ``config`` (JSON-able dict, also flattened into attributes),
    ``time`` (T,) and ``series`` name -> array (T, ...)."""
    time = np.asarray(time)
    with h5py.File(path, "w") as f:
        f.attrs["fishjax_version"] = VERSION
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
