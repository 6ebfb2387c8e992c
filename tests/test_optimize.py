"""U-NSGA-III loop: reproducibility, HDF5 log, resume after SIGKILL, bad run files."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from fishjax.cli import main
from fishjax.evaluation import Batch, batches
from fishjax.optimize import DEFAULT_LOWER, DEFAULT_UPPER, load_failures, optimize, progress
from fishjax.tracking import BEFORE_SETTING

LO, HI = np.asarray(DEFAULT_LOWER), np.asarray(DEFAULT_UPPER)


def surrogate(X):
    """A DTLZ2-like three-objective test function of the normalised gains; members with
    y0 > 0.97 'diverge'."""
    y = (np.asarray(X) - LO) / (HI - LO)
    g = np.sum((y[:, 2:] - 0.5) ** 2, axis=1)
    a, b = y[:, 0] * np.pi / 2, y[:, 1] * np.pi / 2
    F = np.stack([(1 + g) * np.cos(a) * np.cos(b), (1 + g) * np.cos(a) * np.sin(b),
                  (1 + g) * np.sin(a)], 1)
    flags = (y[:, 0] > 0.97).astype(np.int32)
    return np.where(flags[:, None] == 1, 1e6, F), flags


def test_same_seed_same_front(tmp_path):
    a = optimize(surrogate, str(tmp_path / "a.h5"), pop_size=16, n_gen=6, seed=3, progress=False)
    b = optimize(surrogate, str(tmp_path / "b.h5"), pop_size=16, n_gen=6, seed=3, progress=False)
    np.testing.assert_array_equal(a[1], b[1])
    c = optimize(surrogate, str(tmp_path / "c.h5"), pop_size=16, n_gen=6, seed=4, progress=False)
    assert not np.array_equal(a[1], c[1])
    with h5py.File(tmp_path / "a.h5") as f:
        assert f.attrs["complete"] == 6 and f["X"].shape == (6, 16, 6) and f["F"].shape == (6, 16, 3)
        assert np.all(f["X"][...] >= LO) and np.all(f["X"][...] <= HI)
    # the front improves: final mean distance to the unit sphere below the first generation's
    with h5py.File(tmp_path / "a.h5") as f:
        first = f["F"][0]
    ok = a[2] == 0
    assert np.mean(np.linalg.norm(a[1][ok], axis=1)) < np.mean(np.linalg.norm(first[first[:, 0] < 1e5], axis=1))


def test_the_run_file_keeps_when_each_failed_genome_failed(tmp_path):
    """An evaluator's `last_failed_at` (here members whose first gain is above 0.35 fail,
    at a time set by that gain) lands in the run file's labelled `failed_at` beside the
    flags, NaN where the genome was healthy, for every generation, resumed ones included.
    A run with failures replays on resume and repeats from its seed (pymoo 0.6.2's own
    tournament broke ties between failed genomes with an unseeded generator:
    fishjax.optimize.seeded_tournament)."""
    def timed(X):
        F, _ = surrogate(X)
        flags = (np.asarray(X)[:, 0] > 0.35).astype(np.int32)
        timed.last_failed_at = np.where(flags != 0, 10.0 * np.asarray(X)[:, 0], np.nan)
        return np.where(flags[:, None] == 1, 1e6, F), flags

    out = str(tmp_path / "run.h5")
    optimize(timed, out, pop_size=16, n_gen=2, seed=3, progress=False)
    optimize(timed, out, pop_size=16, n_gen=3, seed=3, progress=False)
    again = str(tmp_path / "again.h5")
    optimize(timed, again, pop_size=16, n_gen=3, seed=3, progress=False)
    with h5py.File(out) as f, h5py.File(again) as g:
        np.testing.assert_array_equal(f["X"][...], g["X"][...])
    with h5py.File(out) as f:
        X, flags, when = f["X"][...], f["flags"][...], f["failed_at"]
        assert when.shape == (3, 16) and when.attrs["units"] == "L/U_c"
        when = when[...]
    assert flags.sum() > 0
    np.testing.assert_array_equal(when[flags != 0], 10.0 * X[..., 0][flags != 0])
    assert np.isnan(when[flags == 0]).all()
    listed = load_failures(out)                    # what `fishjax report` prints of them
    assert len(listed) == flags.sum() and listed[0]["reason"] == "non-finite value"
    assert all(d["t"] == 10.0 * X[d["generation"], d["genome"], 0] for d in listed)


class Interrupt(Exception):
    pass


def test_an_interrupted_generation_keeps_its_finished_batches(tmp_path):
    """An evaluator that reports its batches (of 3 genomes; 14 a generation, so the last
    batch holds 2; members whose first gain is above 0.35 fail) is stopped after the second batch of generation 2: the file keeps the
    two generations and those two batches, the resumed run evaluates only the other 8
    genomes (cut into the same batches), and the log is the uninterrupted run's, bit for
    bit, failure times included."""
    calls = []

    def streaming(X, done=None):
        X = np.asarray(X)
        calls.append(X)
        F, _ = surrogate(X)
        flags = (X[:, 0] > 0.35).astype(np.int32)             # as in the test above
        F, when = np.where(flags[:, None] != 0, 1e6, F), np.where(flags != 0, 10.0 * X[:, 0], np.nan)
        start = 0
        for B in batches(X, 3):
            rows = np.arange(start, start + len(B))
            done(Batch(rows, F[rows], flags[rows], when[rows]))
            start += len(B)
            if len(calls) == 3 and streaming.stop_after == start:     # in generation 2
                raise Interrupt
        streaming.last_failed_at = when
        return F, flags

    out, ref = str(tmp_path / "run.h5"), str(tmp_path / "ref.h5")
    streaming.stop_after = None
    optimize(streaming, ref, pop_size=14, n_gen=4, seed=2, progress=False)
    calls.clear()
    streaming.stop_after = 6
    with pytest.raises(Interrupt):
        optimize(streaming, out, pop_size=14, n_gen=4, seed=2, progress=False)
    with h5py.File(out) as f:
        assert f.attrs["complete"] == 2 and f["partial"].attrs["generation"] == 2
        np.testing.assert_array_equal(f["partial/finished"][...], np.arange(14) < 6)
    assert progress(out) == "2 complete generations of 14 genomes; 6 of generation 2 kept"
    interrupted = calls[-1]
    streaming.stop_after = None
    calls.clear()
    optimize(streaming, out, pop_size=14, n_gen=4, seed=2, progress=False)
    assert [len(X) for X in calls] == [8, 14]             # the rest of generation 2, then 3
    np.testing.assert_array_equal(calls[0], interrupted[6:])
    with h5py.File(out) as a, h5py.File(ref) as b:
        assert a.attrs["complete"] == b.attrs["complete"] == 4 and "partial" not in a
        for name in ("X", "F", "flags", "failed_at"):
            np.testing.assert_array_equal(a[name][...], b[name][...])
        assert np.isfinite(a["failed_at"][...]).any()


def test_a_report_of_a_run_with_no_complete_generation_says_where_it_stands(tmp_path):
    from fishjax.optimize import RunLog
    from fishjax.report import summarize

    out = str(tmp_path / "run.h5")
    log = RunLog(out, {"scene": "x"}, pop_size=4)
    X = np.full((4, 6), 0.01)
    log.save_batch(X, np.arange(2), np.ones((2, 3)), np.zeros(2), np.full(2, np.nan), None, 5.0)
    with pytest.raises(ValueError, match="no complete generation yet .0 complete generations "
                                         "of 4 genomes; 2 of generation 0 kept"):
        summarize(out)


SCRIPT = textwrap.dedent("""
    import sys, time, numpy as np
    sys.path.insert(0, {tests!r})
    from test_optimize import surrogate
    from fishjax.optimize import optimize
    def slow(X):
        time.sleep(0.4)
        F, flags = surrogate(X)
        with open({calls!r}, "a") as f:
            f.write(f"{{X[0, 0]!r}}\\n")
        return F, flags
    optimize(slow, {out!r}, pop_size=12, n_gen=8, seed=5, progress=False)
""")


@pytest.mark.slow
def test_resume_after_sigkill_loses_and_repeats_nothing(tmp_path):
    out, calls = str(tmp_path / "run.h5"), str(tmp_path / "calls.txt")
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(tests=os.path.dirname(__file__), calls=calls, out=out))
    proc = subprocess.Popen([sys.executable, str(script)])
    deadline = time.time() + 120
    while time.time() < deadline:           # kill during the evaluation of generation 4
        if os.path.exists(calls) and len(open(calls).read().splitlines()) >= 3:
            time.sleep(0.2)
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    with h5py.File(out) as f:
        killed_at = int(f.attrs["complete"])
    assert 2 <= killed_at < 8
    subprocess.run([sys.executable, str(script)], check=True, timeout=180)
    ref = str(tmp_path / "ref.h5")
    optimize(surrogate, ref, pop_size=12, n_gen=8, seed=5, progress=False)
    with h5py.File(out) as a, h5py.File(ref) as b:
        assert a.attrs["complete"] == b.attrs["complete"] == 8
        np.testing.assert_array_equal(a["X"][...], b["X"][...])
        np.testing.assert_array_equal(a["F"][...], b["F"][...])
    # every logged generation was evaluated once; only the interrupted one was started twice
    evaluated = open(calls).read().splitlines()
    assert len(evaluated) in (8, 9)
    with h5py.File(out) as f:
        firsts = [repr(x) for x in f["X"][:, 0, 0]]
    assert sorted(set(evaluated)) == sorted(set(firsts))


def test_a_run_logged_by_another_numpy_resumes_from_its_logged_genomes(tmp_path):
    """The genomes pymoo regenerates on resume may differ from the logged ones in their
    last bits (another NumPy build: 7e-18 measured on a study file): such a file resumes,
    and continues from the logged genomes exactly (the same run as one never stopped
    from those genomes); a file whose genomes differ by more is refused, untouched."""
    from fishjax.optimize import DEFAULT_LOWER, DEFAULT_UPPER, REPLAY_ATOL

    out = str(tmp_path / "run.h5")
    optimize(surrogate, out, pop_size=12, n_gen=2, seed=3, progress=False)
    with h5py.File(out, "a") as f:
        X = f["X"][...]
        f["X"][1] = np.nextafter(X[1], np.inf)               # one ulp off, generation 1
        nudged = f["X"][...]
    optimize(surrogate, out, pop_size=12, n_gen=3, seed=3, progress=False)
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["X"][:2], nudged)
        assert int(f.attrs["complete"]) == 3
    with h5py.File(out, "a") as f:
        f["X"][1, 0, 0] += 1e3 * REPLAY_ATOL * (DEFAULT_UPPER[0] - DEFAULT_LOWER[0])
        before = f["X"][...]
    with pytest.raises(ValueError, match="generation 1 does not replay"):
        optimize(surrogate, out, pop_size=12, n_gen=4, seed=3, progress=False)
    with h5py.File(out) as f:
        np.testing.assert_array_equal(f["X"][...], before)
        assert int(f.attrs["complete"]) == 3


def test_an_interrupted_generation_logged_by_another_numpy_resumes_from_its_kept_genomes(
        tmp_path):
    """As for logged generations (above), for an interrupted one: kept genomes one ulp from
    pymoo's regenerated ones (2e-16 measured on a study's file after a reinstall) are those
    the rest of the generation and its log use; kept genomes farther off are refused and
    the file is left untouched."""
    from fishjax.optimize import REPLAY_ATOL

    calls = []

    def streaming(X, done=None):
        X = np.asarray(X)
        calls.append(X)
        F, flags = surrogate(X)
        done(Batch(np.arange(3), F[:3], flags[:3], np.full(3, np.nan)))
        if streaming.stop and len(calls) == 2:          # after generation 1's first batch
            raise Interrupt
        return F, flags

    def interrupted(name, nudge):
        out = str(tmp_path / name)
        calls.clear()
        streaming.stop = True
        with pytest.raises(Interrupt):
            optimize(streaming, out, pop_size=12, n_gen=3, seed=5, progress=False)
        with h5py.File(out, "a") as f:
            f["partial/X"][...] = nudge(f["partial/X"][...])
            return out, f["partial/X"][...]

    out, kept = interrupted("ulp.h5", lambda X: np.nextafter(X, np.inf))
    streaming.stop = False
    calls.clear()
    optimize(streaming, out, pop_size=12, n_gen=3, seed=5, progress=False)
    np.testing.assert_array_equal(calls[0], kept[3:])    # the rest of generation 1, kept X
    with h5py.File(out) as f:
        assert int(f.attrs["complete"]) == 3 and "partial" not in f
        np.testing.assert_array_equal(f["X"][1], kept)
    span = HI - LO
    out, kept = interrupted("far.h5", lambda X: X + 1e3 * REPLAY_ATOL * span)
    streaming.stop = False
    with pytest.raises(ValueError, match="interrupted generation 1 does not replay"):
        optimize(streaming, out, pop_size=12, n_gen=3, seed=5, progress=False)
    with h5py.File(out) as f:
        assert int(f.attrs["complete"]) == 1
        np.testing.assert_array_equal(f["partial/X"][...], kept)


def test_a_run_file_older_than_a_setting_resumes_only_at_the_value_it_had_then(tmp_path):
    out = str(tmp_path / "run.h5")
    optimize(surrogate, out, pop_size=12, n_gen=1, seed=1, config={"target": "straight"},
             progress=False)
    with pytest.raises(ValueError, match="different configuration .*'lag'"):
        optimize(surrogate, out, pop_size=12, n_gen=2, seed=1,
                 config={"target": "straight", "lag": 0.0}, progress=False)
    with pytest.raises(ValueError, match="different configuration .*'lag'"):
        optimize(surrogate, out, pop_size=12, n_gen=2, seed=1,
                 config={"target": "straight", "lag": 0.1}, progress=False,
                 before={"lag": 0.0})
    optimize(surrogate, out, pop_size=12, n_gen=2, seed=1,
             config={"target": "straight", "lag": 0.0}, progress=False, before={"lag": 0.0})
    with h5py.File(out) as f:
        assert int(f.attrs["complete"]) == 2
        assert json.loads(f.attrs["config_json"]).get("lag") is None     # the file as written


def _digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_mismatched_or_corrupt_run_files_are_refused_and_untouched(tmp_path):
    out = str(tmp_path / "run.h5")
    optimize(surrogate, out, pop_size=12, n_gen=2, seed=1, config={"target": "straight"},
             progress=False)
    before = _digest(out)
    with pytest.raises(ValueError, match="different configuration .*'target'.* left untouched"):
        optimize(surrogate, out, pop_size=12, n_gen=3, seed=1, config={"target": "sinusoidal"},
                 progress=False)
    with pytest.raises(ValueError, match="different configuration .*'seed'"):
        optimize(surrogate, out, pop_size=12, n_gen=3, seed=2, config={"target": "straight"},
                 progress=False)
    assert _digest(out) == before
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(ValueError, match="not a readable fishjax run file"):
        optimize(surrogate, str(bad), pop_size=12, n_gen=2, progress=False)
    assert bad.read_bytes() == b"not an hdf5 file at all"
    with pytest.raises(ValueError, match="gain bounds"):
        optimize(surrogate, str(tmp_path / "x.h5"), lower=HI, upper=LO, progress=False)


@pytest.mark.slow
def test_cli_optimize_end_to_end_on_a_tiny_scene(tmp_path, capsys):
    import json

    out = str(tmp_path / "run.h5")
    # the h = 0.05 body's run (H005_RUN), which 16 cells per length resolve better than the
    # default h = 0.025 body's
    args = ["optimize", "--preset", "quick", "--out", out, "--pop-size", "4", "--n-gen", "2",
            "--t-end", "0.06", "--cells-per-length", "16", "--box", "2", "1", "--dtype",
            "float64", "--thickness", "0.05", "--kernel", "peskin4", "--coupling-stride", "1",
            "1", "--no-jump-correction", "--alpha-max", "0.25", "--target-speed", "0.2",
            "--no-progress"]
    assert main(args) == 0
    stdout = capsys.readouterr().out.strip().splitlines()
    assert len(stdout) == 1                          # only the result: notices go to stderr
    res = json.loads(stdout[0])
    assert res["final_population"] == 4 and res["infeasible"] == 0
    with h5py.File(out) as f:
        assert f.attrs["complete"] == 2
        cfg = json.loads(f.attrs["config_json"])
        assert cfg["preset"] == "quick" and cfg["t_end"] == 0.06 and cfg["pop_size"] == 4
        F = f["F"][...]
        assert json.loads(f["F"].attrs["columns"]) == ["tracking_error", "cost_of_transport",
                                                       "strain_energy"]
        assert [d.label for d in f["X"].dims] == ["generation", "genome", "gain"]
        assert "kp_position" in f["X"].attrs["columns"] and "units" in f["flags"].attrs
    assert np.all(np.isfinite(F)) and np.all(F[..., 0] > 0.5)      # about the 1 L offset
    # rerunning the same command resumes a finished run at once; other settings are refused
    assert main(args) == 0
    capsys.readouterr()
    assert main(args[:-1] + ["--seed", "9", "--no-progress"]) == 2
    capsys.readouterr()
    # the report re-simulates the two controllers of [S] Fig. 5 with the run's configuration
    assert main(["report", out, "--trajectories"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert os.path.getsize(rep["files"]["trajectories"]) > 5000
    # gradient refinement of the front, appended to the run file, resumable, in the report
    assert main(["refine", out, "--learning-rate", "-1"]) == 2       # refused before compiling
    assert "learning_rate must be > 0" in capsys.readouterr().err
    refine = ["refine", out, "--steps", "1", "--no-progress"]
    assert main(refine) == 0
    ref = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    with h5py.File(out) as f:
        g = f["refine"]
        assert g.attrs["complete"] == 2 and g["J"].shape == (2, ref["members"], 3, 6)
        assert [d.label for d in g["J"].dims] == ["generation", "genome", "objective", "gain"]
        np.testing.assert_allclose(g["F"][0], F.reshape(-1, 3)[json.loads(
            g.attrs["config_json"])["members"]], rtol=1e-12)     # the front, re-evaluated
    assert main(refine) == 0 and json.loads(capsys.readouterr().out)["members"] == ref["members"]
    assert main(["report", out]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rep["refined"]["members"] == ref["members"] and rep["refined"]["steps_logged"] == 1
    # the front re-evaluated at the run's own dt gives the logged objectives; at dt / 2 it is
    # logged in its own group, read back on a rerun, and summarised in the report
    assert main(["verify", out, "--dt-factor", "0"]) == 2              # refused before running
    assert "dt_factor must be a finite number > 0" in capsys.readouterr().err
    assert main(["verify", out, "--dt-factor", "1", "--no-progress"]) == 0
    same = json.loads(capsys.readouterr().out)
    assert same["dt"] == same["run_dt"] and len(same["members"]) == ref["members"]
    np.testing.assert_allclose(same["F"], same["F_run"], rtol=1e-12)
    assert same["agreement"]["median_ratio"]["e"] == pytest.approx(1.0, rel=1e-12)
    half = ["verify", out, "--dt-factor", "2", "--count", "2", "--no-progress"]
    assert main(half) == 0
    ver = json.loads(capsys.readouterr().out)
    assert ver["dt"] == pytest.approx(ver["run_dt"] / 2, rel=1e-12) and len(ver["members"]) == 2
    assert ver["flagged"] == 0 and np.all(np.isfinite(ver["F"]))
    with h5py.File(out) as f:
        assert f[ver["group"]].attrs["complete"] == 1 and f[ver["group"]]["F"].shape == (1, 2, 3)
    assert main(half) == 0                       # read back, not run again: the same numbers
    again = json.loads(capsys.readouterr().out)
    assert again["F"] == ver["F"] and again["wall_s"] == ver["wall_s"]
    assert main(half[:-2] + ["3", "--no-progress"]) == 2     # other members, same group
    assert "holds a verification of other members" in capsys.readouterr().err
    assert main(["report", out]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert [v["group"] for v in rep["verified"]] == sorted([same["group"], ver["group"]])


def test_agreement_ranks_and_fronts_of_a_re_evaluation():
    from fishjax.verification import agreement, pick_members

    F0 = np.array([[1.0, 3.0, 2.0], [2.0, 1.0, 3.0], [3.0, 2.0, 1.0], [4.0, 4.0, 4.0]])
    # e doubled and its two smallest swapped, C_ot and E unchanged; the fourth dominated
    F = F0 * [2.0, 1.0, 1.0]
    F[[0, 1], 0] = F[[1, 0], 0]
    a = agreement(F0, np.zeros(4), F, np.zeros(4))
    assert a["healthy_in_both"] == 4 and a["front_sizes"] == [3, 3] and a["front_shared"] == 3
    assert a["median_ratio"] == {"e": 2.0, "C_ot": 1.0, "E": 1.0}    # ratios 4, 1, 2, 2
    assert a["spearman"]["e"] == pytest.approx(0.8) and a["spearman"]["E"] == 1.0
    # a member flagged in either is left out; below 3 left, only the count
    b = agreement(F0, [0, 0, 0, 1], F, [0, 0, 0, 0])
    assert b["healthy_in_both"] == 3 and b["spearman"]["C_ot"] == 1.0
    assert agreement(F0, [0, 0, 1, 1], F, np.zeros(4)) == {"healthy_in_both": 2}
    # the lowest e, C_ot and E first, then by e
    assert pick_members(F0).tolist() == [0, 1, 2, 3]
    assert pick_members(F0[::-1]).tolist() == [3, 2, 1, 0]
    assert pick_members(F0[[3, 1, 0, 2]], 2).tolist() == [2, 1]


def test_report_figures_and_correlations(tmp_path, capsys):
    import json

    from fishjax.optimize import non_dominated
    out = str(tmp_path / "run.h5")
    optimize(surrogate, out, pop_size=16, n_gen=5, seed=2, progress=False)
    assert main(["report", out, "--out", str(tmp_path / "rep")]) == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for name in ("pareto", "correlations", "kp_vs_error"):
        assert os.path.getsize(s["files"][name]) > 5000
    # summary.json names its figures relative to its own folder, so the folder can move
    stored = json.load(open(tmp_path / "rep" / "summary.json"))["files"]
    assert stored == {k: os.path.basename(v) for k, v in s["files"].items()}
    assert all((tmp_path / "rep" / name).exists() for name in stored.values())
    assert s["evaluated"] == 80 and s["non_dominated"] >= 5
    # what the figures draw: every non-dominated point on each of the 4 Pareto panels and
    # on k_p against e; the bars are the summary's correlations, front then all genomes
    nd = s["non_dominated"]
    assert s["drawn"]["pareto"] == [nd] * 4 and s["drawn"]["kp_vs_error"] == nd
    keys = ("error_cot", "error_energy", "cot_energy")
    np.testing.assert_allclose(s["drawn"]["correlations"],
                               [s["pearson"][k] for k in keys] + [s["pearson_all"][k] for k in keys])
    assert all(-1 <= v <= 1 for v in s["pearson"].values())
    for k in keys:          # each correlation inside its own interval, of the front's size
        lo, hi = s["pearson_ci"][k]
        assert lo <= s["pearson"][k] <= hi and s["pearson_n"] >= 3
    F = np.array([[1, 2, 3], [2, 1, 3], [2, 2, 4], [1, 2, 3.5]])
    assert list(non_dominated(F)) == [True, True, False, False]
    assert main(["report", str(tmp_path / "missing.h5")]) == 2


def test_correlation_interval_covers_the_true_correlation_at_its_level():
    """Fisher's 95% interval: r = 0 of 28 pairs gives +-tanh(1.96 / 5); over 4000 seeded
    samples of 20 bivariate normal pairs with rho = 0.6 it covers rho 95% of the time
    (within three binomial standard errors); undefined for n < 4."""
    from fishjax.report import correlation_interval

    half = np.tanh(1.959964 / 5)
    np.testing.assert_allclose(correlation_interval(0.0, 28), [-half, half], rtol=1e-12)
    rng = np.random.default_rng(0)
    rho, n, trials = 0.6, 20, 4000
    cov = [[1, rho], [rho, 1]]
    hits = 0
    for _ in range(trials):
        a, b = rng.multivariate_normal([0, 0], cov, n).T
        lo, hi = correlation_interval(np.corrcoef(a, b)[0, 1], n)
        hits += lo <= rho <= hi
    assert abs(hits / trials - 0.95) < 3 * np.sqrt(0.95 * 0.05 / trials), hits / trials
    assert np.isnan(correlation_interval(0.5, 3)).all()


def test_still_error_is_the_error_of_a_swimmer_that_stays_put():
    from fishjax.tracking import tracking_setup
    from fishjax.report import still_error
    t = np.arange(100) * 0.01
    cfg = tracking_setup("quick", t_end=1.0, target_speed=0.2)
    assert still_error(cfg) == pytest.approx(np.mean(1 + 0.2 * t), rel=1e-12)
    cfg = tracking_setup("quick", t_end=1.0, target="sinusoidal", target_speed=0.04,
                         target_amplitude=0.4, target_offset=[0.2, 0.0])
    r = np.stack([0.2 + 0.04 * t, 0.4 * np.sin(0.05 * np.pi * t)], 1)
    ref = np.mean(np.linalg.norm(r, axis=1) + np.abs(np.arctan2(r[:, 1], r[:, 0])))
    assert still_error(cfg) == pytest.approx(ref, rel=1e-12)
    assert still_error({"pop_size": 8}) is None


@pytest.mark.parametrize("argv,message", [
    (["--pop-size", "0"], "pop_size must be >= 3; got 0"),
    (["--pop-size", "-4"], "pop_size must be >= 3; got -4"),
    (["--n-gen", "0"], "n_gen must be >= 1; got 0"),
    (["--dtype", "float16"], "dtype must be one of ('float32', 'float64'); got 'float16'"),
    (["--dt", "0.1"], "dt = 0.1 is above the estimated stable limit"),
    (["--target-speed", "-1e-2"], "target_speed must be >= 0; got -0.01"),
    (["--kernel", "peskin"], "kernel must be one of ('bilinear', 'roma3', 'peskin4'); got 'peskin'"),
    (["--config", "TYPO.toml"], "unknown: 'popsize' (did you mean 'pop_size'?)"),
    (["--workers", "1", "--scheduler", "tcp://host:8786"], "--workers and --scheduler choose two ways"),
    (["--workers", "0"], "workers must be an integer >= 1"),
    (["--batch", "0"], "batch must be >= 1; got 0"),
    (["--vectorize", "-1"], "vectorize must be >= 0; got -1"),
    (["--thickness", "1.5"], "thickness must be in (0, 1); got 1.5"),
    (["--coupling-stride", "0", "2"], "coupling_stride must be two integers >= 1"),
    (["--coupling-stride", "2", "2", "--solid-update", "explicit"],
     "coupling_stride must be 1 1 unless solid_update is implicit"),
])
def test_optimize_refuses_what_it_cannot_run_before_starting(tmp_path, capsys, argv, message):
    (tmp_path / "TYPO.toml").write_text("popsize = 8\n")
    argv = [str(tmp_path / a) if a == "TYPO.toml" else a for a in argv]
    out = tmp_path / "run.h5"
    t0 = time.time()
    assert main(["optimize", "--preset", "quick", "--out", str(out)] + argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("fishjax optimize: ") and message in err, err
    assert not out.exists() and time.time() - t0 < 15          # no worker started, nothing run


def test_tracking_scene_carries_the_body_and_the_coupling_of_its_settings():
    """thickness, kernel, coupling_stride and jump_correction reach the closed-loop swimmer:
    by default the calibrated body of docs/free_swimming.md (h = 0.025, bilinear, stride
    2 x 2, jump-corrected; the quick preset at h_E = 1/128, the study and paper presets at
    1/192), with H005_RUN the h = 0.05 body coupled at every node by Peskin-4 at 1/64."""
    from fishjax.kernels import Bilinear, Peskin4
    from fishjax.tracking import H005_RUN, PRESETS, tracking_scene, tracking_setup

    assert {p: PRESETS[p]["cells_per_length"] for p in PRESETS} == {
        "quick": 128, "study": 192, "paper": 192}
    # the 8 genomes of quick and study in two batches: one per worker on a 2-core machine
    assert [tracking_setup(p)["batch"] for p in ("quick", "study", "paper")] == [4, 4, 8]
    scene, dt = tracking_scene(tracking_setup("quick", dt=2.5e-4))
    swimmer = scene.swimmer
    assert swimmer.mesh.geometry.thickness == 0.025 and swimmer.coupling_stride == (2, 2)
    assert isinstance(swimmer.kernel, Bilinear) and swimmer.flow.grid.nx == 384
    assert swimmer.jump_correction is True
    assert scene.controller.alpha_max == 0.2 and scene.target.speed == 0.1
    index, area = swimmer.coupling_points()
    assert len(index) < swimmer.mesh.n_nodes / 2
    assert area.sum() == pytest.approx(0.025 * swimmer.mesh.geometry.length, rel=1e-9)
    assert dt == pytest.approx(2.5e-4)
    old, _ = tracking_scene(tracking_setup("quick", **H005_RUN))
    assert old.swimmer.mesh.geometry.thickness == 0.05 and isinstance(old.swimmer.kernel, Peskin4)
    assert old.swimmer.coupling_points()[0] is None and old.swimmer.flow.grid.nx == 192
    assert old.swimmer.jump_correction is False
    assert old.controller.alpha_max == 0.25 and old.target.speed == 0.2


def test_a_stored_time_step_gives_its_run_the_same_steps_per_control_interval():
    """A run stores dt = dt_c / n; replayed from the file, the scene takes n steps a
    control interval again, not n + 1, though dt_c / (dt_c / n) rounds above n (n = 27 and
    53 in float64; with JAX's 64-bit mode off dt is float32, and the converged-v0.1
    study's 69 replayed as 70 and ran a different trajectory)."""
    from fishjax.tracking import tracking_scene, tracking_setup

    for n in (23, 27, 40, 53, 69):
        scene, dt = tracking_scene(tracking_setup("quick", dt=0.01 / n, dtype="float32"))
        assert scene.steps_per_control == n and dt == 0.01 / n
    # a dt that does not divide the interval is still lowered to the next whole number
    scene, dt = tracking_scene(tracking_setup("quick", dt=0.01 / 69.5, dtype="float32"))
    assert scene.steps_per_control == 70 and dt == pytest.approx(0.01 / 70, rel=1e-12)


def test_calibrated_tracking_config_is_a_valid_run_of_the_calibrated_body():
    """benchmarks/configs/seed_calibrated_tracking.toml (`fishjax optimize --config`, the
    tracking study's calibrated-v0.1 scene) names only optimisation settings, passes the
    checks and describes the calibrated body of seed_calibrated.toml on the unscaled
    v = 0.1 target."""
    import tomllib

    from fishjax.tracking import tracking_setup

    folder = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "configs")
    with open(os.path.join(folder, "seed_calibrated_tracking.toml"), "rb") as f:
        values = tomllib.load(f)
    with open(os.path.join(folder, "seed_calibrated.toml"), "rb") as f:
        body = tomllib.load(f)
    cfg = tracking_setup("study", **values)
    for key in ("thickness", "cells_per_length", "coupling_stride", "kernel", "dt", "re", "G",
                "K0"):
        assert cfg[key] == body[key], key
    assert cfg["target_speed"] == 0.1 and cfg["target_offset"] == [1.0, 0.0]


def test_run_setup_gives_a_file_older_than_a_setting_the_run_it_made(tmp_path):
    """A run file written before `thickness`, `coupling_stride`, `jump_correction` and
    `vectorize` were settings (the reduced study's, of the h = 0.05 body at every node by
    the kernel's constraint, each batch one vmapped call) comes back from `run_setup` as
    the run it made, not with today's defaults (the calibrated body at stride 2 x 2,
    jump-corrected, on a CPU each genome alone), as the report's re-simulation and the
    study's table need."""
    from fishjax.tracking import H005_RUN, run_setup, tracking_setup

    cfg = tracking_setup("quick", **{**H005_RUN, "target_speed": 0.04}, t_end=2.0, vectorize=0)
    old = {k: v for k, v in cfg.items()
           if k not in ("thickness", "coupling_stride", "jump_correction", "vectorize")}
    out = str(tmp_path / "old.h5")
    optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=1, seed=0, progress=False,
             config=old)
    assert run_setup(out) == cfg
    assert tracking_setup("quick")["thickness"] == 0.025
    assert tracking_setup("quick")["jump_correction"] is True
    assert run_setup(out, thickness=0.025)["thickness"] == 0.025


def test_a_file_older_than_vectorize_resumes_with_the_default_settings(tmp_path):
    """Resuming a run file written before `vectorize` existed with today's defaults
    (`vectorize` left to the backend) continues it as it ran, each batch one vmapped call,
    where the run log refused it before; a `vectorize` asked for explicitly that differs
    from the file's is still refused."""
    from fishjax.tracking import resume_setup, tracking_setup

    cfg = tracking_setup("quick", t_end=2.0)
    old = {k: v for k, v in {**cfg, "vectorize": 0}.items() if k != "vectorize"}
    out = str(tmp_path / "old.h5")
    optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=1, seed=0, progress=False,
             config=old)
    assert cfg["vectorize"] is None
    with pytest.raises(ValueError, match=r"differs in \['vectorize'\]"):
        optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=2, seed=0, progress=False,
                 config=cfg, before=BEFORE_SETTING)
    resumed = resume_setup(out, cfg)
    assert resumed["vectorize"] == 0 and {**resumed, "vectorize": None} == cfg
    X, F, _ = optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=2, seed=0,
                       progress=False, config=resumed, before=BEFORE_SETTING)
    with h5py.File(out, "r") as f:
        assert int(f.attrs["complete"]) == 2
    with pytest.raises(ValueError, match=r"differs in \['vectorize'\]"):
        optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=3, seed=0, progress=False,
                 config=resume_setup(out, {**cfg, "vectorize": 1}), before=BEFORE_SETTING)
    assert resume_setup(str(tmp_path / "new.h5"), cfg) == cfg


def test_a_run_at_the_default_dt_resumes_at_its_own_after_the_default_changed(tmp_path):
    """A run file stores the dt its run used; resumed with dt left to the default (None),
    the run takes the file's dt instead of today's default (and is not refused for the
    difference); a dt given explicitly that differs is refused."""
    from fishjax.tracking import resume_setup, tracking_setup

    cfg = tracking_setup("quick", t_end=2.0, vectorize=1)
    out = str(tmp_path / "run.h5")
    optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=1, seed=0, progress=False,
             config={**cfg, "dt": 2.5e-4})
    assert cfg["dt"] is None
    resumed = resume_setup(out, cfg)
    assert resumed == {**cfg, "dt": 2.5e-4}
    optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=2, seed=0, progress=False,
             config=resumed)
    with pytest.raises(ValueError, match=r"differs in \['dt'\]"):
        optimize(surrogate, out, pop_size=cfg["pop_size"], n_gen=3, seed=0, progress=False,
                 config=resume_setup(out, {**cfg, "dt": 4e-4}))
