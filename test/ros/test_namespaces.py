"""Per-robot namespaces and the node plan shared by blf-launch and swarm.launch.py.

The topology's optional ``names`` give each agent its namespace: ``/<name>/state``,
``/<name>/consensus``, ``/<name>/control``, ``/<name>/pose``; the neighbours'
topics are resolved through them; ``-r __ns:=`` moves a node and its topics. Names
do not enter the mathematics: a named run equals the default run bit for bit.
"""

import ast
import json
import re
import sys

import numpy as np
import pytest
import yaml

from blf_core.scenario import config as cfg
from blf_core.model import graph
from blf_core.errors import GraphError
from proc import communicate, spawn, wait_until

from helpers import ROOT, launch_cmd

CFG = ROOT / "config"

NAMED = {"agent_ids": [1, 2, 3], "edges": [1, 2, 2, 3], "weights": [1.0, 1.0], "names": ["cf1", "cf2", "cf3"]}


# ------------------------------------------------------------------ names in the topology
def test_default_names_are_agent_id():
    g = graph.from_dict({"agent_ids": [4, 7], "edges": [4, 7]})
    assert g.names == ("agent_4", "agent_7") and g.name(7) == "agent_7"
    assert "names" not in g.to_dict()  # the default is not written out


def test_names_round_trip_and_do_not_change_the_graph():
    g = graph.from_dict(NAMED)
    d = dict(NAMED)
    d.pop("names")
    plain = graph.from_dict(d)
    assert g.names == ("cf1", "cf2", "cf3") and g.name(2) == "cf2"
    assert np.array_equal(g.laplacian, plain.laplacian) and g.agent_ids == plain.agent_ids
    assert graph.from_dict(g.to_dict()).names == g.names


@pytest.mark.parametrize(
    "names, message",
    [
        (["cf1", "cf2"], "topology.names: 2 names for 3 agent ids [1, 2, 3]"),
        (["cf1", "cf1", "cf3"], "topology.names: duplicate names ['cf1']"),
        (["cf1", "2cf", "cf3"], "topology.names[1]: '2cf' is not a ROS name"),
        (["cf1", "c f", "cf3"], "topology.names[1]: 'c f' is not a ROS name"),
        (["cf1", "a/b", "cf3"], "topology.names[1]: 'a/b' is not a ROS name"),
        (["cf1", "a__b", "cf3"], "topology.names[1]: 'a__b' is not a ROS name"),
        (["cf1", 2, "cf3"], "topology.names[1]: 2 is not a ROS name"),
        ("cf1", "topology.names: expected a list of names, got 'cf1'"),
    ],
)
def test_bad_names_are_refused_with_the_value(names, message):
    with pytest.raises(GraphError) as e:
        graph.from_dict({**NAMED, "names": names})
    assert str(e.value).startswith(message), str(e.value)


def test_names_with_an_adjacency_matrix():
    g = graph.from_dict({"agent_ids": [1, 2], "adjacency": [0, 1, 1, 0], "names": ["a", "b"]})
    assert g.names == ("a", "b")


# ------------------------------------------------------------------ topic names
def test_swarm_topics_follow_the_names_and_the_namespace():
    from blf_ros import interface as ri

    g = graph.from_dict(NAMED)
    root, sub = ri.SwarmTopics(g), ri.SwarmTopics(g, "/swarm_a/")
    assert root.agent(2, "consensus") == "/cf2/consensus" and root.agent(1, "pose") == "/cf1/pose"
    assert (root.status, root.markers, root.recorder) == ("/blf/sim/status", "/blf/markers", "/blf/bag/status")
    assert sub.agent(3, "state") == "/swarm_a/cf3/state" and sub.status == "/swarm_a/blf/sim/status"
    assert ri.join("/", "a/", "/b", "c") == "/a/b/c" and ri.join("/") == "/"
    assert ri.parent("/swarm_a/cf1") == "/swarm_a" and ri.parent("/cf1") == "/" and ri.parent("/") == "/"


# ------------------------------------------------------------------ the plan
def test_the_plan_names_every_node_its_namespace_and_parameters(tmp_path):
    from blf_sim.plan import command, swarm_plan

    scn = cfg.load_scenario(CFG / "s1_distributed.yaml", mode="distributed", topology=NAMED)
    plan = swarm_plan(scn, tmp_path, mcap=True, startup_timeout=30.0, force=False)
    assert [(s.name, s.package, s.executable, s.namespace) for s in plan] == [
        ("blf_bag", "blf_sim", "bag", "/"),
        ("blf_sim", "blf_sim", "sim", "/"),
        ("blf_agent_1", "blf_agent", "agent", "/cf1"),
        ("blf_agent_2", "blf_agent", "agent", "/cf2"),
        ("blf_agent_3", "blf_agent", "agent", "/cf3"),
    ]
    assert plan[1].parameters == {
        "out_dir": str(tmp_path),
        "startup_timeout": 30.0,
        "wait_for_recorder": True,
        "force": False,
    }
    assert plan[0].parameters == {"mcap_file": f"{tmp_path}/run.mcap"}
    assert [s.parameters for s in plan[2:]] == [{"agent_id": 1}, {"agent_id": 2}, {"agent_id": 3}]
    cmd = command(plan[3], "PY", "P.yaml")
    assert cmd == [
        "PY",
        "-m",
        "blf_agent.agent_node",
        "--ros-args",
        "--params-file",
        "P.yaml",
        "-r",
        "__ns:=/cf2",
        "-p",
        "agent_id:=2",
    ]
    assert command(plan[1], "PY", "P.yaml")[-2:] == ["-p", "force:=false"]
    no_mcap = swarm_plan(scn, tmp_path, mcap=False)
    assert [s.name for s in no_mcap][0] == "blf_sim" and no_mcap[0].parameters["wait_for_recorder"] is False
    grouped = swarm_plan(scn, tmp_path, agents_per_process=2)
    assert [(s.name, s.arguments) for s in grouped[2:]] == [
        ("blf_agents_1-2", ["--agents", "1,2"]),
        ("blf_agents_3-3", ["--agents", "3"]),
    ]


def _entry_points(package):
    """console_scripts of src/<package>/setup.py: name -> module."""
    text = (ROOT / "src" / package / "setup.py").read_text()
    return {m.group(1): m.group(2) for m in re.finditer(r'"([\w-]+) = ([\w.]+):\w+"', text)}


def test_every_planned_executable_is_the_module_blf_launch_runs(tmp_path):
    """``ros2 run <package> <executable>`` (the launch file) and ``python -m <module>``
    (blf-launch) start the same program."""
    from blf_sim.plan import swarm_plan

    scn = cfg.load_scenario(CFG / "s1_distributed.yaml", mode="distributed")
    for spec in swarm_plan(scn, tmp_path) + swarm_plan(scn, tmp_path, agents_per_process=3):
        assert _entry_points(spec.package).get(spec.executable) == spec.module, spec


def test_launch_file_and_blf_launch_build_on_the_same_plan():
    """``launch`` is not installable here, so the launch file cannot run in this suite: it is
    checked to take its node list from the plan and nothing else (no node of its own but RViz)."""
    tree = ast.parse((ROOT / "src" / "blf_sim" / "launch" / "swarm.launch.py").read_text())
    imported = {(n.module, a.name) for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert {("blf_sim.plan", "prepare_run"), ("blf_sim.plan", "swarm_plan")} <= imported
    node_calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "Node"]
    packages = [kw.value for n in node_calls for kw in n.keywords if kw.arg == "package"]
    literal = [p.value for p in packages if isinstance(p, ast.Constant)]
    assert literal == ["rviz2"], literal  # every other node comes from spec.package
    launcher = ast.parse((ROOT / "src" / "blf_sim" / "blf_sim" / "launch.py").read_text())
    imported = {(n.module, a.name) for n in ast.walk(launcher) if isinstance(n, ast.ImportFrom) for a in n.names}
    assert {("plan", "prepare_run"), ("plan", "swarm_plan"), ("plan", "command")} <= imported


def test_shipped_rviz_config_shows_the_default_swarm():
    rv = yaml.safe_load((CFG / "swarm.rviz").read_text())
    vm = rv["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "world"
    topics = {d["Class"].split("/")[-1] + " " + d["Topic"]["Value"] for d in vm["Displays"] if "Topic" in d}
    assert topics == {"MarkerArray /blf/markers"} | {f"Pose /agent_{a}/pose" for a in (1, 2, 3)} | {
        f"Path /agent_{a}/path" for a in (1, 2, 3)
    }


# ------------------------------------------------------------------ a named run
def _topology_file(path):
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"topology": NAMED}}}))
    return path


@pytest.mark.ros
@pytest.mark.timeout(240)
@pytest.mark.slow
def test_named_run_equals_the_default_run_and_lists_its_topics_under_the_names(tmp_path):
    import rclpy

    topo = _topology_file(tmp_path / "topology_named.yaml")
    out = tmp_path / "named"
    p = spawn(
        [
            *launch_cmd(CFG / "s1_distributed.yaml", out, topology=topo),
            "--step-timeout",
            "5",
            "--no-report",
            "--set",
            "horizon=20",
        ],
        cwd=ROOT,
    )
    from nav_msgs.msg import Path

    rclpy.init()
    node = rclpy.create_node("blf_test_names")
    seen, trails = set(), []
    # what RViz's trail display reads; this node is discovered by the simulator a second or so after
    # it starts (no node waits for it), so the run is long enough for several trails
    node.create_subscription(Path, "/cf2/path", trails.append, 1)
    try:

        def look():
            rclpy.spin_once(node, timeout_sec=0.05)
            seen.update(t for t, _ in node.get_topic_names_and_types())
            return p.poll() is not None or (
                {f"/cf{a}/{k}" for a in (1, 2, 3) for k in ("state", "consensus", "control", "pose")} <= seen
                and len(trails) >= 2
            )

        assert wait_until(look, 120), (seen, len(trails))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    rc, stdout, stderr = communicate(p, 120)
    assert rc == 0, stdout + stderr
    agent_topics = {
        t
        for t in seen
        if t not in ("/rosout", "/parameter_events", "/clock") and not t.startswith(("/blf/", "/swarm/"))
    }
    assert agent_topics and all(
        re.fullmatch(r"/cf[123]/(state|consensus|control|fault|pose|odom|path)", t) for t in agent_topics
    ), sorted(seen)
    assert {"/swarm/plan", "/swarm/plan_ack"} <= seen  # the swarm-wide ones
    # the trail: poses of agent 2 in the world frame, in time order, growing
    assert trails and trails[-1].header.frame_id == "world" and len(trails[-1].poses) > len(trails[0].poses)
    stamps = [q.header.stamp.sec + q.header.stamp.nanosec * 1e-9 for q in trails[-1].poses]
    assert stamps == sorted(stamps) and all(q.header.frame_id == "world" for q in trails[-1].poses)
    # the agents' nodes live in the namespaces
    log = (out / "logs" / "blf_agent_2.log").read_text()
    assert "topics /cf2/..." in log and "/cf1/consensus, /cf3/consensus" in log, log
    # bit for bit the default run (the offline engine equals the ROS run: test_ros_system)
    ref = tmp_path / "default"
    code = spawn(
        [
            sys.executable,
            "-c",
            "import sys; from blf_core.tools.cli import run_main; sys.exit(run_main())",
            str(CFG / "s1_distributed.yaml"),
            "--out",
            str(ref),
            "--set",
            "horizon=20",
            "--no-report",
        ],
        cwd=ROOT,
    )
    rc2, o2, e2 = communicate(code, 120)
    assert rc2 == 0, o2 + e2
    assert (out / "timeseries.csv").read_bytes() == (ref / "timeseries.csv").read_bytes()
    m = json.loads((out / "metrics.json").read_text())
    assert m["mcap"]["lost"] == 0 and "/cf1/state" in m["mcap"]["topics"], m.get("mcap")


@pytest.mark.ros
@pytest.mark.timeout(240)
@pytest.mark.slow
def test_use_sim_time_changes_nothing_but_the_nodes_clocks(tmp_path):
    """Every node with use_sim_time:=true: the run starts (the watchdogs are on the steady
    clock, not on a /clock that stands still before step 0), completes, and its record is
    the default run's bit for bit."""
    out, ref = tmp_path / "sim_time", tmp_path / "default"
    p = spawn(
        [
            *launch_cmd(str(CFG / "s1_distributed.yaml"), str(out)),
            "--step-timeout",
            "5",
            "--no-report",
            "--use-sim-time",
            "--set",
            "horizon=1",
        ],
        cwd=ROOT,
    )
    rc, stdout, stderr = communicate(p, 150)
    assert rc == 0, stdout + stderr
    assert yaml.safe_load((out / "params.yaml").read_text())["/**"]["ros__parameters"]["use_sim_time"] is True
    code = spawn(
        [
            sys.executable,
            "-c",
            "import sys; from blf_core.tools.cli import run_main; sys.exit(run_main())",
            str(CFG / "s1_distributed.yaml"),
            "--out",
            str(ref),
            "--set",
            "horizon=1",
            "--no-report",
        ],
        cwd=ROOT,
    )
    rc2, o2, e2 = communicate(code, 120)
    assert rc2 == 0, o2 + e2
    assert (out / "timeseries.csv").read_bytes() == (ref / "timeseries.csv").read_bytes()


@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    "module, extra",
    [
        ("blf_sim.sim_node", ["-p", "out_dir:={tmp}/run"]),
        ("blf_agent.agent_node", ["-p", "agent_id:=1"]),
        ("blf_sim.bag_node", ["-p", "mcap_file:={tmp}/run.mcap"]),
    ],
)
def test_a_node_refuses_a_parameter_it_does_not_declare(tmp_path, module, extra):
    """``-p horizon:=5.0`` is a scenario key, not a parameter: rclpy would ignore it and run
    the scenario's horizon; the nodes say so and exit 2 before anything is written."""
    cmd = [
        sys.executable,
        "-m",
        module,
        "--ros-args",
        "-p",
        "scenario:=s1_distributed",
        "-p",
        "horizon:=5.0",
        *[a.format(tmp=tmp_path) for a in extra],
    ]
    rc, out, err = communicate(spawn(cmd, cwd=tmp_path), 60)
    assert rc == 2, out + err
    assert "parameter horizon: not a parameter of node /" in err and "overrides:=['horizon=VALUE']" in err, err
    assert "Traceback" not in err and not (tmp_path / "run").exists() and not (tmp_path / "run.mcap").exists()


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_the_recorder_makes_its_folder_and_names_an_unwritable_one(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    cmd = [
        sys.executable,
        "-m",
        "blf_sim.bag_node",
        "--ros-args",
        "-p",
        "scenario:=s1_distributed",
        "-p",
        f"mcap_file:={blocker}/sub/run.mcap",
    ]
    rc, out, err = communicate(spawn(cmd, cwd=tmp_path), 60)
    assert rc == 2 and err.strip().startswith(f"blf_bag: error: parameter mcap_file: cannot write {blocker}/sub/"), err
    assert "Traceback" not in err
