"""Run identity: two swarms on one ROS domain and the same topics never mix.

Every lockstep message carries its run's id and every status or fault string
starts with ``run R:`` (blf_ros.interface); a node acts only on its own run's
messages and names the first message of any other run it sees. The ROS tests
start two real swarms with the same ``--domain-id``, together and one while the
other runs, and compare each record with its offline run bit for bit.
"""

import json
import types

import numpy as np
import pytest

from proc import communicate

from helpers import ROOT

CFG = ROOT / "config"


class _Logger:
    def __init__(self):
        self.lines = []

    def warning(self, text):
        self.lines.append(text)


def _node(domain=7):
    log = _Logger()
    return types.SimpleNamespace(
        context=types.SimpleNamespace(get_domain_id=lambda: domain), get_logger=lambda: log
    ), log


def test_status_strings_carry_the_run_id_and_untagged_ones_belong_to_no_run():
    from blf_ros import interface as ri

    assert ri.untag(ri.tag(4294967295, "stopped: agent 2: x\ny")) == (4294967295, "stopped: agent 2: x\ny")
    assert ri.untag("completed") == (None, "completed")
    assert ri.untag("run abc: completed") == (None, "run abc: completed")
    ids = {ri.new_run_id() for _ in range(200)}
    assert all(1 <= r <= ri.RUN_ID_MAX for r in ids) and len(ids) > 190


def test_a_node_names_each_other_run_once_and_never_takes_its_messages():
    from blf_ros import interface as ri

    node, log = _node(domain=7)
    run = ri.RunIdentity(node, 11)
    assert run.ours(11, "/blf/agent_1/state")
    assert not run.ours(12, "/blf/agent_1/state", 40)
    assert not run.ours(12, "/blf/agent_2/consensus", 41)  # same other run: named once
    assert not run.ours(None, "/blf/sim/status")  # an untagged string: no run's
    assert log.lines == [
        "another swarm, run id 12, is publishing on /blf/agent_1/state (its step 40) in domain 7: this run (11) "
        "ignores its messages",
        "another swarm, with no run id, is publishing on /blf/sim/status in domain 7: this run (11) ignores its "
        "messages",
    ]
    assert run.foreign == [
        {"run_id": 12, "topic": "/blf/agent_1/state", "step": 40},
        {"run_id": None, "topic": "/blf/sim/status", "step": None},
    ]
    waiting, log2 = _node()
    unknown = ri.RunIdentity(waiting, 0)  # an agent before its first state
    assert unknown.run_id is None and not unknown.ours(None, "/x") and not unknown.ours(5, "/x")
    assert log2.lines == []


# ------------------------------------------------------------------ two real swarms, one domain
def _launch(out, *extra, topology=None):
    # two swarms share two cores here: a longer step timeout than test_ros_system's 5 s (the last one counts)
    from test_ros_system import launch

    return launch(out, "s1_distributed.yaml", "--step-timeout", "10", "--no-report", *extra, topology=topology)


def _offline(tmp, sets, topology=None):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    out = tmp / ("offline-" + "-".join(sets).replace("=", "_") + (topology or ""))
    run(
        load_scenario(CFG / "s1_distributed.yaml", sets, topology=str(CFG / topology) if topology else None),
        out,
        progress=False,
    )
    return np.genfromtxt(out / "timeseries.csv", delimiter=",", skip_header=1)


def _same(a, b):
    assert a.shape == b.shape
    assert np.array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


def _mcap_runs(path):
    """The run ids of the lockstep messages in an MCAP file, and their counts per topic."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

    kinds = {"state": AgentState, "control": AgentControl, "consensus": ConsensusState}
    runs, counts = set(), {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            kind = channel.topic.rsplit("/", 1)[-1]
            if kind in kinds:
                runs.add(deserialize_message(message.data, kinds[kind]).run_id)
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return runs, counts


def _check_pair(tmp_path, a, b, sets_a, sets_b, topo_b):
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert ma["completed"] and mb["completed"]
    assert ma["run_id"] != mb["run_id"]
    _same(np.genfromtxt(a / "timeseries.csv", delimiter=",", skip_header=1), _offline(tmp_path, sets_a))
    _same(np.genfromtxt(b / "timeseries.csv", delimiter=",", skip_header=1), _offline(tmp_path, sets_b, topo_b))
    for d, m in ((a, ma), (b, mb)):
        runs, counts = _mcap_runs(d / "run.mcap")
        assert runs == {m["run_id"]}, (d, runs)  # the recorder kept only its own run
        assert all(n <= m["rows"] for n in counts.values()), counts  # and none twice
    return ma, mb


def _names_other(run_dir, other_id):
    text = "".join(p.read_text() for p in (run_dir / "logs").iterdir())
    return f"another swarm, run id {other_id}, is publishing on /" in text


@pytest.mark.ros
@pytest.mark.timeout(400)
@pytest.mark.slow
def test_two_swarms_started_together_on_one_domain_both_equal_their_offline_runs(tmp_path):
    sets_a, sets_b = ["horizon=8"], ["horizon=8", "gains.k2=5.0"]
    pa = _launch(tmp_path / "A", *sum((["--set", s] for s in sets_a), []))
    pb = _launch(tmp_path / "B", *sum((["--set", s] for s in sets_b), []), topology="topology_complete3.yaml")
    (rca, outa, erra), (rcb, outb, errb) = communicate(pa, 300), communicate(pb, 300)
    assert rca == 0 and rcb == 0, outa + erra + outb + errb
    ma, mb = _check_pair(tmp_path, tmp_path / "A", tmp_path / "B", sets_a, sets_b, "topology_complete3.yaml")
    # they overlapped (the same topics, the same domain), and whichever heard the other said so
    # by run id (a swarm whose nodes matched only after the other had ended hears nothing of it)
    assert _names_other(tmp_path / "A", mb["run_id"]) or _names_other(tmp_path / "B", ma["run_id"])


@pytest.mark.ros
@pytest.mark.timeout(400)
@pytest.mark.slow
def test_a_swarm_started_mid_run_on_the_same_domain_disturbs_neither(tmp_path):
    sets_a, sets_b = ["horizon=60"], ["horizon=3", "gains.k2=5.0"]
    pa = _launch(tmp_path / "A", *sum((["--set", s] for s in sets_a), []))
    from test_ros_system import wait_for_steps

    wait_for_steps(tmp_path / "A", 120)
    pb = _launch(tmp_path / "B", *sum((["--set", s] for s in sets_b), []), topology="topology_complete3.yaml")
    rcb, outb, errb = communicate(pb, 300)
    a_running = pa.poll() is None
    rca, outa, erra = communicate(pa, 300)
    assert rca == 0 and rcb == 0, outa + erra + outb + errb
    assert a_running, "A ended before B: B did not start mid-run (make A's horizon longer)"
    ma, mb = _check_pair(tmp_path, tmp_path / "A", tmp_path / "B", sets_a, sets_b, "topology_complete3.yaml")
    assert _names_other(tmp_path / "B", ma["run_id"]) and _names_other(tmp_path / "A", mb["run_id"])
    assert {f["run_id"] for f in ma["foreign_runs"]} == {mb["run_id"]}
