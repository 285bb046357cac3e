"""The safety mechanisms, each with an expectation computed here: the barrier stop of every
margin (exactly at 0, in exact binary arithmetic), thrust u1 <= 0 (B4 singular), B2 singular,
non-finite and singular states, and the desired-attitude clip (41). No ROS needed."""

import numpy as np
import pytest

from blf_core.control.centralized import CentralizedController
from blf_core.scenario.config import Scenario
from blf_core.control.distributed import Agent, Swarm
from blf_core.model.dynamics import COS_THETA_MIN, check_state
from blf_core.errors import BarrierViolation, NumericalFault
from test_checker_boundary import E1, E3, raw


def agents_of(scn):
    return [
        Agent(a, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt) for i, a in enumerate(scn.graph.agent_ids)
    ]


def step0(agents, x, who):
    """Publish step 0 for every agent, then run agent *who*'s control."""
    msgs = {ag.id: ag.publish(0, x[ag.i]) for ag in agents}
    ag = agents[who - 1]
    return ag.control({j: msgs[j] for j in ag.nbr_ids})


# each distributed estimate at t = 0 (q = 0) lands exactly on 0 for the named agent (checker cases)
ESTIMATES = [
    ("a_b1", 1, dict(e1=E1, kb1=1.0)),  # 4^2 - 4 * 0.5^2 ... kb1^2 - N e1^2 = 0
    ("a_e1", 1, dict(e1=E1, ke1=1.0, weights=[2.0, 1.0, 1.0])),  # ke1^2 - (N/2) * 2 * 0.25 = 0
    ("a_b3", 1, dict(e3=E3, kb3=1.0)),
    ("a_e3", 1, dict(e3=E3, ke3=1.0, weights=[2.0, 1.0, 1.0])),
]


@pytest.mark.parametrize("name,who,kw", ESTIMATES, ids=[c[0] for c in ESTIMATES])
def test_a_distributed_estimate_at_zero_stops_the_agent_and_the_swarm(name, who, kw):
    scn = Scenario(raw(**kw), mode="distributed")
    agents = agents_of(scn)
    before = agents[who - 1].S.copy()
    with pytest.raises(
        BarrierViolation,
        match=rf"agent {who}: barrier margin {name} \(distributed estimate\) = 0 "
        r"<= 0 at step 0",
    ):
        step0(agents, scn.x0, who)
    assert np.array_equal(agents[who - 1].S, before)
    sw = Swarm(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    pd, vd, ad = scn.trajectory(0.0)
    with pytest.raises(BarrierViolation, match=rf"barrier margin {name} \(distributed estimate\) = 0 <= 0"):
        sw(0, np.ascontiguousarray(scn.x0), pd, vd, ad)


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_attitude_margin_at_zero_stops(mode):
    scn = Scenario(raw(x5=[[0, 0, 0], [0, 0.5, 0], [0, 0, 0], [0, 0, 0]], kb5=0.5), mode=mode)
    with pytest.raises(BarrierViolation, match=r"barrier margin a_b5 = 0 <= 0 at step 0"):
        if mode == "centralized":
            CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)(0, scn.x0.copy())
        else:
            step0(agents_of(scn), scn.x0, 2)


@pytest.mark.parametrize(
    "name,kw",
    [
        ("a_b1", dict(e1=E1, kb1=0.5)),
        ("a_e1", dict(e1=E1, ke1=0.5)),
        ("a_b3", dict(e3=E3, kb3=0.5)),
        ("a_e3", dict(e3=E3, ke3=0.5)),
    ],
)
def test_a_true_margin_at_zero_stops_the_centralized_controller(name, kw):
    scn = Scenario(raw(**kw), mode="centralized")
    ctrl = CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)
    with pytest.raises(BarrierViolation, match=rf"centralized: barrier margin {name} = 0 <= 0 at step 0"):
        ctrl(0, scn.x0.copy())


def hover_thrust_case(vz):
    """Zero position errors, agent 2 climbing at vz: u1 = m (-k2 (vz - 0) + g) by (35) with every
    other term 0 (alpha2 = 0, its derivative 0: the errors and their other rates vanish)."""
    scn = Scenario(raw(), mode="distributed")
    x = scn.x0.copy()
    x[1, 5] = vz
    return scn, x


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_negative_thrust_stops_with_the_value(mode):
    scn, x = hover_thrust_case(12.0)
    # the climb also enters alpha2's derivative through a_b1's rate; only the sign matters here,
    # the value is checked in the exact case below
    with pytest.raises(NumericalFault, match=r"thrust u1 = -[0-9.e+]+ N <= 0 at step 0 .*B4 is singular"):
        if mode == "centralized":
            CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)(0, x)
        else:
            step0(agents_of(scn), x, 2)


def test_thrust_sign_threshold_is_where_the_hand_law_crosses_zero():
    """Agent 2 climbing at vz: the distributed law of the hand model (test_laws_by_hand) gives u1(vz);
    find its zero vz0 by root-finding there, then the agent must stop 0.1 % above vz0 (naming the hand
    model's u1) and pass the thrust check 0.1 % below."""
    from scipy.optimize import brentq
    from test_laws_by_hand import DT, HandSwarm, cases, setup, states

    graph = cases()["path3"]
    traj, params = setup(graph)
    from test_laws_by_hand import GAINS

    X0 = states(traj, 3, 1, seed=3)[0]

    def at(vz):
        X = X0.copy()
        X[1, 5] = vz
        return X

    def hand_u1(vz):
        return HandSwarm(graph, traj, params).step(0, at(vz))[1][1, 0]

    vz0 = brentq(hand_u1, 0.0, 50.0, xtol=1e-12)
    for vz, stops in ((vz0 * 1.001, True), (vz0 * 0.999, False)):
        agents = [Agent(a, graph, GAINS, params[i], traj, DT) for i, a in enumerate(graph.agent_ids)]
        if stops:
            with pytest.raises(NumericalFault, match=rf"agent 2: thrust u1 = {hand_u1(vz):.6g} N <= 0 at step 0"):
                step0(agents, at(vz), 2)
        else:
            # u1 ~ 0.01 N > 0 passes the thrust check; u_v = m / u1 (...) is then huge, the desired
            # tilt is clipped and the attitude barrier (checked after the thrust) stops the step
            with pytest.raises(BarrierViolation, match="agent 2: barrier margin a_b5"):
                step0(agents, at(vz), 2)
            assert hand_u1(vz) > 0


def test_non_finite_thrust_is_not_sent():
    """A NaN vertical velocity makes u1 NaN: the thrust check (u1 > 0 fails for NaN) stops the step."""
    scn, x = hover_thrust_case(np.nan)
    with pytest.raises(NumericalFault, match=r"agent 2: thrust u1 = nan N <= 0 at step 0"):
        step0(agents_of(scn), x, 2)


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
def test_b2_singular_stops(mode):
    scn = Scenario(raw(kb5=4.0), mode=mode)
    x = scn.x0.copy()
    x[2, 6] = np.pi / 2  # roll 90 deg: cos(phi) cos(theta) ~ 6e-17
    with pytest.raises(NumericalFault, match="B2 singular"):
        if mode == "centralized":
            CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)(0, x)
        else:
            step0(agents_of(scn), x, 3)


@pytest.mark.parametrize("col", range(12))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_every_non_finite_state_entry_is_a_fault(col, bad):
    x = np.zeros((3, 12))
    x[2, col] = bad
    with pytest.raises(NumericalFault, match=r"non-finite state of agent 3 at step 5"):
        check_state(x, step=5, t=0.05)


def test_singular_attitude_threshold_is_strict():
    x = np.zeros((2, 12))
    x[0, 7] = np.arccos(COS_THETA_MIN) + 1e-9  # |cos| just below the threshold
    with pytest.raises(NumericalFault, match="singular attitude of agent 1"):
        check_state(x, step=1, t=0.01)
    x[0, 7] = np.arccos(COS_THETA_MIN) - 1e-9  # just above: fine
    check_state(x, step=1, t=0.01)
    x[0, 7] = -np.pi / 2
    with pytest.raises(NumericalFault, match="singular attitude of agent 1"):
        check_state(x, step=1, t=0.01, agent_ids=[1, 2])
    check_state(np.zeros((2, 12)), step=1, t=0.01)  # a finite, level state passes


def test_numerical_faults_stop_with_a_named_reason():
    """thrust <= 0 (B4 singular), cos(phi) cos(theta) ~ 0 (B2 singular) and |sin| > 1 in (41)
    in the numpy laws (the centralized path). Moved here from the ROS-marked test_reliability.py."""
    from blf_core.control.laws import desired_angles, thrust, virtual_input

    z = np.zeros(1)
    with pytest.raises(NumericalFault, match=r"thrust u1 = -1 N <= 0 at step 7"):
        virtual_input(
            np.zeros((1, 2)),
            np.zeros((1, 2)),
            np.zeros((1, 2)),
            1.0,
            1.0,
            np.zeros((1, 2)),
            1.0,
            np.ones(1),
            np.array([-1.0]),
            7,
            0.07,
            "agent 1",
        )
    with pytest.raises(NumericalFault, match="B2 singular"):
        thrust(z, z, z, 1.0, 1.0, z, 1.0, np.ones(1), np.array([np.pi / 2]), z, 3, 0.03)
    phi, theta, sat = desired_angles(np.array([[3.0, -2.0]]), np.array([0.1]), 0.5)
    assert sat[0] and phi[0] == pytest.approx(0.5, abs=1e-12) or phi[0] == pytest.approx(-0.5, abs=1e-12)
    # s_phi = 3 sin(0.1) + 2 cos(0.1) > sin(0.5): clipped to +max_tilt; s_theta = (3 cos 0.1 - 2 sin 0.1) / cos(0.5) > 1
    assert phi[0] == pytest.approx(0.5, abs=1e-12) and theta[0] == pytest.approx(0.5, abs=1e-12)
    # only the roll clipped (s_phi = -u_y = 0.6 > sin 0.5, s_theta = 0.1 / cos(0.5) < sin 0.5): still flagged
    phi, theta, sat = desired_angles(np.array([[0.1, -0.6]]), np.array([0.0]), 0.5)
    assert sat[0] and phi[0] == pytest.approx(0.5) and theta[0] == pytest.approx(np.arcsin(0.1 / np.cos(0.5)))
    # only the pitch clipped
    phi, theta, sat = desired_angles(np.array([[0.6, 0.0]]), np.array([0.0]), 0.5)
    assert sat[0] and phi[0] == 0.0 and theta[0] == pytest.approx(0.5)
    phi, theta, sat = desired_angles(np.array([[0.1, 0.05]]), np.array([0.0]), 0.5)
    assert (
        not sat[0]
        and phi[0] == pytest.approx(np.arcsin(-0.05))
        and theta[0] == pytest.approx(np.arcsin(0.1 / np.cos(np.arcsin(-0.05))))
    )


@pytest.mark.parametrize("mode", ["centralized", "distributed"])
@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_one_clipped_desired_angle_is_flagged(mode, axis):
    """At zero yaw a lateral velocity error asks only for roll (s_phi = -u_y), a forward one only for
    pitch (s_theta = u_x / cos(phi_d)); beyond max_tilt that angle is clipped to +-max_tilt, the
    other stays 0, and the step is flagged saturated (41)."""
    scn = Scenario(raw(kb5=1.0), mode=mode)
    x = scn.x0.copy()
    x[1, 4 if axis == "roll" else 3] = 2.0
    if mode == "centralized":
        _, d = CentralizedController(scn.graph, scn.gains, scn.params, scn.trajectory, scn.dt)(0, x)
        x5d, sat = d["x5d"][1], d["saturated"][1]
    else:
        agents = agents_of(scn)
        step0(agents, x, 2)
        x5d, sat = agents[1].last["x5d"], agents[1].last["saturated"]
    tilt = scn.gains.max_tilt
    clipped, other = (x5d[0], x5d[1]) if axis == "roll" else (x5d[1], x5d[0])
    assert abs(clipped) == pytest.approx(tilt, rel=1e-12)
    assert other == 0.0
    assert bool(sat)
