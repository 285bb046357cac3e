"""blf-robustness (blf_core.studies.robustness): the delay x loss study on the offline asynchronous engine.

A 2 x 2 grid (0 and 100 ms, 0 and 50 % loss), one seed, 5 s, on scenario 1 with gains
that converge: the files and their columns, the same results with one worker or two, the
fault-free point holds, losses are counted, and bad input exits 2 with one line.
"""

import csv
import json
import subprocess
import sys

import pytest

from blf_core.record.metrics import margin_key
from blf_core.studies import robustness as rb
from helpers import ROOT

pytestmark = pytest.mark.timeout(180)
S1 = str(ROOT / "config" / "s1_distributed.yaml")
GAINS = ["--set", "gains.kb5=0.45", "--set", "gains.k1=1.0e-2", "--set", "gains.k3=1.0e-2", "--set", "gains.k2=5.0"]
GRID = ["--delays", "0,100", "--losses", "0,50", "--seeds", "1", "--horizon", "5"]


def rows(path):
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return r.fieldnames, list(r)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The small study run twice in this process: {workers: output directory}."""
    out = {}
    for w in (1, 2):
        d = tmp_path_factory.mktemp("robust") / f"w{w}"
        assert rb.main([S1, "--out", str(d), *GAINS, *GRID, "--workers", str(w), "--no-progress"]) == 0
        out[w] = d
    return out


def test_files_rows_and_columns(study):
    d = study[1]
    cols, runs = rows(d / "runs.csv")
    assert cols == rb.RUN_COLS and len(runs) == 4
    assert [(float(r["delay_ms"]), float(r["loss_pct"]), int(r["seed"])) for r in runs] == [
        (0, 0, 0),
        (0, 50, 0),
        (100, 0, 0),
        (100, 50, 0),
    ]  # ordered by (delay, loss, seed)
    cols, table = rows(d / "table.csv")
    assert cols == rb.TABLE_COLS and len(table) == 4
    s = json.loads((d / "summary.json").read_text())
    assert len(s["table"]) == 4 and s["settings"]["delays_ms"] == [0, 100] and s["settings"]["seeds"] == 1
    assert [x["loss_pct"] for x in s["largest_delay_all_barriers_held"]] == [0, 50]
    assert s["interrupted"] is False and s["runs_finished"] == s["runs_planned"] == 4
    figs = sorted(p.name for p in (d / "figures").iterdir())
    assert figs == sorted(f"{stem}.png" for stem, *_ in rb.HEATMAPS)
    assert all((d / "figures" / f).stat().st_size > 1000 for f in figs)
    md = (d / "README.md").read_text()
    assert md.count("\n| 0 | 0 |") == 1 and md.count("\n| 100 | 50 |") == 1
    assert not (d / "runs").exists()  # no --keep-runs: metrics only


def test_results_do_not_depend_on_the_workers(study):
    for name in ("runs.csv", "table.csv"):
        assert (study[1] / name).read_text() == (study[2] / name).read_text(), name
    s1, s2 = (json.loads((study[w] / "summary.json").read_text()) for w in (1, 2))
    assert s1["table"] == s2["table"]
    assert s1["largest_delay_all_barriers_held"] == s2["largest_delay_all_barriers_held"]


def test_fault_free_point_holds_and_losses_are_counted(study):
    _, table = rows(study[1] / "table.csv")
    at = {(float(r["delay_ms"]), float(r["loss_pct"])): r for r in table}
    ok = at[(0.0, 0.0)]
    assert int(ok["completed"]) == int(ok["runs"]) == 1 and int(ok["crossed"]) == 0 and ok["barriers"] == ""
    assert float(ok["min_ab5"]) > 0 and float(ok["min_ae3"]) > 0 and float(ok["rmse_mean_m"]) > 0
    for (d, p), r in at.items():
        assert int(r["sent"]) > 0
        assert (int(r["lost"]) > 0) == (p > 0), (d, p, r["lost"])
        assert int(r["completed"]) + int(r["crossed"]) + int(r["faults"]) == int(r["runs"])
    _, runs = rows(study[1] / "runs.csv")
    for r in runs:
        if r["stop"] == "barrier":  # a crossing is named, and its margin's minimum is <= 0
            assert r["barrier"] in ("a_b1", "a_e1", "a_b3", "a_e3", "a_b5")
            assert r["barrier_kind"] in ("true", "estimate") and float(r["crossed_t_s"]) <= 5.0
            key = "min_" + margin_key(r["barrier"], r["barrier_kind"])
            assert float(r[key]) <= 0, r
        else:
            assert r["stop"] == "completed" and r["completed"] == "true" and float(r["t_final_s"]) == 5.0
    s = json.loads((study[1] / "summary.json").read_text())
    for x in s["largest_delay_all_barriers_held"]:  # consistent with the table
        assert x["largest_delay_ms"] is not None  # the zero-delay points hold at either loss
        for (d, p), r in at.items():
            if p == x["loss_pct"] and d <= x["largest_delay_ms"]:
                assert r["completed"] == r["runs"]


@pytest.mark.parametrize("bad, named", [("0,-5", "-5"), ("0,ten", "ten"), ("0,nan", "nan")])
def test_bad_delay_exits_2_with_one_line(tmp_path, bad, named):
    r = subprocess.run(
        [sys.executable, "-m", "blf_core.studies.robustness", S1, "--out", str(tmp_path / "o"), "--delays", bad],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("blf-robustness: error: --delays: ") and named in lines[0], lines
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--losses", "0,150"], "--losses: 150 % is out of range"),
        (["--seeds", "0"], "--seeds: 0 is less than 1"),
        (["--delays", "10,10"], "given twice"),
        (["--workers", "0"], "--workers: 0"),
        (["--horizon", "-1"], "--horizon"),
        (["--delays", "0,3600001"], "--delays: 3600001 ms is out of range"),
        (["--seeds", "100001"], "--seeds: 100001 is more than 100000"),
        (["--seeds", "1" + "0" * 400], "--seeds: 1000000000000000"),
        (
            ["--delays", "0,1,2,3,4,5,6,7,8,9", "--losses", "0,10", "--seeds", "5001"],
            "--delays x --losses x --seeds: 10 x 2 x 5001 = 100020 runs, more than the 100000 a study holds",
        ),
        (["--scheduler", "tcp://127.0.0.1"], "--scheduler 'tcp://127.0.0.1': expected tcp://HOST:PORT"),
    ],
)
def test_bad_grid_values_exit_2(tmp_path, capsys, extra, says):
    assert rb.main([S1, "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "o").exists()


def test_the_largest_grid_a_study_holds_is_taken(tmp_path, monkeypatch):
    """At exactly MAX_JOBS runs the grid passes its bound (the run is not started: the t = 0
    check is the next step, made to stop here)."""
    monkeypatch.setattr(rb, "grid_sets", lambda *a: (_ for _ in ()).throw(SystemExit("grid taken")))
    with pytest.raises(SystemExit, match="grid taken"):
        rb.main(
            [
                S1,
                "--out",
                str(tmp_path / "o"),
                "--delays",
                ",".join(map(str, range(10))),
                "--losses",
                "0,10",
                "--seeds",
                "5000",
            ]
        )
    assert not (tmp_path / "o").exists()


def test_non_empty_out_is_refused(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert rb.main([S1, "--out", str(tmp_path), *GAINS, *GRID]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_a_scenario_that_is_not_distributed_is_refused(tmp_path, capsys):
    assert rb.main([str(ROOT / "config" / "s1_centralized.yaml"), "--out", str(tmp_path / "o"), *GRID]) == 2
    err = capsys.readouterr().err
    assert err.startswith("blf-robustness: error: timing.mode") and "centralized" in err


def test_resume_runs_only_what_the_journal_lacks_and_writes_what_a_whole_study_does(study, tmp_path):
    import shutil

    d = tmp_path / "cut"
    shutil.copytree(study[1], d)
    lines = (d / "journal.jsonl").read_text().splitlines()
    assert len(lines) == 5  # the settings and the 4 runs
    (d / "journal.jsonl").write_text("\n".join(lines[:3]) + "\n")  # as if stopped after 2 runs
    for name in ("runs.csv", "table.csv", "summary.json"):
        (d / name).unlink()
    assert rb.main([S1, "--out", str(d), *GAINS, *GRID, "--workers", "1", "--no-progress", "--resume"]) == 0
    for name in ("runs.csv", "table.csv", "README.md"):
        assert (d / name).read_text() == (study[1] / name).read_text(), name
    assert len((d / "journal.jsonl").read_text().splitlines()) == 5


def test_resume_may_grow_the_grid_but_not_change_the_problem(study, tmp_path, capsys):
    import shutil

    d = tmp_path / "grow"
    shutil.copytree(study[1], d)
    more = ["--delays", "0,100", "--losses", "0,50", "--seeds", "2", "--horizon", "5"]
    assert rb.main([S1, "--out", str(d), *GAINS, *more, "--workers", "1", "--no-progress", "--resume"]) == 0
    _, runs = rows(d / "runs.csv")
    assert len(runs) == 8 and "4 of them from the journal" in capsys.readouterr().out
    other = ["--set", "gains.k2=6.0"]
    assert rb.main([S1, "--out", str(d), *GAINS, *other, *GRID, "--no-progress", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds a study with other sets" in err and "Traceback" not in err


def test_force_replaces_an_earlier_study(study, tmp_path):
    import shutil

    d = tmp_path / "again"
    shutil.copytree(study[1], d)
    (d / "runs" / "stale").mkdir(parents=True)
    one = ["--delays", "0", "--losses", "0", "--seeds", "1", "--horizon", "5"]
    assert rb.main([S1, "--out", str(d), *GAINS, *one, "--workers", "1", "--no-progress", "--force"]) == 0
    _, runs = rows(d / "runs.csv")
    assert len(runs) == 1 and not (d / "runs").exists()


@pytest.mark.timeout(300)
def test_a_dask_scheduler_runs_the_same_study(study, tmp_path):
    """--scheduler: the runs on an existing Dask cluster's workers give the same rows."""
    import logging

    from dask.distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR
    ) as cluster:
        d = tmp_path / "remote"
        assert (
            rb.main([S1, "--out", str(d), *GAINS, *GRID, "--scheduler", cluster.scheduler_address, "--no-progress"])
            == 0
        )
    assert (d / "runs.csv").read_text() == (study[1] / "runs.csv").read_text()
