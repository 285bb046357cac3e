"""Comparison methods of Section VI-A.3, on the same dynamics and hierarchy.

Both map a desired acceleration of each agent to thrust and desired attitude
exactly like the BLF controllers (u1 from the z channel, u_v from x, y, eq. 41)
and use the attitude backstepping of Section V *without* the barrier, so that a
comparison isolates the position/formation law.

FiniteTimeController
    Leader-follower finite-time formation tracking in the structure of
    N. P. Nguyen, D. Park, D. N. Ngoc, N. Xuan-Mung, T. T. Huynh, T. N. Nguyen,
    S. K. Hong, "Quadrotor Formation Control via Terminal Sliding Mode Approach:
    Theory and Experiment Results", Drones 6(7):172, 2022 (fast terminal sliding
    mode; the followers' formation centre tracks the leader in finite time), the
    kind of method the paper cites as [20] (its reference list is not in our copy).
    Agent 1 is the leader, which the paper places at the average of the agents
    (true for scenario 1: its z offset 0.5 is the mean of 0.5, 1, 0). Without the
    disturbance observer (no disturbances here). Per axis, with the nonsingular
    fast terminal sliding surface (Feng, Yu, Man 2002)

        s = e + sig(edot)^(p/q) / beta,       1 < p/q < 2,  sig(x)^a = |x|^a sign(x)
        v = -beta (q/p) sig(edot)^(2 - p/q) - k1 s - k2 sig(s)^rho,   0 < rho < 1

    (sdot = (p/(q beta)) |edot|^(p/q - 1) (edot_dot - beta (q/p) sig(edot)^(2-p/q)),
    so edot_dot = ... + v makes s reach 0 in finite time, then e in finite time).
    Leader: e = p_1 - p_1d, acceleration a_1 = pdd_1d + v. Followers F: with
    q = p - d (d the desired offsets), L_F the Laplacian of the graph among the
    followers and B = diag(b_i), b_i = a_i1 the link to the leader,

        xi_F = (L_F + B) (q_F - 1 q_1),     xidd_F = (L_F + B) (qdd_F - 1 qdd_1)

    and the followers' accelerations solve xidd_F = v(xi_F):
    a_F = 1 a_1 + (L_F + B)^-1 v. This is the ideal form of the law, as if every
    follower knew its neighbours' accelerations; taking them as the path's
    acceleration instead (a purely local form) was unstable here.

BacksteppingController
    The Theorem 1/2 structure with every barrier term removed:
    A2 = zdot_d - k1 e1, u1 = m/(cos phi cos theta) (Adot2 - e1 - k2 e2 + g),
    A4 = xdot_3d - k3 e3, u_v = m/u1 (Adot4 - e3 - k4 e4): decoupled agents, no formation term.
"""

import numpy as np

from blf_core.model.dynamics import ParamArrays, relative_rotor_speed
from blf_core.control.laws import AttitudeController, desired_angles, thrust, virtual_input


def sig(x, a):
    return np.abs(x) ** a * np.sign(x)


class _Hierarchy:
    """Acceleration command (N, 3) -> thrust, u_v, desired attitude, torques (shared by both baselines)."""

    def __init__(self, graph, gains, params, trajectory, dt):
        self.graph, self.gains, self.traj, self.dt = graph, gains, trajectory, float(dt)
        self.pa = ParamArrays(params)
        n = graph.n
        self.att = AttitudeController(
            self.pa, np.full(n, gains.kb5), np.full(n, gains.k5), np.full(n, gains.k6), dt, barrier=False
        )
        self.prev_u = np.zeros((n, 4))

    def finish(self, step, x, acc, extra):
        t = step * self.dt
        m = self.pa.m
        u1 = thrust(acc[:, 2], 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, m, x[:, 6], x[:, 7], step, t)
        uv = virtual_input(acc[:, 0:2], 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, m, u1, step, t)
        phi_d, theta_d, sat = desired_angles(uv, x[:, 8], self.gains.max_tilt)
        x5d = np.stack([phi_d, theta_d, self.traj.yaw], axis=1)
        om = relative_rotor_speed(self.prev_u, self.pa)
        tau, att = self.att(x[:, 6:9], x[:, 9:12], x5d, om, step, t)
        u = np.column_stack([u1, tau])
        self.prev_u = u
        n = self.graph.n
        diag = {
            "x5d": x5d,
            "saturated": sat,
            "ab5": att["ab5"],
            "alpha2": np.full(n, np.nan),
            "alpha4": np.full((n, 2), np.nan),
            "ab1": np.nan,
            "ae1": np.nan,
            "ab3": np.nan,
            "ae3": np.nan,
        }
        diag.update(extra)
        return u, diag


class BacksteppingController(_Hierarchy):
    mode = "backstepping"

    def __call__(self, step, x):
        g, t = self.gains, step * self.dt
        pd, vd, ad = self.traj(t)
        e = x[:, 0:3] - pd
        ed = x[:, 3:6] - vd
        k_pos = np.array([g.k3, g.k3, g.k1])
        k_vel = np.array([g.k4, g.k4, g.k2])
        A = vd - k_pos * e  # A4 (x, y) and A2 (z)
        Adot = ad - k_pos * ed
        e2 = x[:, 3:6] - A
        acc = Adot - e - k_vel * e2  # u1 = m/cc (acc_z + g); u_v = m/u1 acc_xy
        return self.finish(step, x, acc, {"alpha2": A[:, 2], "alpha4": A[:, 0:2]})


class FiniteTimeController(_Hierarchy):
    """See the module docstring. Parameters: beta, p_over_q, k1, k2, rho (per axis, same for all).

    Defaults (ours; the paper gives none for [20]): beta = 1, p/q = 1.2, k1 = 1, k2 = 0.5,
    rho = 0.8. With p/q = 5/3, rho = 0.5 the |edot|^(1/3) term made the desired attitude
    chatter and, through the attitude loop (k5 = k6 = 1), scenario 1 diverged.
    """

    mode = "finite_time"

    def __init__(self, graph, gains, params, trajectory, dt, beta=1.0, p_over_q=1.2, k1=1.0, k2=0.5, rho=0.8, leader=0):
        super().__init__(graph, gains, params, trajectory, dt)
        self.beta, self.pq, self.k1, self.k2, self.rho = beta, p_over_q, k1, k2, rho
        self.leader = leader
        A = graph.adjacency
        self.F = np.array([i for i in range(graph.n) if i != leader])
        AF = A[np.ix_(self.F, self.F)]
        self.H = np.diag(AF.sum(axis=1)) - AF + np.diag(A[self.F, leader])  # L_F + B, positive definite
        self.H_inv = np.linalg.inv(self.H)

    def _v(self, e, ed):
        s = e + sig(ed, self.pq) / self.beta
        return -self.beta / self.pq * sig(ed, 2.0 - self.pq) - self.k1 * s - self.k2 * sig(s, self.rho)

    def __call__(self, step, x):
        t = step * self.dt
        pd, vd, ad = self.traj(t)
        off = self.traj.offsets
        p, v = x[:, 0:3], x[:, 3:6]
        q, qd = p - off, v  # offset-free positions
        ld, F = self.leader, self.F
        acc = np.empty_like(p)
        acc[ld] = ad[ld] + self._v(p[ld] - pd[ld], v[ld] - vd[ld])  # leader tracks its trajectory
        xi = self.H @ (q[F] - q[ld])  # followers' formation errors
        xid = self.H @ (qd[F] - qd[ld])
        acc[F] = acc[ld] + self.H_inv @ self._v(xi, xid)
        return self.finish(step, x, acc, {})


BASELINES = {"backstepping": BacksteppingController, "finite_time": FiniteTimeController}
