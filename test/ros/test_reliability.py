"""Reliability: the simulator killed, two swarms side by side, bad launcher input."""

import json
import os
import re
import signal
import sys
import time

import numpy as np
import pytest
import yaml

from proc import communicate, spawn, stop, wait_until

from helpers import ROOT, read_table, rows_on_disk

CFG = ROOT / "config"
pytestmark = [pytest.mark.ros]


def params_file(tmp, scenario, timeout, sets=(), run_id=None):
    """The shared parameter file blf-launch would write (run id 0, the default: the simulator draws one)."""
    from blf_core.scenario.config import load_scenario
    from blf_sim.plan import shared_parameters

    scn = load_scenario(CFG / scenario, list(sets))
    p = tmp / "params.yaml"
    p.write_text(yaml.safe_dump(shared_parameters(scn, CFG / scenario, run_id or 0, timeout, sets)))
    return p, scn


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_simulator_killed_every_agent_exits_within_its_timeout(tmp_path):
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 3.0)
    sim_log = tmp_path / "sim.log"
    sim = spawn(
        [
            sys.executable,
            "-m",
            "blf_sim.sim_node",
            "--ros-args",
            "--params-file",
            str(pfile),
            "-p",
            f"out_dir:={tmp_path / 'run'}",
        ],
        stdout=open(sim_log, "w"),
        stderr=subprocess_stdout(),
    )
    agents = [
        spawn(
            [
                sys.executable,
                "-m",
                "blf_agent.agent_node",
                "--ros-args",
                "--params-file",
                str(pfile),
                "-p",
                f"agent_id:={a}",
            ]
        )
        for a in scn.graph.agent_ids
    ]
    try:
        assert wait_until(
            lambda: "progress: step" in sim_log.read_text() and "step 0/" not in sim_log.read_text().splitlines()[-1],
            60,
        ), sim_log.read_text()
        os.killpg(sim.pid, signal.SIGKILL)
        t0 = time.monotonic()
        results = [communicate(a, 30) for a in agents]
        elapsed = time.monotonic() - t0
    finally:
        for p in agents + [sim]:
            stop(p)
    print(f"simulator SIGKILL -> every agent exited after {elapsed:.2f} s (step_timeout 3 s)")
    for code, out, err in results:
        assert code == 1, (code, err[-500:])
        assert "timed out after 3.0 s waiting for" in err + out
    assert elapsed < 3.0 + 5.0, elapsed


def subprocess_stdout():
    import subprocess

    return subprocess.STDOUT


@pytest.mark.timeout(300)
@pytest.mark.parametrize("how", ["explicit", "default"])
@pytest.mark.slow
def test_two_swarms_on_different_domains_do_not_interfere(tmp_path, how):
    """Two swarms with the same topic names (agents 1-3) at once, each on its own domain:
    given explicitly, or (default) both started from shells with the same ROS_DOMAIN_ID and
    no --domain-id, when each launcher reserves a free domain of its own. Each record must
    equal its offline run bit for bit (cross-talk would change them)."""
    import contextlib
    import re
    import domain_coordinator
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    runs = [
        ("s1_distributed.yaml", None, ["horizon=1"]),
        ("s1_distributed.yaml", "topology_complete3.yaml", ["horizon=1", "gains.k2=5.0"]),
    ]
    with contextlib.ExitStack() as held:
        doms = [held.enter_context(domain_coordinator.domain_id()) for _ in runs] if how == "explicit" else [None] * 2
        procs = []
        for k, ((scenario, topo, sets), dom) in enumerate(zip(runs, doms)):
            cmd = [sys.executable, "-m", "blf_sim.launch", str(CFG / scenario)] + ([str(CFG / topo)] if topo else [])
            for s in sets:
                cmd += ["--set", s]
            out = tmp_path / f"run{k}"
            cmd += ["--out", str(out), "--no-report", "--no-mcap"] + (["--domain-id", str(dom)] if dom else [])
            procs.append((spawn(cmd, cwd=ROOT), out))
        results = [communicate(p, 240) for p, _ in procs]
    for code, o, e in results:
        assert code == 0, o + e
    used = [re.search(r"ROS_DOMAIN_ID=(\d+)", o).group(1) for _, o, _ in results]
    assert used[0] != used[1], used
    if how == "explicit":
        assert used == [str(d) for d in doms]
    for (scenario, topo, sets), (_, out) in zip(runs, procs):
        scn = load_scenario(CFG / scenario, sets, mode="distributed", topology=CFG / topo if topo else None)
        run(scn, tmp_path / (out.name + "_offline"), progress=False)
        a = read_table(out)
        b = read_table(tmp_path / (out.name + "_offline"))
        assert np.array_equal(a, b, equal_nan=True), out


BAD_LAUNCH = [
    (["config/missing.yaml"], "scenario file not found"),
    (["config/s1_distributed.yaml", "config/missing_topology.yaml"], "topology file not found"),
    (["config/s1_distributed.yaml", "--set", "gains.kb_1=2"], "unknown key(s) ['kb_1']"),
    (["config/s1_printed_distributed.yaml"], "refusing to run"),
    (["config/s1_centralized.yaml"], "is a 'centralized' scenario, but the ROS swarm runs only the distributed"),
    (
        ["config/s1_distributed.yaml", "--agents-per-process", "0"],
        "--agents-per-process: must be auto or an integer >= 1, got '0'",
    ),
    (
        ["config/s1_distributed.yaml", "--agents-per-process", "two"],
        "--agents-per-process: must be auto or an integer >= 1, got 'two'",
    ),
    (
        ["config/s1_distributed.yaml", "--domain-id", "abc"],
        "--domain-id: expected a number 0..232 or 'auto', got 'abc'",
    ),
    (["config/s1_distributed.yaml", "--domain-id", "300"], "--domain-id: must be in 0..232, got 300"),
    (["config/s1_distributed.yaml", "--step-timeout", "-1"], "--step-timeout: must be 0.01..3600 s, got -1.0"),
    (["config/s1_distributed.yaml", "--grace", "nan"], "--grace: must be 0.01..600 s, got nan"),
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "args,expect",
    BAD_LAUNCH,
    ids=[
        "no_scenario",
        "no_topology",
        "typo",
        "infeasible",
        "centralized",
        "no_agents_per_process",
        "agents_per_process_not_a_number",
        "domain_not_a_number",
        "domain_out_of_range",
        "negative_timeout",
        "nan_grace",
    ],
)
def test_launcher_rejects_bad_input_before_starting_anything(tmp_path, args, expect):
    out = tmp_path / "run"
    p = spawn([sys.executable, "-m", "blf_sim.launch", *args, "--out", str(out)], cwd=ROOT)
    code, o, e = communicate(p, 60)
    assert code == 2, o + e
    lines = e.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0] and "Traceback" not in e
    assert not out.exists()


@pytest.mark.timeout(120)
def test_launcher_rejects_a_disconnected_topology_file(tmp_path):
    bad = tmp_path / "topo.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    topology:\n      agent_ids: [1, 2, 3]\n      edges: [1, 2]\n")
    p = spawn(
        [
            sys.executable,
            "-m",
            "blf_sim.launch",
            str(CFG / "s1_distributed.yaml"),
            str(bad),
            "--out",
            str(tmp_path / "run"),
        ],
        cwd=ROOT,
    )
    code, o, e = communicate(p, 60)
    assert code == 2 and "not connected" in e and e.count("\n") == 1
    assert not (tmp_path / "run").exists()


BAD_NODE_PARAMETERS = [
    ("blf_agent.agent_node", ["agent_id:=7"], "agent_id: 7 is not in topology.agent_ids [1, 2, 3]"),
    ("blf_agent.agent_node", ["agent_id:=-1"], "agent_id"),  # (its node name was built from it)
    ("blf_agent.agent_node", ["agent_id:=1", "consensus_prefix:=relay x"], "consensus_prefix: 'relay x' is not"),
    ("blf_sim.relay_node", ["delay_s:=4000.0"], "delay_s"),
    ("blf_sim.relay_node", ["agents:=[1, 1]"], "parameter agents: an id twice, got [1, 1]"),
    ("blf_sim.relay_node", ["agents:=[-1]"], "parameter agents: -1 is not in [0, 2147483647]"),
    ("blf_sim.relay_node", ["prefix:=/"], "parameter prefix: '/' is the relay's own namespace"),
    ("blf_sim.relay_node", ["prefix:=/a b"], "parameter prefix: '/a b' is not an absolute namespace"),
    ("blf_sim.relay_node", ["delay:=0.5"], "parameter delay: not a parameter of node /blf_relay"),
    ("blf_sim.relay_node", ["qos:=fast"], "parameter qos: must be reliable or best_effort, got 'fast'"),
    ("blf_sim.bag_node", ["mcap_file:=."], "parameter mcap_file: '.' is a folder"),
    ("blf_sim.sim_node", ["wait_for_recorder:=true", "qos_depth:=1"], "recorder_window: 1 must be below qos_depth 1"),
]
"""(module, -p values, what the one error line says) of node parameters refused at start."""


@pytest.mark.timeout(60)
@pytest.mark.parametrize("module,params,expect", BAD_NODE_PARAMETERS)
def test_node_with_bad_parameters_exits_2_with_one_line(tmp_path, module, params, expect):
    pfile, _ = params_file(tmp_path, "s1_distributed.yaml", 3.0)
    extra = [v for p in params for v in ("-p", p)]
    if module == "blf_sim.sim_node":
        extra += ["-p", f"out_dir:={tmp_path / 'run'}"]
    files = [] if module == "blf_sim.relay_node" else ["--params-file", str(pfile)]
    p = spawn([sys.executable, "-m", module, "--ros-args", *files, *extra], cwd=tmp_path)
    code, o, e = communicate(p, 30)
    lines = [ln for ln in e.strip().splitlines() if ln.strip()]
    assert code == 2 and expect in e and "Traceback" not in e, (code, o[-1500:], e[-1500:])
    assert len(lines) == 1, e


@pytest.mark.timeout(60)
def test_a_simulator_started_on_an_earlier_record_refuses_and_leaves_it(tmp_path):
    """ros2 run blf_sim sim with out_dir of an earlier run's record: exit 2 in one line naming the
    folder and what it holds; the record is left as it was (force:=true replaces it; blf-launch
    refuses a non-empty --out before it starts anything)."""
    pfile, _ = params_file(tmp_path, "s1_distributed.yaml", 3.0)
    old = tmp_path / "run"
    old.mkdir()
    (old / "metrics.json").write_text('{"completed": true}\n')
    (old / "timeseries.csv").write_text("t\n0\n")
    cmd = [sys.executable, "-m", "blf_sim.sim_node", "--ros-args", "--params-file", str(pfile)]
    p = spawn(cmd + ["-p", f"out_dir:={old}"])
    code, o, e = communicate(p, 30)
    lines = [ln for ln in e.strip().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in e, e
    assert f"out_dir: {old} holds a run record (metrics.json, timeseries.csv)" in lines[0]
    assert (old / "metrics.json").read_text() == '{"completed": true}\n' and sorted(os.listdir(old)) == [
        "metrics.json",
        "timeseries.csv",
    ]


def manual_swarm(tmp, pfile, scn, agent_extra=(), sim_extra=()):
    """Simulator and agents started one by one (as with ros2 run), logs in tmp."""  # noqa: D401
    sim_log = tmp / "sim.log"
    sim = spawn(
        [
            sys.executable,
            "-m",
            "blf_sim.sim_node",
            "--ros-args",
            "--params-file",
            str(pfile),
            "-p",
            f"out_dir:={tmp / 'run'}",
            *sim_extra,
        ],
        stdout=open(sim_log, "w"),
        stderr=subprocess_stdout(),
    )
    agents = {
        a: spawn(
            [
                sys.executable,
                "-m",
                "blf_agent.agent_node",
                "--ros-args",
                "--params-file",
                str(pfile),
                "-p",
                f"agent_id:={a}",
                *agent_extra,
            ],
            stdout=open(tmp / f"agent{a}.log", "w"),
            stderr=subprocess_stdout(),
        )
        for a in scn.graph.agent_ids
    }
    return sim, sim_log, agents


def ended(proc, log, timeout):
    """*proc*'s exit code once it ends (at most *timeout* s); on time-out the AssertionError
    carries the end of its *log* (a node of manual_swarm writes there, not to a pipe)."""
    try:
        return communicate(proc, timeout)[0]
    except AssertionError as exc:
        raise AssertionError(f"{exc}\nend of {log.name}:\n{log.read_text()[-3000:]}") from None


def started(sim_log):
    text = sim_log.read_text()
    return "progress: step" in text and "step 0/" not in text.splitlines()[-1]


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_an_agent_without_run_id_does_not_join_a_running_swarm(tmp_path):
    """Started by hand without a run id into a running swarm (its own, restarted, or another
    one): it refuses at once, names the run it found, and tells no simulator anything."""
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 15.0)
    sim, sim_log, agents = manual_swarm(tmp_path, pfile, scn)
    new = None
    try:
        assert wait_until(lambda: started(sim_log), 60), sim_log.read_text()
        run_id = re.search(r"simulator: run id (\d+)", sim_log.read_text()).group(1)
        new = spawn(
            [
                sys.executable,
                "-m",
                "blf_agent.agent_node",
                "--ros-args",
                "--params-file",
                str(pfile),
                "-p",
                "agent_id:=2",
            ]
        )
        code_new, out_new, err_new = communicate(new, 60)
        assert code_new == 1, out_new + err_new
        assert f"agent 2: found a running swarm (run id {run_id}, step " in out_new + err_new
        assert "an agent does not join a running swarm" in out_new + err_new
        assert sim.poll() is None and "stopped" not in sim_log.read_text()  # the running swarm goes on
    finally:
        for p in list(agents.values()) + [sim] + ([new] if new else []):
            stop(p)


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_a_killed_simulator_leaves_its_rows_and_a_record_that_says_so(tmp_path):
    """SIGKILL of the simulator: timeseries.csv holds every row up to its last flush (the file
    grows while the run goes; the interval itself, record.FLUSH_INTERVAL, is checked on a fake
    clock in test_record_safety), metrics.json says it did not complete, and blf-report
    completes the metrics from the rows."""
    from blf_core.record.store import FLUSH_INTERVAL, Record

    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 3.0, ["horizon=300"])
    sim, sim_log, agents = manual_swarm(tmp_path, pfile, scn)
    run = tmp_path / "run"
    try:
        assert wait_until(
            lambda: (
                "progress: step" in sim_log.read_text()
                and int(re.findall(r"progress: step (\d+)/", sim_log.read_text())[-1]) >= 1500
            ),
            120,
        ), sim_log.read_text()[-2000:]
        first = rows_on_disk(run)
        time.sleep(2.5 * FLUSH_INTERVAL)  # (more than one flush interval on a loaded host)
        last = rows_on_disk(run)
        os.killpg(sim.pid, signal.SIGKILL)
        sim.wait(timeout=10)
    finally:
        for p in list(agents.values()) + [sim]:
            stop(p)
    r = Record(run)
    assert r.metrics["completed"] is False and r.metrics["in_progress"] is True
    assert last > first > 0, (first, last)  # flushed while the run went on
    assert len(r.data) >= last, (len(r.data), last)  # every row on disk at the kill is read back
    np.testing.assert_array_equal(r.col("step"), np.arange(len(r.data)))  # whole rows, in order
    code, out, err = communicate(spawn([sys.executable, "-m", "blf_core.tools.report", str(run)]), 120)
    assert code == 0, out + err
    assert "metrics.json rebuilt from its rows (completed: false)" in out
    m = json.loads((run / "metrics.json").read_text())
    assert m["completed"] is False and m["rows"] == len(r.data) and "in_progress" not in m
    assert f"pid {sim.pid}) stopped at step {len(r.data) - 1} before the run ended" in m["stop_reason"]
    assert m["rmse_position_m"]["mean"] > 0 and (run / "report.md").exists()


@pytest.mark.timeout(180)
def test_restarted_agent_fails_the_run_clearly(tmp_path):
    # premise: the restarted agent is up before the simulator's step timeout ends the run for
    # another reason; a new agent process takes 2-4 s here (Python, rclpy, numba and loading the
    # compiled kernels ~0.8 s, discovery), more on a loaded machine: 15 s leaves room for that
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 15.0, run_id=12345)
    sim, sim_log, agents = manual_swarm(tmp_path, pfile, scn)
    new = None
    try:
        assert wait_until(lambda: started(sim_log), 60), sim_log.read_text()
        os.killpg(agents[2].pid, signal.SIGKILL)
        agents[2].wait(timeout=10)
        new = spawn(
            [
                sys.executable,
                "-m",
                "blf_agent.agent_node",
                "--ros-args",
                "--params-file",
                str(pfile),
                "-p",
                "agent_id:=2",
            ]
        )
        code_new, out_new, err_new = communicate(new, 60)
        code_sim = communicate(sim, 60)[0]
        # the neighbours end on the simulator's "stopped" status, well before their own 15 s timeout
        codes = {a: ended(agents[a], tmp_path / f"agent{a}.log", 30) for a in (1, 3)}
    finally:
        for p in list(agents.values()) + [sim] + ([new] if new else []):
            stop(p)
    assert code_new == 1 and "joined a running swarm at step" in err_new + out_new
    assert code_sim == 1
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["completed"] is False and "joined a running swarm" in m["stop_reason"]
    for a in (1, 3):
        log = (tmp_path / f"agent{a}.log").read_text()
        assert codes[a] == 1, log[-1500:]
        stopped = [ln for ln in log.splitlines() if f"agent {a}: simulator stopped" in ln]
        assert stopped and "joined a running swarm" in stopped[0], log[-1500:]
        assert "timed out" not in log


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_qos_events_report_a_vanished_neighbour_before_the_timeout(tmp_path):
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 4.0)
    sim, sim_log, agents = manual_swarm(tmp_path, pfile, scn)
    try:
        assert wait_until(lambda: started(sim_log), 60), sim_log.read_text()
        os.killpg(agents[2].pid, signal.SIGKILL)
        codes = {a: communicate(agents[a], 30)[0] for a in (1, 3)}
        communicate(sim, 30)
    finally:
        for p in list(agents.values()) + [sim]:
            stop(p)
    for a in (1, 3):
        log = (tmp_path / f"agent{a}.log").read_text()
        events = [
            ln
            for ln in log.splitlines()
            if "QoS liveliness lost: neighbour 2" in ln or "QoS deadline missed: no consensus from neighbour 2" in ln
        ]
        assert events, log[-1500:]
        assert codes[a] == 1 and "timed out after 4.0 s" in log
        assert log.index(events[0]) < log.index("timed out after 4.0 s")  # reported before the timeout


def relay(pfile, agents, delay, drop_every, *extra):
    return spawn(
        [
            sys.executable,
            "-m",
            "blf_sim.relay_node",
            "--ros-args",
            "-p",
            f"agents:={agents}",
            "-p",
            "prefix:=/blf_relay",
            "-p",
            f"delay_s:={delay}",
            "-p",
            f"drop_every:={drop_every}",
            "-p",
            "watchdog:=1.0",
            *extra,
        ]
    )


def relayed_swarm(tmp, pfile, scn, delay, *relay_args, timeout=120):
    """Run the swarm of *pfile* with its consensus through the relay (delay_s *delay*,
    *relay_args*) until the simulator exits; (its exit code, its log path). Every process is
    stopped."""
    r = relay(pfile, [1, 2, 3], delay, 0, *relay_args)
    sim, sim_log, agents = manual_swarm(
        tmp, pfile, scn, ["-p", "consensus_prefix:=/blf_relay"], ["-p", "startup_timeout:=60.0"]
    )
    try:
        code = communicate(sim, timeout)[0]
    finally:
        for p in list(agents.values()) + [sim, r]:
            stop(p)
    return code, sim_log


def relayed_run(tmp_path, delay, *relay_args):
    """A 1 s run of scenario 1 whose agents hear each other only through the relay (delay_s
    *delay*, *relay_args*); returns (simulator exit code, its log, metrics, the record equals
    the offline run's bit for bit)."""
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 5.0, ["horizon=1"])
    code, sim_log = relayed_swarm(tmp_path, pfile, scn, delay, *relay_args)
    if code != 0:
        return code, sim_log.read_text()[-1500:], None, False
    run(load_scenario(CFG / "s1_distributed.yaml", ["horizon=1"]), tmp_path / "offline", progress=False)
    a = read_table(tmp_path / "run")
    b = read_table(tmp_path / "offline")
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    return code, sim_log.read_text()[-1500:], m, np.array_equal(a, b, equal_nan=True)


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_random_delays_that_reorder_messages_leave_the_result_unchanged(tmp_path):
    """Delays uniform in 0..20 ms, drawn per message (the neighbours' messages of a step arrive
    in any order, each late by its own delay): the lockstep waits for each, and the record is
    the offline run's bit for bit."""
    code, log, m, same = relayed_run(tmp_path, 0.0, "-p", "delay_model:=uniform:0.0,0.02", "-p", "seed:=11")
    assert code == 0, log
    assert m["completed"] and same


@pytest.mark.timeout(120)
def test_relay_refuses_a_bad_link_model(tmp_path):
    rc, out, err = communicate(relay(None, [1], 0.0, 0, "-p", "loss_model:=ge:0.5"), 60)
    assert rc == 2 and "blf_relay: error: loss 'ge:0.5': expected 2 or 3 or 4 comma-separated numbers" in err, err
    assert "Traceback" not in err


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_delayed_neighbour_messages_slow_the_run_but_not_its_result(tmp_path):
    code, log, m, same = relayed_run(tmp_path, 0.02)
    assert code == 0, log
    assert m["completed"] and m["steps_per_s"] < 1 / 0.02 * 1.1  # every step waited for the delay
    assert same


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_a_frozen_agent_is_named_with_the_step_it_stopped_at(tmp_path):
    """kill -STOP of agent 1: the run's stop reason names agent 1 and the step, never the
    agents that only waited for it."""
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 3.0)
    sim, sim_log, agents = manual_swarm(tmp_path, pfile, scn, (), ["-p", "startup_timeout:=60.0"])
    try:
        assert wait_until(lambda: started(sim_log), 60), sim_log.read_text()
        os.kill(agents[1].pid, signal.SIGSTOP)
        code = communicate(sim, 60)[0]
        os.kill(agents[1].pid, signal.SIGCONT)
    finally:
        for p in list(agents.values()) + [sim]:
            stop(p)
    assert code == 1
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    k = m["rows"]  # the step the swarm could not complete
    # agent 1 froze before its consensus message of step k (its neighbour names it), or after
    # it and before its control (then only the simulator misses something: agent 1's control)
    assert m["stop_reason"] in (
        f"agent 2: timed out after 3.0 s waiting for consensus of step {k} from neighbour(s) [1]",
        f"simulator: timed out after 4.5 s at step {k} waiting for the control of agent(s) [1]",
    ), m["stop_reason"]


@pytest.mark.timeout(180)
@pytest.mark.slow
def test_dropped_neighbour_message_stops_the_run_within_the_timeout(tmp_path):
    pfile, scn = params_file(tmp_path, "s1_distributed.yaml", 3.0)
    r = relay(pfile, [1, 2, 3], 0.0, 40)  # every agent's step-39 message is lost
    sim, sim_log, agents = manual_swarm(
        tmp_path, pfile, scn, ["-p", "consensus_prefix:=/blf_relay"], ["-p", "startup_timeout:=60.0"]
    )
    try:
        code = communicate(sim, 120)[0]
        codes = {a: communicate(p, 30)[0] for a, p in agents.items()}
    finally:
        for p in list(agents.values()) + [sim, r]:
            stop(p)
    assert code == 1
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["completed"] is False
    # an agent's timeout (shorter than the simulator's) names the step and the silent neighbours;
    # DDS's deadline event (at half the timeout) names them in the agent's log before that
    a2 = (tmp_path / "agent2.log").read_text()
    assert re.fullmatch(
        r"agent \d: timed out after 3.0 s waiting for consensus of step 39 from neighbour\(s\) "
        r"\[[\d, ]+\]",
        m["stop_reason"],
    ), m["stop_reason"]
    assert "QoS deadline missed: no consensus from neighbour" in a2 and "(step 39," in a2
    assert m["rows"] == 39 and all(c == 1 for c in codes.values())
