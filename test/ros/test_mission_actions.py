"""Mission commands as the ``/swarm/fly`` action (blf_swarm_msgs/action/Fly, blf_sim.actions),
through the Python API (blf_ros.swarm.Swarm.fly), on the ROS swarm in real time and in the
lockstep: feedback that is the record's (each agent's error and the true margins of the row it
names), the goal's end as commands.jsonl tells it (reached, refused, preempted), a cancel that
brings the swarm to rest, a cancel refused for a formation. No speed is asserted."""

import json
import os
import sys

import numpy as np
import pytest

from blf_core.record.store import Record
from proc import communicate, spawn, stop

from helpers import ROOT, launch_cmd

SCN = ROOT / "config" / "mission_demo.yaml"

pytestmark = pytest.mark.ros

CLIENT = """
import json, sys
from action_msgs.msg import GoalStatus
from blf_ros.swarm import CommandRefused, Swarm
from blf_swarm_msgs.action import Fly
from blf_swarm_msgs.msg import MissionCommand
from blf_swarm_msgs.srv import Command

STATUS = {GoalStatus.STATUS_SUCCEEDED: "succeeded", GoalStatus.STATUS_ABORTED: "aborted",
          GoalStatus.STATUS_CANCELED: "canceled"}
WIDE = [[1.5, 0.0, 0.0], [-0.75, 1.299038105676658, 0.0], [-0.75, -1.299038105676658, 0.0]]
CANCEL = CANCEL_AT


def report(name, flight, r, **extra):
    fb = [{"t": f.t, "progress": f.progress, "version": f.plan_version, "margins": list(f.min_margins),
           "ids": list(f.agent_ids), "errors": list(f.errors)} for f in flight.feedbacks]
    res = r.result
    print("RESULT " + json.dumps({"name": name, "status": STATUS.get(r.status, r.status), "outcome": res.outcome,
          "reason": res.reason, "version": res.version, "t_start": res.t_start, "ends": res.ends,
          "t_end": res.t_end, "predicted": list(res.predicted_margins), "min_margins": list(res.min_margins),
          "ids": list(res.agent_ids), "errors": list(res.errors), "feedback": fb, **extra}), flush=True)


with Swarm(timeout=60.0) as swarm:
    f = swarm.fly({"command": "takeoff", "height": 1.5, "duration": 3.0})
    report("takeoff", f, f.result())
    try:
        swarm.fly({"command": "go_to", "centre": [10.0, 0.0, 1.5], "duration": 1.0})
        print("REFUSED none")
    except CommandRefused as exc:
        print("REFUSED " + json.dumps(str(exc)), flush=True)
    # another run's goal: refused by the simulator, with its reason
    other = swarm.actions.send_goal_async(Fly.Goal(run_id=swarm.run_id + 1, command=MissionCommand(command="hover",
                                          duration=1.0)))
    swarm._spin_until(other.done, "the foreign goal taken")
    res = other.result().get_result_async()
    swarm._spin_until(res.done, "the foreign goal's end")
    print("FOREIGN " + json.dumps([STATUS.get(res.result().status), res.result().result.reason]), flush=True)
    f = swarm.fly({"command": "go_to", "centre": [3.0, 0.0, 1.5], "duration": 8.0}, wait=False, stop_duration=2.0)
    swarm._spin_until(lambda: any(x.progress >= CANCEL for x in f.feedbacks), "the go_to under way", 120.0)
    t_cancel = swarm.t
    ok = f.cancel()
    report("go_to", f, f.result(), cancel_accepted=ok, t_cancel=t_cancel)
    swarm.wait(3.0)
    f = swarm.fly({"command": "formation", "offsets": WIDE, "duration": 3.0}, wait=False)
    ok = f.cancel()
    report("formation", f, f.result(), cancel_accepted=ok)
    # a robot's own commands: robot 3 to a goal, robot 2 to a new offset; a hover for one robot is refused
    swarm.go_to([1.0, 0.0, 1.5], duration=4.0)
    a = swarm.robot("agent_3").go_to([1.0, -2.0, 1.5], duration=3.0)
    b = swarm.robot("agent_2").offset([-0.75, 2.0, 0.0], duration=3.0)
    print("ROBOT " + json.dumps([[a.version, a.t_start, a.ends], [b.version, b.t_start, b.ends]]), flush=True)
    one = swarm.robot("agent_1")
    req = Command.Request(run_id=swarm.run_id, command=MissionCommand(command="hover", duration=1.0))
    fut = one.client.call_async(req)
    swarm._spin_until(fut.done, "the robot's answer")
    print("ROBOT_REFUSED " + json.dumps([fut.result().accepted, fut.result().reason]), flush=True)
    f = swarm.fly({"command": "land", "duration": 4.0})
    report("land", f, f.result())
"""


def _fly(tmp, timing, horizon, cancel_at):
    out = tmp / "run"
    swarm = spawn(
        [
            *launch_cmd(str(SCN), str(out)),
            "--no-report",
            "--no-mcap",
            "--timing",
            timing,
            "--set",
            f"horizon={horizon}",
        ],
        cwd=ROOT,
    )
    try:
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        script = CLIENT.replace("CANCEL_AT", repr(cancel_at))
        rc, script_out, script_err = communicate(spawn([sys.executable, "-c", script], cwd=ROOT, env=env), 300)
        rc_swarm, swarm_out, swarm_err = communicate(swarm, 200)
    finally:
        stop(swarm)
    assert rc == 0, script_out[-3000:] + script_err[-3000:]
    assert rc_swarm == 0, swarm_out[-3000:] + swarm_err[-3000:]
    results = {}
    for line in script_out.splitlines():
        kind, _, rest = line.partition(" ")
        if kind == "RESULT":
            r = json.loads(rest)
            results[r["name"]] = r
        elif kind in ("REFUSED", "FOREIGN", "ROBOT", "ROBOT_REFUSED"):
            results[kind] = json.loads(rest) if rest != "none" else None
    decisions = [json.loads(x) for x in (out / "commands.jsonl").read_text().splitlines()]
    return out, results, decisions


@pytest.fixture(scope="module")
def realtime(tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("fly_rt"), "realtime", 70, 0.3)


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
    return _fly(tmp_path_factory.mktemp("fly_ls"), "lockstep", 200, 0.1)


def _row(rec, t):
    k = int(round(t / (rec.t[1] - rec.t[0])))
    assert abs(rec.t[k] - t) < 1e-9
    return k


def _check_feedback(rec, r, exact_ab5):
    """Every feedback is the record at the row it names: each agent's error |p - p_d| and, since
    t_start, the smallest true margins (a_b5: the agents' own, exact in the lockstep)."""
    fb = r["feedback"]
    assert fb, r["name"]
    pos = np.stack([rec.agent(c) for c in ("x", "y", "z")], axis=-1)
    des = np.stack([rec.agent(c) for c in ("xd", "yd", "zd")], axis=-1)
    err = np.linalg.norm(pos - des, axis=-1)
    margins = np.c_[rec.col("ab1"), rec.col("ae1"), rec.col("ab3"), rec.col("ae3"), rec.agent("ab5").min(1)]
    low = np.full(5, np.inf)
    ts = [f["t"] for f in fb]
    assert ts == sorted(ts)
    for f in fb:
        k = _row(rec, f["t"])
        assert f["ids"] == [1, 2, 3]
        np.testing.assert_allclose(f["errors"], err[k], rtol=0, atol=1e-12)
        if f["t"] >= r["t_start"] - 1e-9:
            low = np.minimum(low, margins[k])
            np.testing.assert_allclose(f["margins"][:4], low[:4], rtol=1e-12)
            if exact_ab5:
                np.testing.assert_allclose(f["margins"][4], low[4], rtol=1e-12)
            assert np.all(np.asarray(f["margins"]) > 0)
        expect = np.clip((f["t"] - r["t_start"]) / (r["ends"] - r["t_start"]), 0.0, 1.0)
        assert f["progress"] == pytest.approx(expect, abs=1e-12)
    np.testing.assert_allclose(r["min_margins"][:4], low[:4], rtol=1e-12)


def _check(flown, exact_ab5, lockstep):
    out, results, decisions = flown
    rec = Record(out)
    t = rec.t
    lines = {(d["kind"], d.get("version")): d for d in decisions if d.get("version") is not None}
    # the take-off: succeeded at its end, as commands.jsonl's outcome says; feedback is the record
    tk = results["takeoff"]
    assert (tk["status"], tk["outcome"], tk["reason"]) == ("succeeded", "reached", "")
    assert lines[("outcome", tk["version"])]["t"] == pytest.approx(tk["t_end"])
    assert tk["t_end"] == pytest.approx(tk["ends"])
    assert len(tk["predicted"]) == 5 and min(tk["predicted"]) > 0
    _check_feedback(rec, tk, exact_ab5)
    assert max(f["progress"] for f in tk["feedback"]) > 0.9
    k = _row(rec, tk["t_end"])
    assert np.mean(rec.agent("z")[k]) == pytest.approx(1.5, abs=0.05)
    # a goal that would clip the rotors: refused before anything moves, with the simulator's reason
    assert "prediction crossed" in results["REFUSED"] and "rotors would be clipped" in results["REFUSED"]
    refused = [d for d in decisions if d["kind"] == "command" and d["verdict"] == "refused"]
    assert [d["command"] for d in refused] == ["go_to"]
    assert results["FOREIGN"][0] == "aborted" and "the command is for run" in results["FOREIGN"][1]
    # the cancelled go_to: a hover from as soon as it could start, the go_to preempted by it, the
    # swarm at rest after the hover's end
    go = results["go_to"]
    assert go["cancel_accepted"] is True
    assert (go["status"], go["outcome"]) == ("canceled", "canceled"), go
    hover = [d for d in decisions if d["kind"] == "command" and d["command"] == "hover" and d["verdict"] == "accepted"]
    assert len(hover) == 1 and hover[0]["ends"] - hover[0]["t_start"] == pytest.approx(2.0)
    assert f"plan version {hover[0]['version']}" in go["reason"]
    assert go["t_cancel"] - 0.05 <= hover[0]["t"] and hover[0]["t_start"] < go["ends"]
    assert lines[("outcome", go["version"])]["preempted_by"] == "hover"
    _check_feedback(rec, go, exact_ab5)
    k = _row(rec, round(hover[0]["ends"], 2))
    rest = np.c_[rec.agent("xd")[k], rec.agent("yd")[k], rec.agent("zd")[k]]
    for j in (k, k + 100):  # the plan holds still after the hover's end, the swarm with it
        np.testing.assert_allclose(np.c_[rec.agent("xd")[j], rec.agent("yd")[j], rec.agent("zd")[j]], rest, atol=1e-12)
    assert np.all(np.abs(np.c_[rec.agent("vxd")[k], rec.agent("vyd")[k], rec.agent("vzd")[k]]) < 1e-12)
    j = k + 100
    np.testing.assert_allclose(np.c_[rec.agent("x")[j], rec.agent("y")[j], rec.agent("z")[j]], rest, atol=0.05)
    k0 = _row(rec, round(hover[0]["t_start"], 2))
    assert np.mean(rec.agent("vxd")[k0]) > 1e-3  # it stopped a moving swarm
    if lockstep:  # the hover starts at the next step: short of the goal x = 3 (in real time it
        # starts 1.5 s or more after the cancel, and stopping from there may carry it past the goal)
        assert rest[:, 0].mean() < 3.0 - 0.1, rest
    # the formation: cancel refused, reached at its end
    fm = results["formation"]
    assert fm["cancel_accepted"] is False and (fm["status"], fm["outcome"]) == ("succeeded", "reached")
    # a robot's own commands move only its place: robot 3 at its goal, robot 2 at its new offset,
    # the others where the formation had them (the centre at the go_to's [1, 0, 1.5])
    (va, sa, ea), (vb, sb, eb) = results["ROBOT"]
    robot = {d["version"]: d for d in decisions if d["kind"] == "command" and d.get("verdict") == "accepted"}
    assert robot[va]["source"] == "/agent_3/command" and robot[vb]["source"] == "/agent_2/command"
    assert robot[va]["command"] == robot[vb]["command"] == "formation"
    pos = np.stack([rec.agent(c) for c in ("x", "y", "z")], axis=-1)
    wide = np.array([[1.5, 0.0, 0.0], [-0.75, 1.299038105676658, 0.0], [-0.75, -1.299038105676658, 0.0]])
    centre = np.array([1.0, 0.0, 1.5])
    ka, kb = _row(rec, round(sb - 0.01, 2)), _row(rec, round(eb, 2))
    np.testing.assert_allclose(pos[ka], [centre + wide[0], centre + wide[1], [1.0, -2.0, 1.5]], atol=0.05)
    np.testing.assert_allclose(pos[kb], [centre + wide[0], centre + [-0.75, 2.0, 0.0], [1.0, -2.0, 1.5]], atol=0.05)
    assert sa < ea <= sb or sa >= eb  # one after the other
    ok, why = results["ROBOT_REFUSED"]
    assert ok is False and "a robot's own command is formation" in why and "got 'hover'" in why
    ld = results["land"]
    assert (ld["status"], ld["outcome"]) == ("succeeded", "reached")
    assert lines[("outcome", ld["version"])]["max_error_m"] < 0.1
    assert t[-1] > ld["ends"]


@pytest.mark.timeout(600)
def test_fly_goals_on_the_real_time_swarm(realtime):
    _check(realtime, exact_ab5=False, lockstep=False)


@pytest.mark.timeout(600)
def test_fly_goals_on_the_lockstep_swarm(lockstep):
    _check(lockstep, exact_ab5=True, lockstep=True)
