"""The MCAP file holds every message the run published, read back by an independent reader.

A 100 s run (10,001 steps) through blf-launch; the file is read with ``rosbags``
(its own CDR decoder, the types taken from the file's ros2msg schemas), not with
the ``mcap`` library the recorder writes with.
"""

import json
import os

import pytest
import yaml

from proc import communicate, spawn

from helpers import ROOT, launch_cmd

CFG = ROOT / "config"
pytestmark = [pytest.mark.ros]

HORIZON = 100.0


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mcap") / "run"
    p = spawn(
        [
            *launch_cmd(str(CFG / "s1_distributed.yaml"), str(out)),
            "--no-report",
            "--set",
            f"horizon={HORIZON}",
        ],
        cwd=ROOT,
    )
    rc, stdout, stderr = communicate(p, 400)
    assert rc == 0, stdout + stderr
    return out, stdout, json.loads((out / "metrics.json").read_text())


@pytest.mark.timeout(600)
def test_every_published_message_is_in_the_file(long_run):
    from rosbags.highlevel import AnyReader

    out, stdout, m = long_run
    steps = m["steps"] + 1
    assert steps == 10001
    published = m["published"]
    for a in (1, 2, 3):
        for kind in ("state", "consensus", "control"):
            assert published[f"/agent_{a}/{kind}"] == steps, (a, kind)
        assert published[f"/agent_{a}/pose"] == (steps - 1) // 10 + 1  # viz_every = 10
    assert published["/clock"] == steps and published["/blf/sim/status"] == 2  # running, completed
    assert published["/swarm/status"] == 2
    with AnyReader([out / "run.mcap"]) as reader:
        counts = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        # the file holds exactly what was published, topic by topic
        assert {t: n for t, n in counts.items() if n} == {t: n for t, n in published.items() if n}
        # and every message decodes, the custom ones field by field plausible
        seen = {}
        for conn, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
            if conn.msgtype == "blf_swarm_msgs/msg/SwarmStatus":  # no header: its own step and time
                assert msg.run_id == m["run_id"] and 0 <= msg.step < steps and msg.t == msg.step * 0.01
                assert msg.state in ("running", "completed") and list(msg.members) == [1, 2, 3]
            elif conn.msgtype.startswith("blf_swarm_msgs/"):
                assert msg.run_id == m["run_id"] and 0 <= msg.step < steps
                # log time = simulated time of the message (ns)
                assert timestamp == msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                if conn.msgtype.endswith("ConsensusState"):
                    assert len(msg.q_alpha2) == 3 and len(msg.q_alpha4) == 6
            elif conn.msgtype == "visualization_msgs/msg/MarkerArray":
                stamp = msg.markers[0].header.stamp  # markers: their own simulated time
                assert timestamp == stamp.sec * 10**9 + stamp.nanosec
        assert seen == {t: n for t, n in counts.items() if n}
    # the comparison is in metrics.json and the summary
    check = m["mcap"]
    assert check["lost"] == 0 and all(t["expected"] == t["recorded"] for t in check["topics"].values())
    assert "every published message recorded" in stdout and "warning: mcap" not in stdout


@pytest.mark.timeout(600)
def test_channels_carry_the_writers_qos_for_ros2_bag_play(long_run):
    from mcap.reader import make_reader

    out, _, _ = long_run
    with open(out / "run.mcap", "rb") as f:
        channels = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    state = yaml.safe_load(channels["/agent_1/state"].metadata["offered_qos_profiles"])
    assert len(state) == 1  # one publisher: the simulator
    assert state[0]["reliability"] == "reliable" and state[0]["durability"] == "transient_local"
    consensus = yaml.safe_load(channels["/agent_2/consensus"].metadata["offered_qos_profiles"])
    # the agents offer a deadline and a liveliness lease of step_timeout / 2 (5 s by default)
    assert consensus[0]["deadline"] == {"sec": 5, "nsec": 0}
    assert consensus[0]["liveliness"] == "automatic"
    clock = yaml.safe_load(channels["/clock"].metadata["offered_qos_profiles"])
    assert clock[0]["durability"] == "volatile" and clock[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_a_frozen_recorder_does_not_stop_the_run_and_its_loss_is_reported(tmp_path):
    """The simulator waits for the recorder at most step_timeout, then goes on without it:
    the run completes, and what the recorder missed is counted per topic and warned about."""
    import signal
    import time
    from blf_sim.processes import run_processes
    from proc import wait_until

    out = tmp_path / "run"
    p = spawn(
        [
            *launch_cmd(str(CFG / "s1_distributed.yaml"), str(out)),
            "--step-timeout",
            "3",
            "--no-report",
            "--set",
            "horizon=100",
        ],
        cwd=ROOT,
    )
    # long enough that the run cannot end while the recorder is stopped (at ~700 steps/s without it,
    # 40 s of simulated time could: the launcher then killed the stopped recorder)
    log = out / "logs" / "blf_sim.log"
    bag = None
    try:
        assert wait_until(lambda: log.exists() and "progress: step" in log.read_text(), 120), "never started"
        bags = [pid for pid, cmd in run_processes(out).items() if b"blf_sim.bag_node" in cmd]
        assert len(bags) == 1, (bags, log.read_text()[-2000:])
        bag = bags[0]
        os.kill(bag, signal.SIGSTOP)
        time.sleep(6.0)  # longer than step_timeout: the simulator stops waiting
        os.kill(bag, signal.SIGCONT)
        bag = None
        rc, stdout, stderr = communicate(p, 200)
    finally:
        if bag is not None:
            try:
                os.kill(bag, signal.SIGCONT)
            except ProcessLookupError:
                pass
    assert rc == 0, stdout + stderr
    text = log.read_text()
    assert "the MCAP recorder holds nothing past step" in text and "the run goes on without waiting" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["mcap"]["lost"] > 0, m.get("mcap")
    lossy = [t for t, v in m["mcap"]["topics"].items() if v["lost"]]
    assert all(v["expected"] == v["recorded"] + v["lost"] for v in m["mcap"]["topics"].values())
    for topic in lossy:
        assert f"warning: mcap lost {m['mcap']['topics'][topic]['lost']} of" in stdout and topic in stdout
