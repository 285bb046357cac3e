"""Commanding a running real-time swarm from Python (blf_ros.swarm, /swarm/command): the example
mission script flies on the ROS swarm, a refused command leaves it untouched, a command for
another run or a malformed one is refused with its reason, and an emergency reaches every agent.
Expectations come from the script's numbers and the record; no speed is asserted."""

import json
import os
import sys

import numpy as np
import pytest

from blf_core.params import G
from blf_core.record.store import Record
from blf_core.scenario.config import load_scenario
from proc import communicate, spawn, stop

from helpers import ROOT, assert_smooth, launch_cmd

SCN = ROOT / "config" / "mission_demo.yaml"
EXAMPLE = ROOT / "examples" / "mission_api.py"
OFFSETS = np.array([[1.0, 0.0], [-0.5, 0.8660254037844386], [-0.5, -0.8660254037844386]])

pytestmark = pytest.mark.ros

AFTER = """
import sys
from blf_core.errors import ConfigError
from blf_ros.swarm import CommandRefused, Swarm
from blf_swarm_msgs.srv import Command
from blf_swarm_msgs.msg import MissionCommand

with Swarm(timeout=30.0) as swarm:
    from rcl_interfaces.srv import GetParameters
    c = swarm.node.create_client(GetParameters, "/blf_sim/get_parameters")
    swarm._spin_until(c.service_is_ready, "the simulator's parameter service")
    f = c.call_async(GetParameters.Request(names=["commands", "out_dir"]))
    swarm._spin_until(f.done, "an answer")
    v = f.result().values
    print("params:", v[0].bool_value, v[1].string_value)
    bad = Command.Request(run_id=swarm.run_id + 1, command=MissionCommand(command="hover"))
    f = swarm.client.call_async(bad)
    swarm._spin_until(f.done, "an answer")
    print("foreign:", f.result().accepted, f.result().reason)
    goal = MissionCommand(command="go_to", centre=[0.0, float("nan"), 1.0], duration=2.0)
    nan = Command.Request(run_id=swarm.run_id, command=goal)
    f = swarm.client.call_async(nan)
    swarm._spin_until(f.done, "an answer")
    print("nan:", f.result().accepted, f.result().reason)
    try:
        swarm.go_to([0.0, 0.0, float("nan")], duration=2.0)
    except ConfigError as exc:
        print("checked here:", exc)
    swarm.takeoff(1.0, duration=2.0)
    e = swarm.emergency()
    print("emergency:", e.version, e.t_start)
    try:
        swarm.hover(1.0)
    except CommandRefused as exc:
        print("after:", exc)
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("api")
    out = tmp / "run"
    swarm = spawn(
        [*launch_cmd(str(SCN), str(out)), "--no-report", "--no-mcap", "--timing", "realtime", "--set", "horizon=45"],
        cwd=ROOT,
    )
    try:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        rc, script_out, script_err = communicate(spawn([sys.executable, str(EXAMPLE)], cwd=ROOT, env=env), 150)
        rc2, after_out, after_err = communicate(spawn([sys.executable, "-c", AFTER], cwd=ROOT, env=env), 60)
        rc_swarm, swarm_out, swarm_err = communicate(swarm, 120)
    finally:
        stop(swarm)
    assert rc == 0, script_out + script_err
    assert rc2 == 0, after_out + after_err
    assert rc_swarm == 0, swarm_out[-3000:] + swarm_err[-3000:]
    decisions = [json.loads(x) for x in (out / "commands.jsonl").read_text().splitlines()]
    return out, script_out, after_out, decisions


@pytest.mark.timeout(400)
def test_the_example_mission_flies_on_the_real_time_swarm(flown):
    out, script_out, _, decisions = flown
    cmds = [d for d in decisions if d["kind"] == "command" and d["source"] == "/swarm/command"]
    names = [(d["command"], d["verdict"]) for d in cmds]
    assert names[:5] == [
        ("takeoff", "accepted"),
        ("go_to", "refused"),
        ("formation", "accepted"),
        ("go_to", "accepted"),
        ("land", "accepted"),
    ], names
    assert "refused as expected: go_to refused: the prediction crossed" in script_out
    # each accepted command's outcome at its end (commands.jsonl), within 5 cm of the plan, none preempted
    outcomes = [d for d in decisions if d["kind"] == "outcome"][:4]
    assert [d["command"] for d in outcomes] == ["takeoff", "formation", "go_to", "land"], outcomes
    assert all("preempted_by" not in d and d["max_error_m"] < 0.05 for d in outcomes), outcomes
    rec = Record(out)
    t, x, y, z = rec.t, rec.agent("x"), rec.agent("y"), rec.agent("z")
    # the refused go_to (10 m in 1 s) moved nothing: at the formation's start the centre is still over the start
    form = cmds[2]
    k = int(np.searchsorted(t, form["t_start"]))
    np.testing.assert_allclose([x[k].mean(), y[k].mean(), z[k].mean()], [0.0, 0.0, 1.5], atol=0.05)
    # the go_to's goal (the script's [1.0, 0.5, 1.5]) reached at its end
    go = cmds[3]
    k = int(np.searchsorted(t, go["ends"]))
    np.testing.assert_allclose([x[k].mean(), y[k].mean(), z[k].mean()], [1.0, 0.5, 1.5], atol=0.05)
    # landed where the formation (1.5 times the scenario's offsets) put them, and on the ground
    land = cmds[4]
    k = int(np.searchsorted(t, land["ends"] + 1.0))
    np.testing.assert_allclose(np.c_[x[k], y[k]], [1.0, 0.5] + 1.5 * OFFSETS, atol=0.05)
    assert np.all(z[k] == 0.0)
    m = json.loads((out / "metrics.json").read_text())
    assert sorted(e["agent"] for e in m["ground"]["events"] if e["event"] == "touchdown")[:3] == [1, 2, 3]
    # every agent held each version before its start (the emergency's starts at the next row: the
    # plant flies the fallback itself, whoever holds it)
    late = [a for a in m["mission"]["late_acknowledgements"] if a["t_start"] != m["mission"]["emergency_at"]]
    assert late == []


@pytest.mark.timeout(400)
def test_the_reference_of_the_real_time_swarm_has_no_step(flown):
    out = flown[0]
    rec = Record(out)
    dt = rec.t[1] - rec.t[0]
    for c in ("xd", "yd", "zd", "vxd", "vyd", "vzd"):
        assert_smooth(rec.agent(c), c)  # no step in the desired position or velocity
        assert_smooth(np.diff(rec.agent(c), axis=0) / dt, c + " rate")  # nor in their rates


@pytest.mark.timeout(400)
def test_foreign_malformed_and_late_commands_are_refused_and_the_emergency_acts(flown):
    out, _, after, decisions = flown
    assert f"params: True {out}" in after  # the simulator's parameter services are on
    assert "foreign: False the command is for run" in after
    assert "nan: False" in after and "centre[1]: must be finite" in after
    assert "checked here: command (go_to).centre[2]: must be finite" in after
    assert "after: hover refused: after the emergency stop at t = " in after
    m = json.loads((out / "metrics.json").read_text())
    e = m["mission"]["emergency_at"]
    assert m["completed"] and e is not None
    # from the emergency on, in the air, the plant flew the fallback: hover thrust m g / (cos phi
    # cos theta) from the recorded attitude, and roll and pitch levelled
    rec = Record(out)
    k = int(np.searchsorted(rec.t, e)) + 1
    phi, theta = rec.agent("phi")[k:], rec.agent("theta")[k:]
    assert np.all(rec.agent("z")[k] > 0.5)  # it happened in the air
    mass = load_scenario(SCN).params[0].mass
    np.testing.assert_allclose(rec.agent("u1")[k:], mass * G / (np.cos(phi) * np.cos(theta)), rtol=1e-9)
    assert np.all(np.abs(phi[100:]) < 0.02) and np.all(np.abs(theta[100:]) < 0.02)
    # every agent came to hold every version, the emergency's included
    accepted = sum(1 for d in decisions if d["kind"] == "command" and d["verdict"] == "accepted")
    assert m["mission"]["acknowledged_s"]["n"] == accepted
