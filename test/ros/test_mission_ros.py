"""A mission flown by the ROS lockstep swarm (blf-launch --mission): the simulator decides every
command as blf-run --mission does (its twin of the controllers, admission by prediction), sends
each accepted one to the agents as a plan version, and holds the step until every agent holds
it. The record is the offline one bit for bit: the plan each agent evaluates is the same to the
bit as the offline engine's. Assertions compare records and decisions, not speeds."""

import json

import numpy as np
import pytest

from blf_core.engine import run
from blf_core.params import G
from blf_core.record.store import Record
from blf_core.scenario.config import load_scenario
from blf_core.scenario.mission import load_mission
from proc import communicate, spawn

from helpers import ROOT, launch_cmd, read_table

SCN = ROOT / "config" / "mission_demo.yaml"
DEMO = ROOT / "examples" / "mission_demo.yaml"

pytestmark = pytest.mark.ros

STOPS = """commands:
  - {at: 0.5, command: takeoff, height: 1.5, duration: 3.0}
  - {at: 4.0, command: go_to, centre: [10.0, 0.0, 1.5], duration: 1.0}
  - {at: 4.5, command: formation, duration: 2.0, offsets: [[1.2, 0, 0], [-0.6, 1.04, 0], [-0.6, -1.04, 0]]}
  - {at: 7.0, command: emergency}
  - {at: 7.5, command: hover}
"""
"""A mission with a refused command (10 m in 1 s), an accepted one, an emergency and a command
after it (refused)."""


OTHERS = """commands:
  - {at: 0.5, command: takeoff, height: 1.5, duration: 3.0}
  - {at: 4.0, command: follow, waypoints: [[2.0, 0.5, 0.0, 1.5], [4.0, 0.5, 0.5, 1.8]]}
  - {at: 8.5, command: hover, duration: 1.5}
  - {at: 10.5, command: follow, polynomial: one.csv, blend: 1.0, relative: true}
  - {at: 15.0, command: follow, path: s_shape, blend: 3.0, relative: true}
"""
"""The commands the demo does not fly: waypoints, hover, a Crazyswarm file (relative to the
mission file), a preset path."""


def _poly_file(folder):
    T = 2.0  # 1 m in x, rest to rest with velocity, acceleration and jerk 0 at both ends (degree 7;
    # a quintic's jerk step at its end clips the rotors there: the prediction refuses that file)
    cx = [0, 0, 0, 0, 35 / T**4, -84 / T**5, 70 / T**6, -20 / T**7]
    row = [T] + cx + [0.0] * 24
    head = "Duration," + ",".join(f"c{k}" for k in range(32))
    (folder / "one.csv").write_text(head + "\n" + ",".join(map(str, row)) + "\n")


def _launch(out, mission, sets=(), status=0, timeout=240):
    cmd = [*launch_cmd(str(SCN), str(out)), "--no-report", "--no-mcap", "--mission", str(mission)]
    for s in sets:
        cmd += ["--set", s]
    rc, stdout, stderr = communicate(spawn(cmd, cwd=ROOT), timeout)
    assert rc == status, stdout[-3000:] + stderr[-3000:]
    return stdout, stderr


def _offline(tmp_path, mission, sets=()):
    scn = load_scenario(SCN, list(sets))
    m = run(scn, tmp_path / "offline", progress=False, log=lambda s: None, mission=load_mission(mission, scn))
    return m


def _decisions(run_dir):
    """commands.jsonl without what depends on the wall clock (the predictions' wall time)."""
    out = []
    for line in (run_dir / "commands.jsonl").read_text().splitlines():
        d = json.loads(line)
        if "prediction" in d:
            d["prediction"].pop("wall_s")
        out.append(d)
    return out


@pytest.mark.timeout(400)
def test_the_demo_mission_on_the_ros_swarm_is_the_offline_run_bit_for_bit(tmp_path):
    _launch(tmp_path / "run", DEMO)
    _offline(tmp_path, DEMO)
    ros, off = tmp_path / "run", tmp_path / "offline"
    assert (ros / "timeseries.csv").read_bytes() == (off / "timeseries.csv").read_bytes()
    assert _decisions(ros) == _decisions(off)
    m = json.loads((ros / "metrics.json").read_text())
    assert m["completed"] and m["mission"]["accepted"] == 5 and "twin_differs_from_step" not in m["mission"]
    ack = m["mission"]["acknowledged_s"]
    assert ack["n"] == 5 and ack["max"] < 30.0  # every version held by every agent (the step waited)
    assert m["ground"]["on_ground_at_end"] == [1, 2, 3]
    for a in (1, 2, 3):  # each agent says which versions it took
        log = (ros / "logs" / f"blf_agent_{a}.log").read_text()
        assert all(f"plan version {v} from t = " in log for v in range(1, 6)), log[-2000:]


@pytest.mark.timeout(400)
def test_refusals_and_an_emergency_on_the_ros_swarm_match_the_offline_run(tmp_path):
    mission = tmp_path / "stops.yaml"
    mission.write_text(STOPS)
    sets = ["horizon=8"]
    out, _ = _launch(tmp_path / "run", mission, sets)
    _offline(tmp_path, mission, sets)
    ros, off = tmp_path / "run", tmp_path / "offline"
    assert read_table(ros).shape == read_table(off).shape
    assert (ros / "timeseries.csv").read_bytes() == (off / "timeseries.csv").read_bytes()
    d = [x for x in _decisions(ros) if x["kind"] == "command"]
    assert [x["verdict"] for x in d] == ["accepted", "refused", "accepted", "accepted", "refused"]
    assert "refused" in out and "the prediction crossed" in out
    m = json.loads((ros / "metrics.json").read_text())
    assert m["mission"]["emergency_at"] == 7.0
    # from the emergency on, the plant flew the fallback: hover thrust m g / (cos phi cos theta)
    rec = Record(ros)
    k = int(np.searchsorted(rec.t, 7.0))
    phi, theta = rec.agent("phi")[k:], rec.agent("theta")[k:]
    mass = load_scenario(SCN).params[0].mass
    np.testing.assert_allclose(rec.agent("u1")[k:], mass * G / (np.cos(phi) * np.cos(theta)), rtol=1e-9)


@pytest.mark.timeout(400)
def test_waypoints_hover_a_polynomial_file_and_a_preset_path_on_the_ros_swarm_bit_for_bit(tmp_path):
    mission = tmp_path / "others.yaml"
    mission.write_text(OTHERS)
    _poly_file(tmp_path)
    sets = ["horizon=20"]
    _launch(tmp_path / "run", mission, sets)
    _offline(tmp_path, mission, sets)
    ros, off = tmp_path / "run", tmp_path / "offline"
    assert (ros / "timeseries.csv").read_bytes() == (off / "timeseries.csv").read_bytes()
    d = [x for x in _decisions(ros) if x["kind"] == "command"]
    assert [x["verdict"] for x in d] == ["accepted"] * 5, [x.get("reason") for x in d]
    assert _decisions(ros) == _decisions(off)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "text, extra, match",
    [
        ("commands:\n  - {at: 1, command: go_to, centre: [0, 0, .nan], duration: 2}\n", [], "centre[2]: must be"),
        ("commands:\n  - {at: 1, command: hover}\n", ["--timing", "realtime"], "a mission flies in the lockstep"),
        ("commands:\n  - {at: 99, command: hover}\n", [], "after the run's horizon"),
    ],
)
def test_blf_launch_refuses_a_bad_mission_before_anything_starts(tmp_path, text, extra, match):
    mission = tmp_path / "bad.yaml"
    mission.write_text(text)
    out = tmp_path / "run"
    cmd = [*launch_cmd(str(SCN), str(out)), "--no-report", "--no-mcap", "--mission", str(mission), *extra]
    rc, stdout, stderr = communicate(spawn(cmd, cwd=ROOT), 60)
    assert rc == 2, stdout + stderr
    assert match in stderr and "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert not out.exists()
