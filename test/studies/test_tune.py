"""blf-tune (blf_core.studies.tune): the constrained Optuna study over the gains, on small studies.

A study of a few short trials runs in seconds; what is asserted is how trials are scored and
constrained, that the study resumes and that its outputs say what they claim, not how good the
gains found are (that is a figure of docs/PERFORMANCE.md)."""

import csv
import json
import pathlib

import numpy as np
import pytest

from blf_core.control import checker
from blf_core.studies import tune
from blf_core.scenario.config import load_scenario
from blf_core.model.dynamics import ParamArrays, rotor_thrusts
from blf_core.engine import run

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed.yaml"
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]


def test_rotor_thrusts_invert_the_mixer():
    """Random rotor thrusts -> inputs by the mixer of dynamics.relative_rotor_speed -> back."""
    p = load_scenario(S1).params[0]
    kf, kd, arm = p.lift_coefficient, p.drag_coefficient, p.arm
    f = np.random.default_rng(0).uniform(0.5, 6.0, (20, 4))
    u = np.stack(
        [
            f.sum(1),
            arm * (f[:, 3] - f[:, 1]),
            arm * (f[:, 2] - f[:, 0]),
            kd / kf * (f[:, 0] - f[:, 1] + f[:, 2] - f[:, 3]),
        ],
        1,
    )
    np.testing.assert_allclose(rotor_thrusts(u, kf, kd, arm), f, rtol=1e-12, atol=1e-12)
    hover = rotor_thrusts([[p.mass * 9.81, 0, 0, 0]], kf, kd, arm)
    np.testing.assert_allclose(hover, p.mass * 9.81 / 4)


def test_a_range_is_parsed_and_a_bad_one_refused():
    gains = load_scenario(S1).gains
    space = tune.search_space(gains, ["k2=1:20:log", "ke3=0.1:0.3"])
    assert space["k2"] == (1.0, 20.0, True) and space["ke3"] == (0.1, 0.3, False)
    assert space["kb5"] == (tune.KB5_LOW, gains.max_tilt, False) and space["k1"] == tune.DEFAULT_SPACE["k1"]
    for bad, needle in (
        ("k9=1:2", "NAME one of"),
        ("k2=2:1", "0 < LO < HI"),
        ("k2=1:2:lin", "LO:HI:log"),
        ("kb5=0.1:0.9", "tilt limit"),
    ):
        with pytest.raises(tune.BlfError, match=needle):
            tune.search_space(gains, [bad])


def test_the_score_of_a_run_is_its_metrics_and_rotor_thrusts(tmp_path):
    """The hand-found converging gains on scenario 1 (15 s): settled, every constraint met; the
    objectives are the run's settling time, torque effort and torque peak; the rotor extremes
    are those of the record's inputs through the mixer."""
    scn = load_scenario(S1, TUNED + ["horizon=15"])
    m = run(scn, tmp_path / "r", progress=False, log=lambda s: None)
    obj, cons, met = tune.score(scn, m, 0.05, 7.2)
    assert obj["settling"] == m["settling_time_s"]["max"] and met["completed"]
    effort = sum(m["controls"][k]["effort"]["mean"] for k in ("tau_phi", "tau_theta", "tau_psi"))
    assert obj["effort"] == pytest.approx(effort)
    assert obj["peak"] == max(m["torque_norm_N_m"]["peak"]["per_agent"].values())
    d = np.genfromtxt(tmp_path / "r" / "timeseries.csv", delimiter=",", names=True)
    pa = ParamArrays(scn.params)
    f = np.concatenate(
        [
            rotor_thrusts(
                np.stack([d[f"{c}_{a}"] for c in ("u1", "tau_phi", "tau_theta", "tau_psi")], 1),
                pa.kf[i],
                pa.kd[i],
                pa.arm[i],
            )
            for i, a in enumerate(scn.graph.agent_ids)
        ]
    )
    assert met["rotor_max_N"] == pytest.approx(f.max()) and met["rotor_min_N"] == pytest.approx(f.min())
    assert cons["completed"] == 0 and cons["safety"] < 0 and cons["rotors"] < 0
    # a rotor limit below the peak thrust is a violation of exactly the excess
    _, cons2, _ = tune.score(scn, m, 0.05, f.max() / 1.1)
    assert cons2["rotors"] == pytest.approx(0.1)


def test_an_unsettled_run_scores_by_its_remaining_error():
    scn = load_scenario(S1, ["horizon=5"])
    m = {"completed": True, "settling_time_s": {"max": None}, "steady_state_error_m": {"mean": 0.1}}
    tol = scn.metrics["settling_tolerance"]
    assert tol == 0.05
    obj, *_ = _score_without_record(scn, m)
    assert obj["settling"] == pytest.approx(5 * (1 + 0.1 / 0.05))


def _score_without_record(scn, m, tmp=None):
    import tempfile

    d = pathlib.Path(tempfile.mkdtemp())
    cols = ["t"] + [f"{c}_{a}" for a in scn.graph.agent_ids for c in ("u1", "tau_phi", "tau_theta", "tau_psi")]
    (d / "timeseries.csv").write_text(",".join(cols) + "\n" + ",".join(["0"] + ["14.4", "0", "0", "0"] * scn.n) + "\n")
    return tune.score(scn, m, 0.05, 7.2)


@pytest.mark.parametrize("smallest", ["ab1_est", "ae3", "ab5_est"])
def test_the_safety_constraint_is_the_smallest_margin_over_its_barrier_squared(smallest):
    """Every true and estimated margin is divided by its barrier squared (kb1 = 10, ke3 = 0.14,
    kb5 = 0.45 here: none 1, so a slip in a power shows); the safety constraint is the required
    fraction less the smallest of them, whichever margin it is."""
    scn = load_scenario(S1, TUNED + ["horizon=5"])
    g = scn.gains
    bound = {"ab1": g.kb1, "ae1": g.ke1, "ab3": g.kb3, "ae3": g.ke3, "ab5": g.kb5}
    mins = {}
    for k, b in bound.items():
        mins[k] = 0.9 * b * b
        mins[k + "_est"] = 0.8 * b * b
    mins[smallest] = 0.3 * bound[smallest.split("_")[0]] ** 2
    m = {"completed": True, "settling_time_s": {"max": 2.0}, "min_barrier_margin": mins}
    _, cons, _ = _score_without_record(scn, m)
    assert cons["safety"] == pytest.approx(0.05 - 0.3, rel=1e-12)


def test_t0_violation_is_negative_only_when_every_condition_holds():
    ok = checker.check(load_scenario(S1, TUNED))
    assert tune.t0_violation(ok) < 0
    bad = checker.check(load_scenario(ROOT / "config" / "s1_printed_distributed.yaml"))  # the printed gains
    assert not checker.first_failure(ok) and checker.first_failure(bad)
    assert tune.t0_violation(bad) > 0


def _tune(out, *extra):
    return tune.main([str(S1), "--out", str(out), "--horizon", "8", "--seed", "3", "--no-progress", *extra])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("tune") / "s"
    rc = _tune(out, "--trials", "6", "--workers", "2", "--range", "kb5=0.3:0.5")
    return rc, out


def test_a_small_study_writes_its_trials_best_yaml_and_figure(study, capsys):
    rc, out = study
    assert rc == 0
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert len(rows) == 6 and {r["state"] for r in rows} == {"COMPLETE"}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trials"] == 6 and summary["objectives"] == ["settling", "effort", "peak"]
    assert (out / "pareto.png").stat().st_size > 10000
    feas = [r for r in rows if r["feasible"] == "True"]
    for r in rows:  # feasible iff every constraint <= 0
        assert (r["feasible"] == "True") == all(float(r[f"c_{k}"]) <= 0 for k in tune.CONSTRAINTS)
    assert feas, rows  # seeds 3 and 4 of the two workers: 3 of the 6 are feasible
    # best.yaml: the lexicographically best feasible trial, loadable, its gains commented
    best = min(feas, key=lambda r: [float(r[f"obj_{k}"]) for k in ("settling", "effort", "peak")])
    assert summary["best"]["number"] == int(best["number"])
    text = (out / "best.yaml").read_text()
    assert text.startswith("# Tuned by blf-tune:") and f"# blf-tune trial {best['number']}; was" in text
    scn = load_scenario(out / "best.yaml")
    for k in ("k1", "k2", "k3", "k4", "k5", "k6", "kb5"):
        assert getattr(scn.gains, k) == pytest.approx(float(best[k]), rel=1e-5)
    # and it runs as the trial did
    m = run(load_scenario(out / "best.yaml", ["horizon=8"]), out / "again", progress=False, log=lambda s: None)
    assert m["completed"] == (best["completed"] == "True")
    assert 0.3 <= scn.gains.kb5 <= 0.5


def test_a_study_goes_on_to_more_trials_only_with_resume(study, capsys):
    rc, out = study
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert _tune(out, "--trials", "8", "--range", "kb5=0.3:0.5") == 2
    err = capsys.readouterr().err
    assert "exists and is not empty" in err and "--resume" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before  # nothing touched
    assert _tune(out, "--trials", "8", "--range", "kb5=0.3:0.5", "--resume") == 0
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [int(r["number"]) for r in rows] == list(range(8))


def test_resuming_with_another_problem_is_refused(study, capsys):
    rc, out = study
    assert _tune(out, "--trials", "9", "--safety", "0.2", "--range", "kb5=0.3:0.5", "--resume") == 2
    err = capsys.readouterr().err
    assert "was started with other safety" in err and "Traceback" not in err


@pytest.mark.slow
def test_force_starts_a_new_study_in_place_of_the_old(tmp_path, capsys):
    out = tmp_path / "s"
    assert _tune(out, "--trials", "2", "--range", "kb5=0.3:0.5") == 0
    (out / "notes.txt").write_text("mine")
    assert _tune(out, "--trials", "1", "--safety", "0.2", "--range", "kb5=0.3:0.5", "--resume", "--force") == 2
    assert "give one" in capsys.readouterr().err
    assert _tune(out, "--trials", "1", "--safety", "0.2", "--range", "kb5=0.3:0.5", "--force") == 0
    rows = list(csv.DictReader(open(out / "trials.csv")))
    assert [int(r["number"]) for r in rows] == [0]  # the old study (2 trials) is gone
    assert json.loads((out / "summary.json").read_text())["safety"] == 0.2
    assert (out / "notes.txt").read_text() == "mine"  # what blf-tune did not write stays


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--trials", "0"], "--trials: 0 is less than 1"),
        (["--trials", "100001"], "--trials: 100001 is more than 100000"),
        (["--seed", str(2**63)], "--seed: 9223372036854775808 is more than 9223372036854775807"),
        (["--robust", "timing.mode=async", "--robust-seeds", "1001"], "--robust-seeds: 1001 is more than 1000"),
        (["--objectives", "settling,speed"], "--objectives"),
        (["--safety", "1.5"], "--safety: 1.5 is not in [0, 1)"),
        (["--max-rotor-thrust", "1"], "does not hold the hover thrust"),
        (["--range", "k2=5"], "NAME=LO:HI"),
        (["--storage", "nosuchdb://x"], "--storage 'nosuchdb://x': NoSuchModuleError"),
        (["--storage", "not a url"], "--storage 'not a url': ArgumentError"),
        (["--storage", "sqlite:////proc/blf/study.db"], "the folder /proc/blf does not exist"),
        (["--storage", "sqlite:////sys/study.db"], "cannot write /sys"),
        (["--storage", "sqlite:///:memory:"], "an SQLite study needs a file"),
        (["--storage", "postgresql://u@127.0.0.1:1/db"], "--storage 'postgresql://u@127.0.0.1:1/db': "),
    ],
)
def test_bad_options_are_refused_in_one_line_with_status_2(tmp_path, capsys, args, needle):
    assert _tune(tmp_path / "x", *args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()


def test_a_storage_folder_that_is_a_file_or_read_only_is_refused_before_out(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    for url, needle in (
        (f"sqlite:///{tmp_path}/f/study.db", "f is not a folder"),
        (f"sqlite:///{tmp_path}", "is not a file"),
    ):
        assert _tune(tmp_path / "x", "--storage", url) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
        assert not (tmp_path / "x").exists()
    # a storage that serves is taken: the check does not refuse what works
    tune.check_storage(f"sqlite:///{tmp_path}/ok.db")
    assert not (tmp_path / "ok.db").exists()


def test_a_non_empty_directory_without_a_study_is_refused(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("")
    assert _tune(tmp_path / "x", "--trials", "1") == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert _tune(tmp_path / "x", "--trials", "1", "--resume") == 2
    assert "holds no study.db" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == ["f"]


def test_a_realtime_scenario_and_an_out_under_a_file_are_refused(tmp_path, capsys):
    assert _tune(tmp_path / "x", "--trials", "1", "--set", "timing.mode=realtime") == 2
    assert "realtime runs only as ROS processes" in capsys.readouterr().err
    (tmp_path / "f").write_text("")
    assert _tune(tmp_path / "f" / "sub", "--trials", "1") == 2
    err = capsys.readouterr().err
    assert "--out" in err and "Traceback" not in err


ASYNC_FAULTS = [
    "--robust",
    "timing.mode=async",
    "--robust",
    "timing.loss=bernoulli:0.1",
    "--robust",
    "timing.delay=fixed:0.012",
    "--robust",
    "timing.jitter=0.002",
]
"""10 % Bernoulli loss, 12 ms delay, 2 ms jitter: the shipped tuned gains of scenario 1 cross a_b5
there within 1.4 s in seeds 0..2, the hand-found TUNED gains hold (docs/PERFORMANCE.md)."""


def _pinned(gains):
    """--range entries that pin every searched gain to within 1e-6 of *gains* (dict)."""
    out = []
    for k, v in gains.items():
        out += ["--range", f"{k}={v * (1 - 1e-6)!r}:{v * (1 + 1e-6)!r}"]
    return out


@pytest.mark.slow
def test_robust_runs_make_a_trial_infeasible_that_holds_only_in_the_lockstep(tmp_path, capsys):
    """The shipped tuned gains, pinned: the trial is feasible in the lockstep (c_completed,
    c_safety, c_rotors <= 0) but none of its 2 runs under the asynchronous faults completes:
    c_robust = 1, the trial is infeasible and no best.yaml is written."""
    tuned = load_scenario(ROOT / "config" / "s1_distributed_tuned.yaml").gains
    gains = {k: getattr(tuned, k) for k in ("k1", "k2", "k3", "k4", "k5", "k6", "kb5")}
    out = tmp_path / "s"
    assert _tune(out, "--trials", "1", "--robust-seeds", "2", *ASYNC_FAULTS, *_pinned(gains)) == 0
    (row,) = list(csv.DictReader(open(out / "trials.csv")))
    assert row["completed"] == "True" and all(float(row[f"c_{k}"]) <= 0 for k in ("completed", "safety", "rotors"))
    assert float(row["c_robust"]) >= 1.0 and row["feasible"] == "False"
    assert row["robust_completed"] == "0" and "a_b5" in row["robust_stop_reason"]
    assert not (out / "best.yaml").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["robust"] == {"overrides": ASYNC_FAULTS[1::2], "seeds": 2}
    assert "no feasible trial" in capsys.readouterr().out


@pytest.mark.slow
def test_robust_runs_keep_a_trial_feasible_that_holds_under_the_faults(tmp_path, capsys):
    """The hand-found gains, pinned: both robust runs complete with every margin above the
    safety fraction (c_robust = safety - their smallest margin fraction < 0); best.yaml says so."""
    base = load_scenario(S1).gains
    gains = {k: getattr(base, k) for k in ("k4", "k5", "k6")}
    gains.update({"kb5": 0.45, "k1": 1.0e-2, "k3": 1.0e-2, "k2": 5.0})
    out = tmp_path / "s"
    assert _tune(out, "--trials", "1", "--robust-seeds", "2", *ASYNC_FAULTS, *_pinned(gains)) == 0
    (row,) = list(csv.DictReader(open(out / "trials.csv")))
    assert row["feasible"] == "True" and row["robust_completed"] == "2"
    assert float(row["c_robust"]) == pytest.approx(0.05 - float(row["robust_min_margin_fraction"]))
    assert float(row["c_robust"]) < 0
    text = (out / "best.yaml").read_text()
    assert "# robust: 2 of 2 runs with timing.mode=async timing.loss=bernoulli:0.1" in text
    assert "2 of 2 --robust runs completed" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--robust", "timing.mode=realtime"], "--robust timing.mode=realtime"),
        (["--robust", "timing.mode=async", "--robust-seeds", "0"], "--robust-seeds: 0 is less than 1"),
        (["--robust", "timing.loss=often"], "--robust timing.loss=often: loss 'often'"),
        (["--robust", "timing.mode"], "--robust 'timing.mode': expected KEY=VALUE"),
        (["--robust", "gains.k1=0.1"], "--robust 'gains.k1=0.1': the gains are what the trials search"),
        (["--robust-seeds", "abc"], "--robust-seeds"),
        # the lockstep ignores every timing key but mode: a study under them would test nothing
        (["--robust", "timing.loss=bernoulli:0.1"], "--robust timing.loss: timing.mode is lockstep"),
        (
            ["--robust", "timing.delay=fixed:0.05", "--robust", "dt=0.005"],
            "--robust timing.delay: timing.mode is lockstep",
        ),
        (["--set", "timing.jitter=0.002"], "--set timing.jitter: timing.mode is lockstep"),
    ],
)
def test_bad_robust_options_are_refused_in_one_line_with_status_2(tmp_path, capsys, args, needle):
    assert _tune(tmp_path / "x", "--trials", "1", *args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists()


def test_robust_timing_keys_with_the_asynchronous_mode_are_taken(tmp_path):
    """The refusal above is of the lockstep only: with timing.mode=async given anywhere (--set or
    --robust, in either order) the same keys act and the options are accepted."""
    from blf_core.studies.tune import _parser, _settings

    for extra in (
        ["--robust", "timing.loss=bernoulli:0.1", "--robust", "timing.mode=async"],
        ["--set", "timing.mode=async", "--robust", "timing.loss=bernoulli:0.1"],
    ):
        args = _parser().parse_args([str(S1), "--out", str(tmp_path / "y"), *extra])
        assert "timing.loss=bernoulli:0.1" in _settings(args)[1]["robust"]


def test_a_trial_of_a_study_from_before_the_robust_constraint_counts_as_run_without_it():
    """constraints_of: a trial holding only the four older constraints gets robust = 0 (it was
    judged without robust runs, and a resumed study without --robust keeps it feasible); a
    trial with none (it failed) gets 1 for each."""
    from types import SimpleNamespace

    old = SimpleNamespace(constraints={"t0": -0.5, "completed": 0.0, "safety": -0.4, "rotors": -0.4})
    assert tune.constraints_of(old) == [-0.5, 0.0, -0.4, -0.4, 0.0]
    assert tune.constraints_of(SimpleNamespace(constraints=None)) == [1.0] * len(tune.CONSTRAINTS)
