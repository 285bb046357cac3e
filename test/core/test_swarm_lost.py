"""A run whose swarm is gone says so (blf_core.engine.plant.AsyncPlant.check_present): when fewer
agents than ``timing.min_agents`` were heard from within ``timing.leave_after`` (their newest
control, or their start), the run stops with a stop reason of its own and blf-run exits 3, where
it used to fly the fallback to the horizon and report "completed"."""

import json

import pytest

from blf_core.engine import run
from blf_core.errors import SWARM_LOST
from blf_core.scenario.config import load_scenario
from blf_core.tools.cli import EXIT_LOST, run_main

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed.yaml"  # path 1-2-3, dt 10 ms, control period 10 ms
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]
DT = PERIOD = 0.01
LEAVE_AFTER = 0.5


def _blf_run(tmp_path, capsys, *sets):
    out = tmp_path / "r"
    argv = [str(S1), "--out", str(out), "--no-report", "--no-progress", "--timing", "async"]
    rc = run_main(argv + sum((["--set", s] for s in TUNED + ["horizon=2"] + list(sets)), []))
    err = capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else None
    return rc, m, err


def _stop_t(m):
    return float(m["stop_reason"].split("(t = ")[1].split(" s)")[0])


@pytest.mark.parametrize("at", [0.0, 0.5])
def test_a_swarm_with_every_agent_killed_stops_lost_with_exit_3(tmp_path, capsys, at):
    """Every agent killed at *at*: the run stops at the first row more than leave_after after the
    newest control that reached the plant (a tick at most one period before the kill; at t = 0 no
    control was made, the start counts), exit 3, not completed, the rows before the stop kept."""
    rc, m, err = _blf_run(tmp_path, capsys, f"timing.faults=kill 1@{at},kill 2@{at},kill 3@{at}")
    assert rc == EXIT_LOST == 3, err
    assert not m["completed"] and m["stop_reason"].startswith(SWARM_LOST), m["stop_reason"]
    assert "0 of 3 agents" in m["stop_reason"] and "silent: [1, 2, 3]" in m["stop_reason"]
    t = _stop_t(m)
    newest = max(at - PERIOD, 0.0)  # the latest the last control can have been made before the kill
    assert at + LEAVE_AFTER - PERIOD < t <= at + LEAVE_AFTER + DT, t
    assert t > newest + LEAVE_AFTER
    assert m["rows"] == round(t / DT)  # rows 0..k-1: the stop is at row k
    assert "Traceback" not in err


def test_fewer_than_min_agents_stops_and_names_the_silent_one(tmp_path, capsys):
    """min_agents = 3 on three agents, agent 2 killed at 0.5 s: lost about leave_after later,
    naming agent 2; with the default min_agents (1) the same run completes (exit 0)."""
    rc, m, _ = _blf_run(tmp_path, capsys, "timing.faults=kill 2@0.5", "timing.min_agents=3")
    assert rc == 3 and "2 of 3 agents" in m["stop_reason"] and "silent: [2]" in m["stop_reason"], m["stop_reason"]
    assert 0.5 + LEAVE_AFTER - PERIOD < _stop_t(m) <= 0.5 + LEAVE_AFTER + DT
    rc, m, err = _blf_run(tmp_path / "b", capsys, "timing.faults=kill 2@0.5")
    assert rc == 0 and m["completed"], err


def test_a_restart_within_leave_after_keeps_the_swarm_and_a_later_one_does_not(tmp_path):
    """min_agents = 3, agent 2 killed at 0.5 s: restarted at 0.8 s (0.3 s of silence, less than
    leave_after) the run completes; restarted at 1.2 s (0.7 s) it is lost before the restart."""
    scn = load_scenario(S1, TUNED + ["timing.mode=async", "horizon=1.5", "timing.min_agents=3"])
    logs = []
    sets = TUNED + ["timing.mode=async", "horizon=1.5", "timing.min_agents=3"]
    m = run(
        load_scenario(S1, sets + ["timing.faults=kill 2@0.5,start 2@0.8"]),
        tmp_path / "a",
        progress=False,
        log=logs.append,
    )
    assert m["completed"], m["stop_reason"]
    m = run(
        load_scenario(S1, sets + ["timing.faults=kill 2@0.5,start 2@1.2"]),
        tmp_path / "b",
        progress=False,
        log=logs.append,
    )
    assert not m["completed"] and m["stop_reason"].startswith(SWARM_LOST), m["stop_reason"]
    assert _stop_t(m) < 1.2
    assert scn.timing.min_agents == 3


@pytest.mark.parametrize("value, needle", [("0", "got 0"), ("4", "4 is more than"), ("two", "'two'"), ("1.5", "1.5")])
def test_min_agents_out_of_range_is_refused_with_status_2(tmp_path, capsys, value, needle):
    """min_agents must be an integer in 1..N: 0, N + 1, a string and a fraction are refused in one
    line naming the value, nothing written; N itself (the boundary) is accepted."""
    out = tmp_path / "x"
    argv = [str(S1), "--out", str(out), "--no-report", "--no-progress", "--timing", "async", "--set", "horizon=0.05"]
    rc = run_main(argv + ["--set", f"timing.min_agents={value}"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("blf-run: error: timing.min_agents") and needle in err, err
    assert err.count("\n") == 1 and not out.exists()
    assert run_main(argv + ["--set", "timing.min_agents=3"]) == 0
