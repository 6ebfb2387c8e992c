"""The tracking task of the seed's optimisation ([S] section 3.2): its run configuration
(:data:`PRESETS`, :func:`tracking_setup`, checked by :func:`check_tracking_setup` before
anything compiles) and the closed-loop scene it describes (:func:`tracking_scene`), built
on the swimmer of :mod:`fishjax.scene`.
"""

from __future__ import annotations

import json
import math
import os
import warnings

import h5py

from .controller import ControllerConfig
from .grid import _require
from .params import check_known, check_number
from .population import TrackingScene
from .scene import BEFORE_FIELD, H005, SwimSetup, build, preflight
from .target import TARGETS, target_from_config


PRESETS = {
    # end to end on 2 CPU cores in about 8 minutes: the study's scene (the seed's gates
    # at 2 and 4, five periods of control) at the coarsest grid on which the calibrated body
    # passes the quasi-static bending check (h_E = 1/128: its free-swimming U 6.5% low and E
    # 7% high against the grid-converged values), long enough for its best controllers to
    # close on the target (e about half the still swimmer's 1.60), a small box
    "quick": dict(pop_size=8, n_gen=3, t_end=12.0, t_forward=2.0, t_heading=4.0,
                  box=(3.0, 1.5), cells_per_length=128, batch=4),
    # the reduced study (benchmarks/tracking_study.py) at the converged setting
    # (h_E = 1/192 with the jump correction: U -3%, E +3%): the seed's gates at 2 and 4, five
    # periods of control
    "study": dict(pop_size=8, n_gen=3, t_end=12.0, t_forward=2.0, t_heading=4.0,
                  box=(3.0, 1.5), cells_per_length=192, batch=4),
    # (quick and study: their 8 genomes in two batches, one per core of a 2-core machine)
    # the seed's scale [S]: population 64, 50 generations, t = 80, gates at 2 and 4
    "paper": dict(pop_size=64, n_gen=50, t_end=80.0, t_forward=2.0, t_heading=4.0,
                  box=(6.0, 6.0), cells_per_length=192),
}
#: The run settings of the optimisations before the calibrated body became the default:
#: the h = 0.05 body at h_E = 1/64 (:data:`fishjax.scene.H005`) with alpha_max 0.25 and
#: the target at v = 0.2 (``tracking_setup(preset, **H005_RUN)``).
H005_RUN = {**H005, "alpha_max": 0.25, "target_speed": 0.2}
#: The values settings added after a run file was written had before they existed, so
#: that :func:`run_setup` gives an older file the run it made (the reduced study's files
#: predate `thickness` and `coupling_stride`: they ran the h = 0.05 body at every node; every
#: file before `vectorize` ran each batch as one vmapped call, and before `jump_correction`
#: with the kernel's interpolation).
BEFORE_SETTING = {**BEFORE_FIELD, "thickness": 0.05, "activation_time": 0.0, "vectorize": 0}


def tracking_setup(preset: str = "quick", **overrides) -> dict:
    """The full run configuration of a preset with overrides (every key documented in
    :func:`tracking_scene`)."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}; got {preset!r}")
    cfg = dict(re=500.0, G=1e3, K0=1e4, delta=0.5, period=2.0, alpha_max=0.2, dt_c=0.01,
               target="straight", target_speed=0.1, target_amplitude=2.0,
               target_offset=(1.0, 0.0), thickness=0.025, kernel="bilinear",
               solid_update="implicit", coupling_stride=(2, 2), jump_correction=True,
               dtype="float32", dt=None,
               activation_time=0.0, seed=0, batch=8, vectorize=None, preset=preset)
    cfg.update(PRESETS[preset])
    check_known("optimisation settings", overrides, cfg)
    cfg.update(overrides)
    for pair in ("box", "target_offset", "coupling_stride"):     # as JSON stores them
        cfg[pair] = list(cfg[pair])
    check_tracking_setup(cfg)
    return cfg


def _stored(path: str) -> dict:
    """The settings stored in a run file as written; ``ValueError`` for a file that is not
    a run file."""
    try:
        with h5py.File(path, "r") as f:
            return json.loads(f.attrs["config_json"])
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"{path} is not a readable fishjax run file ({e})") from None


def run_setup(path: str, **overrides) -> dict:
    """The run configuration stored in a run file (its preset's settings as the run used
    them, dt included; a setting the file predates takes its value of then,
    :data:`BEFORE_SETTING`), with overrides; ``ValueError`` for a file that is not a run
    file."""
    stored = {**BEFORE_SETTING, **_stored(path)}
    keys = set(tracking_setup(stored.get("preset", "quick"))) - {"preset"}
    return tracking_setup(stored.get("preset", "quick"),
                          **{**{k: stored[k] for k in keys if k in stored}, **overrides})


#: Settings whose ``None`` means "the default": resuming a run file, they take its value.
RESUME_AS_STORED = ("vectorize", "dt")


def resume_setup(path: str, cfg: dict) -> dict:
    """`cfg` for resuming the run file at `path` (as it is where there is no such file):
    a setting of :data:`RESUME_AS_STORED` left to its default (None) takes the file's value,
    so that a run resumes as it ran instead of being refused for it: `vectorize` (a file
    written before the setting: each batch one vmapped call) and `dt` (the file's, also
    after the default time step changed). Every other difference is still refused by the
    run log."""
    if not os.path.exists(path):
        return cfg
    try:
        stored = {**BEFORE_SETTING, **_stored(path)}
    except ValueError:
        return cfg                                  # the run log says what is wrong with it
    return {**cfg, **{k: stored[k] for k in RESUME_AS_STORED if cfg[k] is None and k in stored}}


def stored_dtype(path: str) -> str | None:
    """The dtype a run file's run used; None where the file cannot say (whoever reads it
    next reports why)."""
    try:
        return _stored(path).get("dtype")
    except ValueError:
        return None


#: Meaning and allowed values of the run's own settings, for the command line's help (the
#: swimmer's settings are described by :data:`fishjax.scene.FIELD_HELP`).
SETTING_HELP = {
    "pop_size": "population size (an integer >= 3)", "n_gen": "generations (an integer >= 1)",
    "seed": "random seed (an integer >= 0)", "t_end": "rollout length of each genome (> 0)",
    "target": "target path: straight or sinusoidal", "target_speed": "target speed (>= 0)",
    "target_amplitude": "amplitude of the sinusoidal target (>= 0)",
    "alpha_max": "largest contraction amplitude the controllers may set (> 0)",
    "dt_c": "control interval (> 0; the seed's 0.01)",
    "t_forward": "time the position loop switches on (>= 0)",
    "t_heading": "time the heading loop switches on (>= 0)",
    "activation_time": "the muscles' activation time constant (>= 0; 0: the controller's "
                       "outputs applied at once, as in the seed)",
    "target_offset": "the target's start relative to the swimmer's CoM (L)",
    "batch": "genomes per compiled call (an integer >= 1): every engine cuts the population "
             "into such batches, so that the objectives do not depend on the number of "
             "workers; on a GPU, the population's share per GPU",
    "vectorize": "genomes of a batch in one vmapped call (an integer >= 0; 0: the whole batch, "
                 "1: each genome alone, its objectives the same bits in any batch; default: "
                 "1 on a CPU, where it is faster per genome, 0 on a GPU)",
}


#: The run's own numeric settings: ``(name, lower bound, bounds, integer)``; `vectorize`
#: may also be None (the backend's choice).
RANGES = (("pop_size", 3, "[]", True),                 # one per objective at least
          ("n_gen", 1, "[]", True), ("seed", 0, "[]", True), ("batch", 1, "[]", True),
          ("vectorize", 0, "[]", True), ("t_end", 0, "()", False), ("dt_c", 0, "()", False),
          ("alpha_max", 0, "()", False), ("activation_time", 0, "[]", False),
          ("target_speed", 0, "[]", False), ("target_amplitude", 0, "[]", False))
#: The settings that take integers (the command line's flags are typed by it).
INTEGER_SETTINGS = frozenset(name for name, *_, integer in RANGES if integer)


def check_tracking_setup(cfg: dict) -> None:
    """Raise ``ValueError`` naming the first setting outside its range, before any worker
    starts or anything compiles: the run's own settings here (:data:`RANGES`), the swimmer's
    through :meth:`fishjax.scene.SwimSetup.check` and the preflight's stability bound on dt."""
    for name, lo, bounds, integer in RANGES:
        if not (name == "vectorize" and cfg[name] is None):
            check_number(name, cfg[name], lo, None, bounds, integer)
    _require(cfg["target"] in TARGETS, "target", f"one of {tuple(TARGETS)}", cfg["target"])
    setup, swimmer, params = _swim_setup(cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")             # the preflight's advice; its refusal stays
        preflight(setup, swimmer, params)


def tracking_scene(cfg: dict):
    """The closed-loop scene of a run configuration and its time step: ``(TrackingScene,
    dt)``, dt lowered so that a control interval is a whole number of steps. Builds the
    mesh and operators; compiles nothing.

    Scene keys: `re`, `G`, `K0`, `delta` (0.5 in the seed's optimisation), `period`,
    `alpha_max`, `dt_c`, `t_forward`, `t_heading`, `activation_time`, `t_end`, `target`,
    `target_speed`, `target_amplitude`, `target_offset`,
    `thickness` (0.025, the calibrated body of docs/free_swimming.md; ``**H005`` of
    :mod:`fishjax.scene` is the earlier h = 0.05 body), `box`, `cells_per_length`, `kernel`,
    `solid_update`, `coupling_stride`, `jump_correction`, `dtype`, `dt` (None:
    :func:`fishjax.scene.default_dt`). The defaults are the calibrated body's: bilinear
    kernel, multiplier at stride 2 x 2, the jump-corrected constraint,
    `alpha_max` 0.2 (its open-loop speed peaks there, 0.19), `target_speed` 0.1 (the
    seed's slowest target; 0.2 and 0.3 are above the body's top speed).
    """
    _, swimmer, params = _swim_setup(cfg)
    # a stored dt_c / n must give n steps again, not n + 1, though dt_c / dt rounds above n
    # (in float64 for some n, in float32 for most): a thousandth of a step's slack
    steps = max(1, math.ceil(cfg["dt_c"] / float(params.dt) - 1e-3))
    ctrl = ControllerConfig(alpha_max=cfg["alpha_max"], period=cfg["period"], dt_c=cfg["dt_c"],
                            t_forward=cfg["t_forward"], t_heading=cfg["t_heading"],
                            activation_time=cfg["activation_time"])
    scene = TrackingScene(swimmer=swimmer, controller=ctrl, target=target_from_config(cfg),
                          target_offset=tuple(cfg["target_offset"]), t_end=cfg["t_end"],
                          steps_per_control=steps)
    return scene, cfg["dt_c"] / steps


def _swim_setup(cfg: dict):
    """``(SwimSetup, SwimmerConfig, SwimParams)`` of a run configuration's swimmer."""
    setup = SwimSetup(re=cfg["re"], G=cfg["G"], K0=cfg["K0"], period=cfg["period"],
                      delta=cfg["delta"], thickness=cfg["thickness"],
                      cells_per_length=cfg["cells_per_length"], box=tuple(cfg["box"]),
                      kernel=cfg["kernel"], dtype=cfg["dtype"], solid_update=cfg["solid_update"],
                      coupling_stride=tuple(cfg["coupling_stride"]),
                      jump_correction=cfg["jump_correction"], dt=cfg["dt"], alpha0=0.0)
    return (setup,) + build(setup)
