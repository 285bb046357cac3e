"""Which value lands in which message field: the nodes' Wire (blf_ros.wire, blf_ros.cdr) against rclpy.

The nodes publish and read the lockstep messages as raw CDR through blf_ros.wire.Wire;
recorders and ``ros2 topic echo`` read them with rclpy's typesupport. Here the expected
field of every value is written out by hand (never taken from the Wire's own field
list), with a distinct value in every slot, in both directions:

- encode with the Wire exactly as the node does, decode with rclpy, compare field by field;
- serialize with rclpy from named fields, decode with the Wire, and check each value
  arrives where the consumer (agent, simulator) reads it: the (12,) state row of
  blf_core.model.dynamics, the kernel's message row (kernels.M_*), the diagnostics row (kernels.D_*).
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from blf_ros import wire as bw
from blf_core import kernels as kn
from blf_core.model import graph as Gm
from blf_core.scenario.config import Gains
from blf_core.control.distributed import Agent
from blf_core.params import QuadParams
from blf_core.model.trajectory import Trajectory
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

N = 4


def distinct(k, start=1.0):
    """k distinct, non-round values (a swap of any two slots changes the message)."""
    return start + 0.1 * np.arange(k) + 0.0123


def test_state_fields_from_the_simulators_state_row():
    x = distinct(12)  # [x y z vx vy vz phi theta psi p q r] (dynamics module layout)
    m = deserialize_message(bw.STATE_WIRE.encode(2.5, 250, 3, x), AgentState)
    assert (m.step, m.agent_id, m.header.stamp.sec, m.header.stamp.nanosec) == (250, 3, 2, 500000000)
    assert list(m.position) == [x[0], x[1], x[2]]
    assert list(m.velocity) == [x[3], x[4], x[5]]
    assert list(m.euler) == [x[6], x[7], x[8]]  # phi, theta, psi
    assert list(m.body_rates) == [x[9], x[10], x[11]]  # p, q, r


def test_state_fields_to_the_agents_state_row():
    m = AgentState(
        step=7,
        agent_id=2,
        position=[1.0, 2.0, 3.0],
        velocity=[4.0, 5.0, 6.0],
        euler=[0.1, 0.2, 0.3],
        body_rates=[0.4, 0.5, 0.6],
    )
    m.header.frame_id = "world"
    for data in (serialize_message(m), serialize_message(_foreign(m))):
        k, a, x, _, _ = bw.STATE_WIRE.decode(data)
        assert (k, a) == (7, 2)
        np.testing.assert_array_equal(x, [1, 2, 3, 4, 5, 6, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])


def _foreign(m):
    """The same message from another publisher (other frame_id: the generic decoding path)."""
    m.header.frame_id = "map"
    return m


def _diagnostics():
    """A diagnostics row with a distinct value per named slot."""
    D = np.zeros(kn.D_LEN)
    named = {
        "ab1": 1.11,
        "ae1": 2.22,
        "ab3": 3.33,
        "ae3": 4.44,
        "alpha2": 5.55,
        "alpha4x": 6.66,
        "alpha4y": 7.77,
        "phid": 0.111,
        "thetad": 0.222,
        "psid": 0.333,
        "ab5": 0.0444,
    }
    D[kn.D_AB1], D[kn.D_AE1], D[kn.D_AB3], D[kn.D_AE3] = named["ab1"], named["ae1"], named["ab3"], named["ae3"]
    D[kn.D_ALPHA2], D[kn.D_ALPHA4], D[kn.D_ALPHA4 + 1] = named["alpha2"], named["alpha4x"], named["alpha4y"]
    D[kn.D_X5D], D[kn.D_X5D + 1], D[kn.D_X5D + 2] = named["phid"], named["thetad"], named["psid"]
    D[kn.D_AB5] = named["ab5"]
    D[kn.D_SAT] = 1.0
    return D, named


def test_control_fields_from_the_agents_control_and_diagnostics():
    u = np.array([14.7, 0.01, -0.02, 0.03])  # u1, tau_phi, tau_theta, tau_psi
    D, v = _diagnostics()
    # what agent_node publishes: [u, D[CONTROL_D]], saturated flag from D_SAT
    data = bw.CONTROL_WIRE.encode(0.3, 30, 2, bw.control_values(u, D), D[kn.D_SAT] != 0)
    m = deserialize_message(data, AgentControl)
    assert (m.step, m.agent_id) == (30, 2)
    assert m.thrust == 14.7 and list(m.torque) == [0.01, -0.02, 0.03]
    assert list(m.desired_euler) == [v["phid"], v["thetad"], v["psid"]]
    assert (m.ab5, m.ab1, m.ae1, m.ab3, m.ae3) == (v["ab5"], v["ab1"], v["ae1"], v["ab3"], v["ae3"])
    assert m.alpha2 == v["alpha2"] and list(m.alpha4) == [v["alpha4x"], v["alpha4y"]]
    assert m.saturated is True
    m = deserialize_message(bw.CONTROL_WIRE.encode(0.3, 30, 2, bw.control_values(u, D), False), AgentControl)
    assert m.saturated is False


def test_control_fields_to_the_simulators_record():
    m = AgentControl(
        step=5,
        agent_id=3,
        thrust=15.0,
        torque=[0.1, 0.2, 0.3],
        desired_euler=[0.01, 0.02, 0.03],
        saturated=True,
        ab5=0.004,
        ab1=1.5,
        ae1=2.5,
        ab3=3.5,
        ae3=4.5,
        alpha2=-0.5,
        alpha4=[0.6, -0.7],
    )
    m.header.frame_id = "world"
    for data in (serialize_message(m), serialize_message(_foreign(m))):
        k, a, v, sat, _ = bw.CONTROL_WIRE.decode(data)
        # what sim_node does with them: U = v[0:4], D[CONTROL_D] = v[4:], D_SAT = sat
        D = np.full(kn.D_LEN, np.nan)
        D[bw.CONTROL_D] = bw.control_parts(v)[1]
        assert (k, a, sat) == (5, 3, True)
        np.testing.assert_array_equal(v[0:4], [15.0, 0.1, 0.2, 0.3])
        assert list(D[kn.D_X5D : kn.D_X5D + 3]) == [0.01, 0.02, 0.03]
        assert (D[kn.D_AB5], D[kn.D_AB1], D[kn.D_AE1], D[kn.D_AB3], D[kn.D_AE3]) == (0.004, 1.5, 2.5, 3.5, 4.5)
        assert D[kn.D_ALPHA2] == -0.5 and list(D[kn.D_ALPHA4 : kn.D_ALPHA4 + 2]) == [0.6, -0.7]
        assert np.isnan(D[kn.D_SAT])  # the flag travels separately, not among the floats


def _agent():
    graph = Gm.path(N)
    traj = Trajectory(
        {
            "path": {"x": {"rate": 0.3}, "y": {"offset": 1.0}, "z": {"rate": -0.1}},
            "offsets": [[0, 0, 0.5 * i] for i in range(N)],
        },
        N,
    )
    gains = Gains(kb1=2.0, ke1=1.6, kb3=3.0, ke3=2.2, kb5=1.2, k1=0.8, k2=1.3, k3=0.7, k4=1.1, k5=1.7, k6=2.3)
    return Agent(2, graph, gains, QuadParams(), traj, 0.01), traj


@pytest.mark.parametrize("rows", [False, True])
def test_consensus_fields_from_the_agents_message_row(rows):
    ag, traj = _agent()
    S = ag.S
    S[kn.S_QAB1], S[kn.S_QAE1], S[kn.S_RAE1] = 0.11, 0.22, 0.33
    S[kn.S_QAB3], S[kn.S_QAE3], S[kn.S_RAE3] = 0.44, 0.55, 0.66
    q2 = distinct(N, 10.0)
    q4 = distinct(2 * N, 20.0)
    S[kn.S_QA2 : kn.S_QA2 + N] = q2
    S[kn.S_QA2 + N : kn.S_QA2 + 3 * N] = q4
    r2, r4 = distinct(N, 30.0), distinct(2 * N, 40.0)
    S[kn.s_rows(N) : kn.s_rows(N) + N] = r2
    S[kn.s_rows(N) + N : kn.s_rows(N) + 3 * N] = r4
    x = distinct(12, 3.0)
    row = ag.publish_row(12, x)
    pd, vd, _ = traj.agent(ag.i, 0.12)
    # what agent_node publishes: the row from M_E1 on, as much of it as the form sends
    wire = bw.consensus_wire(N, rows=rows)
    m = deserialize_message(wire.encode(0.12, 12, 2, row[kn.M_E1 : kn.M_E1 + wire.size]), ConsensusState)
    assert (m.step, m.agent_id) == (12, 2)
    assert m.e1 == pytest.approx(x[2] - pd[2], abs=1e-15)  # z error
    np.testing.assert_allclose(m.e3, [x[0] - pd[0], x[1] - pd[1]], atol=1e-15)  # x, y errors
    assert m.e1_dot == pytest.approx(x[5] - vd[2], abs=1e-15)
    np.testing.assert_allclose(m.e3_dot, [x[3] - vd[0], x[4] - vd[1]], atol=1e-15)
    assert (m.q_ab1, m.q_ae1, m.r_ae1, m.q_ab3, m.q_ae3, m.r_ae3) == (0.11, 0.22, 0.33, 0.44, 0.55, 0.66)
    np.testing.assert_array_equal(m.q_alpha2, q2)
    np.testing.assert_array_equal(m.q_alpha4, q4)  # rows [x, y] flattened
    np.testing.assert_array_equal(m.r_alpha2, r2 if rows else [])
    np.testing.assert_array_equal(m.r_alpha4, r4 if rows else [])


@pytest.mark.parametrize("rows", [False, True])
def test_consensus_fields_to_the_agents_neighbour_row(rows):
    extra = {"r_alpha2": distinct(N, 8.0).tolist(), "r_alpha4": distinct(2 * N, 9.0).tolist()} if rows else {}
    m = ConsensusState(
        step=4,
        agent_id=3,
        e1=0.1,
        e3=[0.2, 0.3],
        e1_dot=0.4,
        e3_dot=[0.5, 0.6],
        q_ab1=1.1,
        q_ae1=1.2,
        r_ae1=1.3,
        q_alpha2=distinct(N, 5.0).tolist(),
        q_ab3=2.1,
        q_ae3=2.2,
        r_ae3=2.3,
        q_alpha4=distinct(2 * N, 7.0).tolist(),
        **extra,
    )
    m.header.frame_id = "world"
    for data in (serialize_message(m), serialize_message(_foreign(m))):
        k, j, vals, _, _ = bw.consensus_wire(N, rows=rows).decode(data)
        assert (k, j) == (4, 3)
        # what Agent.control_rows does with them: row[M_E1:M_E1 + len] = values
        row = np.full(kn.msg_len(N), np.nan)
        row[kn.M_E1 : kn.M_E1 + len(vals)] = vals
        r = kn.m_rows(N)
        if rows:
            np.testing.assert_array_equal(row[r : r + N], distinct(N, 8.0))
            np.testing.assert_array_equal(row[r + N : r + 3 * N], distinct(2 * N, 9.0))
        else:
            assert np.isnan(row[r:]).all()  # the paper's form sends no row inputs
        assert (row[kn.M_E1], row[kn.M_E3], row[kn.M_E3 + 1]) == (0.1, 0.2, 0.3)
        assert (row[kn.M_E1D], row[kn.M_E3D], row[kn.M_E3D + 1]) == (0.4, 0.5, 0.6)
        assert (row[kn.M_QAB1], row[kn.M_QAE1], row[kn.M_RAE1]) == (1.1, 1.2, 1.3)
        assert (row[kn.M_QAB3], row[kn.M_QAE3], row[kn.M_RAE3]) == (2.1, 2.2, 2.3)
        np.testing.assert_array_equal(row[kn.M_QA2 : kn.M_QA2 + N], distinct(N, 5.0))
        np.testing.assert_array_equal(row[kn.M_QA2 + N : kn.M_QA2 + 3 * N], distinct(2 * N, 7.0))


def test_control_timing_fields_round_trip_through_rclpy():
    """A real-time agent's tick timing (state stamp, lateness, neighbour ages, stale count) in the
    AgentControl fields rclpy reads, and back as control_parts' tail; stamp_ns sets header.stamp."""
    u = np.array([14.7, 0.01, -0.02, 0.03])
    D, _ = _diagnostics()
    timing = np.array([1.23, 0.0007, 0.052, 0.031, 1.0])
    data = bw.CONTROL_WIRE.encode(0.0, 7, 2, bw.control_values(u, D, timing), False, stamp_ns=1_234_567_891)
    m = deserialize_message(data, AgentControl)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 234_567_891)
    assert [getattr(m, f) for f in bw.CONTROL_TIMING] == list(timing)
    assert bw.CONTROL_WIRE.stamp_ns(data) == 1_234_567_891
    got_u, _, got_t = bw.control_parts(bw.CONTROL_WIRE.decode(data).values)
    assert list(got_u) == list(u) and list(got_t) == list(timing)
    assert bw.CONTROL_WIRE.stamp_ns(serialize_message(m)) == 1_234_567_891  # the generic decoder too
