"""Missions offline (blf-run --mission): commands checked, admitted by a prediction that is the
run itself, flown onto a plan without steps, and recorded; a ground plane to start and end on.
Expectations come from the mission file's numbers and the record, not from the plan's code."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from blf_core.engine import run
from blf_core.errors import ConfigError
from blf_core.params import G
from blf_core.record.store import Record
from blf_core.scenario.config import load_scenario
from blf_core.scenario.mission import load_mission, parse, parse_command

from helpers import ROOT, assert_smooth

SCN = ROOT / "config" / "mission_demo.yaml"
DEMO = ROOT / "examples" / "mission_demo.yaml"
RUN = "import sys; from blf_core.tools.cli import run_main; sys.exit(run_main(sys.argv[1:]))"
OFFSETS = np.array([[1.0, 0.0, 0.0], [-0.5, 0.8660254037844386, 0.0], [-0.5, -0.8660254037844386, 0.0]])


def fly(tmp_path, commands, sets=(), name="run"):
    scn = load_scenario(SCN, list(sets))
    lines = []
    m = run(scn, tmp_path / name, progress=False, log=lines.append, mission=parse({"commands": commands}, scn.n))
    decisions = [json.loads(x) for x in (tmp_path / name / "commands.jsonl").read_text().splitlines()]
    return m, Record(tmp_path / name), decisions, lines


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("demo")
    cmds = yaml.safe_load(DEMO.read_text())["commands"]
    return (*fly(tmp, cmds), cmds)


# ---------------------------------------------------------------- checked before anything runs
@pytest.mark.parametrize(
    "cmd, match",
    [
        ({"command": "go_to", "centre": [float("nan"), 0, 1], "duration": 2}, r"centre\[0\]: must be finite"),
        ({"command": "go_to", "centre": [0, 0, 1], "duration": -1}, r"duration: must be in \[0.1, 3600\], got -1"),
        ({"command": "go_to", "centre": [0, 0, 1], "duration": 2, "speed": 1}, "exactly one of duration and speed"),
        ({"command": "go_to", "centre": [0, 0], "duration": 2}, r"centre: expected \[x, y, z\]"),
        ({"command": "takeoff", "height": 1.0}, r"missing argument\(s\) \['duration'\]"),
        ({"command": "fly_to", "centre": [0, 0, 1]}, "unknown command 'fly_to'"),
        ({"command": "hover", "duration": 2, "yaw": 1}, r"unknown argument\(s\) \['yaw'\]"),
        ({"command": "formation", "offsets": [[0, 0, 0]] * 2, "duration": 2}, "expected 3 rows"),
        ({"command": "formation", "offsets": [[0, 0, 0]] * 3, "duration": 0.0999}, r"must be in \[0.1, 3600\]"),
        ({"command": "go_to", "centre": [1e4 + 1, 0, 1], "duration": 2}, r"must be in \[-10000, 10000\]"),
        ({"command": "go_to", "centre": [0, 0, 1], "speed": 100.1}, r"speed: must be in \[0.001, 100\]"),
        ({"command": "follow", "path": "spiral"}, "unknown path 'spiral'"),
        ({"command": "follow", "path": {"x": {"sines": [[1, 2]]}}}, r"\(follow\)\.path\.x\.sines\[0\]: expected \["),
        ({"command": "follow", "path": "helix", "waypoints": [[1, 0, 0, 0]]}, "exactly one of path, waypoints"),
        ({"command": "follow", "waypoints": [[1, 0, 0, 0], [1.05, 0, 0, 1]]}, "times must increase from 0 by at"),
        ({"command": "follow", "polynomial": "no-such.csv"}, "cannot read"),
        ({"command": "land", "duration": True}, "expected a number, got True"),
    ],
)
def test_a_malformed_command_is_refused_naming_the_value(cmd, match):
    with pytest.raises(ConfigError, match=match):
        parse_command({"at": 1.0, **cmd}, 3)


def test_the_duration_bounds_themselves_are_accepted():
    for d in (0.1, 3600.0):
        assert parse_command({"at": 0, "command": "hover", "duration": d}, 3).args["duration"] == d


def test_a_mission_file_is_checked_whole(tmp_path):
    scn = load_scenario(SCN)
    f = tmp_path / "m.yaml"
    f.write_text("commands:\n  - {at: 60.0, command: hover}\n")
    with pytest.raises(ConfigError, match="after the run's horizon 50 s"):
        load_mission(f, scn)
    f.write_text("commands:\n  - {at: 1.0, command: hover\n")
    with pytest.raises(ConfigError, match="YAML syntax error"):
        load_mission(f, scn)
    f.write_text("steps: []\n")
    with pytest.raises(ConfigError, match="the one key 'commands'"):
        load_mission(f, scn)
    f.write_text("commands:\n  - {at: -1.0, command: hover}\n")
    with pytest.raises(ConfigError, match=r"at: must be in \[0, 1e\+09\], got -1"):
        load_mission(f, scn)


def test_blf_run_refuses_a_bad_mission_in_one_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("commands:\n  - {at: 1.0, command: go_to, centre: [0, 0, .nan], duration: 2}\n")
    for extra in (["--mission", str(bad)], ["--mission", str(DEMO), "--timing", "async"]):
        out = tmp_path / "out"
        p = subprocess.run(
            [sys.executable, "-c", RUN, str(SCN), "--out", str(out), *extra],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
        assert not out.exists()


# ---------------------------------------------------------------- flown
def test_the_demo_mission_flies_every_command_and_ends_on_the_ground(demo):
    m, rec, decisions, _, cmds = demo
    assert m["completed"] and m["mission"]["accepted"] == len(cmds) and m["mission"]["refused"] == 0
    x, y, z = rec.agent("x"), rec.agent("y"), rec.agent("z")
    t = rec.t
    # before the take-off at 0.5 s every agent rests where it started (the ground plane, rotors idle)
    early = t < 0.5
    assert np.all(z[early] == 0.0) and np.allclose(x[early], OFFSETS[:, 0]) and np.allclose(y[early], OFFSETS[:, 1])
    assert np.all(rec.agent("u1")[early] > 0)  # the agents asked for thrust; the plant idled it
    # at the take-off's end: 1.5 m up, over the start (the file's numbers)
    k = np.searchsorted(t, 4.5)
    np.testing.assert_allclose(z[k], 1.5, atol=0.02)
    # after the formation change: the offsets of the file, 1.5 m from the centre
    k = np.searchsorted(t, 9.5)
    centre = np.array([x[k].mean(), y[k].mean()])
    np.testing.assert_allclose(np.hypot(x[k] - centre[0], y[k] - centre[1]), 1.5, atol=0.02)
    # the go_to at 28 s: over the origin at 1.5 m when it ends (commands.jsonl says when)
    (go,) = [d for d in decisions if d["kind"] == "command" and d["command"] == "go_to"]
    k = np.searchsorted(t, go["ends"] + 0.5)
    np.testing.assert_allclose([x[k].mean(), y[k].mean(), z[k].mean()], [0.0, 0.0, 1.5], atol=0.03)
    # landed: on the ground at the end, each touchdown recorded, slower than 0.1 m/s
    assert np.all(z[-1] == 0.0)
    downs = [e for e in m["ground"]["events"] if e["event"] == "touchdown"]
    assert sorted(e["agent"] for e in downs) == [1, 2, 3] and all(abs(e["vz_mps"]) < 0.1 for e in downs)
    assert m["ground"]["on_ground_at_end"] == [1, 2, 3]


def test_the_reference_has_no_step_at_any_switch(demo):
    """The recorded desired positions and velocities, and their rates (the desired velocity and
    acceleration by differences): no step anywhere, switches included (helpers.assert_smooth: a
    step in the acceleration at a switch shows as one change beside small ones)."""
    _, rec, decisions, _, _ = demo
    dt = rec.t[1] - rec.t[0]
    for c in ("xd", "yd", "zd", "vxd", "vyd", "vzd"):
        assert_smooth(rec.agent(c), c)
        assert_smooth(np.diff(rec.agent(c), axis=0) / dt, c + " rate")


def test_a_prediction_is_the_run_that_follows(demo):
    """The lockstep is deterministic and the twin is a copy of the swarm: an accepted command's
    predicted smallest margins are the run's own over the same steps (to the record's digits)."""
    _, rec, decisions, _, _ = demo
    dt = rec.t[1] - rec.t[0]
    for d in decisions:
        if d["kind"] != "command" or "prediction" not in d:
            continue
        k0, k1 = d["step"], int(math.ceil(d["prediction"]["until_s"] / dt - 1e-9))
        nxt = [e["step"] for e in decisions if e["kind"] == "command" and e["step"] > k0]
        k1 = min([k1] + [s - 1 for s in nxt])  # the run changes course at the next command
        if k1 <= k0:
            continue
        rows = slice(k0, k1 + 1)
        got = d["prediction"]["min_margins"]
        if nxt and nxt[0] <= int(math.ceil(d["prediction"]["until_s"] / dt - 1e-9)):
            continue  # a later command changed the run inside the predicted window
        for b in ("ab1", "ae1", "ab3", "ae3"):
            assert got[b] == pytest.approx(rec.col(b)[rows].min(), rel=1e-7, abs=1e-12), (d["command"], b)
        assert got["ab5"] == pytest.approx(rec.agent("ab5")[rows].min(), rel=1e-7), d["command"]


def test_a_command_that_would_cross_is_refused_before_anything_moves(tmp_path):
    """A 10 m go_to in 1 s: refused, naming what the prediction met and a duration that holds;
    the run is then the run without it, byte for byte."""
    base = [{"at": 0.5, "command": "takeoff", "height": 1.5, "duration": 4.0}]
    bad = {"at": 6.0, "command": "go_to", "centre": [10.0, 0.0, 1.5], "duration": 1.0}
    m, _, decisions, lines = fly(tmp_path, base + [bad], ["horizon=10"], "with")
    (d,) = [x for x in decisions if x["kind"] == "command" and x["command"] == "go_to"]
    assert d["verdict"] == "refused"
    assert "rotors would be clipped" in d["reason"] or "barrier margin" in d["reason"], d["reason"]
    assert "holds in the prediction" in d["reason"]
    assert any("refused" in x for x in lines)
    fly(tmp_path, base, ["horizon=10"], "without")
    assert (tmp_path / "with" / "timeseries.csv").read_bytes() == (tmp_path / "without" / "timeseries.csv").read_bytes()
    assert m["completed"] and m["mission"]["refused"] == 1


def test_the_suggested_duration_holds(tmp_path):
    base = [{"at": 0.5, "command": "takeoff", "height": 1.5, "duration": 4.0}]
    bad = {"at": 6.0, "command": "formation", "offsets": (OFFSETS * 0.2).tolist(), "duration": 0.2}
    _, _, decisions, _ = fly(tmp_path, base + [bad], ["horizon=12"], "a")
    (d,) = [x for x in decisions if x["kind"] == "command" and x["command"] == "formation"]
    assert d["verdict"] == "refused", d
    hint = float(d["reason"].split("; duration ")[1].split(" s holds")[0])
    _, _, again, _ = fly(tmp_path, base + [{**bad, "duration": hint}], ["horizon=12"], "b")
    assert [x["verdict"] for x in again if x["kind"] == "command" and x["command"] == "formation"] == ["accepted"]


def test_a_new_command_preempts_the_one_in_flight(tmp_path):
    cmds = [
        {"at": 0.5, "command": "takeoff", "height": 1.5, "duration": 4.0},
        {"at": 5.0, "command": "go_to", "centre": [2.0, 0.0, 1.5], "duration": 6.0},
        {"at": 7.0, "command": "go_to", "centre": [0.0, 1.0, 1.5], "duration": 4.0},
        {"at": 8.0, "command": "formation", "offsets": (OFFSETS * 1.2).tolist(), "duration": 2.0},
    ]
    m, rec, decisions, _ = fly(tmp_path, cmds, ["horizon=14"])
    outcomes = {(d["command"], d["at"]): d for d in decisions if d["kind"] == "outcome"}
    assert outcomes[("go_to", 5.0)]["preempted_by"] == "go_to" and outcomes[("go_to", 5.0)]["t"] == 7.0
    assert "preempted_by" not in outcomes[("go_to", 7.0)]  # a formation change leaves the centre alone
    assert outcomes[("go_to", 7.0)]["max_error_m"] < 0.05
    k = np.searchsorted(rec.t, 13.0)
    np.testing.assert_allclose([rec.agent("x")[k].mean(), rec.agent("y")[k].mean()], [0.0, 1.0], atol=0.02)


def test_an_emergency_puts_every_agent_on_its_fallback_at_once(tmp_path):
    cmds = [
        {"at": 0.5, "command": "takeoff", "height": 1.5, "duration": 3.0},
        {"at": 4.0, "command": "go_to", "centre": [1.0, 0.0, 1.5], "duration": 3.0},
        {"at": 5.0, "command": "emergency"},
        {"at": 6.0, "command": "hover"},
    ]
    m, rec, decisions, _ = fly(tmp_path, cmds, ["horizon=8"])
    assert m["mission"]["emergency_at"] == 5.0
    (h,) = [d for d in decisions if d["kind"] == "command" and d["command"] == "hover"]
    assert h["verdict"] == "refused" and "after the emergency stop at t = 5" in h["reason"]
    k = np.searchsorted(rec.t, 5.0)
    phi, theta = rec.agent("phi")[k:], rec.agent("theta")[k:]
    mass = load_scenario(SCN).params[0].mass
    np.testing.assert_allclose(rec.agent("u1")[k:], mass * G / (np.cos(phi) * np.cos(theta)), rtol=1e-9)
    assert np.all(rec.agent("u1")[k - 1] != (mass * G / (np.cos(phi[0]) * np.cos(theta[0]))))


def test_a_start_below_the_ground_is_refused():
    with pytest.raises(ConfigError, match=r"ground.height: agent 1 starts at z = 0 m, below the ground at 0.5 m"):
        load_scenario(SCN, ["ground={height: 0.5}"])
