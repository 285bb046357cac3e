"""The control laws of the code that runs, each step against a hand model written here.

The distributed agent (blf_core.control.distributed.Agent, what the ROS agent node runs, and
Swarm, what the offline engine runs) and the centralized controller are driven for a
few lockstep steps with states chosen here (not from a plant: the laws do not care),
and every output is compared with a plain-numpy model of the paper's equations,
written as matrices and without the kernels' or laws' helpers:

- Table 1 and Section IV-B: the consensus filters (eq. 1, forward Euler, the a_e inputs
  one step late), the estimates a_b1i = kb1^2 - N l, a_e1i = ke1^2 - (N/2) l, per-row
  alpha filters with each agent's own M_i = (a_e1i I + a_b1i L)^-1 (np.linalg.inv);
- (35)-(37) altitude and (38)-(40) translational laws, with the time derivatives of
  docs/DERIVATIONS.md ("Time derivatives");
- (41): the desired attitude must reproduce u_v through the rotation matrix (scipy);
- (42)-(49): A6 = g^-1 (xdot_5d - k5 a_b5 e5), u = B6^-1 (-f + Adot6 - g^T e5 / a_b5 - k6 e6),
  with g the inverse of the body-rate map, f from Euler's equations with the rotor momentum
  (Omega_r of the previous input, rotor speeds by solving the mixer), backward differences
  of the previous samples, the first A6 re-evaluated at the second step with the xdot_5d
  then known (the start-up of docs/DERIVATIONS.md, "Time derivatives");
- the centralized Theorems 1-2: (18)-(19), (30)-(31) with the true margins.

A plausible slip (a sign, g for g^T, a swapped index, a dropped factor N, the wrong
step's r) changes the outputs by far more than the 1e-9 relative tolerance.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from blf_core.model import graph as Gm
from blf_core.control.centralized import CentralizedController
from blf_core.scenario.config import Gains
from blf_core.control.distributed import Agent, Swarm
from blf_core import kernels as kn
from blf_core.params import G, QuadParams
from blf_core.model.trajectory import Trajectory

DT = 0.01
GAINS = Gains(kb1=2.0, ke1=1.6, kb3=3.0, ke3=2.2, kb5=1.2, k1=0.8, k2=1.3, k3=0.7, k4=1.1, k5=1.7, k6=2.3, max_tilt=0.9)
SPEC = {
    "path": {
        "x": {"sines": [[4.0, 0.5, 0.0]]},
        "y": {"sines": [[4.0, 0.5, 1.5707963267948966]]},
        "z": {"rate": -0.1, "sines": [[0.3, 0.7, 0.2]]},
    }
}


def weighted4():
    """Four agents, unequal weights, ids not in index order of their values."""
    A = np.array([[0, 1.5, 0, 0.5], [1.5, 0, 2.0, 0], [0, 2.0, 0, 1.0], [0.5, 0, 1.0, 0]])
    return Gm.from_adjacency(A, [4, 2, 9, 5])


def cases():
    return {"path3": Gm.path(3), "weighted4": weighted4()}


def setup(graph):
    n = graph.n
    spec = dict(SPEC, offsets=[[0.1 * i, -0.2 * i, 0.4 * i] for i in range(n)], yaw=[0.1 + 0.05 * i for i in range(n)])
    traj = Trajectory(spec, n)
    params = [QuadParams(mass=1.2 + 0.1 * i, Ixx=1.1e-2 + 1e-3 * i, Iyy=1.3e-2, Izz=2.2e-2, Ir=4e-4) for i in range(n)]
    return traj, params


def states(traj, n, steps, seed):
    """A state per step near the desired path, with tilt, yaw error and body rates."""
    rng = np.random.default_rng(seed)
    base = np.zeros((n, 12))
    base[:, 0:3] = rng.normal(size=(n, 3)) * 0.15
    base[:, 3:6] = rng.normal(size=(n, 3)) * 0.1
    base[:, 6:9] = rng.normal(size=(n, 3)) * 0.12
    base[:, 9:12] = rng.normal(size=(n, 3)) * 0.3
    out = []
    for k in range(steps):
        pd, vd, _ = traj(k * DT)
        x = base + rng.normal(size=(n, 12)) * 0.004
        x[:, 0:3] += pd
        x[:, 3:6] += vd
        x[:, 8] += traj.yaw
        out.append(x)
    return out


# ------------------------------------------------------------------ hand model
def body_rate_map(phi, theta):
    """W with [p, q, r] = W [phi_dot, theta_dot, psi_dot] (Z-Y-X)."""
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    return np.array([[1.0, 0.0, -st], [0.0, cp, sp * ct], [0.0, -sp, cp * ct]])


def omega_r(u, p):
    kf, kd, l = p.lift_coefficient, p.drag_coefficient, p.arm
    mix = np.array([[kf, kf, kf, kf], [0, -l * kf, 0, l * kf], [-l * kf, 0, l * kf, 0], [kd, -kd, kd, -kd]])
    w = np.sqrt(np.maximum(np.linalg.solve(mix, u), 0.0))
    return w[0] - w[1] + w[2] - w[3]


def backward(hist):
    """d/dt of the last sample of *hist* (list, newest last): 2nd order, 1st order, 0."""
    if len(hist) >= 3:
        return (3 * hist[-1] - 4 * hist[-2] + hist[-3]) / (2 * DT)
    if len(hist) == 2:
        return (hist[-1] - hist[-2]) / DT
    return np.zeros_like(hist[-1])


def desired_attitude(uv, psi):
    """(41): phi_d, theta_d with R(phi_d, theta_d, psi) e3 = [u_x, u_y, .] (checked via scipy),
    each sine clipped to +-sin(max_tilt) (DERIVATIONS.md); returns (phi_d, theta_d, clipped)."""
    ux, uy = uv
    smax = np.sin(GAINS.max_tilt)
    s_phi = ux * np.sin(psi) - uy * np.cos(psi)
    phi = np.arcsin(np.clip(s_phi, -smax, smax))
    s_theta = (ux * np.cos(psi) + uy * np.sin(psi)) / np.cos(phi)
    theta = np.arcsin(np.clip(s_theta, -smax, smax))
    clipped = abs(s_phi) > smax or abs(s_theta) > smax
    if not clipped:
        z = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()[:, 2]
        np.testing.assert_allclose(z[0:2], uv, rtol=1e-12, atol=1e-12)  # the hand model itself is right
    return phi, theta, clipped


class Attitude:
    """Section V for one agent, (42)-(49), with its own derivative memory."""

    def __init__(self, p, g):
        self.p, self.g, self.x5d, self.A6 = p, g, [], []
        self.I = np.diag([p.Ixx, p.Iyy, p.Izz])

    def __call__(self, x, x5d, u_prev):
        g, p = self.g, self.p
        e5 = x[6:9] - x5d
        ab5 = g.kb5**2 - e5 @ e5
        gm = np.linalg.inv(body_rate_map(x[6], x[7]))  # g(x5): eta_dot = g w
        self.x5d.append(x5d)
        x5d_dot = backward(self.x5d)
        A6 = np.linalg.solve(gm, x5d_dot - g.k5 * ab5 * e5)
        if len(self.A6) == 0:
            self.first = (gm, g.k5 * ab5 * e5)  # g(x5) and the feedback term of step 0
        elif len(self.A6) == 1:  # step 0's A6 with this xdot_5d in it
            self.A6[0] = np.linalg.solve(self.first[0], x5d_dot - self.first[1])
        self.A6.append(A6)
        w = x[9:12]
        f = np.linalg.solve(self.I, -np.cross(w, self.I @ w) - np.cross(w, [0, 0, p.Ir * omega_r(u_prev, p)]))
        tau = self.I @ (-f + backward(self.A6) - gm.T @ e5 / ab5 - g.k6 * (w - A6))
        return tau, ab5


class HandSwarm:
    """The distributed algorithm of Table 1 / Section IV-B for all agents, as matrices."""

    def __init__(self, graph, traj, params):
        self.G, self.traj, self.params = graph, traj, params
        n = graph.n
        self.L = np.diag(graph.adjacency.sum(1)) - graph.adjacency
        self.q = {k: np.zeros(n) for k in ("ab1", "ae1", "ab3", "ae3")}
        self.r_prev = {"ae1": np.zeros(n), "ae3": np.zeros(n)}
        self.Q2 = np.zeros((n, n))  # Q2[i, l]: agent i's filter of row l
        self.Q4 = np.zeros((n, n, 2))
        self.att = [Attitude(p, GAINS) for p in params]
        self.u_prev = np.zeros((n, 4))

    def step(self, k, X):
        g, L, A, n = GAINS, self.L, self.G.adjacency, self.G.n
        pd, vd, ad = self.traj(k * DT)
        e1, e1d = X[:, 2] - pd[:, 2], X[:, 5] - vd[:, 2]
        e3, e3d = X[:, 0:2] - pd[:, 0:2], X[:, 3:5] - vd[:, 0:2]
        pub = {
            "q_ab1": self.q["ab1"].copy(),
            "q_ae1": self.q["ae1"].copy(),
            "r_ae1": self.r_prev["ae1"].copy(),
            "q_ab3": self.q["ab3"].copy(),
            "q_ae3": self.q["ae3"].copy(),
            "r_ae3": self.r_prev["ae3"].copy(),
            "q_alpha2": self.Q2.copy(),
            "q_alpha4": self.Q4.copy(),
            "e1": e1,
            "e3": e3,
            "e1_dot": e1d,
            "e3_dot": e3d,
        }
        # inputs r of step k and the filter rates (eq. 1: qdot = -L q - L r)
        r = {
            "ab1": e1**2,
            "ab3": np.sum(e3**2, 1),
            "ae1": np.array([A[i] @ (e1[i] - e1) ** 2 for i in range(n)]),
            "ae3": np.array([A[i] @ np.sum((e3[i] - e3) ** 2, 1) for i in range(n)]),
        }
        qd = {
            "ab1": -L @ self.q["ab1"] - L @ r["ab1"],
            "ab3": -L @ self.q["ab3"] - L @ r["ab3"],
            "ae1": -L @ self.q["ae1"] - L @ self.r_prev["ae1"],
            "ae3": -L @ self.q["ae3"] - L @ self.r_prev["ae3"],
        }
        ab1 = g.kb1**2 - n * (self.q["ab1"] + r["ab1"])
        ae1 = g.ke1**2 - n / 2 * (self.q["ae1"] + r["ae1"])
        ab3 = g.kb3**2 - n * (self.q["ab3"] + r["ab3"])
        ae3 = g.ke3**2 - n / 2 * (self.q["ae3"] + r["ae3"])
        ab1d = -n * (qd["ab1"] + 2 * e1 * e1d)
        ab3d = -n * (qd["ab3"] + 2 * np.sum(e3 * e3d, 1))
        ae1d = -n / 2 * (qd["ae1"] + 2 * np.array([A[i] @ ((e1[i] - e1) * (e1d[i] - e1d)) for i in range(n)]))
        ae3d = -n / 2 * (qd["ae3"] + 2 * np.array([A[i] @ np.sum((e3[i] - e3) * (e3d[i] - e3d), 1) for i in range(n)]))
        U, diag = np.zeros((n, 4)), []
        Q2n, Q4n = self.Q2.copy(), self.Q4.copy()
        for i in range(n):
            nb = A[i] > 0
            M1 = np.linalg.inv(ae1[i] * np.eye(n) + ab1[i] * L)
            M3 = np.linalg.inv(ae3[i] * np.eye(n) + ab3[i] * L)
            M1d = -M1 @ (ae1d[i] * np.eye(n) + ab1d[i] * L) @ M1
            M3d = -M3 @ (ae3d[i] * np.eye(n) + ab3d[i] * L) @ M3
            # per-row filters of agent i: inputs [M_i]_lj e_j at node j (own M_i), eq. (1) per row l
            in2 = M1 * e1[None, :]  # in2[l, j]
            in4 = M3[:, :, None] * e3[None, :, :]  # in4[l, j, :]
            dq2 = np.array(
                [
                    sum(
                        A[i, j] * ((self.Q2[j, l] - self.Q2[i, l]) + (in2[l, j] - in2[l, i])) for j in range(n) if nb[j]
                    )
                    for l in range(n)
                ]
            )
            dq4 = np.array(
                [
                    sum(
                        A[i, j] * ((self.Q4[j, l] - self.Q4[i, l]) + (in4[l, j] - in4[l, i])) for j in range(n) if nb[j]
                    )
                    for l in range(n)
                ]
            )
            l2, l2d = self.Q2[i, i] + M1[i, i] * e1[i], dq2[i] + M1d[i, i] * e1[i] + M1[i, i] * e1d[i]
            l4, l4d = self.Q4[i, i] + M3[i, i] * e3[i], dq4[i] + M3d[i, i] * e3[i] + M3[i, i] * e3d[i]
            # (37), (35)
            c2 = n * g.k1
            alpha2 = vd[i, 2] - c2 * ab1[i] * ae1[i] * l2
            alpha2d = ad[i, 2] - c2 * ((ab1d[i] * ae1[i] + ab1[i] * ae1d[i]) * l2 + ab1[i] * ae1[i] * l2d)
            m = self.params[i].mass
            u1 = (
                m
                / (np.cos(X[i, 6]) * np.cos(X[i, 7]))
                * (alpha2d - e1[i] / ab1[i] - (L @ e1)[i] / ae1[i] - g.k2 * (X[i, 5] - alpha2) + G)
            )
            # (40), (38)
            c4 = n * g.k3
            alpha4 = vd[i, 0:2] - c4 * ab3[i] * ae3[i] * l4
            alpha4d = ad[i, 0:2] - c4 * ((ab3d[i] * ae3[i] + ab3[i] * ae3d[i]) * l4 + ab3[i] * ae3[i] * l4d)
            uv = m / u1 * (alpha4d - e3[i] / ab3[i] - (L @ e3)[i] / ae3[i] - g.k4 * (X[i, 3:5] - alpha4))
            phi_d, theta_d, sat = desired_attitude(uv, X[i, 8])
            x5d = np.array([phi_d, theta_d, self.traj.yaw[i]])
            tau, ab5 = self.att[i](X[i], x5d, self.u_prev[i])
            U[i] = [u1, *tau]
            diag.append(
                {
                    "ab1": ab1[i],
                    "ae1": ae1[i],
                    "ab3": ab3[i],
                    "ae3": ae3[i],
                    "alpha2": alpha2,
                    "alpha4": alpha4,
                    "x5d": x5d,
                    "ab5": ab5,
                    "saturated": sat,
                }
            )
            Q2n[i] = self.Q2[i] + DT * dq2
            Q4n[i] = self.Q4[i] + DT * dq4
        self.Q2, self.Q4 = Q2n, Q4n
        for key in self.q:
            self.q[key] = self.q[key] + DT * qd[key]
        self.r_prev = {"ae1": r["ae1"], "ae3": r["ae3"]}
        self.u_prev = U.copy()
        return pub, U, diag


STEPS = 5
RT = dict(rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", ["path3", "weighted4"])
def test_distributed_agent_equals_the_hand_model(name):
    graph = cases()[name]
    traj, params = setup(graph)
    n = graph.n
    agents = [Agent(a, graph, GAINS, params[i], traj, DT) for i, a in enumerate(graph.agent_ids)]
    hand = HandSwarm(graph, traj, params)
    for k, X in enumerate(states(traj, n, STEPS, seed=n)):
        pub, U, diag = hand.step(k, X)
        msgs = {ag.id: ag.publish(k, X[ag.i]) for ag in agents}
        for i, ag in enumerate(agents):
            m = msgs[ag.id]
            assert (m.step, m.agent_id) == (k, ag.id)
            for f in ("e1", "e1_dot", "q_ab1", "q_ae1", "r_ae1", "q_ab3", "q_ae3", "r_ae3"):
                assert m.__dict__[f] == pytest.approx(pub[f][i], rel=1e-9, abs=1e-14), (k, ag.id, f)
            np.testing.assert_allclose(m.e3, pub["e3"][i], **RT)
            np.testing.assert_allclose(m.e3_dot, pub["e3_dot"][i], **RT)
            np.testing.assert_allclose(m.q_alpha2, pub["q_alpha2"][i], rtol=1e-9, atol=1e-14)
            np.testing.assert_allclose(m.q_alpha4, pub["q_alpha4"][i].ravel(), rtol=1e-9, atol=1e-14)
        for i, ag in enumerate(agents):
            u = ag.control({j: msgs[j] for j in ag.nbr_ids})
            np.testing.assert_allclose(u, U[i], err_msg=f"step {k} agent {ag.id}", **RT)
            d = ag.last
            for f in ("ab1", "ae1", "ab3", "ae3", "alpha2", "ab5"):
                assert d[f] == pytest.approx(diag[i][f], rel=1e-9), (k, ag.id, f)
            np.testing.assert_allclose(d["alpha4"], diag[i]["alpha4"], **RT)
            np.testing.assert_allclose(d["x5d"], diag[i]["x5d"], **RT)
            assert d["saturated"] == diag[i]["saturated"], (k, ag.id)
    # the attitude terms were exercised: non-zero Omega_r (previous input) and body rates
    assert abs(omega_r(hand.u_prev[0], params[0])) > 1.0


@pytest.mark.parametrize("name", ["path3", "weighted4"])
def test_offline_swarm_equals_the_hand_model(name):
    """Swarm (the offline engine's single kernel call) on the same inputs."""
    graph = cases()[name]
    traj, params = setup(graph)
    sw = Swarm(graph, GAINS, params, traj, DT)
    hand = HandSwarm(graph, traj, params)
    for k, X in enumerate(states(traj, graph.n, STEPS, seed=10 + graph.n)):
        _, U_hand, diag = hand.step(k, X)
        pd, vd, ad = traj(k * DT)
        U, D = sw(k, np.ascontiguousarray(X), pd, vd, ad)
        np.testing.assert_allclose(U, U_hand, err_msg=f"step {k}", **RT)
        np.testing.assert_allclose(D[:, kn.D_AB1], [d["ab1"] for d in diag], **RT)
        np.testing.assert_allclose(D[:, kn.D_AE3], [d["ae3"] for d in diag], **RT)
        np.testing.assert_allclose(D[:, kn.D_X5D : kn.D_X5D + 3], [d["x5d"] for d in diag], **RT)
        np.testing.assert_array_equal(D[:, kn.D_SAT], [float(d["saturated"]) for d in diag])


class HandCentral:
    """Theorems 1-2 (eqs. 18-19, 30-31) with the true margins, plus Section V per agent."""

    def __init__(self, graph, traj, params):
        self.G, self.traj, self.params = graph, traj, params
        self.L = np.diag(graph.adjacency.sum(1)) - graph.adjacency
        self.att = [Attitude(p, GAINS) for p in params]
        self.u_prev = np.zeros((graph.n, 4))

    @staticmethod
    def stabilizing(L, kb, ke, k, E, Ed, vd, ad):
        """A = vd - k ab ae M E and its time derivative, M = (ae I + ab L)^-1, E of shape (N, m)."""
        n = L.shape[0]
        ab, ae = kb**2 - np.sum(E * E), ke**2 - np.sum(E * (L @ E))
        abd, aed = -2 * np.sum(E * Ed), -2 * np.sum(E * (L @ Ed))
        M = np.linalg.inv(ae * np.eye(n) + ab * L)
        Md = -M @ (aed * np.eye(n) + abd * L) @ M
        A = vd - k * ab * ae * (M @ E)
        Ad = ad - k * ((abd * ae + ab * aed) * (M @ E) + ab * ae * (Md @ E + M @ Ed))
        return ab, ae, M, A, Ad

    def step(self, k, X):
        g, L, n = GAINS, self.L, self.G.n
        pd, vd, ad = self.traj(k * DT)
        E1, E1d = X[:, 2:3] - pd[:, 2:3], X[:, 5:6] - vd[:, 2:3]
        E3, E3d = X[:, 0:2] - pd[:, 0:2], X[:, 3:5] - vd[:, 0:2]
        ab1, ae1, M1, A2, A2d = self.stabilizing(L, g.kb1, g.ke1, g.k1, E1, E1d, vd[:, 2:3], ad[:, 2:3])
        ab3, ae3, M3, A4, A4d = self.stabilizing(L, g.kb3, g.ke3, g.k3, E3, E3d, vd[:, 0:2], ad[:, 0:2])
        m = np.array([p.mass for p in self.params])
        B2 = np.cos(X[:, 6]) * np.cos(X[:, 7]) / m
        # (18): U1 = B2^-1 (Adot2 - (ae1 I + ab1 L) E1 / (ae1 ab1) - k2 E2 + g)
        U1 = (A2d - (ae1 * np.eye(n) + ab1 * L) @ E1 / (ae1 * ab1) - g.k2 * (X[:, 5:6] - A2) + G)[:, 0] / B2
        # (30): u_v = B4^-1 (Adot4 - (ae3 I + ab3 L) E3 / (ae3 ab3) - k4 E4), B4 = u1 / m
        UV = (A4d - (ae3 * np.eye(n) + ab3 * L) @ E3 / (ae3 * ab3) - g.k4 * (X[:, 3:5] - A4)) * (m / U1)[:, None]
        U = np.zeros((n, 4))
        x5ds, sats = [], []
        for i in range(n):
            phi_d, theta_d, sat = desired_attitude(UV[i], X[i, 8])
            x5d = np.array([phi_d, theta_d, self.traj.yaw[i]])
            tau, _ = self.att[i](X[i], x5d, self.u_prev[i])
            U[i] = [U1[i], *tau]
            x5ds.append(x5d)
            sats.append(sat)
        self.u_prev = U.copy()
        return U, {
            "ab1": ab1,
            "ae1": ae1,
            "ab3": ab3,
            "ae3": ae3,
            "alpha2": A2[:, 0],
            "alpha4": A4,
            "x5d": np.array(x5ds),
            "saturated": np.array(sats),
        }


@pytest.mark.parametrize("name", ["path3", "weighted4"])
def test_centralized_controller_equals_the_hand_model(name):
    graph = cases()[name]
    traj, params = setup(graph)
    ctrl = CentralizedController(graph, GAINS, params, traj, DT)
    hand = HandCentral(graph, traj, params)
    for k, X in enumerate(states(traj, graph.n, STEPS, seed=20 + graph.n)):
        U_hand, d_hand = hand.step(k, X)
        U, d = ctrl(k, X.copy())
        np.testing.assert_allclose(U, U_hand, err_msg=f"step {k}", **RT)
        for f in ("ab1", "ae1", "ab3", "ae3"):
            assert d[f] == pytest.approx(d_hand[f], rel=1e-9), (k, f)
        np.testing.assert_allclose(d["alpha2"], d_hand["alpha2"], **RT)
        np.testing.assert_allclose(d["alpha4"], d_hand["alpha4"], **RT)
        np.testing.assert_allclose(d["x5d"], d_hand["x5d"], **RT)
        np.testing.assert_array_equal(d["saturated"], d_hand["saturated"])


@pytest.mark.parametrize("name", ["path3", "weighted4"])
def test_recorded_true_margins_and_alphas_equal_the_hand_model(name):
    """stepping.truth_terms (the record's ab1..ae3 and alpha*_true columns) against (23), (34),
    (19), (31) with the true margins and np.linalg.inv."""
    from blf_core.protocol.stepping import truth_terms

    class Scn:  # what truth_terms reads of a scenario
        pass

    graph = cases()[name]
    traj, params = setup(graph)
    scn = Scn()
    scn.gains, scn.graph, scn.trajectory, scn.dt = GAINS, graph, traj, DT
    L = np.diag(graph.adjacency.sum(1)) - graph.adjacency
    for k, X in enumerate(states(traj, graph.n, 3, seed=30 + graph.n)):
        pd, vd, ad = traj(k * DT)
        got = truth_terms(scn, k, np.ascontiguousarray(X))
        ab1, ae1, _, A2, _ = HandCentral.stabilizing(
            L, GAINS.kb1, GAINS.ke1, GAINS.k1, X[:, 2:3] - pd[:, 2:3], X[:, 5:6] - vd[:, 2:3], vd[:, 2:3], ad[:, 2:3]
        )
        ab3, ae3, _, A4, _ = HandCentral.stabilizing(
            L, GAINS.kb3, GAINS.ke3, GAINS.k3, X[:, 0:2] - pd[:, 0:2], X[:, 3:5] - vd[:, 0:2], vd[:, 0:2], ad[:, 0:2]
        )
        for f, v in (("ab1", ab1), ("ae1", ae1), ("ab3", ab3), ("ae3", ae3)):
            assert got[f] == pytest.approx(v, rel=1e-12), f
        np.testing.assert_allclose(got["alpha2"], A2[:, 0], **RT)
        np.testing.assert_allclose(got["alpha4"], A4, **RT)


def test_trajectory_derivatives_are_the_derivatives():
    """The desired velocity and acceleration are d/dt of the desired position (central differences)."""
    traj, _ = setup(weighted4())
    h = 1e-5
    for t in (0.0, 0.37, 2.9, 11.2):
        p_m, v_m, _ = traj(t - h)
        p_p, v_p, _ = traj(t + h)
        p, v, a = traj(t)
        np.testing.assert_allclose(v, (p_p - p_m) / (2 * h), rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(a, (v_p - v_m) / (2 * h), rtol=1e-7, atol=1e-8)
        for i in range(4):
            np.testing.assert_array_equal(np.concatenate(traj.agent(i, t)), np.concatenate([p[i], v[i], a[i]]))
    np.testing.assert_allclose(traj(0.0)[0][3] - traj(0.0)[0][0], [0.3, -0.6, 1.2], atol=1e-15)  # offsets
