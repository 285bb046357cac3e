"""Agents leaving and joining the ROS swarm in real time (blf-launch --timing realtime --kill/--start).

The launcher kills an agent's process (SIGKILL: it tells nobody) or starts a new one at the
simulated times the simulator tells it; the survivors find the silent neighbour gone after
timing.leave_after, agree on the members by max-consensus and go on; a restarted agent joins.
The assertions compare memberships, completion and tracking, not speeds, so that they hold on a
loaded 2-core machine."""
import json
import os
import pathlib
import sys

import pytest

from proc import communicate, spawn

ROOT = pathlib.Path(__file__).resolve().parents[1]
HELIX4 = ROOT / "config" / "helix4_distributed.yaml"      # ring 1-2-3-4-1
S1 = ROOT / "config" / "s1_distributed.yaml"              # path 1-2-3
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]

pytestmark = pytest.mark.ros


def _launch(scenario, out, args, timeout=180):
    cmd = [sys.executable, "-m", "blf_sim.launch", str(scenario), "--out", str(out), "--domain-id",
           os.environ["ROS_DOMAIN_ID"], "--grace", "2", "--no-report", "--no-mcap", "--timing", "realtime", *args]
    for s in TUNED:
        cmd += ["--set", s]
    rc, stdout, stderr = communicate(spawn(cmd, cwd=ROOT), timeout)
    assert rc == 0, stdout[-3000:] + stderr[-3000:]
    return json.loads((out / "metrics.json").read_text()), stdout


def test_a_killed_agent_of_a_ring_leaves_and_the_three_survivors_complete(tmp_path):
    """Ring of 4, agent 3 killed at t = 6 s: the run completes; the record holds the kill and the
    change of members to [1, 2, 4] found about leave_after (0.5 s) later; the survivors track, and
    their estimates agree with the true margins of the 3-agent swarm."""
    m, out = _launch(HELIX4, tmp_path / "kill", ["--set", "horizon=14", "--kill", "3@6"])
    assert m["completed"]
    mb = m["membership"]
    assert [f["kind"] for f in m["launcher"]["faults"]] == ["kill"]
    kill = mb["faults"][0]
    assert (kill["kind"], kill["agent"], kill["t"]) == ("kill", 3, 6.0)
    assert mb["changes"][0]["members"] == [1, 2, 4] and mb["changes"][0]["components"] == [[1, 2, 4]]
    # found after leave_after of silence, not before; at most a second later on a loaded machine
    assert 0.5 - 0.02 <= kill["plant_sees_s"] <= 1.5
    only = mb["members_only"]
    assert only["steady_state_error_m"]["3"] is None
    for a in ("1", "2", "4"):
        assert only["steady_state_error_m"][a] < 0.02, only
        for k, v in only["estimate_error"][a].items():
            assert v < 5e-3, (a, k, v)          # |estimate - true 3-agent margin|, m^2, last 5 s
    assert "killed blf_agent_3" in out


def test_killing_the_middle_of_a_path_leaves_two_swarms_of_one(tmp_path):
    """Path 1-2-3, agent 2 killed at t = 6 s: the graph of the members falls apart; each end goes
    on as a swarm of its own (N = 1) and the run completes with both tracking."""
    m, _ = _launch(S1, tmp_path / "mid", ["--set", "horizon=14", "--kill", "2@6"])
    assert m["completed"]
    ch = m["membership"]["changes"]
    assert ch[-1]["members"] == [1, 3] and ch[-1]["components"] == [[1], [3]]
    only = m["membership"]["members_only"]
    for a in ("1", "3"):
        assert only["steady_state_error_m"][a] < 0.05, only


def test_a_join_outside_the_formation_barrier_is_refused_and_the_swarm_goes_on(tmp_path):
    """Agent 3 killed at t = 5 s and started again at t = 6.5 s: the killed quadcopter flew on
    under the plant's fallback (level, hover thrust) and drifted from the formation until the new
    process runs (about 2 s later); it would join outside the formation barrier (ke3 = 0.4 m), so
    its agent is refused with the reason, and the three others complete."""
    m, _ = _launch(HELIX4, tmp_path / "refused", ["--set", "horizon=12", "--kill", "3@5", "--start", "3@6.5"])
    assert m["completed"]
    ref = m["membership"]["refused_joins"]
    assert ref and ref[0]["agent"] == 3 and "join refused" in ref[0]["reason"] and "a_e3" in ref[0]["reason"], ref
    assert m["membership"]["changes"][-1]["members"] == [1, 2, 4]
