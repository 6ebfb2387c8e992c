"""`fishjax swim`: HDF5 output, plots, restart, preflight and bad input."""

import dataclasses
import json

import h5py
import numpy as np
import pytest

from fishjax.cli import main
from fishjax.scene import SwimSetup, build, preflight
from fishjax.swim import run_swim
from fishjax.analysis import swim_metrics

#: A grid too coarse for the jump correction (its face rows would be under a cell apart).
TINY = dict(cells_per_length=16, box=(2.0, 1.0), snapshot_every=0.05, chunk=0.01,
            jump_correction=False)
#: The same with the multiplier on every node, as the explicit and CG solid updates need.
TINY_EVERY_NODE = {**TINY, "coupling_stride": (1, 1)}


@pytest.mark.slow
def test_swim_writes_series_snapshots_and_plots(tmp_path, capsys):
    out = tmp_path / "run.h5"
    assert main(["swim", "--cells-per-length", "16", "--box", "2", "1", "--no-jump-correction",
                 "--t-end", "0.1", "--snapshot-every", "0.05", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["status"] == "ok" and summary["E_mean"] > 0 and summary["E_f"] > 0
    with h5py.File(out) as f:
        cfg = json.loads(f.attrs["config_json"])
        assert cfg["alpha0"] == 0.15 and cfg["re"] == 500.0 and f.attrs["G"] == 1000.0
        t = f["series/t"][...]
        assert abs(t[-1] - 0.1) < 0.011 and f["series/com"].shape == (len(t), 2)
        assert f["snapshots/vorticity"].shape[0] == 2
        assert f["snapshots/x"].shape[1:] == f["mesh_X"].shape
        # every dataset names its dimensions and units; the restart state names its leaves
        assert [d.label for d in f["series/com"].dims] == ["t", "xy"]
        assert f["series/com"].attrs["units"] == "L" and f["series/t"].attrs["units"] == "L/U_c"
        assert [d.label for d in f["snapshots/vorticity"].dims] == ["snapshot", "x", "y"]
        assert all("units" in f[g][k].attrs for g in ("series", "snapshots") for k in f[g])
        assert {"state.flow.u", "state.x", "state.lam", "status.code"} <= set(f["state"])
    # a run shorter than one period (T = 2) has no path length, and says why
    assert np.isnan(summary["C_ot"]) and "one actuation period" in summary["notes"]["C_ot"]
    for png in summary["plots"]:
        assert (tmp_path / png.split("/")[-1]).stat().st_size > 5000


@pytest.mark.slow
def test_restart_continues_exactly(tmp_path):
    full = run_swim(SwimSetup(t_end=0.1, out=str(tmp_path / "full.h5"), **TINY), progress=False)
    run_swim(SwimSetup(t_end=0.05, out=str(tmp_path / "part.h5"), **TINY), progress=False)
    cont = run_swim(SwimSetup(t_end=0.1, out=str(tmp_path / "part.h5"), **TINY),
                    restart=str(tmp_path / "part.h5"), progress=False)
    with h5py.File(tmp_path / "full.h5") as a, h5py.File(tmp_path / "part.h5") as b:
        np.testing.assert_array_equal(a["series/t"][...], b["series/t"][...])
        np.testing.assert_allclose(a["series/com"][...], b["series/com"][...], rtol=0, atol=1e-6)
        np.testing.assert_allclose(a["state/state.flow.u"][...], b["state/state.flow.u"][...], atol=1e-6)
    assert abs(full["E_f"] - cont["E_f"]) < 1e-6 * abs(full["E_f"])


def test_preflight_rejects_an_unstable_dt():
    setup = SwimSetup(dt=1e-3, solid_update="explicit", **TINY_EVERY_NODE)   # the elastic limit
    config, params = build(setup)
    with pytest.raises(ValueError, match=r"^dt = 0.001 is above the estimated stable limit"):
        preflight(setup, config, params)
    with pytest.warns(UserWarning):
        limit = preflight(setup, config, params, strict=False)
    assert 1e-5 < limit < 1e-3
    setup = SwimSetup(dt=0.02, **TINY)            # implicit: the advective limit 0.3 h_E / 1
    config, params = build(setup)
    with pytest.raises(ValueError, match=r"^dt = 0.02 is above the estimated stable limit 0.0187"):
        preflight(setup, config, params)


def test_implicit_default_dt_and_its_preflight_warnings():
    from fishjax.material import Material
    from fishjax.solid import max_frequency
    from fishjax.solid_update import Implicit, ImplicitCG
    from fishjax.scene import (IMPLICIT_DT_OMEGA, IMPLICIT_REFRESH_TIME, REFRESH_DT_OMEGA,
                               default_dt, refresh_for)

    for name, update in (("implicit", Implicit), ("implicit-cg", ImplicitCG)):
        setup = SwimSetup(**TINY_EVERY_NODE, solid_update=name)
        config, params = build(setup)
        omega = max_frequency(config.mesh, Material(G=1e3, K0=1e4))
        dt = float(params.dt)
        assert isinstance(config.solid_update, update)
        assert abs(dt * omega - IMPLICIT_DT_OMEGA) < 1e-9
        assert dt == default_dt(config, setup.re, setup.G, setup.K0, omega, setup.period)
        if name == "implicit":   # one factorisation per IMPLICIT_REFRESH_TIME, R dt omega <= 100
            refresh = config.solid_update.refresh
            assert refresh == refresh_for(dt, omega) >= 1
            assert refresh * dt <= IMPLICIT_REFRESH_TIME + 0.5 * dt
            assert refresh * dt * omega <= REFRESH_DT_OMEGA
            assert (refresh + 1) * dt * omega > REFRESH_DT_OMEGA or \
                abs(refresh * dt - IMPLICIT_REFRESH_TIME) <= 0.5 * dt
    assert config.solid_update.iterations == 24                 # 3 per unit of dt omega_max
    for kwargs, match in ((dict(dt=1e-5), "no longer damps"),
                          (dict(dt=1e-5, solid_update="implicit-cg"), "no longer damps"),
                          (dict(cg_iterations=3, solid_update="implicit-cg"), "cg_iterations = 3 is below"),
                          (dict(tangent_refresh=400), "tangent_refresh = 400 steps")):
        setup = SwimSetup(**TINY_EVERY_NODE, **kwargs)
        with pytest.warns(UserWarning, match=match):
            preflight(setup, *build(setup))


def test_the_subset_scheme_steps_at_a_fraction_of_the_period_capped_for_stiff_bodies():
    """With the multiplier on a subset of the nodes the default dt is T / STEPS_PER_PERIOD
    (the default swimmer at h_E = 1/128), at most MAX_DT_OMEGA / omega_max (a nearly
    incompressible body), the same for a coarse, soft body below the every-node scheme's
    floor IMPLICIT_MIN_DT_OMEGA / omega_max (no warning there: the floor is for sub-kernel
    modes that a subset does not hold) and never above 0.8x the flow's limits (Re = 1 at
    h_E = 1/128: the viscous one)."""
    import warnings

    from fishjax.material import Material
    from fishjax.solid import max_frequency
    from fishjax.scene import (IMPLICIT_MIN_DT_OMEGA, MAX_DT_OMEGA, STEPS_PER_PERIOD,
                               preflight, stable_dt)

    def step(**kw):
        setup = SwimSetup(**{"box": (3.0, 1.5), "cells_per_length": 128, **kw})
        config, params = build(setup)
        omega = float(max_frequency(config.mesh, Material(G=setup.G, K0=setup.K0)))
        return float(params.dt), omega, config, setup

    dt, omega, _, setup = step()
    assert dt == pytest.approx(setup.period / STEPS_PER_PERIOD, rel=1e-6)
    assert 10 < dt * omega < MAX_DT_OMEGA                       # 14.7: the period sets it
    dt, omega, _, _ = step(G=100.0, K0=1e5)
    assert dt * omega == pytest.approx(MAX_DT_OMEGA, rel=1e-6)  # 43.5 at T / 5000: capped
    dt, omega, config, setup = step(cells_per_length=16, G=100.0, K0=1e3, jump_correction=False)
    assert dt == pytest.approx(setup.period / STEPS_PER_PERIOD, rel=1e-6)
    assert dt * omega < IMPLICIT_MIN_DT_OMEGA                       # 3.3: below the floor
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=".*no longer damps")
        preflight(setup, config, build(setup)[1], strict=False)
    dt, omega, config, setup = step(re=1.0)
    assert dt == pytest.approx(0.8 * stable_dt(config, 1.0, setup.G, setup.K0), rel=1e-6)
    assert dt < setup.period / STEPS_PER_PERIOD


@pytest.mark.parametrize("kwargs,name", [(dict(re=0.0), "re"), (dict(G=-1.0), "G"),
                                         (dict(alpha0=1.2), "alpha0"), (dict(delta=1.5), "delta"),
                                         (dict(thickness=-0.1), "thickness"),
                                         (dict(cells_per_length=7), "cells_per_length"),
                                         (dict(cg_iterations=0, solid_update="implicit-cg"),
                                          "cg_iterations"),
                                         (dict(tangent_refresh=0), "tangent_refresh"),
                                         (dict(solid_update="newton"), "solid_update")])
def test_bad_swim_input(kwargs, name):
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        build(SwimSetup(**{**TINY, **kwargs}))


@pytest.mark.parametrize("kwargs,match", [
    (dict(kernel="peskin4"), r"^jump_correction must be false unless kernel is bilinear.*"
                             r"kernel 'peskin4'"),
    (dict(coupling_stride=(1, 1)), r"^jump_correction must be false.*coupling_stride \(1, 1\)"),
    (dict(cells_per_length=64), r"^coupling_stride must be .*\(rows 0.53 cells apart.*"
                                r"or jump_correction false")])
def test_the_jump_correction_is_the_default_and_refused_by_name_where_it_cannot_apply(kwargs,
                                                                                   match):
    """On by default; another kernel, every node coupled, or face rows under a cell apart
    (the default body below h_E = 1/128) are refused before anything compiles, naming
    the way out."""
    assert SwimSetup().jump_correction is True
    with pytest.raises(ValueError, match=match):
        build(SwimSetup(**{**TINY, **kwargs, "jump_correction": True}))
    build(SwimSetup(**{**TINY, "cells_per_length": 128, "jump_correction": True}))


def test_the_low_level_config_has_the_swimmers_defaults():
    """A SwimmerConfig that names only its flow, mesh and actuation is coupled the way
    SwimSetup's default swimmer is: kernel, solid update, stride, correction, frame."""
    from fishjax.coupling import SwimmerConfig

    config, _ = build(SwimSetup(**{**TINY, "cells_per_length": 128, "jump_correction": True}))
    plain = SwimmerConfig(flow=config.flow, mesh=config.mesh, actuation=config.actuation)
    for key in ("kernel", "coupling_stride", "jump_correction", "neutral", "frame", "cfl_max"):
        assert getattr(plain, key) == getattr(config, key), key
    assert type(plain.solid_update) is type(config.solid_update)


@pytest.mark.parametrize("kwargs,match", [(dict(t_end=0.01), r"^t_end must be >= snapshot_every \(0.05\)"),
                                          (dict(chunk=0.0), r"^chunk must be > 0")])
def test_bad_run_length_is_refused_before_compiling(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_swim(SwimSetup(out=str(tmp_path / "x.h5"), **{**TINY, **kwargs}), progress=False)
    assert not (tmp_path / "x.h5").exists()


def test_swim_metrics_on_synthetic_series():
    t = np.linspace(0.01, 8.0, 800)
    u = np.stack([0.2 + 0.05 * np.sin(2 * np.pi * t / 2), 0.1 * np.cos(np.pi * t)], 1)
    com = np.stack([0.2 * t - 0.05 * 2 / (2 * np.pi) * np.cos(2 * np.pi * t / 2),
                    0.1 / np.pi * np.sin(np.pi * t)], 1)
    s = {"t": t, "com": com, "u_com": u, "work": 0.3 * t, "work_pos": 0.3 * t, "work_fluid": 0.27 * t,
         "strain_integral": 0.5 * t}
    m = swim_metrics(s, period=2.0)
    assert abs(m["U"] - 0.2) < 1e-3                 # net speed over whole periods
    assert abs(m["E_mean"] - 0.5) < 1e-12 and abs(m["P_mean"] - 0.27) < 1e-12
    assert abs(m["E_f_body"] - 0.3 * 8.0) < 1e-12 and abs(m["interface_loss"] - 0.1) < 1e-12
    # the period average removes the oscillation: d = 0.2 * (t_end - T) over the valid window
    assert abs(m["path_length"] - 0.2 * (8.0 - 2.0)) < 0.02


def test_swim_metrics_ignore_a_failed_runs_frozen_tail():
    t = np.concatenate([np.linspace(0.01, 4.0, 400), np.full(50, 4.0)])
    ones = np.ones((len(t), 2))
    s = {"t": t, "com": ones * t[:, None], "u_com": ones, "work": t, "work_pos": t,
         "work_fluid": t, "strain_integral": t}
    m = swim_metrics(s, period=2.0)
    assert m["t_end"] == 4.0 and abs(m["U"] - np.sqrt(2)) < 1e-9 and abs(m["P_mean"] - 1) < 1e-12
    early = swim_metrics({k: v[-2:] for k, v in s.items()}, period=2.0)     # failed at once
    assert early["t_end"] == 4.0 and np.isnan(early["U"]) and np.isnan(early["C_ot"])
    assert "two samples" in early["notes"]["all"] and "notes" not in m


@pytest.mark.slow
@pytest.mark.parametrize("jet", [1.0, -1.0])
def test_wake_metrics_read_a_synthetic_jet_and_its_vortex_rows(tmp_path, jet):
    """Snapshots replaced by the shear flow u = -jet cos(2 pi (y - y_tail)/ly) e_x (a jet
    behind a swimmer heading +x for jet > 0): the band average of u . e over its 17
    lateral samples in [-0.2, 0.2] is -jet mean(cos(2 pi l)), up to the bilinear
    interpolation error (k h)^2 / 8 = 1.9% at 16 cells per wavelength, and the vortex rows
    have the reverse von Karman signs exactly when jet > 0."""
    from fishjax.grid import Grid
    from fishjax.analysis import wake_metrics

    out = str(tmp_path / "run.h5")
    run_swim(SwimSetup(t_end=0.1, out=out, **{**TINY, "period": 0.1}), progress=False)
    grid = Grid(32, 16, 2.0, 1.0)
    with h5py.File(out, "a") as f:
        tail = f["series/tail"][-1]
        for k in range(f["snapshots/t"].shape[0]):
            _, Y = grid.centres()
            y = Y + f["snapshots/frame_x0"][k][1]
            k2 = 2 * np.pi / grid.ly
            f["snapshots/vorticity"][k] = -jet * k2 * np.sin(k2 * (y - tail[1]))
    m = wake_metrics(out, periods=1.0)
    band = np.cos(2 * np.pi * np.linspace(-0.2, 0.2, 17)).mean()
    assert m["axial_velocity"] == pytest.approx(-jet * band, rel=0.025)
    assert m["reverse_karman"] is (jet > 0)
    assert np.sign(m["vorticity_left"]) == -np.sign(jet) == -np.sign(m["vorticity_right"])


@pytest.mark.parametrize("alpha0, beta, want", [(0.15, 0.0, (0.15, 0.15)), (0.2, 0.1, (0.15, 0.25)),
                                                (0.2, -0.1, (0.25, 0.15)), (0.0, 0.1, (0.0, 0.1)),
                                                (0.02, -0.1, (0.1, 0.0))])
def test_swim_setup_splits_the_bias_with_the_seeds_envelope_shift(alpha0, beta, want):
    """alpha_{R,L} = alpha0 +- beta/2; a side below zero is set to 0 and the other to |beta|
    ([S] eq. 8, the seed's claim S7: bias alone drives one face)."""
    assert SwimSetup(alpha0=alpha0, beta=beta).alphas() == pytest.approx(want, abs=1e-7)


def test_preflight_warns_when_the_thickness_is_under_resolved():
    setup = SwimSetup(thickness=0.03, cells_per_length=64, box=(2.0, 1.0), jump_correction=False)
    config, params = build(setup)
    with pytest.warns(UserWarning, match=r"cells_per_length >= 108"):
        preflight(setup, config, params)


def test_preflight_bound_follows_the_measured_stability_map():
    """0.55 / omega_max at the seed's G = 1e3, Re = 500 (every measured limit at G <= 1e3 is
    >= 0.54); scaled down where the map found lower limits: G = 1e4 (< 0.15) and Re = 5000
    (0.42 diverged by t = 1.8); never above the seed's value for softer or more viscous
    scenes."""
    from fishjax.scene import elastic_dt_omega

    assert elastic_dt_omega(1e3, 500.0) == pytest.approx(0.55)
    assert elastic_dt_omega(1e2, 50.0) == pytest.approx(0.55)
    assert elastic_dt_omega(1e4, 500.0) < 0.15
    assert elastic_dt_omega(1e3, 5000.0) < 0.42 * 0.8


TINY_FLAGS = ["--cells-per-length", "16", "--box", "2", "1", "--snapshot-every", "0.05",
              "--chunk", "0.01", "--no-plots", "--no-jump-correction"]


@pytest.mark.slow
def test_cli_restart_keeps_the_runs_parameters_and_refuses_changes(tmp_path, capsys):
    """A restart continues with the stored alpha0 (not the command line's default), updates
    the run length it records, writes into the file it continues, and refuses a flag that
    contradicts the stored run, naming both values, without touching the file."""
    run, ref = str(tmp_path / "b.h5"), str(tmp_path / "ref.h5")
    assert main(["swim", "--alpha0", "0.3", "--t-end", "0.1", "--out", ref] + TINY_FLAGS) == 0
    assert main(["swim", "--alpha0", "0.3", "--t-end", "0.05", "--out", run] + TINY_FLAGS) == 0
    capsys.readouterr()
    assert main(["swim", "--restart", run, "--t-end", "0.1", "--no-plots"]) == 0
    assert json.loads(capsys.readouterr().out)["h5"] == run
    with h5py.File(run) as f, h5py.File(ref) as g:
        cfg = json.loads(f.attrs["config_json"])
        assert cfg["alpha0"] == 0.3 and cfg["t_end"] == 0.1 and f.attrs["t_end"] == 0.1
        np.testing.assert_allclose(f["series/strain_energy"][...], g["series/strain_energy"][...],
                                   rtol=1e-5)
        before = f["series/t"].shape
    for flags, match in ((["--alpha0", "0.2"], "alpha0 = 0.2 differs from 0.3 stored in"),
                         (["--cells-per-length", "32"], "cells_per_length = 32 differs from 16")):
        assert main(["swim", "--restart", run, "--t-end", "0.15"] + flags) == 2
        assert match in capsys.readouterr().err
        with h5py.File(run) as f:
            assert f["series/t"].shape == before and f.attrs["t_end"] == 0.1


@pytest.mark.slow
def test_cli_swim_does_not_overwrite_unless_asked(tmp_path, capsys):
    out = tmp_path / "r.h5"
    args = ["swim", "--t-end", "0.05", "--out", str(out)] + TINY_FLAGS
    assert main(args) == 0
    stamp = out.stat().st_mtime_ns
    assert main(args) == 2
    assert "out must be a new file" in capsys.readouterr().err and out.stat().st_mtime_ns == stamp
    assert main(args + ["--overwrite"]) == 0


@pytest.mark.parametrize("argv,message", [
    (["--dt", "nan"], "dt must be a finite number > 0; got nan"),
    (["--re", "inf"], "re must be a finite number > 0; got inf"),
    (["--alpha0", "1.5"], "alpha0 must be in [0, 1); got 1.5"),
    (["--alpha0", "-0.1"], "alpha0 must be in [0, 1); got -0.1"),
    (["--dt", "-1e-4"], "dt must be > 0; got -0.0001"),
    (["--config", "MISSING.toml"], "config must be a readable TOML file"),
    (["--config", "BAD.toml"], "config must be valid TOML"),
    (["--config", "STRING.toml"], "re must be a finite number > 0; got 'fast'"),
    (["--config", "TYPO.toml"], "unknown: 'tend' (did you mean 't_end'?)"),
    (["--restart", "NOT_H5"], "restart must be a fishjax swim run file"),
])
def test_cli_swim_bad_input_is_a_clear_error(tmp_path, capsys, argv, message):
    (tmp_path / "BAD.toml").write_text("re = = 3\n")
    (tmp_path / "STRING.toml").write_text('re = "fast"\n')
    (tmp_path / "TYPO.toml").write_text("tend = 3\n")
    (tmp_path / "NOT_H5").write_text("not hdf5")
    files = {"MISSING.toml", "BAD.toml", "STRING.toml", "TYPO.toml", "NOT_H5"}
    argv = [str(tmp_path / a) if a in files else a for a in argv]
    out = tmp_path / "x.h5"
    assert main(["swim", "--out", str(out)] + TINY_FLAGS + argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("fishjax swim: ") and message in err, err
    assert not out.exists()


def test_cli_demo_bad_size_is_a_clear_error(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--n", "0"]) == 2
    assert "fishjax demo: n must be an even integer >= 16; got 0" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["seed_thin.toml", "seed_calibrated.toml",
                                  "seed_calibrated_converged.toml", "h005.toml"])
def test_benchmark_configs_are_valid_scenes_the_preflight_accepts_without_advice(name):
    """The named bodies of benchmarks/configs (docs/free_swimming.md) parse as `fishjax swim
    --config` files, build, and pass the preflight with no warning (cells across h, dt)."""
    import os
    import tomllib
    import warnings

    from fishjax.params import check_known
    from fishjax.scene import setup_from_dict

    path = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "configs", name)
    with open(path, "rb") as f:
        values = tomllib.load(f)
    check_known(name, values, {k: None for k in SwimSetup.__dataclass_fields__})
    setup = setup_from_dict(values)
    assert setup.thickness * setup.cells_per_length >= 3.2
    config, params = build(setup)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        preflight(setup, config, params)


def test_the_default_swimmer_is_the_calibrated_body_at_its_converged_setting():
    """SwimSetup's defaults are the body and discretisation of
    benchmarks/configs/seed_calibrated_converged.toml (h = 0.025, bilinear, stride 2 x 2,
    h_E = 1/192; its dt is the grid study's, below the default T / 5000), which the
    preflight accepts without advice; benchmarks/configs/h005.toml is fishjax.scene.H005, a valid setting of both
    `fishjax swim` and `fishjax optimize`; a run file written before coupling_stride or
    jump_correction existed comes back coupled at every node or by the kernel, as it ran."""
    import os
    import tomllib
    import warnings

    from fishjax.scene import H005, STEPS_PER_PERIOD, setup_from_dict
    from fishjax.tracking import tracking_setup

    folder = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "configs")
    with open(os.path.join(folder, "seed_calibrated_converged.toml"), "rb") as f:
        converged = tomllib.load(f)
    default = SwimSetup()
    for key in ("thickness", "cells_per_length", "kernel", "coupling_stride", "jump_correction",
                "re", "G", "K0", "alpha0", "period", "delta"):
        want = converged[key]
        assert getattr(default, key) == (tuple(want) if isinstance(want, list) else want), key
    config, params = build(default)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        preflight(default, config, params)
    assert float(params.dt) == pytest.approx(default.period / STEPS_PER_PERIOD)
    assert converged["dt"] < float(params.dt)       # the grid study's dt / h_E = 0.032
    with open(os.path.join(folder, "h005.toml"), "rb") as f:
        h005 = tomllib.load(f)
    assert setup_from_dict(h005) == SwimSetup(**H005)
    assert tracking_setup("study", **h005)["thickness"] == 0.05
    old = {k: v for k, v in dataclasses.asdict(SwimSetup(**H005)).items()
           if k not in ("coupling_stride", "jump_correction")}
    assert setup_from_dict(old) == SwimSetup(**H005)
    # one written before jump_correction: the kernel's constraint, as it ran
    before = {k: v for k, v in dataclasses.asdict(default).items() if k != "jump_correction"}
    assert setup_from_dict(before) == dataclasses.replace(default, jump_correction=False)


def test_float64_without_jax_64_bit_mode_is_refused_not_run_as_float32():
    """With JAX's 64-bit mode off, JAX would make every array of a ``dtype="float64"``
    run float32 and only warn: the setup refuses it by name, with the fix, and the
    command line's ``use_dtype`` (what ``--dtype float64`` calls) turns the mode on."""
    import subprocess
    import sys

    code = ("import jax; from fishjax.scene import SwimSetup; from fishjax.params import use_dtype\n"
            "try:\n SwimSetup(dtype='float64').check(); print('ran')\n"
            "except ValueError as e: print('refused:', e)\n"
            "SwimSetup(dtype='float32').check()\n"
            "use_dtype('float64'); SwimSetup(dtype='float64').check()\n"
            "print('x64', jax.config.read('jax_enable_x64'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**__import__("os").environ, "JAX_ENABLE_X64": "0"}, check=True).stdout
    assert out.startswith("refused: dtype must be float32 while JAX's 64-bit mode is off")
    assert "jax_enable_x64" in out and out.strip().endswith("x64 True")
