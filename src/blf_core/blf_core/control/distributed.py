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
the step-k errors in the message. In the sum-preserving form (``rows="sum_preserving"``)
every agent publishes its own per-row inputs [M_j]_lj e1j instead, and they are
exchanged one step late like the a_e filters' inputs below. The inputs of the a_e filters,
r_ae1_i = sum_j a_ij (e1i - e1j)^2, need the neighbours' errors at step k
themselves, so a one-round lockstep can only exchange them one step late: the
difference term of those two filters uses r(k-1) (0 at k = 0), the output l_i(k)
uses the agent's own r_i(k). The sum of q stays 0, so l still converges to the
average (docs/DERIVATIONS.md, "Discrete consensus filters").

Two classes carry this: :class:`Agent` runs the arithmetic in the compiled
kernels of :mod:`blf_core.kernels` (what the ROS agent node and the offline
engine use); :class:`Swarm` steps N Agents in one kernel call for the offline
engine. Their numpy form, written as the paper prints it, is
:class:`blf_core.control.reference.ReferenceAgent`; test_kernels.py holds the three to
each other.
"""

import numpy as np

from blf_core import kernels as kn
from blf_core.model.dynamics import ParamArrays
from blf_core.errors import RunStopped
from blf_core.kernels.layout import ConsensusMsg, diag_dict, diag_row, message_from_row, message_row  # noqa: F401 (re-exported)
from blf_core.control.laws import b2_singular, require_positive, thrust_not_positive
from blf_core.control.shift import InitialShift, budgets
from blf_core.scenario.config import CONSENSUS_STEPS


def consensus_weights(graph, i, dt, step="euler"):
    """The weights (deg,) agent index *i*'s consensus filters give its neighbours (in the order
    of graph.neighbours(i)) with the consensus *step* (scenario.config.CONSENSUS_STEPS): a_ij for
    ``euler``, forward Euler of eq. (1) as the paper has it; for ``symmetric_implicit``

        c_ij = a_ij / (1 + dt max(d_i, d_j)),   d_i = sum_j a_ij,

    the own-state implicit step's weight a_ij / (1 + dt d_i) made symmetric by taking the smaller
    of the edge's two ends. Symmetric, so the sum of the filter states is kept (the filters still
    converge to the mean of their inputs), and dt sum_j c_ij < 1 at every node, so forward Euler
    on them is stable for any dt lambda_max(L) (docs/DERIVATIONS.md, "A consensus step stable for
    any dt lambda_max(L)"); c_ij = a_ij (1 + O(dt)) as dt -> 0, eq. (1)."""
    nbr = graph.neighbours(i)
    a = graph.adjacency[i, nbr]
    if step == "euler":
        return a
    if step != "symmetric_implicit":
        raise ValueError(f"consensus step: must be one of {list(CONSENSUS_STEPS)}, got {step!r}")
    d = graph.adjacency.sum(axis=1)
    return a / (1.0 + dt * np.maximum(d[i], d[nbr]))


class AgentBase:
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
    control : config.ControlForm, optional
        The form of the law (None: the paper's); its initial shift (control.shift) is kept here.
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt, control=None):
        self.id = agent_id
        self.form = control
        self.shift = None
        if control is not None and control.initial_shift > 0:
            self.shift = InitialShift(*budgets(control.initial_shift, gains))
        self.graph = graph
        self.i = graph.index(agent_id)
        self.n = graph.n
        self.g = gains
        self.traj = trajectory
        self.dt = float(dt)
        self.params = params
        self.pa = ParamArrays([params])
        self.nbr_idx = graph.neighbours(self.i)
        self.nbr_ids = graph.neighbour_ids(agent_id)
        self.w = graph.adjacency[self.i, self.nbr_idx]
        step = "euler" if control is None else control.consensus_step
        self.wf = consensus_weights(graph, self.i, self.dt, step)  # the filters' (eq. 1) weights
        self.cols = np.concatenate([[self.i], self.nbr_idx]).astype(np.int64)  # columns of M this agent needs
        self.V = graph.eigvecs  # L = V diag(lambda) V^T
        self.step = None
        self.x = None
        self.last = {}

    def who(self):
        return f"agent {self.id}"

    def desired(self, t, x=None):
        """The desired (pd, vd, ad) (3,) this agent tracks at *t* (s): the scenario's, or in a form
        with an initial shift the shifted one (control.shift), which starts at the first call
        with the own state *x* (12,)."""
        pd, vd, ad = self.traj.agent(self.i, t)
        if self.shift is None:
            return pd, vd, ad
        if x is not None:
            self.shift.begin(t, x, pd, vd)
        return self.shift.apply(t, pd, vd, ad)

    def _gather(self, msgs):
        if self.step is None:
            raise RuntimeError(f"{self.who()}: control() before publish()")
        got = []
        for j in self.nbr_ids:
            m = msgs.get(j)
            if m is None:
                raise RunStopped(
                    f"{self.who()}: missing consensus message of neighbour {j} for step {self.step}", self.step
                )
            if m.step != self.step or m.agent_id != j:
                raise RunStopped(
                    f"{self.who()}: message from agent {m.agent_id} for step {m.step} "
                    f"where neighbour {j}'s step {self.step} was expected",
                    self.step,
                )
            got.append(m)
        return got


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


class Agent(AgentBase):
    """Distributed controller of one quadcopter: the ROS agent node's and the offline
    engine's. The arithmetic is :class:`blf_core.control.reference.ReferenceAgent`'s (numbered equations there),
    run by the compiled kernels of :mod:`blf_core.kernels` on a flat state vector.

    Parameters as :class:`AgentBase`; *state*, if given, is the (kernels.state_len(N),)
    array to keep the state in (a row of :class:`Swarm`'s matrix); *rows* how the per-row
    filters take their neighbours' inputs (kernels.ROW_INPUTS: ``paper`` or ``sum_preserving``);
    *control* the form of the law (scenario.config.ControlForm; None: the paper's).
    """

    def __init__(self, agent_id, graph, gains, params, trajectory, dt, state=None, rows="paper", control=None):
        super().__init__(agent_id, graph, gains, params, trajectory, dt, control)
        n = self.n
        self.rows = rows
        self.P = kn.agent_params(n, self.dt, gains, float(trajectory.yaw[self.i]), self.pa, 0, rows, control)
        self.S = np.zeros(kn.state_len(n)) if state is None else state
        self.me = np.zeros(kn.msg_len(n))
        self.nb = np.zeros((len(self.nbr_idx), kn.msg_len(n)))
        self.lam = np.ascontiguousarray(graph.eigvals, dtype=float)
        self.V = np.ascontiguousarray(self.V, dtype=float)
        self.wv = np.ascontiguousarray(self.w, dtype=float)
        self.wfv = np.ascontiguousarray(self.wf, dtype=float)
        self.u = np.zeros(4)
        self.D = np.zeros(kn.D_LEN)
        self.R = np.zeros(kn.state_len(n))  # the filter rates of the last control

    @property
    def q_alpha2(self):
        """Per-row alpha_2 filter states (N,) (Table 1 step 3), a view of the state."""
        return self.S[kn.S_QA2 : kn.S_QA2 + self.n]

    @property
    def q_alpha4(self):
        """Per-row alpha_4 filter states (N, 2), a view of the state."""
        return self.S[kn.S_QA2 + self.n : kn.S_QA2 + 3 * self.n].reshape(self.n, 2)

    def resolvent_columns(self, d):
        """Columns [i, neighbours] of M = (a_e I + a_b L)^-1 given d = a_e + a_b lambda, as the
        control kernel computes them (kernels.resolvent_columns; see reference.ReferenceAgent's)."""
        out = np.empty((self.n, len(self.cols)))
        kn.resolvent_columns(self.V, np.ascontiguousarray(d, dtype=float), self.cols, out)
        return out

    def publish_row(self, step, x):
        """:meth:`publish` as the message row (kernels.msg_len(N),), reused at the next call."""
        self.step = int(step)
        self.x = np.array(x, dtype=float)
        pd, self.vd, self.ad = self.desired(self.step * self.dt, self.x)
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
        (what ConsensusState carries besides step and id; in the paper's form without the
        row inputs, kernels.wire_len), in the order of ``nbr_ids``; the caller has checked that
        they are the neighbours' messages of this step."""
        if self.step is None:
            raise RuntimeError(f"{self.who()}: control() before publish()")
        for j, (a, r) in enumerate(zip(self.nbr_ids, rows)):
            self.nb[j, kn.M_STEP], self.nb[j, kn.M_ID] = self.step, a
            self.nb[j, kn.M_E1 : kn.M_E1 + len(r)] = r
        return self._control()

    def _control(self):
        code, value = kn.agent_control(
            self.i,
            self.x,
            self.vd,
            self.ad,
            self.me,
            self.nb,
            self.wv,
            self.wfv,
            self.lam,
            self.V,
            self.cols,
            self.P,
            self.S,
            self.u,
            self.D,
            self.R,
        )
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

    def __init__(self, graph, gains, params, trajectory, dt, rows="paper", control=None):
        n = graph.n
        self.S = np.zeros((n, kn.state_len(n)))
        self.agents = [
            Agent(a, graph, gains, params[i], trajectory, dt, state=self.S[i], rows=rows, control=control)
            for i, a in enumerate(graph.agent_ids)
        ]
        self.dt = float(dt)
        self.ids = np.array(graph.agent_ids, dtype=np.int64)
        self.ptr = np.cumsum([0] + [len(a.nbr_idx) for a in self.agents]).astype(np.int64)
        self.nbr = np.concatenate([a.nbr_idx for a in self.agents]).astype(np.int64)
        self.W = np.concatenate([a.wv for a in self.agents])
        self.WF = np.concatenate([a.wfv for a in self.agents])
        self.lam, self.V = self.agents[0].lam, self.agents[0].V
        self.P = np.stack([a.P for a in self.agents])
        self.MSG = np.zeros((n, kn.msg_len(n)))
        self.U = np.zeros((n, 4))
        self.D = np.zeros((n, kn.D_LEN))
        self.shifting = self.agents[0].shift is not None  # until every agent's shift is over

    def __call__(self, step, x, pd, vd, ad):
        """Controls U (N, 4) and diagnostics D (N, D_LEN) of step k from the states x (N, 12) and
        the scenario's desired pd, vd, ad (N, 3) (each agent shifts its own row, as
        :meth:`Agent.desired` does); the arrays are reused at the next call."""
        if self.shifting:
            pd, vd, ad = self._shifted(step * self.dt, x, pd, vd, ad)
        code, i, value = kn.swarm_control(
            step,
            self.ids,
            x,
            pd,
            vd,
            ad,
            self.MSG,
            self.S,
            self.ptr,
            self.nbr,
            self.W,
            self.WF,
            self.lam,
            self.V,
            self.P,
            self.U,
            self.D,
        )
        if code != kn.OK:
            raise_fault(code, value, step, step * self.dt, self.agents[i].who())
        return self.U, self.D

    def _shifted(self, t, x, pd, vd, ad):
        """Copies of pd, vd, ad with every agent's row shifted (control.shift); clears
        :attr:`shifting` once every shift is over."""
        pd, vd, ad = pd.copy(), vd.copy(), ad.copy()
        for i, a in enumerate(self.agents):
            a.shift.begin(t, x[i], pd[i], vd[i])
            pd[i], vd[i], ad[i] = a.shift.apply(t, pd[i], vd[i], ad[i])
        self.shifting = any(a.shift.running(t) for a in self.agents)
        return pd, vd, ad
