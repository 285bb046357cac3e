"""Distributed BLF formation control: one :class:`Agent` per quadcopter
(paper Section IV, Table 1, extended to the translational part as Section IV-B says).

An Agent knows only: its own id and state, the graph (N and L, as Section IV
requires), the gains, its own desired trajectory, and the
:class:`ConsensusMsg` its neighbours publish. It never sees another agent's state.

Lockstep of step k (the same in the offline engine and in the ROS nodes)::

    msg_i(k) = agent_i.publish(k, x_i(k))          # own errors and filter states
    u_i(k)   = agent_i.control({j: msg_j(k)})      # neighbours' messages of step k
                                                   # -> control, then q(k+1)

Discrete-time consensus filter (eq. 1), forward Euler over the control step::

    q_i(k+1) = q_i(k) + dt [sum_j a_ij (q_j(k) - q_i(k)) + sum_j a_ij (r_j - r_i)]
    l_i(k)   = q_i(k) + r_i(k),  q_i(0) = 0

The inputs r of the a_b filters (e1^2, |e3|^2) and of the per-row alpha filters
(Table 1 steps 3, 5: [M_i]_lj e1j with agent i's own matrix M_i) are formed from
the step-k errors in the message. The inputs of the a_e filters,
r_ae1_i = sum_j a_ij (e1i - e1j)^2, need the neighbours' errors at step k
themselves, so a one-round lockstep can only exchange them one step late: the
difference term of those two filters uses r(k-1) (0 at k = 0), the output l_i(k)
uses the agent's own r_i(k). The sum of q stays 0, so l still converges to the
average (docs/DERIVATIONS.md, "Discrete consensus filters").

Three classes carry this: :class:`ReferenceAgent` is the numpy form, written as
the paper prints it; :class:`Agent` runs the same arithmetic in the compiled
kernels of :mod:`blf_core.kernels` (what the ROS agent node and the offline
engine use); :class:`Swarm` steps N Agents in one kernel call for the offline
engine. test_kernels.py holds them to each other.
"""
import numpy as np

from . import kernels as kn
from .consensus import node_rate
from .dynamics import ParamArrays, relative_rotor_speed
from .errors import RunStopped
from .kernels.layout import ConsensusMsg, diag_dict, diag_row, message_from_row, message_row  # noqa: F401 (re-exported)
from .laws import (AttitudeController, b2_singular, desired_angles, require_positive, thrust, thrust_not_positive,
                   virtual_input)


class _AgentBase:
    """What every form of the distributed agent knows: its place in the graph.

    Parameters
    ----------
    agent_id : int
        Id in the topology.
    graph : graph.Graph
        The whole topology (N and L are needed, Section IV); only neighbours' messages are used.
    gains : config.Gains
    params : params.QuadParams
        This agent's physical parameters.
    trajectory : trajectory.Trajectory
        Only this agent's row is evaluated.
    dt : float
        Control step, s.
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt):
        self.id = agent_id
        self.graph = graph
        self.i = graph.index(agent_id)
        self.n = graph.n
        self.g = gains
        self.traj = trajectory
        self.dt = float(dt)
        self.pa = ParamArrays([params])
        self.nbr_idx = graph.neighbours(self.i)
        self.nbr_ids = [graph.agent_ids[j] for j in self.nbr_idx]
        self.w = graph.adjacency[self.i, self.nbr_idx]
        self.cols = np.concatenate([[self.i], self.nbr_idx]).astype(np.int64)  # columns of M this agent needs
        self.V = graph.eigvecs                                # L = V diag(lambda) V^T
        self.step = None
        self.x = None
        self.last = {}

    def who(self):
        return f"agent {self.id}"

    def _gather(self, msgs):
        if self.step is None:
            raise RuntimeError(f"{self.who()}: control() before publish()")
        got = []
        for j in self.nbr_ids:
            m = msgs.get(j)
            if m is None:
                raise RunStopped(f"{self.who()}: missing consensus message of neighbour {j} for step {self.step}",
                                 self.step)
            if m.step != self.step or m.agent_id != j:
                raise RunStopped(f"{self.who()}: message from agent {m.agent_id} for step {m.step} "
                                 f"where neighbour {j}'s step {self.step} was expected", self.step)
            got.append(m)
        return got


class ReferenceAgent(_AgentBase):
    """The distributed controller of one quadcopter in numpy, written as the paper prints
    it (equation numbers below): the readable reference :class:`Agent` is tested against
    (test_kernels.py). Same interface as :class:`Agent`; slower (~60 numpy calls a step).
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt):
        super().__init__(agent_id, graph, gains, params, trajectory, dt)
        self.wl = self.w.tolist()
        self.wsum = float(self.w.sum())
        self.Vc = np.ascontiguousarray(self.V[self.cols].T)   # (N, 1 + deg)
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
        self.att = AttitudeController(self.pa, [gains.kb5], [gains.k5], [gains.k6], dt)
        self.prev_u = np.zeros((1, 4))

    def resolvent_columns(self, d):
        """Columns [i, neighbours] of M = (a_e I + a_b L)^-1, given d = a_e + a_b lambda.

        The printed form inverts the N x N matrix (and its 2N x 2N twin, which is
        M kron I2, so the same columns serve both) at every step: O(N^3) per agent.
        With L = V diag(lambda) V^T (once, at start-up), M = V diag(1/d) V^T and its
        1 + deg columns cost O(N^2 (1 + deg)) -- O(N^2) for bounded degree, exact up
        to rounding (test_distributed.py checks it against np.linalg.inv).
        """
        return (self.V / d) @ self.Vc

    # -------------------------------------------------------------- publish
    def publish(self, step, x):
        """Take the own state x (12,) of step k and return the consensus message of step k."""
        self.step = int(step)
        self.x = np.array(x, dtype=float)
        pd, vd, ad = self.traj.agent(self.i, self.step * self.dt)
        self.pd, self.vd, self.ad = pd, vd, ad
        self.e1 = float(self.x[2] - pd[2])
        self.e3 = self.x[0:2] - pd[0:2]
        self.e1d = float(self.x[5] - vd[2])
        self.e3d = self.x[3:5] - vd[0:2]
        return ConsensusMsg(step=self.step, agent_id=self.id, e1=self.e1, e3=self.e3.copy(),
                            e1_dot=self.e1d, e3_dot=self.e3d.copy(),
                            q_ab1=self.q_ab1, q_ae1=self.q_ae1, r_ae1=self.r_ae1_prev,
                            q_alpha2=self.q_alpha2.copy(), q_ab3=self.q_ab3, q_ae3=self.q_ae3,
                            r_ae3=self.r_ae3_prev, q_alpha4=self.q_alpha4.reshape(-1).copy())

    # -------------------------------------------------------------- control
    def control(self, msgs):
        """Control [u1, tau_phi, tau_theta, tau_psi] of step k from the neighbours'
        messages of step k (mapping id -> ConsensusMsg); advances the filters to k+1."""
        nb = self._gather(msgs)
        g, n, w, W, k, dt = self.g, self.n, self.w, self.wsum, self.step, self.dt
        t = k * dt
        who = self.who()
        x, i = self.x, self.i
        e1, e3, e1d, e3d = self.e1, self.e3, self.e1d, self.e3d
        wl = self.wl
        e1j = [m.e1 for m in nb]
        e3j = np.array([m.e3 for m in nb]).reshape(-1, 2)
        e1dj = [m.e1_dot for m in nb]
        e3dj = np.array([m.e3_dot for m in nb]).reshape(-1, 2)
        e3sq = float(e3[0] * e3[0] + e3[1] * e3[1])
        d3 = e3 - e3j                                           # (deg, 2): e3i - e3j
        d3sq = (d3 * d3).sum(axis=1).tolist()

        # ---- Table 1 step 1: a_b1
        l_ab1 = self.q_ab1 + e1 * e1
        ab1 = g.kb1 ** 2 - n * l_ab1
        dq_ab1 = node_rate(wl, self.q_ab1, [m.q_ab1 for m in nb], e1 * e1, [v * v for v in e1j])
        # ---- step 2: a_e1 (r exchanged one step late, see module docstring)
        r_ae1 = sum(a * (e1 - v) ** 2 for a, v in zip(wl, e1j))
        l_ae1 = self.q_ae1 + r_ae1
        ae1 = g.ke1 ** 2 - 0.5 * n * l_ae1
        dq_ae1 = node_rate(wl, self.q_ae1, [m.q_ae1 for m in nb], self.r_ae1_prev, [m.r_ae1 for m in nb])
        # same for the translational part (Section IV-B.1)
        l_ab3 = self.q_ab3 + e3sq
        ab3 = g.kb3 ** 2 - n * l_ab3
        dq_ab3 = node_rate(wl, self.q_ab3, [m.q_ab3 for m in nb], e3sq, (e3j * e3j).sum(axis=1).tolist())
        r_ae3 = sum(a * v for a, v in zip(wl, d3sq))
        l_ae3 = self.q_ae3 + r_ae3
        ae3 = g.ke3 ** 2 - 0.5 * n * l_ae3
        dq_ae3 = node_rate(wl, self.q_ae3, [m.q_ae3 for m in nb], self.r_ae3_prev, [m.r_ae3 for m in nb])
        for name, v in (("a_b1", ab1), ("a_e1", ae1), ("a_b3", ab3), ("a_e3", ae3)):
            require_positive(name + " (distributed estimate)", v, k, t, who)

        # ---- step 3/5: per-row alpha filters, with this agent's own M_i = (a_e I + a_b L)^-1:
        # columns [i, nbrs] of M_i = V diag(1 / (a_e + a_b lambda)) V[cols]^T, O(N^2 (1 + deg))
        lam = self.graph.eigvals
        d1, d3m = ae1 + ab1 * lam, ae3 + ab3 * lam
        M1 = self.resolvent_columns(d1)                         # (N, 1 + deg)
        M3 = self.resolvent_columns(d3m)
        we1j = w * e1j
        we3j = w[:, None] * e3j
        Q2 = -W * self.q_alpha2
        Q4 = -W * self.q_alpha4
        for a, m in zip(wl, nb):
            Q2 += a * m.q_alpha2
            Q4 += a * m.q_alpha4.reshape(n, 2)
        dq_alpha2 = Q2 + M1[:, 1:] @ we1j - (W * e1) * M1[:, 0]
        dq_alpha4 = Q4 + M3[:, 1:] @ we3j - W * M3[:, 0:1] * e3[None, :]
        M1ii, M3ii = float(M1[i, 0]), float(M3[i, 0])
        l_alpha2 = self.q_alpha2[i] + M1ii * e1
        l_alpha4 = self.q_alpha4[i] + M3ii * e3

        # ---- exact time derivatives of the estimates (docs/DERIVATIONS.md, "Time derivatives"):
        # l = q + r with q_dot from the filter equation and r_dot from the errors' rates
        ab1d = -n * (dq_ab1 + 2.0 * e1 * e1d)
        ae1d = -0.5 * n * (dq_ae1 + 2.0 * sum(a * (e1 - v) * (e1d - vd) for a, v, vd in zip(wl, e1j, e1dj)))
        ab3d = -n * (dq_ab3 + 2.0 * float(e3[0] * e3d[0] + e3[1] * e3d[1]))
        ae3d = -0.5 * n * (dq_ae3 + 2.0 * float(w @ (d3 * (e3d - e3dj)).sum(axis=1)))
        M1ii_dot = -float(self.vi2 @ ((ae1d + ab1d * lam) / (d1 * d1)))    # [M (aed I + abd L) M]_ii
        M3ii_dot = -float(self.vi2 @ ((ae3d + ab3d * lam) / (d3m * d3m)))
        l_alpha2_dot = dq_alpha2[i] + M1ii_dot * e1 + M1ii * e1d
        l_alpha4_dot = dq_alpha4[i] + M3ii_dot * e3 + M3ii * e3d

        # ---- eqs. (37), (35): altitude
        alpha2 = self.vd[2] - n * g.k1 * ab1 * ae1 * l_alpha2          # (37)
        alpha2_dot = self.ad[2] - n * g.k1 * ((ab1d * ae1 + ab1 * ae1d) * l_alpha2 + ab1 * ae1 * l_alpha2_dot)
        e2 = x[5] - alpha2
        u1 = thrust(np.array([alpha2_dot]), np.array([e1]), np.array([e2]), ab1, ae1,
                    np.array([W * e1 - float(we1j.sum())]), g.k2, self.pa.m, x[6:7], x[7:8], k, t, who)
        # ---- eqs. (40), (38): translational
        alpha4 = self.vd[0:2] - n * g.k3 * ab3 * ae3 * l_alpha4        # (40)
        alpha4_dot = self.ad[0:2] - n * g.k3 * ((ab3d * ae3 + ab3 * ae3d) * l_alpha4 + ab3 * ae3 * l_alpha4_dot)
        e4 = x[3:5] - alpha4
        uv = virtual_input(alpha4_dot[None, :], e3[None, :], e4[None, :], ab3, ae3,
                           (W * e3 - we3j.sum(axis=0))[None, :], g.k4, self.pa.m, u1, k, t, who)
        # ---- Section V: attitude
        phi_d, theta_d, sat = desired_angles(uv, x[8:9], g.max_tilt)
        x5d = np.array([[phi_d[0], theta_d[0], self.traj.yaw[i]]])
        om = relative_rotor_speed(self.prev_u, self.pa)
        tau, att = self.att(x[None, 6:9], x[None, 9:12], x5d, om, k, t, who)
        u = np.concatenate([u1, tau[0]])
        self.prev_u = u[None, :]

        # ---- advance the filters to k+1
        self.q_ab1 += dt * dq_ab1
        self.q_ae1 += dt * dq_ae1
        self.q_ab3 += dt * dq_ab3
        self.q_ae3 += dt * dq_ae3
        self.q_alpha2 = self.q_alpha2 + dt * dq_alpha2
        self.q_alpha4 = self.q_alpha4 + dt * dq_alpha4
        self.r_ae1_prev, self.r_ae3_prev = r_ae1, r_ae3
        self.last = {"ab1": ab1, "ae1": ae1, "ab3": ab3, "ae3": ae3, "alpha2": alpha2, "alpha4": alpha4,
                     "x5d": x5d[0], "ab5": float(att["ab5"][0]), "saturated": bool(sat[0])}
        return u


_MARGIN_NAMES = {kn.BAD_AB1: "a_b1", kn.BAD_AE1: "a_e1", kn.BAD_AB3: "a_b3", kn.BAD_AE3: "a_e3"}


def raise_fault(code, value, step, t, who):
    """Raise the exception of a kernel status *code* (kernels.agent_control) with its value."""
    if code in _MARGIN_NAMES:
        require_positive(_MARGIN_NAMES[code] + " (distributed estimate)", value, step, t, who)
    elif code == kn.BAD_AB5:
        require_positive("a_b5", value, step, t, who)
    elif code == kn.B2_SINGULAR:
        raise b2_singular(value, step, t, who)
    elif code == kn.THRUST_NOT_POSITIVE:
        raise thrust_not_positive(value, step, t, who)
    raise RuntimeError(f"{who}: control kernel returned status {code} (value {value!r}) at step {step}")


class Agent(_AgentBase):
    """Distributed controller of one quadcopter: the ROS agent node's and the offline
    engine's. The arithmetic is :class:`ReferenceAgent`'s (numbered equations there),
    run by the compiled kernels of :mod:`blf_core.kernels` on a flat state vector.

    Parameters as :class:`ReferenceAgent`; *state*, if given, is the (kernels.state_len(N),)
    array to keep the state in (a row of :class:`Swarm`'s matrix).
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt, state=None):
        super().__init__(agent_id, graph, gains, params, trajectory, dt)
        n = self.n
        self.P = kn.agent_params(n, self.dt, gains, float(trajectory.yaw[self.i]), self.pa, 0)
        self.S = np.zeros(kn.state_len(n)) if state is None else state
        self.me = np.zeros(kn.msg_len(n))
        self.nb = np.zeros((len(self.nbr_idx), kn.msg_len(n)))
        self.lam = np.ascontiguousarray(graph.eigvals, dtype=float)
        self.V = np.ascontiguousarray(self.V, dtype=float)
        self.wv = np.ascontiguousarray(self.w, dtype=float)
        self.u = np.zeros(4)
        self.D = np.zeros(kn.D_LEN)

    @property
    def q_alpha2(self):
        """Per-row alpha_2 filter states (N,) (Table 1 step 3), a view of the state."""
        return self.S[kn.S_QA2:kn.S_QA2 + self.n]

    @property
    def q_alpha4(self):
        """Per-row alpha_4 filter states (N, 2), a view of the state."""
        return self.S[kn.S_QA2 + self.n:kn.S_QA2 + 3 * self.n].reshape(self.n, 2)

    def resolvent_columns(self, d):
        """Columns [i, neighbours] of M = (a_e I + a_b L)^-1 given d = a_e + a_b lambda, as the
        control kernel computes them (kernels.resolvent_columns; see ReferenceAgent's)."""
        out = np.empty((self.n, len(self.cols)))
        kn.resolvent_columns(self.V, np.ascontiguousarray(d, dtype=float), self.cols, out)
        return out

    def publish_row(self, step, x):
        """:meth:`publish` as the message row (kernels.msg_len(N),), reused at the next call."""
        self.step = int(step)
        self.x = np.array(x, dtype=float)
        pd, self.vd, self.ad = self.traj.agent(self.i, self.step * self.dt)
        kn.agent_publish(self.step, self.id, self.x, pd, self.vd, self.S, self.me)
        return self.me

    def publish(self, step, x):
        """Take the own state x (12,) of step k and return the consensus message of step k."""
        return message_from_row(self.publish_row(step, x))

    def control(self, msgs):
        """Control [u1, tau_phi, tau_theta, tau_psi] of step k from the neighbours'
        messages of step k (mapping id -> ConsensusMsg); advances the filters to k+1."""
        for j, m in enumerate(self._gather(msgs)):
            message_row(m, self.nb[j])
        return self._control()

    def control_rows(self, rows):
        """:meth:`control` from the neighbours' message rows of step k from kernels.M_E1 on
        (what ConsensusState carries besides step and id), in the order of ``nbr_ids``;
        the caller has checked that they are the neighbours' messages of this step."""
        if self.step is None:
            raise RuntimeError(f"{self.who()}: control() before publish()")
        for j, (a, r) in enumerate(zip(self.nbr_ids, rows)):
            self.nb[j, kn.M_STEP], self.nb[j, kn.M_ID] = self.step, a
            self.nb[j, kn.M_E1:] = r
        return self._control()

    def _control(self):
        code, value = kn.agent_control(self.i, self.x, self.vd, self.ad, self.me, self.nb, self.wv, self.lam,
                                       self.V, self.cols, self.P, self.S, self.u, self.D)
        if code != kn.OK:
            raise_fault(code, value, self.step, self.step * self.dt, self.who())
        self.last = diag_dict(self.D)
        return self.u.copy()


class Swarm:
    """The N :class:`Agent` s of the offline engine, stepped by one kernel call
    (kernels.swarm_control): each agent still reads only its neighbours' message rows,
    and the per-agent arithmetic is the one the ROS agent nodes run.

    ``agents[i]`` are ordinary Agents whose states are the rows of ``S``.
    """

    def __init__(self, graph, gains, params, trajectory, dt):
        n = graph.n
        self.S = np.zeros((n, kn.state_len(n)))
        self.agents = [Agent(a, graph, gains, params[i], trajectory, dt, state=self.S[i])
                       for i, a in enumerate(graph.agent_ids)]
        self.dt = float(dt)
        self.ids = np.array(graph.agent_ids, dtype=np.int64)
        self.ptr = np.cumsum([0] + [len(a.nbr_idx) for a in self.agents]).astype(np.int64)
        self.nbr = np.concatenate([a.nbr_idx for a in self.agents]).astype(np.int64)
        self.W = np.concatenate([a.wv for a in self.agents])
        self.lam, self.V = self.agents[0].lam, self.agents[0].V
        self.P = np.stack([a.P for a in self.agents])
        self.MSG = np.zeros((n, kn.msg_len(n)))
        self.U = np.zeros((n, 4))
        self.D = np.zeros((n, kn.D_LEN))

    def __call__(self, step, x, pd, vd, ad):
        """Controls U (N, 4) and diagnostics D (N, D_LEN) of step k from the states x (N, 12) and
        the desired pd, vd, ad (N, 3); the arrays are reused at the next call."""
        code, i, value = kn.swarm_control(step, self.ids, x, pd, vd, ad, self.MSG, self.S, self.ptr, self.nbr,
                                          self.W, self.lam, self.V, self.P, self.U, self.D)
        if code != kn.OK:
            raise_fault(code, value, step, step * self.dt, self.agents[i].who())
        return self.U, self.D
