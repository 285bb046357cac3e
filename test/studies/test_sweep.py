"""blf-sweep: Monte Carlo samples drawn inside the barrier sets, run on a Dask local cluster;
results independent of the number of workers, bad input refused with exit 2."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from blf_core.scenario.config import Scenario, load_scenario
from blf_core.control.checker import check, first_failure
from blf_core.model.graph import from_dict
from blf_core.studies.sweep import draw_sample, main, random_connected_edges, _position_ratios

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed_tuned.yaml"
SCN = load_scenario(S1)
RAW = __import__("yaml").safe_load(S1.read_text())


@pytest.mark.parametrize("n", [2, 3, 7, 30])
def test_random_graphs_are_connected_and_seeded(n):
    for seed in range(20):
        e = random_connected_edges(n, np.random.default_rng(seed), 0.1)
        g = from_dict({"agent_ids": list(range(1, n + 1)), "edges": e})  # raises if not connected
        assert g.n == n and len(e) >= 2 * (n - 1)
        assert e == random_connected_edges(n, np.random.default_rng(seed), 0.1)


def test_a_sample_starts_inside_every_barrier_at_the_drawn_fill():
    """The tightest position condition is used to the drawn fraction u; every t = 0 condition holds
    (attitude at its desired value); the same (seed, k) draws the same sample."""
    for k in range(6):
        raw, d = draw_sample(RAW, SCN, k, 5, [3, 12], [0.1, 0.9], 0.2, [])
        scn = Scenario(raw, base_dir=str(S1.parent))
        assert scn.n == d["agents"] and 3 <= d["agents"] <= 12
        assert np.max(_position_ratios(scn)) == pytest.approx(d["fill"], rel=1e-9)
        assert first_failure(check(scn)) is None
        again, d2 = draw_sample(RAW, SCN, k, 5, [3, 12], [0.1, 0.9], 0.2, [])
        assert again == raw and d2 == d
        assert d["dt_lambda_max"] == pytest.approx(scn.dt * np.max(np.linalg.eigvalsh(scn.graph.laplacian)), rel=1e-12)
    other, _ = draw_sample(RAW, SCN, 0, 6, [3, 12], [0.1, 0.9], 0.2, [])
    assert other != draw_sample(RAW, SCN, 0, 5, [3, 12], [0.1, 0.9], 0.2, [])[0]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.timeout(600)
@pytest.mark.slow
def test_results_are_the_same_with_one_and_two_workers(tmp_path):
    args = [str(S1), "--samples", "6", "--seed", "3", "--agents", "3:5", "--horizon", "2", "--no-progress"]
    assert main(args + ["--out", str(tmp_path / "w1"), "--workers", "1"]) == 0
    assert main(args + ["--out", str(tmp_path / "w2"), "--workers", "2"]) == 0
    a, b = _rows(tmp_path / "w1" / "samples.csv"), _rows(tmp_path / "w2" / "samples.csv")
    assert a == b and [r["sample"] for r in a] == [str(k) for k in range(6)]
    assert {r["outcome"] for r in a} <= {"success", "failure", "infeasible"}
    s = json.loads((tmp_path / "w2" / "summary.json").read_text())
    o = s["overall"]
    assert o["samples"] == 6 and o["success"] == sum(r["outcome"] == "success" for r in a)
    assert sum(v["samples"] for v in s["per_agents"].values()) == 6
    assert sum(v["samples"] for v in s["per_dt_lambda_max"].values()) == 6
    assert (tmp_path / "w2" / "sweep.png").stat().st_size > 10000
    for r in a:  # a success completed with every margin above 0
        if r["outcome"] == "success":
            assert r["completed"] == "True" and float(r["min_margin_fraction"]) > 0
        elif r["outcome"] == "failure":
            assert r["completed"] == "False" or float(r["min_margin_fraction"]) <= 0


@pytest.mark.parametrize(
    "extra, text",
    [
        (["--samples", "0"], "--samples: 0 is less than 1"),
        (["--samples", "100001"], "--samples: 100001 is more than 100000"),
        (["--seed", "1e3"], "--seed: '1e3' is not an integer"),
        (["--agents", "1:4"], "--agents: '1:4' must be LO:HI with 2 <= LO <= HI"),
        (["--agents", "5:3"], "--agents: '5:3' must be LO:HI"),
        (["--fill", "0.5:1.0"], "--fill: '0.5:1.0' must lie inside (0, 1)"),
        (["--edge-prob", "1.5"], "--edge-prob: 1.5 must be in [0, 1]"),
        (["--horizon", "-1"], "--horizon: -1 s must be > 0"),
        (["--set", "gains.k1=-1"], "gains.k1: must be > 0, got -1.0"),
        (["--workers", "100000"], "--workers: 100000 local worker processes; this machine serves at most"),
        (["--scheduler", "127.0.0.1"], "--scheduler '127.0.0.1': expected tcp://HOST:PORT"),
        (["--scheduler", "tcp://127.0.0.1:1"], "cannot connect to 127.0.0.1:1 within 5 s"),
        (["--agents", "1000:1000"], "more than the 2 GiB allowed"),
        (["--set", "timing.loss=bernoulli:0.2"], "--set timing.loss: timing.mode is lockstep"),
    ],
)
def test_bad_input_is_refused_with_exit_2_and_no_traceback(tmp_path, extra, text):
    p = subprocess.run(
        [sys.executable, "-m", "blf_core.studies.sweep", str(S1), "--out", str(tmp_path / "o"), *extra],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert text in p.stderr and "Traceback" not in p.stderr and p.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_gains_file_without_gains_is_refused(tmp_path):
    f = tmp_path / "g.yaml"
    f.write_text("name: x\n")
    p = subprocess.run(
        [sys.executable, "-m", "blf_core.studies.sweep", str(S1), "--out", str(tmp_path / "o"), "--gains", str(f)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and f"--gains {f}: no 'gains' mapping in it" in p.stderr


ARGS = [str(S1), "--samples", "10", "--seed", "5", "--agents", "3:4", "--horizon", "3", "--no-progress"]
LONG = [*ARGS[:-3], "--horizon", "100", "--fill", "0.001:0.01", "--no-progress"]
"""Samples that fly their whole horizon (about 2 s each here): after two have finished, the
other eight are still running or waiting when a signal arrives, also on a loaded host (ARGS's
samples cross a barrier within 0.3 s, and a slow host finished all of them first)."""


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_sigterm_keeps_the_finished_samples_and_resume_completes_them(tmp_path):
    """SIGTERM to a sweep on two Dask workers: exit 1 soon, no process of it left, the samples that
    finished written and in the journal; --resume runs only the others, and the result is that of
    an uninterrupted sweep."""
    import os
    import signal
    import time

    from proc import communicate, spawn

    assert main(LONG + ["--out", str(tmp_path / "whole"), "--workers", "2"]) == 0
    part = tmp_path / "part"
    p = spawn([sys.executable, "-m", "blf_core.studies.sweep", *LONG, "--out", str(part), "--workers", "2"])
    journal = part / "journal.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and p.poll() is None:
        if journal.exists() and len(journal.read_text().splitlines()) >= 3:  # settings + 2 samples
            break
        time.sleep(0.1)
    assert p.poll() is None, "the sweep ended before it could be interrupted"
    os.kill(p.pid, signal.SIGTERM)
    rc, _, err = communicate(p, timeout=60)
    assert rc == 1 and "interrupted" in err and "Traceback" not in err, err
    gone = time.monotonic() + 20  # the workers went with it (a dead one may wait a moment to be reaped)
    while time.monotonic() < gone:
        try:
            os.killpg(p.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.killpg(p.pid, 0)
    summary = json.loads((part / "summary.json").read_text())
    done = _rows(part / "samples.csv")
    assert summary["interrupted"] is True and 2 <= len(done) < 10
    assert main(LONG + ["--out", str(part), "--workers", "1"]) == 2  # not without --resume
    assert main(LONG + ["--out", str(part), "--workers", "1", "--resume", "--seed", "6"]) == 2  # another sweep
    assert main(LONG + ["--out", str(part), "--workers", "2", "--resume"]) == 0
    assert _rows(part / "samples.csv") == _rows(tmp_path / "whole" / "samples.csv")
    assert json.loads((part / "summary.json").read_text())["resumed"] == len(done)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_long_draw_shows_its_progress_and_ctrl_c_leaves_nothing(tmp_path):
    """Samples of 200 agents take seconds each to draw (the t = 0 check): the draw has its own
    progress bar, and Ctrl-C during it ends the sweep with exit 1, one line, no traceback and no
    --out folder."""
    import signal
    import time

    from proc import communicate, spawn

    out = tmp_path / "big"
    err_file = tmp_path / "stderr.txt"
    cmd = [sys.executable, "-m", "blf_core.studies.sweep", str(S1), "--out", str(out), "--samples", "20"]
    p = spawn(cmd + ["--agents", "200:200", "--workers", "1"], stderr=open(err_file, "w"))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and "draw:" not in err_file.read_text():
        time.sleep(0.1)
    assert p.poll() is None, err_file.read_text()
    p.send_signal(signal.SIGINT)
    rc, _, _ = communicate(p, timeout=60)
    err = err_file.read_text()
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and "draw:" not in ln]
    assert rc == 1 and lines == ["blf-sweep: interrupted while drawing the samples: nothing written"], err
    assert not out.exists()
