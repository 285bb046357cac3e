"""Membership of the asynchronous swarm (blf_core.protocol.membership, blf_core.protocol.asynchronous): the epoch
CRDT and its views, the departure remedies by hand, the validation of a fault schedule, and the
offline engine with agents killed, split off, restarted and refused.

Every numerical bound below was measured first (seed 0, the values quoted next to it) and is
set with the stated margin; where a wrong behaviour would land is quoted too.
"""

import json

import numpy as np
import pytest

from blf_core.model import graph as G
from blf_core import kernels as kn
from blf_core.protocol import membership as mb
from blf_core.tools.cli import run_main
from blf_core.scenario.config import load_scenario
from blf_core.scenario.timing import check_faults, initial_members
from blf_core.engine import run
from blf_core.errors import ConfigError
from blf_core.scenario.timing import parse

from helpers import ROOT

S1 = ROOT / "config" / "s1_distributed.yaml"  # path 1-2-3
HELIX4 = ROOT / "config" / "helix4_distributed.yaml"  # ring 1-2-3-4-1
TUNED = ["gains.kb5=0.45", "gains.k1=1.0e-2", "gains.k3=1.0e-2", "gains.k2=5.0"]
ASYNC = ["timing.mode=async"]
PERIOD = 0.01  # s: control period (control_rate 1 / dt)
DT = 0.01  # s: the record (and state) step
LEAVE_AFTER = 0.5  # s: timing.leave_after default


def path3():
    return G.from_dict({"agent_ids": [1, 2, 3], "edges": [1, 2, 2, 3]})


def ring4(weights=None):
    d = {"agent_ids": [1, 2, 3, 4], "edges": [1, 2, 2, 3, 3, 4, 4, 1]}
    if weights is not None:
        d["weights"] = list(weights)
    return G.from_dict(d)


def _run(path, out, sets, force=False):
    logs = []
    scn = load_scenario(path, TUNED + ASYNC + list(sets))
    m = run(scn, out, progress=False, force=force, log=logs.append)
    return m, logs


def _faults(m, kind, agent):
    return [f for f in m["membership"]["faults"] if f["kind"] == kind and f["agent"] == agent]


# ====================================================================== Membership by hand
def test_merge_is_the_elementwise_max_commutative_associative_and_idempotent():
    """merge() leaves max(own, other) element-wise; merging the same vectors in any order gives
    the same result; merging a vector again changes nothing (and says so)."""
    topo = ring4()
    rng = np.random.default_rng(3)
    vecs = [rng.integers(0, 7, size=4) for _ in range(4)]
    want = np.max(vecs, axis=0)
    results = []
    for perm in ([0, 1, 2, 3], [3, 2, 1, 0], [2, 0, 3, 1], [1, 3, 0, 2]):
        m = mb.Membership(topo)
        for k in perm:
            m.merge(vecs[k])
        results.append(m.epochs.copy())
    for r in results:
        np.testing.assert_array_equal(r, want)
    # two agents exchanging their vectors agree (commutativity)
    a, b = mb.Membership(topo), mb.Membership(topo)
    a.epochs[:], b.epochs[:] = [1, 2, 1, 3], [3, 1, 1, 1]
    ea, eb = a.epochs.copy(), b.epochs.copy()
    assert a.merge(eb) and b.merge(ea)
    np.testing.assert_array_equal(a.epochs, [3, 2, 1, 3])
    np.testing.assert_array_equal(a.epochs, b.epochs)
    # idempotent: the same vector again, or an older one, changes nothing and returns False
    assert not a.merge(eb) and not a.merge([0, 0, 0, 0]) and not a.merge(a.epochs.copy())
    np.testing.assert_array_equal(a.epochs, [3, 2, 1, 3])
    # a vector of another length is ignored
    assert not a.merge([9, 9, 9]) and list(a.epochs) == [3, 2, 1, 3]


def test_concurrent_detections_of_one_departure_give_the_same_epoch():
    """Two agents that find agent 3 gone independently both raise it to epoch 2 (the next even),
    so their vectors agree and merging them changes nothing; a second leave is a no-op."""
    topo = ring4()
    a, b = mb.Membership(topo, [1, 2, 3, 4]), mb.Membership(topo, [1, 2, 3, 4])
    assert a.leave(3) and b.leave(3)
    np.testing.assert_array_equal(a.epochs, [1, 1, 2, 1])
    np.testing.assert_array_equal(a.epochs, b.epochs)
    assert not a.merge(b.epochs) and not b.merge(a.epochs)
    assert not a.leave(3) and list(a.epochs) == [1, 1, 2, 1]  # already out: unchanged
    assert a.members() == [1, 2, 4] and not a.member(3)


def test_join_after_leave_is_the_next_odd_and_a_restart_is_a_new_incarnation():
    """join() of an agent that is out gives the next odd epoch (+1); of an agent that is still in
    (a restart before anybody noticed) it gives +2: the old incarnation has left, a new one joined."""
    m = mb.Membership(ring4(), [1, 2, 3, 4])
    m.leave(3)
    assert m.join(3) == 3 and m.member(3)
    assert m.join(3) == 5 and m.member(3)  # restart while in: +2
    assert m.join(1) == 3  # epoch 1 (in) -> 3
    never = mb.Membership(ring4())  # nobody known yet: all 0
    assert never.members() == [] and never.join(2) == 1
    np.testing.assert_array_equal(never.epochs, [0, 1, 0, 0])
    # every epoch stays odd for members, even for the others
    assert all((e % 2 == 1) == m.member(a) for a, e in zip(m.ids, m.epochs))


def test_a_path_without_its_middle_splits_into_two_one_agent_views():
    """Path 1-2-3 with agent 2 out: components [[1], [3]]; each end's view keeps the topology's
    three ids and arrays but no edge, and its N (View.n) is 1; a non-member's view is empty."""
    topo = path3()
    m = mb.Membership(topo, [1, 2, 3])
    m.leave(2)
    assert mb.components(topo, m.members()) == [[1], [3]]
    views = m.views()
    assert [v.members for v in views] == [(1,), (3,)]
    for me in (1, 3):
        v = m.view(me)
        assert v.members == (me,) and v.n == 1
        assert v.graph.agent_ids == topo.agent_ids and v.graph.n == 3
        assert v.graph.adjacency.shape == (3, 3) and v.graph.eigvals.shape == (3,)
        assert not v.graph.adjacency.any() and not v.graph.laplacian.any()
        assert v.key == (0, (1, 2, 1))
    out = m.view(2)
    assert out.members == () and out.n == 0


def test_a_component_graph_keeps_only_the_component_edges_at_full_size():
    """Ring 1-2-3-4-1 (weights 1, 2, 3, 4) with agent 3 out: the view is the path 4-1-2 at
    N_full = 4 arrays (row and column of 3 zero), its Laplacian has zero row sums and, on the
    members, the eigenvalues of the weighted path; View.n = 3."""
    topo = ring4([1.0, 2.0, 3.0, 4.0])
    m = mb.Membership(topo, [1, 2, 3, 4])
    m.leave(3)
    v = m.view(1)
    assert v.members == (1, 2, 4) and v.n == 3 and v.graph.n == 4
    A = v.graph.adjacency
    i3 = topo.index(3)
    assert not A[i3].any() and not A[:, i3].any()
    want = topo.adjacency.copy()
    want[i3, :] = want[:, i3] = 0.0
    np.testing.assert_array_equal(A, want)
    np.testing.assert_allclose(v.graph.laplacian.sum(axis=1), 0.0, atol=1e-15)
    idx = [topo.index(a) for a in v.members]
    sub = v.graph.laplacian[np.ix_(idx, idx)]
    # path 2 -1- 1 -4- 4 (weights a_12 = 1, a_41 = 4): L = [[5, -1, -4], [-1, 1, 0], [-4, 0, 4]]
    np.testing.assert_allclose(sub, [[5, -1, -4], [-1, 1, 0], [-4, 0, 4]], atol=0)
    np.testing.assert_allclose(np.sort(v.graph.eigvals), np.sort(np.linalg.eigvalsh(v.graph.laplacian)), atol=1e-12)
    assert np.sum(v.graph.eigvals == 0.0) == 2  # members connected + agent 3 isolated


def test_connected_gives_lambda_2_of_the_members_and_zero_for_two_components():
    """connected(): ring of 4 (unit weights) lambda_2 = 2; without agent 3 the path 4-1-2 has
    lambda_2 = 1; without agents 1 and 3 (2 and 4 not adjacent) two components and 0."""
    topo = ring4()
    lam, comps = mb.connected(topo, [1, 2, 3, 4])
    assert lam == pytest.approx(2.0, abs=1e-12) and comps == [[1, 2, 3, 4]]
    lam, comps = mb.connected(topo, [1, 2, 4])
    assert lam == pytest.approx(1.0, abs=1e-12) and comps == [[1, 2, 4]]
    lam, comps = mb.connected(topo, [2, 4])
    assert lam == 0.0 and comps == [[2], [4]]
    lam, comps = mb.connected(path3(), [1, 3])
    assert lam == 0.0 and comps == [[1], [3]]


def test_initial_members_are_those_whose_first_event_is_not_a_start():
    """An agent first started later is absent at t = 0; a killed (and restarted) one is present."""
    topo = ring4()
    assert initial_members((("start", 4, 2.0),), topo) == [1, 2, 3]
    assert initial_members((("kill", 3, 5.0), ("start", 3, 8.0)), topo) == [1, 2, 3, 4]
    assert initial_members((), topo) == [1, 2, 3, 4]


def _ticking_agent(a=2):
    """Agent *a* of the ring (neighbours 1 and 3), its own state and a row of each neighbour held at
    t = 0, its first tick made."""
    from blf_core.control.distributed import Agent
    from blf_core.protocol import asynchronous as an

    scn = load_scenario(HELIX4, TUNED + ASYNC)
    i = scn.graph.index(a)
    ag, _ = an.agent_side(scn, Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt))
    ag.offer_state(0, scn.x0[i])
    for j in ag.nbr_all:
        ag.offer_neighbour(j, 0, np.zeros(kn.msg_len(4) - kn.M_E1), ag.mem.epochs.copy(), 0)
    ag.publish(0)
    return ag


def test_an_agent_counts_its_neighbours_silence_only_while_it_runs():
    """Agent 2 ticks every 10 ms and hears nothing more after t = 0. Ticking on, it takes both
    neighbours for gone once leave_after (0.5 s) has passed. Stalled for 0.3 s (its next tick
    late: a starved process), it records the stall and credits it (less one period) to their
    silence: they leave after 0.5 s of its own running time. Stalled for 1 s (more than
    leave_after: its neighbours have taken it for gone, its rows are 1 s old), it takes nobody
    for gone, forgets what it heard and rejoins: nothing published until it has heard each
    neighbour again, then a join as a new incarnation (epoch + 2) with its filters at 0."""
    ms = 1_000_000
    ticking = _ticking_agent()
    for k in range(1, 52):
        ticking.publish(k * 10 * ms)
    assert not ticking.mem.member(1) and not ticking.mem.member(3)
    left = [e for e in ticking.events if e[1] == "left"]
    assert [d["agent"] for _, _, d in left] == [1, 3] and all(t == 510 * ms for t, _, _ in left)

    short = _ticking_agent()
    short.publish(10 * ms)
    short.publish(310 * ms)  # 0.3 s without a tick
    assert [e[1] for e in short.events] == ["stalled"] and short.events[0][2]["rejoins"] is False
    t = 310 * ms
    while short.mem.member(1):
        t += 10 * ms
        short.publish(t)
    # counted at 310 ms: the 10 ms before the stall and one period of it; they leave when the
    # counted silence is what made the ticking agent's neighbours leave (510 ms)
    assert t - (310 * ms - 20 * ms) == 510 * ms

    long = _ticking_agent()
    long.publish(10 * ms)
    assert long.publish(1010 * ms) is None  # 1 s without a tick: it rejoins
    assert long.mem.member(1) and long.mem.member(3)
    assert [e[1] for e in long.events] == ["stalled"] and long.events[0][2]["rejoins"] is True
    long.agent.S[:] = 1.0  # (filter states it had: a join starts them at 0)
    row = np.zeros(kn.msg_len(4) - kn.M_E1)
    for j in (1, 3):  # rows sampled during the stall, still queued: not heard
        long.offer_neighbour(j, 500 * ms, row, long.mem.epochs.copy(), 0)
    assert long.publish(1020 * ms) is None and long.heard_ns == {}
    pd, vd, _ = long.agent.traj.agent(long.agent.i, 1.02)  # back on its reference, level
    long.offer_neighbour(1, 1015 * ms, row, long.mem.epochs.copy(), 0)
    long.offer_neighbour(3, 1015 * ms, row, long.mem.epochs.copy(), 0)
    assert long.publish(1030 * ms) is None  # its own newest state is from before the stall
    long.offer_state(1020 * ms, np.concatenate([pd, vd, [0.0, 0.0, 0.1], np.zeros(3)]))
    assert long.publish(1040 * ms) is not None
    (joined,) = [d for _, what, d in long.events if what == "joined"]
    assert joined["epoch"] == 3 and not long.agent.S.any()
    # two late ticks in a row are one stall: 0.3 s, then 0.3 s more, is a stall of 0.6 s
    split = _ticking_agent()
    split.publish(10 * ms)
    split.publish(310 * ms)
    split.publish(610 * ms)
    assert [(d["rejoins"], round(d["since_s"], 6)) for _, w, d in split.events if w == "stalled"] == [
        (False, 0.3),
        (True, 0.6),
    ]
    assert split.joining and split.mem.member(1) and split.mem.member(3)
    # a gap of 0.1 s (a fifth of leave_after; more than three periods) is not a stall, 0.11 s is
    late = _ticking_agent()
    late.publish(100 * ms)
    assert [e[1] for e in late.events] == []
    late.publish(210 * ms)
    assert [e[1] for e in late.events] == ["stalled"]


def test_a_rejoin_starts_its_steps_afresh():
    """An agent that controlled with irregular sample steps (13 ms, then 7 ms), stalled 1 s and
    rejoined: its first control after the join takes the nominal period as its Euler step and as
    the step before it (as a first control does, P_H2 = P_H1), not the 7 ms it had before."""
    ms = 1_000_000
    ag = _ticking_agent()
    x0 = ag.x.copy()
    for t in (13 * ms, 20 * ms):
        ag.offer_state(t, x0)
        ag.publish(t)
        assert ag.control(t) is not None
    assert ag.h_prev == pytest.approx(0.007)
    ag.publish(1020 * ms)  # 1 s later: it rejoins
    assert ag.joining
    pd, vd, _ = ag.agent.traj.agent(ag.agent.i, 1.02)
    x = np.concatenate([pd, vd, [0.0, 0.0, 0.1], np.zeros(3)])
    ag.offer_state(1020 * ms, x)
    row = np.zeros(kn.msg_len(4) - kn.M_E1)
    for j in (1, 3):
        ag.offer_neighbour(j, 1020 * ms, row, ag.mem.epochs.copy(), 0)
    assert ag.publish(1030 * ms) is not None and not ag.joining
    for j in (1, 3):  # rows of the new view
        ag.offer_neighbour(j, 1030 * ms, row, ag.mem.epochs.copy(), 0)
    ag.offer_state(1030 * ms, x)
    ag.publish(1030 * ms)
    assert ag.control(1030 * ms) is not None
    P = ag.agent.P
    assert P[kn.P_H1] == pytest.approx(0.01) and P[kn.P_H2] == P[kn.P_H1]


@pytest.mark.parametrize("column,refused", [("M_QAB3", True), ("M_QAE3", False), ("M_QAB1", True), ("M_QAE1", False)])
def test_a_join_is_checked_against_its_neighbours_a_b_estimates_from_their_rows(column, refused):
    """A restarted agent 2 (ring, N = 4 with it; the others members), on its reference: a neighbour
    whose row carries
    q_ab3 = 40 (its a_b3 estimate with N = 4: kb3^2 - 4 (q_ab3 + |e3|^2) = 144 - 160 < 0) or
    q_ab1 = 30 (100 - 120 < 0) refuses the join naming that neighbour and that estimate; the same
    values in q_ae3 or q_ae1 (the a_e filters, not in these conditions) let it join."""
    from blf_core.control.distributed import Agent
    from blf_core.protocol import asynchronous as an

    scn = load_scenario(HELIX4, TUNED + ASYNC)
    i = scn.graph.index(2)
    ag, _ = an.agent_side(scn, Agent(2, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt), 10**9, 1)
    assert ag.joining
    pd, vd, _ = ag.agent.traj.agent(i, 1.0)
    ag.offer_state(10**9, np.concatenate([pd, vd, [0.0, 0.0, 0.1], np.zeros(3)]))
    value = {"M_QAB3": 40.0, "M_QAE3": 40.0, "M_QAB1": 30.0, "M_QAE1": 30.0}[column]
    for j in (1, 3):
        row = np.zeros(kn.msg_len(4) - kn.M_E1)
        if j == 3:
            row[getattr(kn, column) - kn.M_E1] = value
        ag.offer_neighbour(j, 10**9, row, np.array([1, 2, 1, 1]), 0)  # 1, 3, 4 members, 2 marked out
    if refused:
        name = "a_b3" if column == "M_QAB3" else "a_b1"
        with pytest.raises(an.JoinRefused, match=rf"neighbour 3's estimate {name} = -?\d.* would not be positive"):
            ag.publish(10**9 + 10**7)
    else:
        assert ag.publish(10**9 + 10**7) is not None
        assert [d["agent"] for _, w, d in ag.events if w == "joined"] == [2]


# ====================================================================== remap by hand
N4 = 4
Q_ROWS = slice(kn.S_QA2, kn.S_QA2 + 3 * N4)


def _states(seed=0):
    """Random state vectors of agents 1..4 (kernels.state_len(4)) and agent 3's last message row."""
    rng = np.random.default_rng(seed)
    S = {a: rng.normal(size=kn.state_len(N4)) for a in (1, 2, 3, 4)}
    row3 = np.zeros(kn.msg_len(N4))
    for c, mc in zip(mb.Q_SCALARS, mb.M_Q_SCALARS):
        row3[mc] = S[3][c]
    row3[kn.M_QA2 :] = S[3][kn.S_QA2 : kn.s_filter(N4)]
    row3[kn.M_E1], row3[kn.M_RAE1] = 0.3, 7.0  # not filter states: never absorbed
    return S, row3


def _departure(topo):
    m = mb.Membership(topo, [1, 2, 3, 4])
    old = {a: m.view(a) for a in (1, 2, 4)}
    old_ep = m.epochs.copy()
    m.leave(3)
    new = {a: m.view(a) for a in (1, 2, 4)}
    return old, new, old_ep, m.epochs.copy()


def _q2(S, r):
    return S[kn.S_QA2 + r]


def _q4(S, r):
    return S[kn.S_QA2 + N4 + 2 * r : kn.S_QA2 + N4 + 2 * r + 2]


def _inputs_of_row(r):
    """Indices of the own per-row inputs of row r (r_alpha2, r_alpha4 x, y) in a state vector."""
    o = kn.s_rows(N4)
    return [o + r, o + N4 + 2 * r, o + N4 + 2 * r + 1]


def test_absorb_returns_the_departed_agents_q_to_its_neighbours():
    """remedy 'absorb', weighted ring (a_23 = 2, a_34 = 3), agent 3 leaves: agents 2 and 4 take
    2/5 and 3/5 of q_3 from its last row, agent 1 (not a neighbour) nothing; for every scalar
    filter and every survivor row of q_alpha2, q_alpha4 the sum over survivors after equals the sum
    before plus agent 3's (the sum over all agents is kept); agent 3's rows are zeroed; the
    non-filter states are untouched."""
    topo = ring4([1.0, 2.0, 3.0, 4.0])
    old, new, old_ep, new_ep = _departure(topo)
    S, row3 = _states()
    before = {a: S[a].copy() for a in S}
    done = {}
    for a in (1, 2, 4):
        done[a] = mb.remap(S[a], old[a], new[a], a, old_ep, new_ep, {3: row3.copy()}, "absorb", topo.agent_ids)
    assert done[2]["departed"] == [3] and done[2]["joined"] == []
    assert done[2]["absorbed"][3]["share"] == pytest.approx(2 / 5, rel=1e-15)
    assert done[4]["absorbed"][3]["share"] == pytest.approx(3 / 5, rel=1e-15)
    assert done[1]["absorbed"] == {}
    surv = (1, 2, 4)
    for c in mb.Q_SCALARS:
        np.testing.assert_allclose(
            sum(S[a][c] for a in surv), sum(before[a][c] for a in surv) + before[3][c], rtol=1e-13, atol=1e-14
        )
        np.testing.assert_allclose(
            sum(S[a][c] for a in surv), sum(before[a][c] for a in (1, 2, 3, 4)), rtol=1e-13, atol=1e-14
        )
    r3 = topo.index(3)
    for r in (topo.index(a) for a in surv):
        np.testing.assert_allclose(
            sum(_q2(S[a], r) for a in surv),
            sum(_q2(before[a], r) for a in surv) + _q2(before[3], r),
            rtol=1e-13,
            atol=1e-14,
        )
        np.testing.assert_allclose(
            sum(_q4(S[a], r) for a in surv),
            sum(_q4(before[a], r) for a in surv) + _q4(before[3], r),
            rtol=1e-13,
            atol=1e-14,
        )
    for a in surv:
        assert _q2(S[a], r3) == 0.0 and not _q4(S[a], r3).any()
        rest = [
            k
            for k in range(kn.state_len(N4))
            if k not in mb.Q_SCALARS and not Q_ROWS.start <= k < Q_ROWS.stop and k not in _inputs_of_row(r3)
        ]
        np.testing.assert_array_equal(S[a][rest], before[a][rest])
        assert not S[a][_inputs_of_row(r3)].any()
    # agent 1 took nothing: its filter states are as before but for agent 3's rows
    np.testing.assert_array_equal(S[1][list(mb.Q_SCALARS)], before[1][list(mb.Q_SCALARS)])


def test_reset_zeroes_every_filter_state_and_none_keeps_them_but_the_departed_rows():
    """'reset': every scalar filter and every q_alpha row of every survivor is 0 after the move;
    'none': all as before except agent 3's q_alpha2 / q_alpha4 rows, which are 0; neither touches
    the non-filter states."""
    topo = ring4()
    old, new, old_ep, new_ep = _departure(topo)
    r3 = topo.index(3)
    rest = [
        k
        for k in range(kn.state_len(N4))
        if k not in mb.Q_SCALARS and not Q_ROWS.start <= k < Q_ROWS.stop and k not in _inputs_of_row(r3)
    ]
    for remedy in ("reset", "none"):
        S, row3 = _states(1)
        before = {a: S[a].copy() for a in S}
        for a in (1, 2, 4):
            done = mb.remap(S[a], old[a], new[a], a, old_ep, new_ep, {3: row3}, remedy, topo.agent_ids)
            assert done["departed"] == [3] and done["absorbed"] == {}
            np.testing.assert_array_equal(S[a][rest], before[a][rest])
            assert not S[a][_inputs_of_row(r3)].any()
            if remedy == "reset":
                assert not S[a][list(mb.Q_SCALARS)].any() and not S[a][Q_ROWS].any()
            else:
                want = before[a].copy()
                want[kn.S_QA2 + r3] = 0.0
                want[kn.S_QA2 + N4 + 2 * r3 : kn.S_QA2 + N4 + 2 * r3 + 2] = 0.0
                want[_inputs_of_row(r3)] = 0.0
                np.testing.assert_array_equal(S[a], want)


def test_a_joining_agent_gets_zero_rows_under_every_remedy():
    """Agent 3 rejoins (epoch 2 -> 3): for absorb, reset and none the survivors' rows of agent 3
    start at 0 (its q starts at 0 too, so the sum stays what it was); under 'none' and 'absorb'
    nothing else changes (nobody departed)."""
    topo = ring4()
    m = mb.Membership(topo, [1, 2, 3, 4])
    m.leave(3)
    old, old_ep = m.view(1), m.epochs.copy()
    m.join(3)
    new, new_ep = m.view(1), m.epochs.copy()
    r3 = topo.index(3)
    for remedy in ("absorb", "reset", "none"):
        S, _ = _states(2)
        before = S[1].copy()
        done = mb.remap(S[1], old, new, 1, old_ep, new_ep, {}, remedy, topo.agent_ids)
        assert done["joined"] == [3] and done["departed"] == []
        assert _q2(S[1], r3) == 0.0 and not _q4(S[1], r3).any()
        if remedy != "reset":
            want = before.copy()
            want[kn.S_QA2 + r3] = 0.0
            want[kn.S_QA2 + N4 + 2 * r3 : kn.S_QA2 + N4 + 2 * r3 + 2] = 0.0
            want[_inputs_of_row(r3)] = 0.0
            np.testing.assert_array_equal(S[1], want)


# ====================================================================== fault schedules refused
@pytest.mark.parametrize(
    "faults, needles",
    [
        ("kill 7@1", ["kill 7@1", "agent 7 is not in topology.agent_ids [1, 2, 3]"]),
        ("kill 2@6", ["kill 2@6", "t = 6 s is not before the horizon 6 s"]),
        ("kill 2@7.5", ["kill 2@7.5", "t = 7.5 s"]),
        ("kill 2@1,kill 2@2", ["kill 2@2", "agent 2 is not running then"]),
        ("kill 2@1,start 2@2,start 2@3", ["start 2@3", "agent 2 is already running then"]),
        ("kill2@1", ["timing.faults[0]", "'kill2@1'"]),
        ("kill 2 @ soon", ["timing.faults[0]", "'kill 2 @ soon'"]),
        ("explode 2@1", ["timing.faults[0]", "'explode 2@1'"]),
        ("kill 2@-1", ["timing.faults[0]", "'kill 2@-1'", ">= 0"]),
        ("start 1@1,start 2@1,start 3@1", ["no agent is running at t = 0"]),
    ],
)
def test_a_bad_fault_schedule_is_refused_naming_the_entry(faults, needles):
    """load_scenario refuses the schedule with a ConfigError whose message names the entry and
    the offending value (unknown agent, time at or past the horizon, a kill of an agent not running,
    a start of a running one, bad syntax, nobody at t = 0)."""
    with pytest.raises(ConfigError) as e:
        load_scenario(S1, ASYNC + ["horizon=6", f"timing.faults={faults}"])
    for n in needles:
        assert n in str(e.value), str(e.value)


def test_a_valid_schedule_is_parsed_sorted_by_time_and_a_late_starter_is_absent_at_t0():
    """'start 3@2, kill 1@1' is accepted (3 absent at t = 0), sorted by time; a time just before
    the horizon is accepted."""
    scn = load_scenario(S1, ASYNC + ["horizon=6", "timing.faults=start 3@2,kill 1@1,kill 2@5.99"])
    assert scn.timing.faults == (("kill", 1, 1.0), ("start", 3, 2.0), ("kill", 2, 5.99))
    assert initial_members(scn.timing.faults, scn.graph) == [1, 2]


def test_check_faults_by_hand_refuses_alternation_errors():
    """check_faults on tuples: kill, start, kill of one agent is valid; kill twice is not."""
    topo = path3()
    check_faults((("kill", 2, 1.0), ("start", 2, 2.0), ("kill", 2, 3.0)), topo, 10.0)
    with pytest.raises(ConfigError, match=r"kill 2@3: agent 2 is not running then"):
        check_faults((("kill", 2, 1.0), ("kill", 2, 3.0)), topo, 10.0)


def test_a_fault_schedule_in_the_lockstep_is_refused():
    """timing.faults with timing.mode lockstep: ConfigError saying a schedule needs async or realtime
    (timing.py documents it; a lockstep run cannot kill anybody)."""
    with pytest.raises(ConfigError, match="timing.faults: a fault schedule needs timing.mode async or realtime"):
        parse({"faults": ["kill 2@1"]}, 0.01)


@pytest.mark.parametrize(
    "flag, needle",
    [
        (["--kill", "9@1"], "kill 9@1: agent 9 is not in topology.agent_ids [1, 2, 3]"),
        (["--kill", "2"], "got 'kill 2'"),
        (["--kill", "2@1", "--kill", "2@1.5"], "kill 2@1.5: agent 2 is not running then"),
        (["--start", "2@3"], "t = 3 s is not before the horizon 2 s"),
    ],
)
def test_blf_run_refuses_a_bad_kill_in_one_line_with_status_2(tmp_path, capsys, flag, needle):
    """blf-run --kill / --start with a bad entry: exit status 2, one line 'blf-run: error: ...'
    naming the entry on stderr, no traceback, no record written."""
    out = tmp_path / "x"
    rc = run_main(
        [str(S1), "--out", str(out), "--no-report", "--no-progress", "--timing", "async", "--set", "horizon=2", *flag]
    )
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("blf-run: error: ") and err.count("\n") == 1, err
    assert needle in err and "Traceback" not in err
    assert not (out / "metrics.json").exists()


def test_blf_run_kill_and_start_reach_the_schedule_and_the_record(tmp_path, capsys):
    """blf-run --timing async --kill 2@0.5 --start 2@0.55 on the path: exit 0, the record's
    settings list both entries, and metrics membership has both faults with the start joined."""
    out = tmp_path / "r"
    rc = run_main(
        [
            str(S1),
            "--out",
            str(out),
            "--no-report",
            "--no-progress",
            "--timing",
            "async",
            *sum((["--set", s] for s in TUNED + ["horizon=1.5"]), []),
            "--start",
            "2@0.55",
            "--kill",
            "2@0.5",
        ]
    )
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    m = json.loads((out / "metrics.json").read_text())
    assert m["timing"]["settings"]["faults"] == ["kill 2@0.5", "start 2@0.55"]
    kinds = [(f["kind"], f["agent"], f["t"]) for f in m["membership"]["faults"]]
    assert kinds == [("kill", 2, 0.5), ("start", 2, 0.55)]
    assert m["membership"]["faults"][1]["join_s"] > 0


# ====================================================================== the offline engine
@pytest.fixture(scope="module")
def kill3_at10(tmp_path_factory):
    """helix4 (ring), tuned gains, 20 s, agent 3 killed at 10 s (remedy reset)."""
    out = tmp_path_factory.mktemp("kill3") / "run"
    m, _ = _run(HELIX4, out, ["horizon=20", "timing.faults=kill 3@10"])
    return m, out


def test_a_killed_agent_is_found_gone_after_leave_after_and_the_survivors_reform(kill3_at10):
    """Kill 3@10 on the ring: the run completes; one change, members [1, 2, 4] in one component
    with epochs [1, 1, 2, 1]; the detection comes leave_after after the last row's stamp:
    leave_after - (period + dt) < detection_s <= leave_after + period (the last row's state is
    less than a period plus a state step old at the kill; the detector ticks within a period;
    measured 0.494 s); the plant sees it within two control periods after (measured 0.010 s);
    the detectors are 3's neighbours (2 and 4), and every survivor moved to a 3-agent view."""
    m, _ = kill3_at10
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    assert mem["initial_members"] == [1, 2, 3, 4] and mem["remedy"] == "reset"
    assert mem["leave_after_s"] == LEAVE_AFTER and mem["refused_joins"] == []
    (f,) = mem["faults"]
    assert (f["kind"], f["agent"], f["t"]) == ("kill", 3, 10.0)
    assert LEAVE_AFTER - (PERIOD + DT) < f["detection_s"] <= LEAVE_AFTER + PERIOD
    assert f["detected_t"] == pytest.approx(10.0 + f["detection_s"], abs=1e-9)
    assert f["detected_by"] in (2, 4)
    assert f["detection_s"] <= f["plant_sees_s"] <= f["detection_s"] + 2 * PERIOD
    (c,) = mem["changes"]
    assert c["members"] == [1, 2, 4] and c["components"] == [[1, 2, 4]] and c["epochs"] == [1, 1, 2, 1]
    assert c["t"] == pytest.approx(10.0 + f["plant_sees_s"], abs=1e-9)
    ag = mem["agents"]
    assert ag["3"] == []
    left = {a for a in ("1", "2", "4") for e in ag[a] if e["event"] == "left"}
    assert left == {"2", "4"}  # agent 1 is not 3's neighbour: it learns
    for a in ("1", "2", "4"):
        views = [e for e in ag[a] if e["event"] == "view"]
        assert views[-1]["members"] == [1, 2, 4] and views[-1]["n"] == 3 and views[-1]["departed"] == [3]
        assert LEAVE_AFTER - (PERIOD + DT) < views[-1]["t"] - 10.0 <= LEAVE_AFTER + 2 * PERIOD


def test_after_a_late_kill_with_reset_the_survivors_estimates_match_the_truth(kill3_at10):
    """Kill 3@10, remedy reset: over the last 5 s the survivors' distributed margins against the
    true margins of the 3-agent swarm: max |ab1_est - ab1| < 2e-6 m^2 (measured <= 3.7e-8; remedy
    'none' gives 1.1e-4), |ab3_est - ab3| < 3e-8 (measured <= 1.0e-10; 'none' 1.1e-5), |ae1|, |ae3|
    < 1e-5 (measured <= 1.6e-7); the survivors track (steady-state error < 1e-3 m, measured
    <= 7.2e-5 m); the dead agent has no steady-state value in members_only."""
    m, _ = kill3_at10
    mo = m["membership"]["members_only"]
    assert set(mo["estimate_error"]) == {"1", "2", "4"}
    for a, e in mo["estimate_error"].items():
        assert e["ab1"] < 2e-6 and e["ab3"] < 3e-8, (a, e)
        assert e["ae1"] < 1e-5 and e["ae3"] < 1e-5, (a, e)
    for a in ("1", "2", "4"):
        assert mo["steady_state_error_m"][a] < 1e-3
    assert mo["steady_state_error_m"]["3"] is None and mo["rmse_m"]["3"] is not None


@pytest.fixture(scope="module")
def early_kill(tmp_path_factory):
    """Kill 3@1 on the ring (during the transient), 10 s, remedies reset and none."""
    root = tmp_path_factory.mktemp("early")
    return {
        r: _run(HELIX4, root / r, ["horizon=10", "timing.faults=kill 3@1", f"timing.remedy={r}"])[0]
        for r in ("reset", "none")
    }


def test_an_early_kill_with_reset_leaves_far_smaller_estimate_errors_than_none(early_kill):
    """Kill 3@1 (q_3 far from 0): the bias 'none' leaves in the survivors' filters shows in the last
    5 s. reset: ab1 < 2e-4, ae1 < 6e-4 m^2 (measured <= 3.5e-5, 1.5e-4); none is above both
    (measured >= 9.4e-4, 2.4e-3), and per survivor reset is at least 5 times smaller than none
    (measured ratios >= 26 for ab1, >= 16 for ae1). Both runs complete."""
    rs, no = early_kill["reset"], early_kill["none"]
    assert rs["completed"] and no["completed"]
    er, en = rs["membership"]["members_only"]["estimate_error"], no["membership"]["members_only"]["estimate_error"]
    assert set(er) == set(en) == {"1", "2", "4"}
    for a in er:
        assert er[a]["ab1"] < 2e-4 and er[a]["ae1"] < 6e-4, (a, er[a])
        assert en[a]["ab1"] > 2e-4 and en[a]["ae1"] > 6e-4, (a, en[a])
        for k in ("ab1", "ae1"):
            assert 5 * er[a][k] < en[a][k], (a, k, er[a][k], en[a][k])


def test_without_faults_there_is_no_membership_record_and_a_later_kill_changes_nothing_before_it(tmp_path):
    """No fault: metrics.json has no 'membership' key. With 'kill 3@2' the record before t = 2 s is
    the no-fault record bit for bit in every state, control and estimate column (the membership
    machinery does nothing until somebody leaves); the true alphas (computed per component once a
    schedule exists) agree to rtol 1e-10 (measured 1e-13 apart); after the control timeout agent 3
    flies the fallback and the records differ."""
    m0, _ = _run(HELIX4, tmp_path / "nofault", ["horizon=3"])
    m1, _ = _run(HELIX4, tmp_path / "kill", ["horizon=3", "timing.faults=kill 3@2"])
    assert m0["completed"] and m1["completed"]
    on_disk = json.loads((tmp_path / "nofault" / "metrics.json").read_text())
    assert "membership" not in on_disk and "membership" not in m0
    assert m1["membership"]["faults"][0]["kind"] == "kill"
    a = np.genfromtxt(tmp_path / "nofault" / "timeseries.csv", delimiter=",", names=True)
    b = np.genfromtxt(tmp_path / "kill" / "timeseries.csv", delimiter=",", names=True)
    assert a.dtype.names == b.dtype.names
    pre = a["t"] < 2.0
    assert pre.sum() == 200
    for n in a.dtype.names:
        if "_true_" in n:
            np.testing.assert_allclose(b[n][pre], a[n][pre], rtol=1e-10, atol=1e-12, err_msg=n)
        else:
            np.testing.assert_array_equal(b[n][pre], a[n][pre], err_msg=n)
    post = a["t"] > 2.0 + 0.1 + DT
    assert not np.array_equal(a["u1_3"][post], b["u1_3"][post])


# ------------------------------------------------------------------ the path split in two
@pytest.fixture(scope="module")
def split(tmp_path_factory):
    """s1 (path 1-2-3), tuned gains, 15 s, the middle agent 2 killed at 5 s."""
    out = tmp_path_factory.mktemp("split") / "run"
    m, _ = _run(S1, out, ["horizon=15", "timing.faults=kill 2@5"])
    return m, out


def test_killing_the_middle_of_a_path_leaves_two_one_agent_swarms(split):
    """Kill 2@5 on the path 1-2-3: the run completes; the change has members [1, 3] in components
    [[1], [3]]; both ends moved to a view of their own with N = 1; they keep tracking: steady-state
    error < 5e-3 m (measured 2.2e-4, 3.4e-4 m); a 1-agent swarm has no formation error, so its
    a_e estimates are ke^2 exactly, as the truth: estimate error of ae1 and ae3 is 0; ab1 and ab3
    within 1e-5 m^2 (measured <= 1.7e-6)."""
    m, _ = split
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    (c,) = mem["changes"]
    assert c["members"] == [1, 3] and c["components"] == [[1], [3]] and c["epochs"] == [1, 2, 1]
    (f,) = mem["faults"]
    assert LEAVE_AFTER - (PERIOD + DT) < f["detection_s"] <= LEAVE_AFTER + PERIOD
    for a in ("1", "3"):
        v = [e for e in mem["agents"][a] if e["event"] == "view"][-1]
        assert v["members"] == [int(a)] and v["n"] == 1 and 2 in v["departed"]
        assert [e["agent"] for e in mem["agents"][a] if e["event"] == "left"] == [2]
    mo = mem["members_only"]
    for a in ("1", "3"):
        assert mo["steady_state_error_m"][a] < 5e-3, mo["steady_state_error_m"]
        e = mo["estimate_error"][a]
        assert e["ae1"] == 0.0 and e["ae3"] == 0.0, e
        assert e["ab1"] < 1e-5 and e["ab3"] < 1e-5, e
    assert mo["steady_state_error_m"]["2"] is None


def test_members_estimate_error_is_against_the_agents_own_component(tmp_path):
    """member_metrics documents 'the distributed estimates against the true margins of the agent's
    component'. Path split at 5 s, the steady window (6.4 s of 12 s) covering the transient after
    the split: agent 3's reported ab1 error must equal max |ab1_est_3 - (kb1^2 - e1_3^2)| (the true
    a_b1 of the 1-agent swarm {3}) over that window."""
    out = tmp_path / "run"
    m, _ = _run(S1, out, ["horizon=12", "metrics.steady_window=6.4", "timing.faults=kill 2@5"])
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    win = d["t"] >= d["t"][-1] - 6.4
    split_t = max(
        [m["membership"]["changes"][0]["t"]]
        + [e["t"] for a in ("1", "3") for e in m["membership"]["agents"][a] if e["event"] == "view"]
    )
    assert d["t"][win][0] > split_t  # everybody split before the window
    kb1 = load_scenario(S1, TUNED).gains.kb1
    own = kb1**2 - (d["z_3"] - d["zd_3"]) ** 2
    want = float(np.max(np.abs(d["ab1_est_3"][win] - own[win])))
    got = m["membership"]["members_only"]["estimate_error"]["3"]["ab1"]
    assert got == pytest.approx(want, rel=1e-6, abs=1e-10)


# ------------------------------------------------------------------ restarts
SLOW_HELIX = [
    "trajectory.path.x.sines=[[4.0, 0.05, 0.0]]",
    "trajectory.path.y.sines=[[4.0, 0.05, 1.5707963267948966]]",
    "trajectory.path.z.rate=-0.01",
    "initial.X2=[-0.005, -0.005, -0.005, -0.005]",
    "initial.X4=[0.19, 0, 0.19, 0, 0.19, 0, 0.19, 0]",
]
"""helix4 ten times slower (0.2 m/s): a quad hovering 3 s under the fallback is still inside
the formation barrier (N/2) r_ae3 < ke3^2 when it restarts."""


def test_a_restarted_agent_rejoins_as_a_new_incarnation(tmp_path):
    """Slow helix4, kill 3@5, start 3@8, 15 s: agent 3 is found gone (epochs [1, 1, 2, 1]), then
    joins as epoch 3 within two control periods of its start (it needs its own state and a row of
    each neighbour; measured 0.0073 s); the final members are [1, 2, 3, 4] with epochs [1, 1, 3, 1];
    every agent tracks at the end: steady-state error < 0.01 m (measured <= 1.5e-3), estimate
    errors < 1e-3 m^2 (measured <= 1.3e-4)."""
    m, _ = _run(HELIX4, tmp_path / "r", ["horizon=15", "timing.faults=kill 3@5,start 3@8"] + SLOW_HELIX)
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    assert mem["refused_joins"] == []
    (k,), (s,) = _faults(m, "kill", 3), _faults(m, "start", 3)
    assert LEAVE_AFTER - (PERIOD + DT) < k["detection_s"] <= LEAVE_AFTER + PERIOD
    assert 0 < s["join_s"] < 2 * PERIOD and s["joined_t"] == pytest.approx(8.0 + s["join_s"], abs=1e-9)
    assert [c["epochs"] for c in mem["changes"]] == [[1, 1, 2, 1], [1, 1, 3, 1]]
    assert mem["changes"][-1]["members"] == [1, 2, 3, 4] and mem["changes"][-1]["components"] == [[1, 2, 3, 4]]
    joined = [e for e in mem["agents"]["3"] if e["event"] == "joined"]
    assert len(joined) == 1 and joined[0]["epoch"] == 3
    for a in ("1", "2", "4"):
        assert [e["members"] for e in mem["agents"][a] if e["event"] == "view"][-1] == [1, 2, 3, 4]
    mo = mem["members_only"]
    for a in ("1", "2", "3", "4"):
        assert mo["steady_state_error_m"][a] < 0.01, (a, mo["steady_state_error_m"])
        assert max(mo["estimate_error"][a].values()) < 1e-3, (a, mo["estimate_error"][a])
    # the x5d its join check predicted is what its first control (one period later, from the
    # neighbours' rows of the new view) asks for (measured 3.1e-4 rad apart)
    d = np.genfromtxt(tmp_path / "r" / "timeseries.csv", delimiter=",", names=True)
    k = int(np.flatnonzero(d["t"] >= joined[0]["t"] + PERIOD)[0])
    first = np.array([d["phid_3"][k], d["thetad_3"][k], d["psid_3"][k]])
    assert np.max(np.abs(first - joined[0]["x5d"])) < 2e-3, (first, joined[0]["x5d"])


def test_a_restart_whose_first_control_would_cross_the_attitude_barrier_is_refused(tmp_path):
    """Slow helix4, kill 3@5, start 3@11: after 6 s under the fallback the quad is level (so a
    check against a level desired attitude passes) but 1.1 m from its slot, and its first control
    would ask for x5d = (0.437, -0.234, 0.1) rad: |x5 - x5d|^2 = 0.246 >= kb5^2 = 0.2025. The join
    is refused naming a_b5 with that value, which is |x5 - x5d|^2 from the record's attitude at
    t = 11 s (before the check, this join crossed a_b5 at its first control, 17 ms later, and
    stopped the run); agent 3 stays out and the others complete."""
    out = tmp_path / "r"
    m, logs = _run(HELIX4, out, ["horizon=11.5", "timing.faults=kill 3@5,start 3@11"] + SLOW_HELIX)
    assert m["completed"], m["stop_reason"]
    (r,) = m["membership"]["refused_joins"]
    assert r["agent"] == 3 and 11.0 <= r["t"] < 11.0 + 2 * PERIOD
    assert "|x5 - x5d|^2 < kb5^2 (a_b5)" in r["reason"] and "(N = 4)" in r["reason"], r["reason"]
    value = float(r["reason"].split("(a_b5): ")[1].split(" >= ")[0])
    x5d = np.array([float(v) for v in r["reason"].split("x5d = [")[1].split("]")[0].split(",")])
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    k = int(np.flatnonzero(np.isclose(d["t"], r["t"] - r["t"] % DT))[0])
    x5 = np.array([d["phi_3"][k], d["theta_3"][k], d["psi_3"][k]])
    assert value == pytest.approx(float((x5 - x5d) @ (x5 - x5d)), rel=2e-3) and value >= 0.45**2
    assert x5[0] ** 2 + x5[1] ** 2 < 0.45**2  # level: the old check let it in
    assert [c["members"] for c in m["membership"]["changes"]] == [[1, 2, 4]]
    assert any("join refused" in s for s in logs)


def test_a_restart_before_anybody_noticed_is_a_departure_and_a_join(tmp_path):
    """helix4, kill 3@5, start 3@5.05 (before leave_after): nobody reports agent 3 'left' (the kill
    has no detection), but the new incarnation takes epoch 3 and every other agent moves to a view
    where 3 both departed (the old self) and joined (the new one); members never change."""
    m, _ = _run(HELIX4, tmp_path / "r", ["horizon=6", "timing.faults=kill 3@5,start 3@5.05"])
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    (k,), (s,) = _faults(m, "kill", 3), _faults(m, "start", 3)
    assert "detected_t" not in k and "plant_sees_s" not in k
    assert 0 < s["join_s"] < 2 * PERIOD
    assert [(c["members"], c["epochs"]) for c in mem["changes"]] == [([1, 2, 3, 4], [1, 1, 3, 1])]
    for a in ("1", "2", "4"):
        evs = mem["agents"][a]
        assert not [e for e in evs if e["event"] == "left"]
        (v,) = [e for e in evs if e["event"] == "view"]
        assert v["departed"] == [3] and v["joined"] == [3] and v["n"] == 4


def test_a_restart_after_3_s_on_the_fast_helix_is_refused_by_the_formation_barrier(tmp_path):
    """helix4 at its own speed (2 m/s), kill 3@5, start 3@8: the restarted quad hovered 3 s under
    the fallback, metres behind its neighbours, so its join would start outside a_e3:
    (N/2) r_ae3 = 33.34 >= ke3^2 = 0.16 (N = 4); the join is refused and recorded, agent 3 stays
    out (no second change), and the run of the others completes."""
    m, logs = _run(HELIX4, tmp_path / "r", ["horizon=8.5", "timing.faults=kill 3@5,start 3@8"])
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    (r,) = mem["refused_joins"]
    assert r["agent"] == 3 and 8.0 <= r["t"] < 8.0 + 2 * PERIOD
    assert "join refused" in r["reason"] and "(N/2) r_ae3 < ke3^2 (a_e3)" in r["reason"] and "(N = 4)" in r["reason"]
    assert any("join refused" in s for s in logs)
    assert [c["members"] for c in mem["changes"]] == [[1, 2, 4]]
    (s,) = _faults(m, "start", 3)
    assert "joined_t" not in s


def _shift_poly(tau):
    """phi(tau), g(tau) of the initial shift (control.shift), written out here."""
    phi = (1 - tau) ** 4 * (1 + 4 * tau + 10 * tau**2 + 20 * tau**3)
    return phi, tau * (1 - tau) ** 4 * (1 + 4 * tau + 10 * tau**2)


def test_a_join_whose_shifted_reference_would_leave_a_barrier_is_refused(tmp_path, monkeypatch):
    """Robust form, helix4 at 2 m/s with the formation barrier ke3 = 10 m, kill 3@5, start 3@7.5:
    the restarted quad is inside every barrier at its join (the t = 0 conditions hold), but it
    starts 2 m/s slower than its slot, and the shifted reference it would track (control.shift:
    e0 phi(tau) + v0 T g(tau)) first carries it further out: N |e3|^2 reaches kb3^2 = 144 on the
    way. The join is refused naming a_b3, the time and the shift's duration, with the value that
    the shift polynomials, written out here, give from the record's state of agent 3 at the
    join; and with that check lifted the same join is accepted and the run stops on a true
    barrier crossing (measured: a_e3 at 10.32 s), which is what the check prevents."""
    sets = ["horizon=12", "gains.ke3=10", "control.form=robust", "timing.faults=kill 3@5,start 3@7.5"]
    out = tmp_path / "r"
    m, _ = _run(HELIX4, out, sets)
    assert m["completed"], m["stop_reason"]
    (r,) = m["membership"]["refused_joins"]
    reason = r["reason"]
    assert "N |e3|^2 < kb3^2 (a_b3) along its shifted reference: " in reason and "N = 4)" in reason, reason
    value = float(reason.split("reference: ")[1].split(" >= ")[0])
    t_cross = float(reason.split(" at t = ")[1].split(" s")[0])
    t0 = float(reason.split("the shift from t = ")[1].split(" s")[0])
    T = float(reason.split(" lasts ")[1].split(" s")[0])
    assert 7.5 <= t0 < 7.5 + 2 * PERIOD and t0 < t_cross < t0 + T
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    k = int(np.argmin(np.abs(d["t"] - t0)))  # the state the check started from
    e0 = np.array([d["x_3"][k] - d["xd_3"][k], d["y_3"][k] - d["yd_3"][k]])
    v0 = np.array([d["vx_3"][k] - d["vxd_3"][k], d["vy_3"][k] - d["vyd_3"][k]])
    assert 4 * float(e0 @ e0) < 144.0  # inside a_b3 at the join itself
    tau = np.linspace(0.0, 1.0, 2001)
    phi, g = _shift_poly(tau)
    s = phi[:, None] * e0 + (T * g)[:, None] * v0
    along = 4 * np.sum(s * s, axis=1)
    assert along.max() >= 144.0
    first = tau[int(np.flatnonzero(along >= 144.0)[0])] * T + t0
    assert first <= t_cross < first + 0.01 * T  # the check samples the shift every T / 200
    tc = (t_cross - t0) / T
    phi, g = _shift_poly(tc)
    sc = phi * e0 + T * g * v0
    assert value == pytest.approx(4 * float(sc @ sc), rel=1e-3) and value >= 144.0
    assert [c["members"] for c in m["membership"]["changes"]] == [[1, 2, 4]]

    from blf_core.protocol import asynchronous as an

    monkeypatch.setattr(an.AsyncAgent, "_shift_check", lambda self, *args: "")
    m, _ = _run(HELIX4, tmp_path / "lifted", sets)
    assert m["membership"]["refused_joins"] == []
    stop = m["stop_reason"]
    assert not m["completed"] and "barrier margin" in stop and "(true)" in stop, stop


def test_a_robust_join_does_not_step_its_neighbours_desired_attitude(tmp_path):
    """helix4 at 1.4 m/s, ke3 = 5 m, kill 3@2.63, start 3@5.06 (accepted in both forms): in the
    paper form the joiner's errors enter its neighbours' formation terms at once and their
    desired attitude steps by 0.117 rad in one period (measured; 2e-4 rad per period before the
    join), the x5d jump that can cross a neighbour's a_b5; in the robust form the joiner's
    reference starts where it is (control.shift), its published errors start at 0 and its
    neighbours' x5d moves at most 1.6e-3 rad per period (measured) in the 0.1 s after the join."""
    fr, v = 0.348, 4 * 0.348
    sets = [
        "horizon=6",
        "gains.ke3=5",
        f"trajectory.path.x.sines=[[4.0, {fr}, 0.0]]",
        f"trajectory.path.y.sines=[[4.0, {fr}, 1.5707963267948966]]",
        f"initial.X4=[{v}, 0, {v}, 0, {v}, 0, {v}, 0]",
        "initial.X3=[0, 4, 0, 4, 0, 4, 0, 4]",
        "timing.faults=kill 3@2.63,start 3@5.06",
    ]
    steps = {}
    for form in ("paper", "robust"):
        out = tmp_path / form
        m, _ = _run(HELIX4, out, sets + [f"control.form={form}"])
        assert m["completed"] and m["membership"]["refused_joins"] == [], (form, m["stop_reason"])
        (s,) = _faults(m, "start", 3)
        d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
        after = (d["t"][1:] > s["joined_t"]) & (d["t"][1:] < s["joined_t"] + 0.1)
        steps[form] = [
            float(np.max(np.hypot(np.diff(d[f"phid_{a}"]), np.diff(d[f"thetad_{a}"]))[after])) for a in (2, 4)
        ]
    assert min(steps["paper"]) > 0.05, steps
    assert max(steps["robust"]) < 5e-3, steps


# ------------------------------------------------------------------ a join refused
def test_a_late_starter_outside_the_altitude_barrier_is_refused_and_the_others_fly_on(tmp_path):
    """helix4, agent 4 first started at 2 s (absent at t = 0: it hovers under the fallback from
    z = -6 m); at its join N e1^2 = 4 * 5.9^2 >= kb1^2 = 100: refused naming a_b1 with the value,
    which is 4 e1^2 from the record's z_4 - zd_4 at t = 2 s; agent 4 never becomes a member and
    flies the fallback all along; members 1..3 run as a 3-agent swarm to the end. The t = 0
    check counts the absent agent (E1^T L E1 = 70.8 > ke1^2), so the run needs force."""
    sets = ["horizon=4", "timing.faults=start 4@2", "initial.X1=[1.4, 1.05, 0.5, -6.0]"]
    out = tmp_path / "r"
    m, logs = _run(HELIX4, out, sets, force=True)
    assert m["completed"], m["stop_reason"]
    mem = m["membership"]
    assert mem["initial_members"] == [1, 2, 3]
    (r,) = mem["refused_joins"]
    assert r["agent"] == 4 and 2.0 <= r["t"] < 2.0 + 2 * PERIOD
    assert "N e1^2 < kb1^2 (a_b1)" in r["reason"] and "at t = 2.000 s (N = 4)" in r["reason"], r["reason"]
    value = float(r["reason"].split("(a_b1): ")[1].split(" >= ")[0])
    assert " >= 100 " in r["reason"]
    d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    k = int(np.flatnonzero(np.isclose(d["t"], 2.0))[0])
    e1 = d["z_4"][k] - d["zd_4"][k]
    assert value == pytest.approx(4 * e1**2, rel=1e-3) and value >= 100.0
    assert mem["changes"] == []
    (s,) = _faults(m, "start", 4)
    assert "joined_t" not in s
    assert m["timing"]["agents"]["4"]["fallback_s"] == pytest.approx(4.0)
    assert m["timing"]["agents"]["4"]["ticks"] == 0
    for a in ("1", "2", "3"):
        assert [e["n"] for e in mem["agents"][a] if e["event"] == "view"] == [3]
    assert any("join refused" in s for s in logs)
