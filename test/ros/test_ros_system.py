"""The distributed ROS 2 system: launcher, separate nodes, lockstep, topologies, faults.

Every test starts real processes (the launcher, one simulator node, one agent
node per quadcopter) under the session's reserved ROS_DOMAIN_ID and LOCALHOST
discovery, and stops all of them.
"""

import json
import os
import pathlib
import signal
import sys
import time

import numpy as np
import pytest

from proc import communicate, spawn, stop, swarm_processes, wait_until

from helpers import ROOT, launch_cmd, read_table, rows_on_disk

CFG = ROOT / "config"
pytestmark = [pytest.mark.ros]


def launch(out, scenario="s1_distributed.yaml", *extra, topology=None):
    cmd = launch_cmd(CFG / scenario, out, "--step-timeout", "5", *extra, topology=topology and CFG / topology)
    return spawn(cmd, cwd=ROOT)


def wait_for_steps(out, timeout=90):
    """Wait until the simulator of the run in *out* reports progress past step 0."""
    log = out / "logs" / "blf_sim.log"
    assert wait_until(
        lambda: (
            log.exists() and "progress: step" in log.read_text() and "step 0/" not in log.read_text().splitlines()[-1]
        ),
        timeout,
    ), "the run never started"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ros") / "run"
    p = launch(out, "s1_distributed.yaml", "--set", "horizon=1")
    rc, stdout, stderr = communicate(p, 120)
    return out, rc, stdout, stderr


@pytest.mark.timeout(180)
def test_launcher_runs_three_agents_to_a_complete_record(short_run):
    out, rc, stdout, stderr = short_run
    assert rc == 0, stdout + stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is True and m["engine"] == "ros" and m["steps"] == 100 and m["rows"] == 101
    assert "completed: s1_distributed" in stdout and f"record: {out}" in stdout
    assert sorted(p.name for p in (out / "logs").iterdir()) == [
        "blf_agent_1.log",
        "blf_agent_2.log",
        "blf_agent_3.log",
        "blf_bag.log",
        "blf_sim.log",
    ]
    assert swarm_processes(out) == []
    assert (out / "report.md").exists() and len(list((out / "figures").glob("*.png"))) == 9


@pytest.mark.timeout(180)
def test_ros_run_is_recorded_as_mcap_with_every_topic(short_run):
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from blf_swarm_msgs.msg import ConsensusState

    out, rc_, _, _ = short_run
    assert rc_ == 0
    with open(out / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        for a in (1, 2, 3):
            for kind in ("state", "consensus", "control"):
                assert counts[f"/agent_{a}/{kind}"] == 101, (a, kind, counts)
        assert counts["/clock"] == 101 and counts["/blf/sim/status"] >= 2
        # RViz topics every viz_every = 10 steps (published because the recorder subscribes)
        assert all(counts[f"/agent_{a}/pose"] == 11 for a in (1, 2, 3)) and counts["/blf/markers"] == 11, counts
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas["blf_swarm_msgs/msg/ConsensusState"].encoding == "ros2msg"
        assert b"MSG: std_msgs/Header" in schemas["blf_swarm_msgs/msg/ConsensusState"].data
        steps = []
        for schema, channel, message in reader.iter_messages(topics=["/agent_2/consensus"]):
            m = deserialize_message(message.data, ConsensusState)
            assert m.agent_id == 2 and len(m.q_alpha2) == 3
            steps.append(m.step)
        assert steps == list(range(101))


@pytest.mark.timeout(180)
def test_recorded_messages_equal_the_run_record(short_run):
    """What a recorder sees on the wire (run.mcap, read with rclpy's typesupport) is what the
    run record says: every agent's state, control and consensus errors at every step, field by
    field against the timeseries.csv columns of docs/RUN_RECORD.md."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

    out, rc_, _, _ = short_run
    assert rc_ == 0
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    types = {"state": AgentState, "control": AgentControl, "consensus": ConsensusState}
    seen = {}
    with open(out / "run.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            parts = channel.topic.split("/")  # /agent_<a>/<kind>
            if len(parts) != 3 or parts[2] not in types:
                continue
            a, kind = int(parts[1].split("_")[1]), parts[2]
            m = deserialize_message(message.data, types[kind])
            assert m.agent_id == a
            row = data[int(m.step)]
            assert row["step"] == m.step
            col = lambda name: row[f"{name}_{a}"]  # noqa: E731
            if kind == "state":
                assert list(m.position) == [col("x"), col("y"), col("z")]
                assert list(m.velocity) == [col("vx"), col("vy"), col("vz")]
                assert list(m.euler) == [col("phi"), col("theta"), col("psi")]
                assert list(m.body_rates) == [col("p"), col("q"), col("r")]
            elif kind == "control":
                assert [m.thrust, *m.torque] == [col("u1"), col("tau_phi"), col("tau_theta"), col("tau_psi")]
                assert list(m.desired_euler) == [col("phid"), col("thetad"), col("psid")]
                assert [m.ab5, m.ab1, m.ae1, m.ab3, m.ae3] == [
                    col("ab5"),
                    col("ab1_est"),
                    col("ae1_est"),
                    col("ab3_est"),
                    col("ae3_est"),
                ]
                assert [m.alpha2, *m.alpha4] == [col("alpha2"), col("alpha4x"), col("alpha4y")]
                assert m.saturated == bool(col("saturated"))
            else:
                assert m.e1 == col("z") - col("zd")
                assert list(m.e3) == [col("x") - col("xd"), col("y") - col("yd")]
                assert m.e1_dot == col("vz") - col("vzd")
                assert list(m.e3_dot) == [col("vx") - col("vxd"), col("vy") - col("vyd")]
            seen[a, kind] = seen.get((a, kind), 0) + 1
    assert seen == {(a, k): 101 for a in (1, 2, 3) for k in types}, seen


@pytest.mark.timeout(180)
def test_ros_run_equals_offline_distributed_run(short_run, tmp_path):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    out, rc, _, _ = short_run
    assert rc == 0
    run(load_scenario(CFG / "s1_distributed.yaml", ["horizon=1"]), tmp_path / "offline", progress=False)
    a, b = read_table(out), read_table(tmp_path / "offline")
    assert a.shape == b.shape == (101, a.shape[1])
    # bit for bit: the agent nodes and the offline engine run the same compiled kernels
    # (blf_core.kernels) and the messages carry float64 exactly
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


@pytest.mark.timeout(180)
@pytest.mark.slow
@pytest.mark.parametrize(
    "form",
    [
        ["consensus.row_inputs=sum_preserving"],
        ["control.form=robust"],
        ["control.form=robust", "control.attitude_filter=true"],
    ],
)
def test_the_other_forms_run_on_ros_as_offline(tmp_path, form):
    """consensus.row_inputs: sum_preserving (the agent nodes publish their per-row inputs,
    ConsensusState r_alpha2, r_alpha4, and read their neighbours') and control.form: robust
    (the formation damping; with the attitude filter, each agent's own command filter): the
    record equals the offline engine's bit for bit, and differs from the paper's form."""
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    sets = ["horizon=1", *form]
    p = launch(tmp_path / "ros", "s1_distributed_tuned.yaml", *[a for s in sets for a in ("--set", s)])
    rc, stdout, stderr = communicate(p, 150)
    assert rc == 0, stdout + stderr
    run(load_scenario(CFG / "s1_distributed_tuned.yaml", sets), tmp_path / "offline", progress=False)
    run(load_scenario(CFG / "s1_distributed_tuned.yaml", sets[:1]), tmp_path / "paper", progress=False)
    a, b = read_table(tmp_path / "ros"), read_table(tmp_path / "offline")
    c = read_table(tmp_path / "paper")
    assert a.shape == b.shape == c.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])
    assert not np.array_equal(b[~np.isnan(b)], c[~np.isnan(c)])


@pytest.mark.timeout(180)
def test_rclpy_executor_gives_the_same_record_as_the_lean_one(short_run, tmp_path):
    """The default LeanExecutor is a speed-up only: rclpy's SingleThreadedExecutor
    (BLF_EXECUTOR=single) produces the same run record."""
    out, rc, _, _ = short_run
    assert rc == 0
    env = dict(os.environ, BLF_EXECUTOR="single")
    cmd = launch_cmd(
        CFG / "s1_distributed.yaml",
        tmp_path / "single",
        "--set",
        "horizon=1",
        "--step-timeout",
        "5",
        "--no-mcap",
        "--no-report",
    )
    rc2, stdout, stderr = communicate(spawn(cmd, cwd=ROOT, env=env), 120)
    assert rc2 == 0, stdout + stderr
    a, b = read_table(out), read_table(tmp_path / "single")
    assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


@pytest.mark.timeout(180)
def test_agents_hosted_in_one_process_give_the_same_record(short_run, tmp_path):
    """--agents-per-process 2: three agent nodes in two processes (one node per agent,
    same topics), and the same run record as one process per agent."""
    out, rc, _, _ = short_run
    assert rc == 0
    run = tmp_path / "grouped"
    rc2, stdout, stderr = communicate(
        launch(
            run, "s1_distributed.yaml", "--set", "horizon=1", "--no-mcap", "--no-report", "--agents-per-process", "2"
        ),
        120,
    )
    assert rc2 == 0, stdout + stderr
    assert "3 agent nodes in 2 process(es)" in stdout
    logs = sorted(p.name for p in (run / "logs").iterdir())
    assert logs == ["blf_agents_1-2.log", "blf_agents_3-3.log", "blf_sim.log"]
    text = (run / "logs" / "blf_agents_1-2.log").read_text()
    assert "[blf_agent_1]: agent 1: completed 100 steps" in text and "[blf_agent_2]: agent 2: completed" in text
    a, b = read_table(out), read_table(run)
    assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])
    assert swarm_processes(run) == []


@pytest.mark.timeout(240)
@pytest.mark.slow
def test_every_agent_is_a_separate_node_that_reads_only_its_state_and_neighbours(tmp_path):
    import rclpy
    from blf_swarm_msgs.msg import ConsensusState
    from blf_ros import interface as ri

    out = tmp_path / "run"
    p = launch(out, "s1_distributed.yaml", "--set", "horizon=60")
    rclpy.init()
    node = rclpy.create_node("blf_test_inspector")
    try:
        names = {f"blf_agent_{a}" for a in (1, 2, 3)} | {"blf_sim"}
        assert wait_until(
            lambda: (rclpy.spin_once(node, timeout_sec=0.1), names <= set(node.get_node_names()))[1], 60
        ), node.get_node_names()
        neighbours = {1: [2], 2: [1, 3], 3: [2]}
        for a, nb in neighbours.items():

            def graph():
                rclpy.spin_once(node, timeout_sec=0.1)
                subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(f"blf_agent_{a}", f"/agent_{a}")}
                pubs = {t for t, _ in node.get_publisher_names_and_types_by_node(f"blf_agent_{a}", f"/agent_{a}")}
                return subs, pubs

            # each agent in its own namespace /agent_<a> (the default names of topology.names); of the
            # swarm-wide topics it reads the simulator's status and plan, and answers the plan
            expect_subs = {f"/agent_{a}/state", "/blf/sim/status", "/swarm/plan"}
            expect_subs |= {f"/agent_{j}/consensus" for j in nb}
            expect_pubs = {
                f"/agent_{a}/consensus",
                f"/agent_{a}/control",
                f"/agent_{a}/fault",
                "/swarm/plan_ack",
                "/rosout",
                "/parameter_events",
            }
            assert wait_until(lambda: graph() == (expect_subs, expect_pubs), 20), (a, graph())
        controls = {f"/agent_{a}/control" for a in (1, 2, 3)}

        def sim_subs():
            rclpy.spin_once(node, timeout_sec=0.1)
            return {t for t, _ in node.get_subscriber_names_and_types_by_node("blf_sim", "/")}

        # the graph cache fills as discovery goes on: the simulator's subscriptions may come last
        assert wait_until(lambda: controls <= sim_subs(), 20), sim_subs()
        sim_subs = sim_subs()
        assert not any("consensus" in t for t in sim_subs)
        got = {1: [], 2: [], 3: []}
        for a in got:
            node.create_subscription(
                ConsensusState,
                f"/agent_{a}/consensus",
                lambda m, a=a: got[a].append((m.agent_id, m.step)),
                ri.lockstep_qos(10),
            )
        assert wait_until(
            lambda: (rclpy.spin_once(node, timeout_sec=0.05), all(len(v) >= 20 for v in got.values()))[1], 60
        ), {a: len(v) for a, v in got.items()}
        for a, msgs in got.items():
            assert {i for i, _ in msgs} == {a}, (a, msgs[:5])
            steps = [k for _, k in msgs]
            assert steps == sorted(steps)
        # the ros2cli stand-in sees the same
        echo = spawn(
            [
                sys.executable,
                "-m",
                "blf_agent.topic_tool",
                "echo",
                "/agent_3/consensus",
                "--count",
                "1",
                "--timeout",
                "20",
            ]
        )
        code, text, err = communicate(echo, 40)
        assert code == 0 and "agent_id: 3" in text and "q_alpha2: [" in text, err
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        # Ctrl-C to the launcher: every child stops, the partial record is kept, exit != 0
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
        rc_, stdout, stderr = communicate(p, 60)
        stop(p)
    assert rc_ != 0, stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and m["rows"] > 20
    assert "SIGINT" in m["launcher"]["stop_reason"]
    assert swarm_processes(out) == []


@pytest.mark.timeout(240)
@pytest.mark.parametrize(
    "scenario,topology,extra,n",
    [
        ("s1_distributed.yaml", "topology_complete3.yaml", ["--set", "gains.k2=5.0"], 3),
        ("helix4_distributed.yaml", "topology_ring4.yaml", [], 4),
    ],
)
@pytest.mark.slow
def test_other_topologies_run_without_code_change(tmp_path, scenario, topology, extra, n):
    out = tmp_path / "run"
    p = launch(out, scenario, "--set", "horizon=0.5", *extra, topology=topology)
    rc, stdout, stderr = communicate(p, 180)
    assert rc == 0, stdout + stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] and m["agents"] == n
    import yaml

    resolved = yaml.safe_load((out / "config.yaml").read_text())
    expect = yaml.safe_load((CFG / topology).read_text())["/**"]["ros__parameters"]["topology"]
    assert resolved["topology"]["agent_ids"] == expect["agent_ids"]
    assert len(resolved["topology"]["edges"]) == len(expect["edges"])


@pytest.mark.timeout(240)
@pytest.mark.slow
def test_killing_an_agent_stops_everything_and_keeps_the_partial_record(tmp_path):
    out = tmp_path / "run"
    p = launch(out, "s1_distributed.yaml", "--set", "horizon=60")
    try:
        wait_for_steps(out)
        victims = [
            pid for pid in swarm_processes(out) if b"agent_id:=2" in pathlib.Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        assert len(victims) == 1
        os.kill(victims[0], signal.SIGKILL)
        t_kill = time.monotonic()
        rc, stdout, stderr = communicate(p, 90)
        elapsed = time.monotonic() - t_kill
    finally:
        stop(p)
    print(f"agent SIGKILL -> launcher finished (every node stopped, record written) after {elapsed:.2f} s")
    assert rc == 1, stdout + stderr
    assert "blf_agent_2" in stdout and "SIGKILL" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and 0 < m["rows"] < 6001
    assert "blf_agent_2" in m["launcher"]["stop_reason"]
    assert m["stop_reason"].startswith("blf_agent_2 (pid ") and "killed by SIGKILL; simulator: " in m["stop_reason"]
    assert swarm_processes(out) == []
    assert elapsed < 30


@pytest.mark.timeout(240)
@pytest.mark.slow
def test_killing_the_simulator_keeps_its_rows_and_a_record_that_says_so(tmp_path):
    """SIGKILL of the simulator: the rows it recorded are on disk (the file grows while the run
    goes: flushed at least once a second, test_record_safety checks the interval on a fake
    clock), the launcher completes metrics.json from every row on disk at the kill (completed:
    false, why), the report is made, every other node stops."""
    import re
    from blf_core.record.store import FLUSH_INTERVAL

    out = tmp_path / "run"
    p = launch(out, "s1_distributed.yaml", "--set", "horizon=60")
    try:
        log = out / "logs" / "blf_sim.log"
        assert wait_until(
            lambda: log.exists() and len(re.findall(r"progress: step (\d+)/", log.read_text())) > 12, 90
        ), "the run never got going"  # > 1500 steps, several flushes
        sim = [
            pid
            for pid in swarm_processes(out)
            if b"blf_sim.sim_node" in pathlib.Path(f"/proc/{pid}/cmdline").read_bytes()
        ]
        assert len(sim) == 1
        first = rows_on_disk(out)
        time.sleep(2.5 * FLUSH_INTERVAL)  # (more than one flush interval on a loaded host)
        last = rows_on_disk(out)
        os.kill(sim[0], signal.SIGKILL)
        rc, stdout, stderr = communicate(p, 90)
    finally:
        stop(p)
    assert rc == 1, stdout + stderr
    assert f"blf_sim (pid {sim[0]}) killed by SIGKILL" in stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and "in_progress" not in m and m["rebuilt"]
    assert last > first > 0, (first, last)  # flushed while the run went on, not only at its end
    assert m["rows"] >= last, (m["rows"], last)  # every row on disk at the kill is in the record
    assert m["stop_reason"].startswith(f"blf_sim (pid {sim[0]}) killed by SIGKILL before the run ended")
    data = read_table(out)
    assert len(data) == m["rows"] > 0 and np.array_equal(data[:, 1], np.arange(m["rows"]))
    assert (out / "report.md").exists() and "STOPPED: s1_distributed" in stdout
    assert swarm_processes(out) == []


@pytest.mark.timeout(240)
def test_nodes_end_when_the_launcher_is_killed(tmp_path):
    """SIGKILL of the launcher itself: every node sees it is gone (it is re-parented) and
    ends; the simulator writes its partial record naming why."""
    out = tmp_path / "run"
    p = launch(out, "s1_distributed.yaml", "--set", "horizon=60")
    try:
        wait_for_steps(out)
        assert len(swarm_processes(out)) == 5  # simulator, three agents, recorder
        os.kill(p.pid, signal.SIGKILL)  # the launcher alone, not its children's groups
        p.wait(timeout=10)
        t_kill = time.monotonic()
        gone = wait_until(lambda: swarm_processes(out) == [], 30)
        elapsed = time.monotonic() - t_kill
    finally:
        for pid in swarm_processes(out):
            os.kill(pid, signal.SIGKILL)
        stop(p)
    print(f"launcher SIGKILL -> every node gone after {elapsed:.2f} s")
    assert gone, "nodes ran on after their launcher was killed"
    m = json.loads((out / "metrics.json").read_text())
    assert m["completed"] is False and 0 < m["rows"] < 6001
    assert f"the launcher (pid {p.pid}) is gone" in m["stop_reason"]
