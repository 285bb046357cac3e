"""Distributed agents (Section IV, Table 1): locality, estimates, agreement with the centralized law."""

import dataclasses

import numpy as np
import pytest

from blf_core.control.centralized import CentralizedController
from blf_core.scenario.config import load_scenario
from blf_core.control.distributed import Agent, ConsensusMsg, diag_dict
from blf_core.model.dynamics import Plant
from blf_core.engine.lockstep import Controllers
from blf_core.protocol.stepping import truth_terms
from blf_core.errors import RunStopped

from helpers import ROOT

MSG_FIELDS = {
    "step",
    "agent_id",
    "e1",
    "e3",
    "e1_dot",
    "e3_dot",
    "q_ab1",
    "q_ae1",
    "r_ae1",
    "q_alpha2",
    "q_ab3",
    "q_ae3",
    "r_ae3",
    "q_alpha4",
    "r_alpha2",
    "r_alpha4",
}


def scenario(name="s1_distributed", sets=()):
    return load_scenario(ROOT / f"config/{name}.yaml", list(sets))


def test_message_fields_match_the_ros_message():
    from blf_swarm_msgs.msg import ConsensusState

    assert {f.name for f in dataclasses.fields(ConsensusMsg)} == MSG_FIELDS
    ros = set(ConsensusState.get_fields_and_field_types()) - {"header"}
    # run_id: which run sent it; membership, topology_version: who is in the swarm as the sender
    # knows it (blf_core.protocol.membership); transport, not the law's
    assert ros == MSG_FIELDS | {"run_id", "membership", "topology_version"}


def test_agent_uses_only_neighbour_messages_of_the_same_step():
    scn = scenario()
    ag = [
        Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt) for i, a in enumerate(scn.graph.agent_ids)
    ]
    msgs = {a.id: a.publish(0, scn.x0[a.i]) for a in ag}
    assert all(m.agent_id == a and len(m.q_alpha2) == 3 and len(m.q_alpha4) == 6 for a, m in msgs.items())
    assert ag[0].nbr_ids == [2] and ag[1].nbr_ids == [1, 3]
    with pytest.raises(RunStopped, match="agent 2: missing consensus message of neighbour 3 for step 0"):
        ag[1].control({1: msgs[1]})
    stale = dataclasses.replace(msgs[3], step=5)
    with pytest.raises(RunStopped, match="message from agent 3 for step 5 where neighbour 3's step 0"):
        ag[1].control({1: msgs[1], 3: stale})
    # a non-neighbour's message is ignored: agent 1 gives the same control with or without it
    u_a = ag[0].control({2: msgs[2], 3: msgs[3]})
    ag0 = Agent(1, scn.graph, scn.gains, scn.params[0], scn.trajectory, scn.dt)
    ag0.publish(0, scn.x0[0])
    np.testing.assert_array_equal(ag0.control({2: msgs[2]}), u_a)


def run_distributed(scn, steps):
    plant = Plant(scn.x0, scn.params)
    ctrl = Controllers(scn)
    shadow = CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    rows = []
    for k in range(steps):
        x = plant.x
        truth = truth_terms(scn, k, x)
        u, D = ctrl(k, x)
        diags = [diag_dict(d) for d in D]
        uc, _ = shadow(k, x)  # what the centralized law would command in the same state
        rows.append((truth, diags, u.copy(), uc))
        plant.step(u, scn.dt)
    return rows, ctrl.agents


def test_estimates_converge_to_centralized_values():
    scn = scenario(sets=["horizon=60"])
    rows, agents = run_distributed(scn, 6001)
    for k in (0, 6000):
        truth, diags, _, _ = rows[k]
        for name in ("ab1", "ae1", "ab3", "ae3"):
            rel = max(abs(d[name] - truth[name]) / abs(truth[name]) for d in diags)
            if k == 0:
                assert name not in ("ab1", "ae1") or rel > 1e-3  # they start apart
            else:
                assert rel < 1e-5, (name, rel)
    truth, diags, _, _ = rows[-1]
    # alpha_2 keeps a bias, and it is exactly the one eq. (1) predicts: Table 1 forms the
    # neighbours' inputs with each agent's *own* matrix, so while the estimates differ
    # sum_m q_{m, row i} drifts from 0, and l_i -> mean(r) + sum_m q_{m, row i} / N.
    # Once the estimates agree: alpha2_i - alpha2_i,true = -k1 a_b1 a_e1 sum_m q_{m, row i}.
    g = scn.gains
    n = scn.n
    # the agents' q are at step k+1 now; the prediction uses the estimates of the last step
    for i, d in enumerate(diags):
        drift = sum(a.q_alpha2[i] for a in agents)
        predicted = -g.k1 * d["ab1"] * d["ae1"] * drift
        err = d["alpha2"] - truth["alpha2"][i]
        assert abs(err) > 1e-7  # the bias is there ...
        np.testing.assert_allclose(err, predicted, rtol=2e-2)  # ... and it is the sum-of-q drift
        drift4 = sum(a.q_alpha4[i] for a in agents)
        np.testing.assert_allclose(
            d["alpha4"] - truth["alpha4"][i], -g.k3 * d["ab3"] * d["ae3"] * drift4, rtol=2e-2, atol=1e-8
        )
    assert n == 3


def test_distributed_controls_approach_the_centralized_ones():
    scn = scenario(sets=["horizon=60"])
    rows, _ = run_distributed(scn, 6001)
    diff = np.array([np.abs(u - uc).max(axis=0) for _, _, u, uc in rows])  # (T, 4)
    early, late = diff[:100].max(axis=0), diff[-500:].max(axis=0)
    assert np.all(late < 0.02 * early), (early, late)
    assert late[0] < 1e-3  # thrust within 1 mN of the centralized law


def test_offline_distributed_run_is_deterministic(tmp_path):
    from blf_core.engine import run

    scn = scenario(sets=["horizon=2"])
    a = run(scn, tmp_path / "a", progress=False)
    b = run(scenario(sets=["horizon=2"]), tmp_path / "b", progress=False)
    assert a["completed"] and b["completed"]
    assert (tmp_path / "a/timeseries.csv").read_text() == (tmp_path / "b/timeseries.csv").read_text()


@pytest.mark.parametrize("n", [3, 7, 20])
def test_agent_resolvent_columns_equal_the_printed_inverse(n):
    """Each agent's O(N^2) columns of M = (a_e I + a_b L)^-1 (eqs. 37, 40) equal the
    printed form's O(N^3) inverse; the 2N x 2N matrix of the translational part is
    M kron I2, so its columns are the same numbers."""
    from blf_core.scenario.config import Scenario
    from blf_core.scenario.generated import helix_line

    rng = np.random.default_rng(n)
    raw = helix_line(n, 0.01, 10)
    if n > 3:  # a ring plus a chord: uneven degrees
        a = int(rng.integers(1, n // 2))
        raw["topology"]["edges"] += [1, n, a, a + n // 2]
    scn = Scenario(raw, mode="distributed")
    g = scn.graph
    for i in (0, n // 2, n - 1):
        ag = Agent(i + 1, g, scn.gains, scn.params[i], scn.trajectory, scn.dt)
        cols = np.concatenate([[i], g.neighbours(i)])
        for ae, ab in ((0.5, 2.0), (3.0, 0.01)):
            direct = np.linalg.inv(ae * np.eye(n) + ab * g.laplacian)
            ours = ag.resolvent_columns(ae + ab * g.eigvals)
            np.testing.assert_allclose(ours, direct[:, cols], rtol=1e-10, atol=1e-13)
            big = np.linalg.inv(ae * np.eye(2 * n) + ab * np.kron(g.laplacian, np.eye(2)))
            np.testing.assert_allclose(
                np.kron(ours, np.eye(2)), big[:, np.ravel([[2 * c, 2 * c + 1] for c in cols])], rtol=1e-10, atol=1e-13
            )
