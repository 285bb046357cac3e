"""Theorems 1 and 2 and Section V along closed-loop runs of their subsystems.

For the altitude and translational subsystems the control is evaluated inside
the ODE (scipy solve_ivp, tight tolerances), so the Lyapunov identities
(29) Vdot2 = -k1 |E1|^2 - k2 |E2|^2 and Vdot4 = -k3 |E3|^2 - k4 |E4|^2 can be
checked pointwise with the *true* rate of E2 = X2 - A2 (A2 differentiated by
central differences along the solution, not taken from the controller): the
identity holds only if the control law, the closed-form Adot and the barrier
terms are all right.
"""

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from blf_core.model import graph as Gm
from blf_core.model.dynamics import ParamArrays, Plant
from blf_core.control.laws import AttitudeController, stabilizer, thrust, virtual_input
from blf_core.params import G, QuadParams

from helpers import ROOT

H = 1e-4  # central-difference step for the true dA/dt, s
P = QuadParams()
GRAPH = Gm.path(3)
L = GRAPH.laplacian
M = P.mass


def zd(t):
    """Desired altitudes with non-zero second derivative: 0.5 sin(0.7 t) + offsets."""
    off = np.array([0.5, 1.0, 0.0])
    return off + 0.5 * np.sin(0.7 * t), np.full(3, 0.35 * np.cos(0.7 * t)), np.full(3, -0.245 * np.sin(0.7 * t))


def altitude_rhs(kb1, ke1, k1, k2):
    def rhs(t, s):
        x1, x2 = s[:3], s[3:]
        p, v, a = zd(t)
        ab, ae, A2, A2dot, _ = stabilizer(
            GRAPH, kb1, ke1, k1, (x1 - p)[:, None], (x2 - v)[:, None], v[:, None], a[:, None]
        )
        u1 = thrust(A2dot[:, 0], x1 - p, x2 - A2[:, 0], ab, ae, L @ (x1 - p), k2, M, np.zeros(3), np.zeros(3), 0, t)
        return np.concatenate([x2, -G + u1 / M])

    return rhs


def test_theorem1_lyapunov_decreases_and_barriers_hold():
    kb1, ke1, k1, k2 = 1.0, 0.7, 1.0, 1.0
    p0, v0, _ = zd(0.0)
    s0 = np.concatenate([p0 + [-0.25, -0.5, 0.05], v0 + 0.181])
    rhs = altitude_rhs(kb1, ke1, k1, k2)
    sol = solve_ivp(rhs, (0, 15), s0, rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.success
    ts = np.linspace(0, 15, 1501)
    V, Vdot, target, ab_min, ae_min = [], [], [], np.inf, np.inf

    def a2(t):
        s = sol.sol(t)
        p, v, a = zd(t)
        return stabilizer(GRAPH, kb1, ke1, k1, (s[:3] - p)[:, None], (s[3:] - v)[:, None], v[:, None], a[:, None])

    for t in ts[1:-1]:
        s = sol.sol(t)
        p, v, a = zd(t)
        E1, E1dot = s[:3] - p, s[3:] - v
        ab, ae, A2, A2dot, _ = a2(t)
        A2rate = (a2(t + H)[2] - a2(t - H)[2])[:, 0] / (2 * H)
        np.testing.assert_allclose(A2dot[:, 0], A2rate, rtol=1e-5, atol=1e-6)  # the closed form is exact
        E2 = s[3:] - A2[:, 0]
        E2dot = rhs(t, s)[3:] - A2rate
        ab_min, ae_min = min(ab_min, ab), min(ae_min, ae)
        V.append(0.5 * np.log(kb1**2 / ab) + 0.5 * np.log(ke1**2 / ae) + 0.5 * E2 @ E2)  # (23) + (27)
        Vdot.append(E1 @ ((ae * np.eye(3) + ab * L) @ E1dot) / (ae * ab) + E2 @ E2dot)  # (25) + (28)
        target.append(-k1 * E1 @ E1 - k2 * E2 @ E2)  # (29)
    V = np.array(V)
    assert ab_min > 0 and ae_min > 0
    np.testing.assert_allclose(Vdot, target, rtol=1e-5, atol=1e-9)
    assert np.all(np.diff(V) <= 1e-12), "V2 increased"
    assert V[-1] < 1e-4 * V[0]


def xyd(t):
    """Helix (50) in x, y for three agents."""
    p = np.array([4 * np.sin(0.5 * t), 4 * np.cos(0.5 * t)])
    v = np.array([2 * np.cos(0.5 * t), -2 * np.sin(0.5 * t)])
    a = np.array([-np.sin(0.5 * t), -np.cos(0.5 * t)])
    return np.tile(p, (3, 1)), np.tile(v, (3, 1)), np.tile(a, (3, 1))


def test_theorem2_lyapunov_decreases_and_barriers_hold():
    kb3, ke3, k3, k4 = 1.12, 0.3, 1.0, 1.0
    u1 = np.full(3, M * G)

    def terms(t, s):
        x3, x4 = s[:6].reshape(3, 2), s[6:].reshape(3, 2)
        p, v, a = xyd(t)
        ab, ae, A4, A4dot, _ = stabilizer(GRAPH, kb3, ke3, k3, x3 - p, x4 - v, v, a)
        uv = virtual_input(A4dot, x3 - p, x4 - A4, ab, ae, L @ (x3 - p), k4, M, u1, 0, t)
        return x3 - p, x4 - v, ab, ae, A4, A4dot, (u1 / M)[:, None] * uv

    def rhs(t, s):
        return np.concatenate([s[6:], terms(t, s)[6].reshape(-1)])

    p0, v0, _ = xyd(0.0)
    x30 = p0 + [[0.0, -0.5], [0.05, -0.5], [0.0, -0.45]]
    x40 = np.array([[1.5, 0.0], [1.5, 0.1], [1.4, 0.0]])
    sol = solve_ivp(rhs, (0, 15), np.concatenate([x30.ravel(), x40.ravel()]), rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.success
    V, Vdot, target = [], [], []
    Lk = np.kron(L, np.eye(2))
    for t in np.linspace(0, 15, 1501)[1:-1]:
        s = sol.sol(t)
        E3, E3dot, ab, ae, A4, A4dot, acc = terms(t, s)
        assert ab > 0 and ae > 0
        A4rate = (terms(t + H, sol.sol(t + H))[4] - terms(t - H, sol.sol(t - H))[4]) / (2 * H)
        np.testing.assert_allclose(A4dot, A4rate, rtol=1e-5, atol=1e-6)
        E4 = s[6:].reshape(3, 2) - A4
        E4dot = acc - A4rate
        V.append(0.5 * np.log(kb3**2 / ab) + 0.5 * np.log(ke3**2 / ae) + 0.5 * np.sum(E4 * E4))  # (34)
        e, ed = E3.ravel(), E3dot.ravel()
        Vdot.append(e @ ((ae * np.eye(6) + ab * Lk) @ ed) / (ae * ab) + np.sum(E4 * E4dot))
        target.append(-k3 * e @ e - k4 * np.sum(E4 * E4))
    np.testing.assert_allclose(Vdot, target, rtol=1e-5, atol=1e-9)
    V = np.array(V)
    assert np.all(np.diff(V) <= 1e-12), "V4 increased"
    assert V[-1] < 1e-4 * V[0]


def test_attitude_lyapunov_decreases_and_barrier_holds():
    """Section V alone: set-point x5d, the discrete controller (ZOH, dt = 1 ms, numerical Adot6)
    on the full rotational dynamics (6)-(7). V6 = V5 + |e6|^2 / 2 decreases step by step
    until it reaches the level set by the O(dt^2) derivative error. This drives laws.AttitudeController,
    the centralized controller's path; the distributed agent's kernel is held to (49) by
    test_attitude_lyapunov_identity_in_the_distributed_agent."""
    dt = 1e-3
    kb5, k5, k6 = 0.17, 1.0, 1.0
    pa = ParamArrays([P])
    ctrl = AttitudeController(pa, [kb5], [k5], [k6], dt)
    x0 = np.zeros((1, 12))
    x0[0, 6:9] = [0.0, 0.0, 0.08]
    plant = Plant(x0, [P])
    x5d = np.array([[0.09, -0.1, 0.1]])
    V = []
    for k in range(8000):
        x = plant.x
        tau, d = ctrl(x[:, 6:9], x[:, 9:12], x5d, np.zeros(1), k, k * dt)
        ab5 = d["ab5"][0]
        assert ab5 > 0
        V.append(0.5 * np.log(kb5**2 / ab5) + 0.5 * float(d["e6"][0] @ d["e6"][0]))
        plant.step(np.array([[P.mass * G, *tau[0]]]), dt)
    V = np.array(V)
    big = V > 1e-6
    # after the first two steps (the derivative memory fills), V6 never grows while it is above 1e-6
    assert np.all(np.diff(V[2:])[big[2:-1]] <= 0), np.max(np.diff(V[2:])[big[2:-1]])
    assert V[-1] < 1e-3 * V[0]


def test_full_model_never_crosses_a_barrier(tmp_path):
    from blf_core.scenario.config import load_scenario
    from blf_core.engine import run

    for name in ("s1_centralized", "s2_centralized"):
        scn = load_scenario(ROOT / f"config/{name}.yaml", ["horizon=10"])
        m = run(scn, tmp_path / name, progress=False)
        assert m["completed"], m["stop_reason"]
        margins = m["min_barrier_margin"]
        assert set(margins) == {"ab1", "ae1", "ab3", "ae3", "ab5"}, margins  # not vacuous
        assert all(v is not None and v > 0 for v in margins.values()), margins


def test_attitude_lyapunov_identity_in_the_distributed_agent():
    """The guard of (49)'s g^T on the code that runs: the distributed Agent (the compiled kernel the
    ROS agent node and the offline engine use) in closed loop with the plant, large tilts (where g
    and g^T differ). At every step, with e5 = x5 - x5d, A6 = g(x5)^-1 (xdot_5d - k5 a_b5 e5),
    e6 = x6 - A6 formed here from the agent's own x5d samples (the same backward differences),
    and the true rates eta_dot = g(x5) x6, x6_dot = I^-1 (-x6 x (I x6) - x6 x [0, 0, Ir Omega_r] + tau)
    of the applied torque, the Lyapunov derivative of (46)-(48),

        V6dot = e5 . (eta_dot - xdot_5d) / a_b5 + e6 . (x6_dot - Adot6),

    equals -k5 |e5|^2 - k6 |e6|^2 exactly, plus the one known mismatch: the controller cancels
    f(x6) with Omega_r of its previous command, the plant runs with the current one. With g in
    place of g^T in (49) the residual e5^T (g - g^T) e6 / a_b5 remains. V6 also decreases."""
    from dataclasses import replace
    from blf_core.scenario.config import Scenario
    from blf_core.control.distributed import Agent

    # hover at fixed points, wide position barriers (the tilt throws the agents sideways), an
    # attitude barrier wide enough for large tilts, k5 = k6 = 1
    raw = yaml.safe_load((ROOT / "config/s1_distributed.yaml").read_text())
    raw.update(
        dt=0.002,
        horizon=3.0,
        trajectory={"path": {"x": {"offset": 0.0}}, "yaw": 0.1, "offsets": [[0, 0, 1.0], [2.0, 0, 1.5], [4.0, 0, 1.0]]},
    )
    raw["initial"] = {"X1": [1.0, 1.5, 1.0], "X3": [0, 0, 2.0, 0, 4.0, 0], "x5": [0, 0, 0.1]}
    raw["gains"].update(kb1=10.0, ke1=5.0, kb3=30.0, ke3=20.0, kb5=0.7, k5=1.0, k6=1.0)
    scn = Scenario(raw, base_dir=ROOT / "config", source="hover", mode="distributed")
    g, dt = scn.gains, scn.dt
    # x5d(0) of the unchanged start (barrier lifted only to read it), then the attitude moved off it
    free = [
        Agent(a, scn.graph, replace(g, kb5=1e6), scn.params[i], scn.trajectory, dt)
        for i, a in enumerate(scn.graph.agent_ids)
    ]
    msgs = {ag.id: ag.publish(0, scn.x0[ag.i]) for ag in free}
    for ag in free:
        ag.control({j: msgs[j] for j in ag.nbr_ids})
    x0 = scn.x0.copy()
    x0[:, 6:9] = np.array([ag.last["x5d"] for ag in free]) + [
        [0.35, -0.3, 0.2],
        [-0.3, 0.4, 0.25],
        [0.4, 0.35, -0.2],
    ]  # |e5| ~ 0.5 < kb5 = 0.7
    agents = [Agent(a, scn.graph, g, scn.params[i], scn.trajectory, dt) for i, a in enumerate(scn.graph.agent_ids)]
    plant = Plant(x0, scn.params)
    pa = ParamArrays(scn.params)
    from blf_core.model.dynamics import relative_rotor_speed

    def backward(h):
        return (
            np.zeros(3)
            if len(h) == 1
            else (h[-1] - h[-2]) / dt
            if len(h) == 2
            else (3 * h[-1] - 4 * h[-2] + h[-3]) / (2 * dt)
        )

    def drift(i, w, om):  # I^-1 (-w x (I w) - w x [0, 0, Ir om]), Euler's equations
        p = scn.params[i]
        inertia = np.diag([p.Ixx, p.Iyy, p.Izz])
        return np.linalg.solve(inertia, -np.cross(w, inertia @ w) - np.cross(w, [0.0, 0.0, p.Ir * om]))

    V, x5d_hist, A6_hist = [], [[] for _ in agents], [[] for _ in agents]
    first = [None] * len(agents)
    u_prev = np.zeros((3, 4))
    worst = 0.0
    for k in range(int(round(3.0 / dt))):
        x = plant.x.copy()
        msgs = {ag.id: ag.publish(k, x[ag.i]) for ag in agents}
        u = np.array([ag.control({j: msgs[j] for j in ag.nbr_ids}) for ag in agents])
        om_now, om_prev = relative_rotor_speed(u, pa), relative_rotor_speed(u_prev, pa)
        v = []
        for ag in agents:
            i = ag.i
            x5d_hist[i].append(np.asarray(ag.last["x5d"], dtype=float).copy())
            x5, w = x[i, 6:9], x[i, 9:12]
            e5 = x5 - x5d_hist[i][-1]
            ab5 = g.kb5**2 - e5 @ e5
            assert ab5 > 0 and ag.last["ab5"] == pytest.approx(ab5, rel=1e-12)
            sp, cp, st, ct = np.sin(x5[0]), np.cos(x5[0]), np.sin(x5[1]), np.cos(x5[1])
            gm = np.linalg.inv([[1.0, 0.0, -st], [0.0, cp, sp * ct], [0.0, -sp, cp * ct]])  # g = W^-1, Z-Y-X
            xd_dot = backward(x5d_hist[i])
            if len(A6_hist[i]) == 0:
                first[i] = (gm, g.k5 * ab5 * e5)
            elif len(A6_hist[i]) == 1:  # the start-up: step 0's A6 re-evaluated with this xdot_5d
                A6_hist[i][0] = np.linalg.solve(first[i][0], xd_dot - first[i][1])
            A6_hist[i].append(np.linalg.solve(gm, xd_dot - g.k5 * ab5 * e5))
            e6 = w - A6_hist[i][-1]
            A6_dot = backward(A6_hist[i])
            p = scn.params[i]
            w_dot = drift(i, w, om_now[i]) + u[i, 1:4] / [p.Ixx, p.Iyy, p.Izz]
            terms = [e5 @ (gm @ w) / ab5, -e5 @ xd_dot / ab5, e6 @ w_dot, -e6 @ A6_dot]
            vdot = sum(terms)
            expect = -g.k5 * e5 @ e5 - g.k6 * e6 @ e6 + e6 @ (drift(i, w, om_now[i]) - drift(i, w, om_prev[i]))
            scale = sum(abs(t) for t in terms) + g.k5 * e5 @ e5 + g.k6 * e6 @ e6
            worst = max(worst, abs(vdot - expect) / scale)
            v.append(0.5 * np.log(g.kb5**2 / ab5) + 0.5 * e6 @ e6)
        V.append(v)
        u_prev = u
        plant.step(u, dt)
    assert worst < 1e-9, worst
    V = np.array(V)
    assert np.all(np.diff(V[6:], axis=0) <= 0)  # once the derivative memories hold true samples
    assert np.all(V[-1] < 0.05 * V[0]), (V[0], V[-1])
