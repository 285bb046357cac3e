"""The paper's equations in numpy: the readable twin of :mod:`blf_core.kernels`.

Nothing here runs in a simulation. These are the forms the compiled kernels were
written from, kept as an independent code path that the tests hold the kernels to
(test_kernels.py along whole runs, test_dynamics.py, test_graph.py, test_consensus.py):

================================ =============================== ========================
reference                        what                            compiled / live form
================================ =============================== ========================
:func:`node_rate`                eq. (1) at one node             kernels.consensus_filters
:class:`NetworkFilter`           eq. (2), the whole network      (tests and studies only)
:func:`resolvent`                (a_e I + a_b L)^-1, formed      kernels.consensus_filters,
                                                                 graph.Graph.apply_resolvent
:func:`derivative`               eqs. (6)-(8)                    kernels.plant.derivative
:func:`plant_step`               one RK4 step                    kernels.plant.rk4_step
:func:`euler_rate_matrix`        g(x5) of eq. (42)               laws.AttitudeController
:class:`ReferenceAgent`          Table 1, Sections IV-V          kernels.agent, Agent
================================ =============================== ========================

High-pass consensus filter, eqs. (1)-(2), in the discrete form every agent runs.
Node i, forward Euler over the control step dt (q_i(0) = 0)::

    qdot_i = sum_j a_ij (q_j - q_i) + sum_j a_ij (r_j - r_i)        (1)
    q_i(k+1) = q_i(k) + dt qdot_i(k),     l_i(k) = q_i(k) + r_i(k)

For a connected undirected graph, sum_i q_i stays 0, so at a fixed point
l_i = mean_j r_j; for slowly varying inputs l_i tracks the mean with an error of
order |rdot| / lambda_2(L). The Euler step is stable for dt lambda_max(L) < 2.
"""

import math

import numpy as np

from blf_core.control.distributed import AgentBase
from blf_core.model.dynamics import rate_drift, relative_rotor_speed, saturate_rotors
from blf_core.kernels.layout import ConsensusMsg
from blf_core.control.laws import (
    AttitudeController,
    FilteredAttitudeController,
    desired_angles,
    require_positive,
    thrust,
    virtual_input,
)
from blf_core.params import G


# ---------------------------------------------------------------- consensus filters, eqs. (1)-(2)
def node_rate(w, q_i, q_j, r_i, r_j):
    """qdot_i of eq. (1) at one node.

    Parameters
    ----------
    w : sequence (deg,)
        Weights a_ij of the neighbours.
    q_i, r_i : float or ndarray (m,)
        Own state and input.
    q_j, r_j : sequence (deg,) or ndarray (deg, m)
        Neighbours' states and inputs, rows in the order of *w*.
    """
    if isinstance(q_i, float) and isinstance(r_i, float):  # scalar filters (np.float64 too): no arrays
        return sum(a * (q - q_i) for a, q in zip(w, q_j)) + sum(a * (r - r_i) for a, r in zip(w, r_j))
    w = np.asarray(w)
    return w @ (np.asarray(q_j) - q_i) + w @ (np.asarray(r_j) - r_i)


class NetworkFilter:
    """The whole network's filter (eq. 2) at once: a reference for tests and studies.

    ``q(k+1) = q(k) - dt (L q(k) + L r(k))``, ``l = q + r``; q, r of shape (N,) or (N, m).
    """

    def __init__(self, graph, dt, shape):
        self.L = graph.laplacian
        self.dt = float(dt)
        self.q = np.zeros(shape)

    def step(self, r):
        """Output l(k) for inputs r(k), then advance q to k+1."""
        r = np.asarray(r, dtype=float)
        out = self.q + r
        self.q = self.q - self.dt * (self.L @ self.q + self.L @ r)
        return out


def resolvent(graph, a_e, a_b):
    """(a_e I + a_b L)^-1 of *graph*, shape (N, N), formed by the eigen-decomposition of L.

    Parameters
    ----------
    a_e, a_b : float
        Barrier margins (must make a_e + a_b lambda > 0 for every eigenvalue).

    Notes
    -----
    With L = V diag(lambda) V^T, (a_e I + a_b L)^-1 = V diag(1 / (a_e + a_b lambda)) V^T:
    O(N^2) once V is known, instead of an O(N^3) inversion (eqs. 19, 31, Table 1 step 3).
    The translational 2N x 2N matrix of eq. (31) is this matrix kron I_2.
    """
    d = a_e + a_b * graph.eigvals
    return (graph.eigvecs / d) @ graph.eigvecs.T


# ---------------------------------------------------------------- plant, eqs. (6)-(8), (42)
def derivative(x, u, omega_r, pa):
    """Time derivative of the (N, 12) state under (N, 4) inputs, eqs. (6)-(8)."""
    vel = x[:, 3:6]
    phi, theta, psi = x[:, 6], x[:, 7], x[:, 8]
    p, q, r = x[:, 9], x[:, 10], x[:, 11]
    u1 = u[:, 0]
    sphi, cphi = np.sin(phi), np.cos(phi)
    sth, cth = np.sin(theta), np.cos(theta)
    spsi, cpsi = np.sin(psi), np.cos(psi)
    dx = np.empty_like(x)
    dx[:, 0:3] = vel
    f = u1 / pa.m
    dx[:, 3] = f * (cpsi * sth * cphi + spsi * sphi)  # eq. (8)
    dx[:, 4] = f * (spsi * sth * cphi - cpsi * sphi)
    dx[:, 5] = -G + f * cphi * cth
    tth = sth / cth
    dx[:, 6] = p + sphi * tth * q + cphi * tth * r  # eq. (7)
    dx[:, 7] = cphi * q - sphi * r
    dx[:, 8] = (sphi * q + cphi * r) / cth
    dx[:, 9:12] = rate_drift(x[:, 9:12], omega_r, pa) + pa.b * u[:, 1:4]  # eq. (6): f(x6) + B6 u
    return dx


def plant_step(x, u, dt, pa):
    """One RK4 step of dt seconds of the (N, 12) states x under the held (N, 4) inputs u,
    in numpy with :func:`derivative` (:meth:`blf_core.model.dynamics.Plant.step`'s reference).
    pa: dynamics.ParamArrays. Returns the new (N, 12) state. The rotors are clipped first
    (dynamics.saturate_rotors)."""
    u, _ = saturate_rotors(u, pa)
    om = relative_rotor_speed(u, pa)
    k1 = derivative(x, u, om, pa)
    k2 = derivative(x + 0.5 * dt * k1, u, om, pa)
    k3 = derivative(x + 0.5 * dt * k2, u, om, pa)
    k4 = derivative(x + dt * k3, u, om, pa)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def euler_rate_matrix(phi, theta):
    """g(x5) of eq. (42): [phi, theta, psi]_dot = g [p, q, r]; shape (..., 3, 3).

    Row 2 is ``[0, cos(phi), -sin(phi)]`` (the paper prints cos(theta): a typo).
    """
    sp, cp = np.sin(phi), np.cos(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    g = np.zeros(np.shape(phi) + (3, 3))
    g[..., 0, 0] = 1.0
    g[..., 0, 1] = sp * tt
    g[..., 0, 2] = cp * tt
    g[..., 1, 1] = cp
    g[..., 1, 2] = -sp
    g[..., 2, 1] = sp / ct
    g[..., 2, 2] = cp / ct
    return g


# ---------------------------------------------------------------- distributed agent, Table 1, Sections IV-V
class ReferenceAgent(AgentBase):
    """The distributed controller of one quadcopter in numpy, written as the paper prints
    it (equation numbers below): the readable reference :class:`blf_core.control.distributed.Agent`
    and the kernels of :mod:`blf_core.kernels.agent` are tested against (test_kernels.py).
    Same interface as Agent; slower (many small numpy calls a step).
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt, rows="paper", control=None):
        super().__init__(agent_id, graph, gains, params, trajectory, dt, control)
        self.rows = rows
        self.wl = self.w.tolist()
        self.wsum = float(self.w.sum())
        self.wfl = self.wf.tolist()  # the filters' weights (eq. 1; distributed.consensus_weights)
        self.wfsum = float(self.wf.sum())
        self.Vc = np.ascontiguousarray(self.V[self.cols].T)  # (N, 1 + deg)
        self.vi2 = self.V[self.i] ** 2
        n = self.n
        # consensus filter states (eq. 1), q(0) = 0
        self.q_ab1 = 0.0
        self.q_ae1 = 0.0
        self.q_alpha2 = np.zeros(n)
        self.q_ab3 = 0.0
        self.q_ae3 = 0.0
        self.q_alpha4 = np.zeros((n, 2))
        self.r_ae1_prev = 0.0
        self.r_ae3_prev = 0.0
        self.r_alpha2_prev = np.zeros(n)  # own per-row inputs of step k - 1 (sum-preserving form)
        self.r_alpha4_prev = np.zeros((n, 2))
        self.filtered = control is not None and control.attitude_filter
        if self.filtered:  # the robust form (scenario.config.ControlForm)
            c = control
            self.att = FilteredAttitudeController(
                self.pa, [gains.kb5], [gains.k5], [gains.k6], c.filter_wn, c.filter_zeta, c.filter_rate
            )
        else:
            self.att = AttitudeController(self.pa, [gains.kb5], [gains.k5], [gains.k6], dt)
        self.prev_u = np.zeros((1, 4))

    def resolvent_columns(self, d):
        """Columns [i, neighbours] of M = (a_e I + a_b L)^-1, given d = a_e + a_b lambda.

        The printed form inverts the N x N matrix (and its 2N x 2N twin, which is
        M kron I2, so the same columns serve both) at every step: O(N^3) per agent.
        With L = V diag(lambda) V^T (once, at start-up), M = V diag(1/d) V^T and its
        1 + deg columns cost O(N^2 (1 + deg)) -- O(N^2) for bounded degree, exact up
        to rounding (test_kernels.py runs it against the kernel Agent, whose columns
        test_distributed.py checks against np.linalg.inv).
        """
        return (self.V / d) @ self.Vc

    # -------------------------------------------------------------- publish
    def publish(self, step, x):
        """Take the own state x (12,) of step k and return the consensus message of step k."""
        self.step = int(step)
        self.x = np.array(x, dtype=float)
        pd, vd, ad = self.desired(self.step * self.dt, self.x)
        self.pd, self.vd, self.ad = pd, vd, ad
        self.e1 = float(self.x[2] - pd[2])
        self.e3 = self.x[0:2] - pd[0:2]
        self.e1d = float(self.x[5] - vd[2])
        self.e3d = self.x[3:5] - vd[0:2]
        return ConsensusMsg(
            step=self.step,
            agent_id=self.id,
            e1=self.e1,
            e3=self.e3.copy(),
            e1_dot=self.e1d,
            e3_dot=self.e3d.copy(),
            q_ab1=self.q_ab1,
            q_ae1=self.q_ae1,
            r_ae1=self.r_ae1_prev,
            q_alpha2=self.q_alpha2.copy(),
            q_ab3=self.q_ab3,
            q_ae3=self.q_ae3,
            r_ae3=self.r_ae3_prev,
            q_alpha4=self.q_alpha4.reshape(-1).copy(),
            r_alpha2=self.r_alpha2_prev.copy(),
            r_alpha4=self.r_alpha4_prev.reshape(-1).copy(),
        )

    # -------------------------------------------------------------- control
    def control(self, msgs):
        """Control [u1, tau_phi, tau_theta, tau_psi] of step k from the neighbours'
        messages of step k (mapping id -> ConsensusMsg); advances the filters to k+1."""
        nb = self._gather(msgs)
        w, k, dt = self.w, self.step, self.dt
        t = k * dt
        who = self.who()
        i = self.i
        e1, e3, e1d, e3d = self.e1, self.e3, self.e1d, self.e3d
        e1j = [m.e1 for m in nb]
        e3j = np.array([m.e3 for m in nb]).reshape(-1, 2)
        e1dj = [m.e1_dot for m in nb]
        e3dj = np.array([m.e3_dot for m in nb]).reshape(-1, 2)
        d3 = e3 - e3j  # (deg, 2): e3i - e3j

        # ---- Table 1 steps 1-2 and Section IV-B.1: the margin estimates
        (ab1, ae1, ab3, ae3), dq, (r_ae1, r_ae3) = self._margin_estimates(nb, e1j, e3j, d3)
        for name, v in (("a_b1", ab1), ("a_e1", ae1), ("a_b3", ab3), ("a_e3", ae3)):
            require_positive(name + " (distributed estimate)", v, k, t, who)

        # ---- step 3/5: per-row alpha filters, with this agent's own M_i = (a_e I + a_b L)^-1:
        # columns [i, nbrs] of M_i = V diag(1 / (a_e + a_b lambda)) V[cols]^T, O(N^2 (1 + deg))
        lam = self.graph.eigvals
        d1, d3m = ae1 + ab1 * lam, ae3 + ab3 * lam
        M1 = self.resolvent_columns(d1)  # (N, 1 + deg)
        M3 = self.resolvent_columns(d3m)
        we1j = w * e1j
        we3j = w[:, None] * e3j
        dq_alpha2, dq_alpha4, r_alpha2, r_alpha4 = self._alpha_filter_rates(
            nb, M1, M3, self.wf * e1j, self.wf[:, None] * e3j
        )
        M1ii, M3ii = float(M1[i, 0]), float(M3[i, 0])
        l_alpha2 = self.q_alpha2[i] + M1ii * e1
        l_alpha4 = self.q_alpha4[i] + M3ii * e3

        # ---- exact time derivatives of the estimates (docs/DERIVATIONS.md, "Time derivatives"):
        # l = q + r with q_dot from the filter equation and r_dot from the errors' rates
        ab1d, ae1d, ab3d, ae3d = self._estimate_rates(dq, e1j, e1dj, d3, e3dj)
        M1ii_dot = -float(self.vi2 @ ((ae1d + ab1d * lam) / (d1 * d1)))  # [M (aed I + abd L) M]_ii
        M3ii_dot = -float(self.vi2 @ ((ae3d + ab3d * lam) / (d3m * d3m)))
        l_alpha2_dot = dq_alpha2[i] + M1ii_dot * e1 + M1ii * e1d
        l_alpha4_dot = dq_alpha4[i] + M3ii_dot * e3 + M3ii * e3d

        alpha2, u1 = self._altitude_control(ab1, ae1, ab1d, ae1d, l_alpha2, l_alpha2_dot, we1j, k, t, who)
        alpha4, uv = self._translational_control(ab3, ae3, ab3d, ae3d, l_alpha4, l_alpha4_dot, we3j, u1, k, t, who)
        u, x5d, att, sat = self._attitude_control(uv, u1, k, t, who)
        self._advance_filters(dq, dq_alpha2, dq_alpha4, r_ae1, r_ae3, r_alpha2, r_alpha4)
        self.last = {
            "ab1": ab1,
            "ae1": ae1,
            "ab3": ab3,
            "ae3": ae3,
            "alpha2": alpha2,
            "alpha4": alpha4,
            "x5d": x5d[0],
            "ab5": float(att["ab5"][0]),
            "saturated": bool(sat[0]),
        }
        return u

    def _margin_estimates(self, nb, e1j, e3j, d3):
        """Table 1 steps 1-2 (a_b1, a_e1) and their translational twins (a_b3, a_e3, Section IV-B.1).

        Parameters
        ----------
        nb : list of ConsensusMsg
            The neighbours' messages of step k, in the order of the weights.
        e1j : list (deg,)
            The neighbours' altitude errors.
        e3j, d3 : ndarray (deg, 2)
            The neighbours' translational errors, and e3i - e3j.

        Returns
        -------
        ((ab1, ae1, ab3, ae3), (dq_ab1, dq_ae1, dq_ab3, dq_ae3), (r_ae1, r_ae3))
            The estimates, the rates of their filters (eq. 1) and the a_e filters' own inputs of step k.
        """
        g, n, wl, wfl, e1, e3 = self.g, self.n, self.wl, self.wfl, self.e1, self.e3
        e3sq = float(e3[0] * e3[0] + e3[1] * e3[1])
        d3sq = (d3 * d3).sum(axis=1).tolist()
        # ---- Table 1 step 1: a_b1
        l_ab1 = self.q_ab1 + e1 * e1
        ab1 = g.kb1**2 - n * l_ab1
        dq_ab1 = node_rate(wfl, self.q_ab1, [m.q_ab1 for m in nb], e1 * e1, [v * v for v in e1j])
        # ---- step 2: a_e1 (r exchanged one step late, see module docstring)
        r_ae1 = sum(a * (e1 - v) ** 2 for a, v in zip(wl, e1j))
        l_ae1 = self.q_ae1 + r_ae1
        ae1 = g.ke1**2 - 0.5 * n * l_ae1
        dq_ae1 = node_rate(wfl, self.q_ae1, [m.q_ae1 for m in nb], self.r_ae1_prev, [m.r_ae1 for m in nb])
        # same for the translational part (Section IV-B.1)
        l_ab3 = self.q_ab3 + e3sq
        ab3 = g.kb3**2 - n * l_ab3
        dq_ab3 = node_rate(wfl, self.q_ab3, [m.q_ab3 for m in nb], e3sq, (e3j * e3j).sum(axis=1).tolist())
        r_ae3 = sum(a * v for a, v in zip(wl, d3sq))
        l_ae3 = self.q_ae3 + r_ae3
        ae3 = g.ke3**2 - 0.5 * n * l_ae3
        dq_ae3 = node_rate(wfl, self.q_ae3, [m.q_ae3 for m in nb], self.r_ae3_prev, [m.r_ae3 for m in nb])
        return (ab1, ae1, ab3, ae3), (dq_ab1, dq_ae1, dq_ab3, dq_ae3), (r_ae1, r_ae3)

    def _alpha_filter_rates(self, nb, M1, M3, we1j, we3j):
        """Table 1 steps 3 and 5: the rates of the per-row filters of alpha_2 (N,) and alpha_4 (N, 2).

        M1, M3 are the columns [i, nbrs] of the agent's own M_i (:meth:`resolvent_columns`), we1j,
        we3j the neighbours' errors weighted with the filters' weights, c_ij e1j, c_ij e3j
        (c_ij = a_ij in the paper's form). The own input of row l is
        [M_i]_li e_i; a neighbour's is [M_i]_lj e_j with this agent's M_i (``rows="paper"``) or
        the one it published, one step late (sum-preserving).
        Returns (dq_alpha2, dq_alpha4, r_alpha2, r_alpha4): the rates and the own inputs of step k.
        """
        n, W, wl, e1, e3 = self.n, self.wfsum, self.wfl, self.e1, self.e3
        Q2 = -W * self.q_alpha2
        Q4 = -W * self.q_alpha4
        for a, m in zip(wl, nb):
            Q2 += a * m.q_alpha2
            Q4 += a * m.q_alpha4.reshape(n, 2)
        r_alpha2 = M1[:, 0] * e1  # own inputs [M_i]_li e1i of every row l
        r_alpha4 = M3[:, 0:1] * e3[None, :]
        if self.rows == "paper":  # the neighbours' inputs [M_i]_lj e1j, with this agent's M_i
            dq_alpha2 = Q2 + M1[:, 1:] @ we1j - (W * e1) * M1[:, 0]
            dq_alpha4 = Q4 + M3[:, 1:] @ we3j - W * M3[:, 0:1] * e3[None, :]
        else:  # sum-preserving: the inputs each neighbour published, one step late
            dq_alpha2 = Q2 - W * self.r_alpha2_prev
            dq_alpha4 = Q4 - W * self.r_alpha4_prev
            for a, m in zip(wl, nb):
                dq_alpha2 = dq_alpha2 + a * m.r_alpha2
                dq_alpha4 = dq_alpha4 + a * m.r_alpha4.reshape(n, 2)
        return dq_alpha2, dq_alpha4, r_alpha2, r_alpha4

    def _estimate_rates(self, dq, e1j, e1dj, d3, e3dj):
        """Exact d/dt of a_b1, a_e1, a_b3, a_e3 (docs/DERIVATIONS.md, "Time derivatives").

        dq: the rates of their filters (:meth:`_margin_estimates`); e1j, e1dj: the neighbours'
        altitude errors and rates; d3 = e3i - e3j and e3dj (deg, 2): the translational ones.
        Returns (ab1d, ae1d, ab3d, ae3d).
        """
        n, w, wl, e1, e3, e1d, e3d = self.n, self.w, self.wl, self.e1, self.e3, self.e1d, self.e3d
        dq_ab1, dq_ae1, dq_ab3, dq_ae3 = dq
        ab1d = -n * (dq_ab1 + 2.0 * e1 * e1d)
        ae1d = -0.5 * n * (dq_ae1 + 2.0 * sum(a * (e1 - v) * (e1d - vd) for a, v, vd in zip(wl, e1j, e1dj)))
        ab3d = -n * (dq_ab3 + 2.0 * float(e3[0] * e3d[0] + e3[1] * e3d[1]))
        ae3d = -0.5 * n * (dq_ae3 + 2.0 * float(w @ (d3 * (e3d - e3dj)).sum(axis=1)))
        return ab1d, ae1d, ab3d, ae3d

    def _altitude_control(self, ab1, ae1, ab1d, ae1d, l_alpha2, l_alpha2_dot, we1j, k, t, who):
        """Table 1 step 4: alpha_2 of eq. (37) and the thrust u1 of eq. (35) (laws.thrust).

        we1j: the weighted neighbours' errors a_ij e1j; k, t, who: for the messages of a failed
        check. Returns (alpha2, u1), u1 of shape (1,).
        """
        g, n, W, x, e1 = self.g, self.n, self.wsum, self.x, self.e1
        alpha2 = self.vd[2] - n * g.k1 * ab1 * ae1 * l_alpha2  # (37)
        alpha2_dot = self.ad[2] - n * g.k1 * ((ab1d * ae1 + ab1 * ae1d) * l_alpha2 + ab1 * ae1 * l_alpha2_dot)
        e2 = x[5] - alpha2
        u1 = thrust(
            np.array([alpha2_dot]),
            np.array([e1]),
            np.array([e2]),
            ab1,
            ae1,
            np.array([W * e1 - float(we1j.sum())]),
            g.k2,
            self.pa.m,
            x[6:7],
            x[7:8],
            k,
            t,
            who,
        )
        return alpha2, u1

    def _translational_control(self, ab3, ae3, ab3d, ae3d, l_alpha4, l_alpha4_dot, we3j, u1, k, t, who):
        """alpha_4 of eq. (40) and the virtual input u_v of eq. (38) (laws.virtual_input).

        we3j: the weighted neighbours' errors a_ij e3j (deg, 2); u1: the thrust (1,); k, t, who:
        for the messages of a failed check. Returns (alpha4 (2,), u_v (1, 2)).
        """
        g, n, W, x, e3 = self.g, self.n, self.wsum, self.x, self.e3
        alpha4 = self.vd[0:2] - n * g.k3 * ab3 * ae3 * l_alpha4  # (40)
        alpha4_dot = self.ad[0:2] - n * g.k3 * ((ab3d * ae3 + ab3 * ae3d) * l_alpha4 + ab3 * ae3 * l_alpha4_dot)
        e4 = x[3:5] - alpha4
        k4 = g.k4
        zeta_f = 0.0 if self.form is None else self.form.formation_damping
        if zeta_f > 0:  # the robust form: at least zeta_f on the fastest formation mode
            k4 = max(k4, 2.0 * zeta_f * math.sqrt(float(np.max(self.graph.eigvals)) / float(np.squeeze(ae3))))
        uv = virtual_input(
            alpha4_dot[None, :],
            e3[None, :],
            e4[None, :],
            ab3,
            ae3,
            (W * e3 - we3j.sum(axis=0))[None, :],
            k4,
            self.pa.m,
            u1,
            k,
            t,
            who,
        )
        return alpha4, uv

    def _attitude_control(self, uv, u1, k, t, who):
        """Section V: the desired roll and pitch of eq. (41) and the torques of eqs. (42)-(49)
        (laws.AttitudeController); keeps the input for the next step's Omega_r.

        Returns (u (4,), x5d (1, 3), the controller's diagnostics, saturated (1,)).
        """
        x = self.x
        phi_d, theta_d, sat = desired_angles(uv, x[8:9], self.g.max_tilt)
        x5d = np.array([[phi_d[0], theta_d[0], self.traj.yaw[self.i]]])
        om = relative_rotor_speed(self.prev_u, self.pa)
        if self.filtered:  # tracks the filtered reference (a_b5 against it); x5d stays eq. (41)'s
            tau, att = self.att(x[None, 6:9], x[None, 9:12], x5d, om, self.dt, k, t, who)
        else:
            tau, att = self.att(x[None, 6:9], x[None, 9:12], x5d, om, k, t, who)
        u = np.concatenate([u1, tau[0]])
        self.prev_u = u[None, :]
        return u, x5d, att, sat

    def _advance_filters(self, dq, dq_alpha2, dq_alpha4, r_ae1, r_ae3, r_alpha2, r_alpha4):
        """Advance the filters to k+1 (forward Euler over dt) and keep the inputs of step k."""
        dt = self.dt
        dq_ab1, dq_ae1, dq_ab3, dq_ae3 = dq
        self.q_ab1 += dt * dq_ab1
        self.q_ae1 += dt * dq_ae1
        self.q_ab3 += dt * dq_ab3
        self.q_ae3 += dt * dq_ae3
        self.q_alpha2 = self.q_alpha2 + dt * dq_alpha2
        self.q_alpha4 = self.q_alpha4 + dt * dq_alpha4
        self.r_ae1_prev, self.r_ae3_prev = r_ae1, r_ae3
        self.r_alpha2_prev, self.r_alpha4_prev = r_alpha2, r_alpha4
