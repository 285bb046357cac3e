"""Run-time topology changes of the asynchronous swarm (timing.faults "graph FILE@T",
blf-run --graph, the simulator's topology_file parameter): how a change is judged
(blf_core.protocol.membership.judge_change), how an agent takes it (AsyncAgent.take_topology), and the
offline engine with changes accepted and refused.

Every numerical bound below was measured first (seed 0, the value quoted next to it) and is set
with the stated margin.
"""

import json

import numpy as np
import pytest

from blf_core.protocol import asynchronous as an
from blf_core.model import graph as G
from blf_core.protocol import membership as mb
from blf_core.tools.cli import run_main, timing_args, timing_sets
from blf_core.scenario.config import load_scenario
from blf_core.control.distributed import Agent
from blf_core.engine import run
from blf_core.engine.logs import SwarmLog
from blf_core.errors import ConfigError
from blf_core.scenario.timing import NS, parse_faults

from test_membership import SLOW_HELIX, TUNED, ring4

from helpers import ROOT

HELIX4 = ROOT / "config" / "helix4_distributed.yaml"  # ring 1-2-3-4-1, ke1 = 1
CHORD = ROOT / "config" / "topology_ring4_chord.yaml"  # the ring and 1-3 (weight 0.5)
SPLIT = ROOT / "config" / "topology_ring4_split.yaml"  # 1-2 and 3-4: not connected
ASYNC = ["timing.mode=async"]
PERIOD = 0.01  # s: the control period
DT = 0.01
SWITCH_AFTER = 0.5  # s: timing.switch_after default


def _graph_entries(*pairs):
    return "timing.faults=" + json.dumps([f"graph {f}@{t}" for f, t in pairs])


def _run(out, sets, scenario=HELIX4):
    logs = []
    scn = load_scenario(scenario, TUNED + ASYNC + list(sets))
    return run(scn, out, progress=False, log=logs.append), logs, scn


# ====================================================================== judging a change
def test_a_connected_change_is_accepted_with_its_lambda_2():
    chord = G.from_dict(
        {"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 3, 3, 4, 4, 1, 1, 3], "weights": [1, 1, 1, 1, 0.5]}
    )
    lam, why = mb.judge_change(chord, [1, 2, 3, 4], 0.01)
    assert why == "" and lam == pytest.approx(2.0)  # ring4's lambda_2 (2) is kept by a 1-3 chord


def test_a_disconnected_graph_is_refused_naming_lambda_2_and_the_components():
    split = G.from_dict({"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 3, 4]}, connected=False)
    lam, why = mb.judge_change(split, [1, 2, 3, 4], 0.01)
    assert lam == 0.0 and "not connected" in why and "[1, 2], [3, 4]" in why


def test_a_graph_connected_over_all_but_not_over_the_members_is_refused():
    """Path 1-2-3-4 after agent 2 left: the members 1, 3, 4 would fall apart ([1] and [3, 4]);
    with every agent a member the same path is accepted."""
    p4 = G.from_dict({"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 3, 3, 4]})
    lam, why = mb.judge_change(p4, [1, 3, 4], 0.01)
    assert lam > 0 and "would disconnect the members [1, 3, 4]" in why and "[1], [3, 4]" in why
    assert mb.judge_change(p4, [1, 2, 3, 4], 0.01)[1] == ""


def test_a_graph_too_stiff_for_the_euler_filters_is_refused():
    heavy = ring4([60.0] * 4)  # lambda_max = 240, dt lambda_max = 2.4
    _, why = mb.judge_change(heavy, [1, 2, 3, 4], 0.01)
    assert "dt * lambda_max(L) = 2.4 >= 2" in why
    assert mb.judge_change(heavy, [1, 2, 3, 4], 0.008)[1] == ""  # 1.92 < 2


def test_a_change_that_starts_outside_the_formation_barrier_is_refused_with_the_value():
    """e1 = (0.3, 0, -0.3, 0): on the ring E1^T L E1 = 4 * 0.09 = 0.36 < ke1^2 = 1; a chord 1-3 of
    weight 2 adds 2 * 0.6^2 = 0.72: 1.08 >= 1, refused; the a_b barriers do not enter."""
    gains = load_scenario(HELIX4).gains
    e1, e3 = np.array([0.3, 0.0, -0.3, 0.0]), np.zeros((4, 2))
    ring = ring4()
    assert mb.judge_change(ring, [1, 2, 3, 4], 0.01, (e1, e3), gains)[1] == ""
    chord2 = G.from_dict(
        {"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 3, 3, 4, 4, 1, 1, 3], "weights": [1, 1, 1, 1, 2.0]}
    )
    _, why = mb.judge_change(chord2, [1, 2, 3, 4], 0.01, (e1, e3), gains)
    assert why == "E1^T L E1 < ke1^2 would not hold with the new graph: 1.08 >= 1"
    # 0.4 times that error in x: 0.0576 on the ring, 0.1728 >= ke3^2 = 0.16 with the chord (a_e3)
    x = (np.zeros(4), np.c_[0.4 * e1, np.zeros(4)])
    assert mb.judge_change(ring, [1, 2, 3, 4], 0.01, x, gains)[1] == ""
    assert mb.judge_change(chord2, [1, 2, 3, 4], 0.01, x, gains)[1] == (
        "E3^T (L kron I2) E3 < ke3^2 would not hold with the new graph: 0.1728 >= 0.16"
    )


def test_an_announcement_round_trips_and_a_foreign_one_is_refused():
    g = ring4([1, 2, 3, 4])
    d = json.loads(json.dumps(mb.topology_payload(g, 3, 5 * NS, "x.yaml")))
    g2, v, at = mb.topology_of_payload(d, ring4())
    assert (v, at) == (3, 5 * NS) and np.array_equal(g2.adjacency, g.adjacency)
    with pytest.raises(ConfigError, match="agents"):
        mb.topology_of_payload(
            mb.topology_payload(G.path(4), 1, 0), G.from_dict({"agent_ids": [1, 2, 3, 5], "edges": [1, 2, 2, 3, 3, 5]})
        )
    with pytest.raises(ConfigError, match="malformed"):
        mb.topology_of_payload({"version": 1}, ring4())


# ====================================================================== the schedule
def test_graph_entries_parse_sorted_after_the_kills_of_the_same_time():
    f = parse_faults(["graph a b.yaml@2", "kill 3@2", "graph c.yaml @ 1"])
    assert f == (("graph", "c.yaml", 1.0), ("kill", 3, 2.0), ("graph", "a b.yaml", 2.0))
    with pytest.raises(ConfigError, match=r"graph FILE@T"):
        parse_faults(["graph @3"])


def test_blf_run_graph_makes_a_relative_file_absolute(tmp_path, monkeypatch):
    import argparse

    ap = argparse.ArgumentParser()
    timing_args(ap, "async", "help")
    ap.add_argument("--set", action="append", default=[])
    monkeypatch.chdir(tmp_path)
    sets = timing_sets(ap.parse_args(["--graph", "ring.yaml@5", "--kill", "2@1"]))
    assert sets == ['timing.faults=["kill 2@1", "graph ' + str(tmp_path / "ring.yaml") + '@5"]']


@pytest.mark.parametrize(
    "entry, needle",
    [
        ("graph nowhere.yaml@2", "timing.faults: graph nowhere.yaml: topology file not found: " + str(ROOT / "config")),
        ("graph topology_path3.yaml@2", "agents [1, 2, 3]"),
        ("graph topology_ring4_chord.yaml@99", "is not before the horizon"),
    ],
)
def test_a_bad_change_in_the_schedule_is_refused_before_the_run(entry, needle):
    with pytest.raises(ConfigError) as e:
        load_scenario(HELIX4, ASYNC + [f"timing.faults={json.dumps([entry])}"])
    assert needle in str(e.value)


def test_a_disconnected_file_loads_and_is_judged_only_when_asked_for():
    scn = load_scenario(HELIX4, ASYNC + [_graph_entries((SPLIT, 2))])
    g = scn.topology_changes[str(SPLIT)]
    assert g.algebraic_connectivity == pytest.approx(0.0, abs=1e-12)


def test_blf_run_refuses_a_bad_graph_file_in_one_line_with_status_2(tmp_path, capsys):
    rc = run_main(
        [
            str(HELIX4),
            "--out",
            str(tmp_path / "r"),
            "--timing",
            "async",
            "--graph",
            str(ROOT / "config" / "topology_path3.yaml") + "@2",
            "--no-progress",
            "--no-report",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "add, remove or reweight edges only" in err
    assert not (tmp_path / "r").exists()


# ====================================================================== one agent takes a change
def _agent(scn, a):
    i = scn.graph.index(a)
    ag, _ = an.agent_side(scn, Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt))
    ag.offer_state(0, scn.x0[i])
    return ag


def test_an_agent_takes_a_change_at_its_first_tick_after_the_switch_time():
    """Agent 2 of the ring (neighbours 1, 3) is told of the ring without 2-3 plus 2-4: it reads
    from 1, 3 and 4 until the switch (old and new neighbours), then from 1 and 4; its law's graph
    is the new one from its first tick at or after at_ns; an older version is ignored."""
    scn = load_scenario(HELIX4, TUNED + ASYNC)
    ag = _agent(scn, 2)
    new = G.from_dict({"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 4, 3, 4, 4, 1]})
    at = int(0.5 * NS)
    assert ag.take_topology(new, 1, at)
    assert not ag.take_topology(ring4(), 1, at)  # not newer than the pending one
    assert ag.neighbours_ahead() == [1, 3, 4]
    ag.publish(at - 1)
    assert ag.mem.topology_version == 0 and ag.agent.nbr_ids == [1, 3]
    ag.publish(at)
    assert ag.mem.topology_version == 1 and ag.agent.nbr_ids == [1, 4] and ag.neighbours_ahead() == [1, 4]
    assert np.array_equal(ag.agent.graph.adjacency, new.adjacency)
    assert ag.events[0][1:] == ("topology", {"version": 1, "neighbours": [1, 4]})
    assert [e[1] for e in ag.events] == ["topology", "view"] and ag.events[1][2]["departed"] == []
    # the new neighbour 4's silence counts from the switch: it is not gone until leave_after after it
    ag.publish(at + int(0.49 * NS))
    assert ag.mem.member(4)
    assert not ag.take_topology(new, 1, at)


def test_rows_of_another_topology_version_are_not_used_for_control():
    scn = load_scenario(HELIX4, TUNED + ASYNC)
    ag = _agent(scn, 2)
    row = np.zeros(ag.rows.shape[1])
    assert ag.offer_neighbour(1, 10, row, ag.mem.epochs.copy(), 0)
    assert not ag.offer_neighbour(1, 20, row, ag.mem.epochs.copy(), 1)


# ====================================================================== the offline engine
@pytest.fixture(scope="module")
def chord_then_split(tmp_path_factory):
    out = tmp_path_factory.mktemp("topo") / "r"
    m, logs, scn = _run(out, ["horizon=4", _graph_entries((CHORD, 0.5), (SPLIT, 2.0))])
    return m, logs, scn, out


def test_an_accepted_change_and_a_refused_one_are_recorded_with_their_times(chord_then_split):
    m, logs, _, _ = chord_then_split
    assert m["completed"], m["stop_reason"]
    tc = m["membership"]["topology_changes"]
    assert [(c["t"], c["accepted"]) for c in tc] == [(0.5, True), (2.0, False)]
    assert tc[0]["version"] == 1 and tc[0]["effective_t"] == pytest.approx(0.5 + SWITCH_AFTER)
    assert tc[0]["lambda2"] == pytest.approx(2.0) and [1, 3, 0.5] in tc[0]["edges"]
    assert tc[1]["lambda2"] == 0.0 and "not connected" in tc[1]["reason"] and "version" not in tc[1]
    assert any("refused" in s and str(SPLIT) in s for s in logs)
    # every agent switched at its first tick after the effective time, to the chord's neighbours
    chord = {1: [2, 3, 4], 2: [1, 3], 3: [1, 2, 4], 4: [1, 3]}
    for a, evs in m["membership"]["agents"].items():
        (ev,) = [e for e in evs if e["event"] == "topology"]
        assert 1.0 <= ev["t"] < 1.0 + PERIOD and ev["version"] == 1 and ev["neighbours"] == chord[int(a)]
    assert [(c["t"], c["members"]) for c in m["membership"]["changes"]] == [(1.0, [1, 2, 3, 4])]


def test_the_chord_carries_rows_from_the_announcement_on(chord_then_split):
    """8 ring links x 400 ticks = 3200 rows, and the chord's 2 links from t = 0.5 s on (agents 1 and 3
    publish to each other from the announcement): 2 x 350 = 700 more (measured 3900)."""
    m = chord_then_split[0]
    assert m["timing"]["consensus"]["sent"] == 3200 + 700


def test_the_mean_estimate_follows_the_new_graph_from_the_switch_on(chord_then_split):
    """Kept filter states and a simultaneous switch keep sum q = 0 (docs/DERIVATIONS.md), so the
    agents' mean a_e1 estimate equals ke1^2 - E1^T L E1 with the graph in force: before the switch
    the ring's (measured max |mean - ring| 1.0e-4 over 0.2..0.99 s, |mean - chord| 4.4e-3), after
    it the chord's (7.6e-5 over 1.02..4 s; the ring's 1.9e-3). The recorded truth switches too."""
    _, _, scn, out = chord_then_split
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    t = d["t"]
    E1 = np.stack([d[f"z_{a}"] - d[f"zd_{a}"] for a in (1, 2, 3, 4)], 1)
    truth = {
        name: scn.gains.ke1**2 - np.einsum("ti,ij,tj->t", E1, g.laplacian, E1)
        for name, g in (("ring", scn.graph), ("chord", scn.topology_changes[str(CHORD)]))
    }
    mean = np.mean([d[f"ae1_est_{a}"] for a in (1, 2, 3, 4)], 0)
    before, after = (t >= 0.2) & (t < 1.0), t > 1.0 + DT
    assert np.max(abs(mean[before] - truth["ring"][before])) < 5e-4
    assert np.max(abs(mean[before] - truth["chord"][before])) > 2e-3
    assert np.max(abs(mean[after] - truth["chord"][after])) < 5e-4
    assert np.max(abs(mean[after] - truth["ring"][after])) > 1e-3
    assert np.max(abs(d["ae1"][t <= 1.0] - truth["ring"][t <= 1.0])) < 1e-12
    assert np.max(abs(d["ae1"][after] - truth["chord"][after])) < 1e-12


def test_a_change_costs_no_more_fallback_than_none(tmp_path, chord_then_split):
    """The switch leaves no agent without a control long enough for the plant's fallback: the
    fallback time equals that of the same run without changes (measured 0.008..0.017 s, all of it
    at the start)."""
    base, _, _ = _run(tmp_path / "base", ["horizon=4"])
    m = chord_then_split[0]
    for a, v in m["timing"]["agents"].items():
        assert v["fallback_s"] == pytest.approx(base["timing"]["agents"][a]["fallback_s"])


def test_a_change_while_an_agent_is_gone_is_judged_on_the_members_and_the_restart_takes_it(tmp_path):
    """Slow helix4: 3 killed at 2 s (found gone at 2.5 s), the ring without 3-4 but with 1-3 asked for
    at 3 s (members 1, 2, 4: the path 4-1-2, connected: accepted), 3 started at 4 s: the new
    incarnation takes version 1 before it joins, joins, and every view ends with all four on it."""
    new = tmp_path / "g.yaml"
    new.write_text("topology:\n  agent_ids: [1, 2, 3, 4]\n  edges: [1, 2, 2, 3, 4, 1, 1, 3]\n")
    sets = ["horizon=7", "timing.faults=" + json.dumps(["kill 3@2", f"graph {new}@3", "start 3@4"])] + SLOW_HELIX
    m, _, _ = _run(tmp_path / "r", sets)
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    (tc,) = mem["topology_changes"]
    assert tc["accepted"] and tc["members"] == [1, 2, 4]
    assert mem["refused_joins"] == []
    evs3 = [e["event"] for e in mem["agents"]["3"]]
    assert evs3.index("topology") < evs3.index("joined")
    for a in ("1", "2", "3", "4"):
        last = [e for e in mem["agents"][a] if e["event"] == "view"][-1]
        assert last["members"] == [1, 2, 3, 4] and last["topology_version"] == 1
    assert mem["changes"][-1]["members"] == [1, 2, 3, 4]


def test_removing_an_edge_is_no_departure_and_keeps_the_states(tmp_path):
    """The chord added at 0.5 s (in force 1.0 s), then the plain ring asked for at 2 s (in force
    2.5 s): agents 1 and 3 stop reading each other, and nobody takes that for a departure (no
    'left' event, epochs stay 1, no filter reset: no 'view' with departed agents)."""
    ring = ROOT / "config" / "topology_ring4.yaml"
    m, _, _ = _run(tmp_path / "r", ["horizon=4", _graph_entries((CHORD, 0.5), (ring, 2.0))])
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    assert [(c["accepted"], c.get("version")) for c in mem["topology_changes"]] == [(True, 1), (True, 2)]
    for a, evs in mem["agents"].items():
        assert not [e for e in evs if e["event"] in ("left", "marked out")], (a, evs)
        assert all(e["departed"] == [] and e["joined"] == [] for e in evs if e["event"] == "view"), (a, evs)
        assert [e["version"] for e in evs if e["event"] == "topology"] == [1, 2]
    assert [c["epochs"] for c in mem["changes"]] == [[1, 1, 1, 1]] * 2


def test_a_change_asked_for_while_another_is_pending_is_refused():
    """One change at a time: a request inside the switch_after of an accepted one is refused with
    the reason (agents hold one pending change; the plant's truth must follow what they fly)."""
    scn = load_scenario(HELIX4, TUNED + ASYNC)
    log = SwarmLog(scn)
    chord = G.from_dict({"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 3, 3, 4, 4, 1, 1, 3]})
    assert log.ask_topology(int(1.0 * NS), chord, "a")[0] == 1
    version, why = log.ask_topology(int(1.2 * NS), ring4(), "b")
    assert version is None and "takes effect only at t = 1.5 s" in why
    assert log.switch(int(1.5 * NS))
    assert log.ask_topology(int(1.6 * NS), ring4(), "c")[0] == 2
    assert [c["accepted"] for c in log.topology_changes] == [True, False, True]
