"""Agents on their own clocks: the asynchronous protocol (``blf-run --timing async``, real time on ROS).

In the lockstep every agent waits for every neighbour's message of step k. Here
nobody waits: each agent runs its control law on its own timer and uses the
latest message it holds from each neighbour; the plant integrates on its own
step with each agent's latest control held. The same classes serve the ROS
real-time mode (``blf-launch --timing realtime``: the agent node drives an
:class:`AsyncAgent` from its clock, the simulator node the plant side,
:class:`blf_core.engine.plant.AsyncPlant` around :class:`HeldControls`) and the
offline engine (:mod:`blf_core.engine.asynchronous`), which plays the same events
in simulated time, deterministically for a seed.

Time is integer nanoseconds. An event at t ns has the float time
``k dt + r / 1e9`` (``(k, r) = divmod(t, dt_ns)``, :class:`TimeBase`), which is the
lockstep's k dt at the record's rows.

Events at one instant are ordered: the plant's state sample is delivered, every
agent that ticks publishes its consensus row, rows sent with no delay are
delivered, those agents compute their controls, controls sent with no delay are
delivered, then the plant records the row (at multiples of dt) and integrates
one physics step with the controls it holds. With no delays, every agent ticking
at t = k dt and a physics step of dt, that is the lockstep's order, and the run
equals the lockstep's bit for bit (test_async.py).

Agent tick (:class:`AsyncAgent`), at its clock's time t:

1. without a state of its own yet, nothing (counted as a skipped tick);
2. publish: the consensus row from the latest own state (stamp t_s) with the
   desired values of t_s (the errors of the sampled instant) and the filter states,
   stamped t_s: a row's age is the age of its information;
3. control, once every neighbour has been heard from at least once (else a
   skipped tick) and only from an own state newer than the previous control's
   (else the plant keeps holding that control: ``same_state`` ticks): with the
   latest row of each neighbour, however old (a row older than ``stale_after`` is
   counted stale, and used: the law holds the last value), its errors carried to
   the own state's time t_s with the rates the row holds, e_j + (t_s - t_j) edot_j
   (a first-order hold: without it the difference terms of (35), (38) jump by
   edot_j times the change in the offset between the two sampling times, which
   the backward differences below turn into torque spikes). The elapsed time h1
   between the state samples of this control and the previous one (and h2 before
   it) feeds the backward differences (eqs. 45, 49): x5d and A6 are functions of
   the sampled state, so their differences are over the samples' times, not over
   the ticks' (with the ticks' times, a state that arrived a little late makes
   one difference 0 and the next twice the change, and the torque (49), which
   contains Adot6, chatters until a_b5 is crossed: docs/DERIVATIONS.md, "Elapsed
   time"). The filters' forward Euler (eq. 1) steps by the nominal period and the
   step is corrected by the elapsed h1 actually taken at the next tick with a new
   sample, before its row is published, so q advances by exactly h1 qdot per
   interval and the neighbours get the corrected q; the local bound h1 d_i <= 1 of that
   step (d_i = sum_j a_ij; it implies h1 lambda_max(L) <= 2) is checked per
   control and violations are counted.

Plant (:class:`HeldControls`): each agent's latest control (by the tick that
made it) is held; a control older than ``control_timeout``, or none yet, is
replaced by the fallback of a flight controller that lost its offboard link:
level the attitude (PD on roll and pitch, rate damping on yaw) at hover thrust
m g / (cos phi cos theta) (:func:`fallback_control`). Fallback steps are counted
per agent.

Links: each directed consensus link (i -> j) has its own delay and loss
(``timing.delay``, ``timing.loss``; blf_core.model.links); the state link simulator ->
agent and the control link agent -> simulator have delays only
(``state_delay``, ``control_delay``). Rows whose delays cross arrive out of
order; an agent keeps the newest by stamp.
"""

import math

import numpy as np

from blf_core import kernels as kn
from blf_core.control import checker
from blf_core.control.distributed import Agent, raise_fault
from blf_core.errors import RunStopped
from blf_core.params import G
from blf_core.scenario.timing import NS, initial_members, periods_ns

FALLBACK_KP, FALLBACK_KD = 16.0, 8.0
"""Fallback attitude gains: roll and pitch as a critically damped 4 rad/s loop (1/s^2, 1/s)."""


class TimeBase:
    """Float seconds of integer ns times, anchored on the record step: ``k dt + r / 1e9``."""

    def __init__(self, dt, dt_ns):
        self.dt, self.dt_ns = float(dt), int(dt_ns)

    def seconds(self, t_ns):
        k, r = divmod(int(t_ns), self.dt_ns)
        return k * self.dt + r / NS if r else k * self.dt


def seeds(seed, n, n_links):
    """The run's independent generator seeds: per agent a clock; per directed consensus link a
    delay and a loss; per agent a state-link and a control-link delay (SeedSequence.spawn)."""
    kids = np.random.SeedSequence([int(seed), 0x61737963]).spawn(n + 2 * n_links + 2 * n)
    return {
        "clock": kids[:n],
        "delay": kids[n : n + n_links],
        "loss": kids[n + n_links : n + 2 * n_links],
        "state": kids[n + 2 * n_links : 2 * n + 2 * n_links],
        "control": kids[2 * n + 2 * n_links :],
    }


def directed_links(graph):
    """The directed consensus links (i, j) of *graph* by agent id, in a fixed order."""
    return [(a, b) for a in graph.agent_ids for b in graph.neighbour_ids(a)]


class Schedule:
    """The tick times (ns) of one agent's timer.

    Tick k is due at ``phase + round(k period / (1 + skew))`` and fires ``lateness`` later,
    ``|N(0, jitter)|`` capped at half a period (a timer fires late, never early).
    """

    def __init__(self, period_ns, timing, seed, start_ns=0):
        rng = np.random.default_rng(seed)
        self.start_ns = int(start_ns)
        self.period_ns = int(period_ns)
        self.phase_ns = int(rng.integers(0, self.period_ns)) if timing.phase == "random" else 0
        self.skew = float(rng.uniform(-timing.skew_ppm, timing.skew_ppm)) * 1e-6 if timing.skew_ppm else 0.0
        self.jitter_ns = timing.jitter * NS
        self.rng = rng
        self.k = -1

    def nominal(self, k):
        if self.skew == 0.0:
            return self.start_ns + self.phase_ns + k * self.period_ns
        return self.start_ns + self.phase_ns + int(round(k * self.period_ns / (1.0 + self.skew)))

    def next(self):
        """(due time, firing time) of the next tick, ns."""
        self.k += 1
        due = self.nominal(self.k)
        late = 0
        if self.jitter_ns:
            late = int(round(min(abs(self.rng.normal(0.0, self.jitter_ns)), self.period_ns / 2)))
        return due, due + late


def fallback_control(x, pa, i):
    """The fallback input [u1, tau_phi, tau_theta, tau_psi] of agent index i in state x (12,): hover
    thrust m g / (cos phi cos theta) (capped at 2 m g), torques I (-kp (phi, theta) - kd (p, q, r))
    with no yaw angle term (yaw rate damped only)."""
    c = math.cos(x[6]) * math.cos(x[7])
    m = pa.m[i]
    u1 = min(m * G / c, 2.0 * m * G) if c > 0.5 else 2.0 * m * G
    I = (pa.Ixx[i], pa.Iyy[i], pa.Izz[i])
    tp = I[0] * (-FALLBACK_KP * x[6] - FALLBACK_KD * x[9])
    tt = I[1] * (-FALLBACK_KP * x[7] - FALLBACK_KD * x[10])
    ty = I[2] * (-FALLBACK_KD * x[11])
    return np.array([u1, tp, tt, ty])


def fallback_controls(x, pa, out=None):
    """Every agent's :func:`fallback_control` for the states x (N, 12), into *out* (N, 4) if given."""
    out = np.empty((len(x), 4)) if out is None else out
    for i in range(len(x)):
        out[i] = fallback_control(x[i], pa, i)
    return out


def carry_row(row, d):
    """Carry a neighbour's message row *row* (kernels.msg_len) *d* s forward in place: its errors
    e1, e3 by their rates (the first-order hold, docs/DERIVATIONS.md "Asynchronous timing")."""
    if d != 0.0:
        row[kn.M_E1] += d * row[kn.M_E1D]
        row[kn.M_E3] += d * row[kn.M_E3D]
        row[kn.M_E3 + 1] += d * row[kn.M_E3D + 1]


def put_row(full, r):
    """Write a neighbour's row *r* into the message row *full* (kernels.msg_len): *r* is a whole
    row, or its part from kernels.M_E1 on as a ConsensusState carries it (in the paper's form
    without the per-row inputs, kernels.wire_len), whose missing tail is left as it is."""
    if r.shape[0] == full.shape[0]:
        full[kn.M_E1 :] = r[kn.M_E1 :]
    else:
        full[kn.M_E1 : kn.M_E1 + r.shape[0]] = r


class AsyncAgent:
    """The agent side of the asynchronous protocol around one :class:`distributed.Agent`
    (module docstring, "Agent tick"). Used by the offline engine and the ROS agent node.

    Parameters
    ----------
    agent : distributed.Agent
    period_ns : int
        The nominal control period (the filters' predicted Euler step).
    stale_after_ns : int
        A neighbour row older than this at a tick counts as stale.
    timebase : TimeBase
    """

    def __init__(
        self,
        agent,
        period_ns,
        stale_after_ns,
        timebase,
        membership=None,
        leave_after_ns=None,
        remedy="reset",
        topology=None,
    ):
        self.agent = agent
        self.id = agent.id
        self.period_ns, self.stale_ns, self.tb = int(period_ns), int(stale_after_ns), timebase
        self.x = None
        self.state_ns = None  # stamp of the held own state
        self.count = 0  # controls computed
        self.fresh = True  # no control since the start or a rejoin: the initial shift restarts at each publish
        self.last_ns = None  # time of the previous control
        self.last_state_ns = None  # stamp of the state it was computed from
        self.same_state = 0  # ticks with no state newer than the last control's
        self.h_prev = None  # the interval before it, s
        self.age_est = None  # s, the neighbour rows' filtered age (the robust form's delay damping)
        self.step_taken = None  # the Euler step the filters took at the previous control, s
        self.skipped = 0
        self.euler_exceeded = 0
        self.published = False
        # membership (blf_core.protocol.membership): None keeps the graph fixed (nobody leaves or joins)
        self.mem, self.remedy = membership, remedy
        self.leave_ns = None if leave_after_ns is None else int(leave_after_ns)
        self.topology = topology if topology is not None else agent.graph
        self.nbr_all = list(self.topology.neighbour_ids(self.id))  # whose rows it reads at all
        self.heard_ns = {}  # newest stamp heard from each (liveness)
        self.last_row = {}  # newest row of each (the departure remedy's q)
        self.events = []  # (t_ns, what, dict) of membership changes it made or saw
        self.started_ns = None
        self.prev_tick_ns = None  # the previous tick's time (a longer gap is the agent's own stall)
        self.fresh_after_ns = None  # rejoining after a stall: what was sampled before this is not heard
        self.stall_from_ns = None  # the last tick on time before the late ones, during a stall
        self.pending_topology = None  # (graph, version, at_ns) of an announced change
        self.waiting = False  # a joining agent that has heard nobody yet said so
        self.joining = membership is not None and not membership.member(self.id)
        self.view = membership.view(self.id) if membership is not None else None
        if self.view is not None and self.view.members and len(self.view.members) != agent.graph.n:
            self.view = None  # not everybody at t = 0: the first tick builds the view
        self._slots()

    def _slots(self):
        a = self.agent
        deg = len(a.nbr_ids)
        self.slot = {j: k for k, j in enumerate(a.nbr_ids)}
        self.rows = np.zeros((deg, kn.msg_len(a.n)))
        self.row_ns = [None] * deg  # stamp of each neighbour's held row
        self.heard = 0
        self.held = None  # the neighbour errors the last control used, and their rates (row blend)
        self.wsum = float(np.sum(a.wfv))  # the filters' weights: h1 wsum <= 1 keeps their Euler step positive

    # ------------------------------------------------------------------ inputs
    def offer_state(self, stamp_ns, x):
        """Hold the own state *x* (12,) sampled at *stamp_ns* if it is newer; returns whether held."""
        if self.state_ns is not None and stamp_ns <= self.state_ns:
            return False
        self.x = np.array(x, dtype=float)
        self.state_ns = int(stamp_ns)
        return True

    def offer_neighbour(self, sender, stamp_ns, row, epochs=None, topology_version=0):
        """Hold neighbour *sender*'s row (from kernels.M_E1 on, or a whole message row) stamped
        *stamp_ns* (the time of the state its errors were sampled at) if it is newer than the held
        one; returns whether held (False: older, not a neighbour, or made in another view of the
        swarm). *epochs*: the sender's membership epochs (blf_core.protocol.membership), merged first."""
        if self.mem is not None and sender in self.nbr_all:
            fresh = self.fresh_after_ns is None or stamp_ns >= self.fresh_after_ns
            if self.heard_ns.get(sender, -1) < stamp_ns and fresh:
                self.heard_ns[sender] = int(stamp_ns)
                r = np.asarray(row, dtype=float)
                full = self.last_row.get(sender)
                if full is None:
                    full = self.last_row[sender] = np.zeros(kn.msg_len(self.agent.n))
                put_row(full, r)
            if epochs is not None:
                self.mem.merge(epochs)
                if topology_version != self.mem.topology_version or not np.array_equal(
                    np.asarray(epochs, dtype=np.int64), self.mem.epochs
                ):
                    return False  # made in another view: not used for control
        k = self.slot.get(sender)
        if k is None:
            return False
        held = self.row_ns[k]
        if held is not None and stamp_ns <= held:
            return False
        if held is None:
            self.heard += 1
        r = np.asarray(row, dtype=float)
        put_row(self.rows[k], r)
        self.rows[k, kn.M_ID] = sender
        self.row_ns[k] = int(stamp_ns)
        return True

    # ------------------------------------------------------------------ membership
    def take_topology(self, graph, version, at_ns):
        """An accepted topology change (blf_core.protocol.membership.judge_change): *graph* from its first tick
        at or after *at_ns*; returns whether it is new (a version above the held and pending ones)."""
        pending = self.pending_topology[1] if self.pending_topology is not None else -1
        if self.mem is None or version <= max(self.mem.topology_version, pending):
            return False
        self.pending_topology = (graph, int(version), int(at_ns))
        return True

    def neighbours_ahead(self):
        """Whose rows the agent reads now or after the announced change (a node subscribes to these)."""
        if self.pending_topology is None:
            return self.nbr_all
        return self.nbr_all + [j for j in self.pending_topology[0].neighbour_ids(self.id) if j not in self.nbr_all]

    def _switch(self, t_ns):
        """Take the pending topology: new neighbours are heard from now on (a member's silence counts
        from the switch), dropped ones forgotten; the view follows (the states are kept:
        docs/DERIVATIONS.md, "Leaving and joining")."""
        g, version, _ = self.pending_topology
        self.pending_topology = None
        if not self.mem.set_topology(g, version):
            return
        old = set(self.nbr_all)
        self.topology = g
        self.nbr_all = list(g.neighbour_ids(self.id))
        for j in self.nbr_all:
            if j not in old and not self.joining:  # (a joining agent must hear them first)
                self.heard_ns[j] = max(self.heard_ns.get(j, -1), int(t_ns))
        for j in old - set(self.nbr_all):
            self.heard_ns.pop(j, None)
            self.last_row.pop(j, None)
        self.events.append((int(t_ns), "topology", {"version": int(version), "neighbours": list(self.nbr_all)}))

    def _membership(self, t_ns):
        """At a tick: an announced topology change due now is taken; neighbours silent past
        leave_after leave; a joining agent joins once it heard its neighbours (it never joins
        alone); an agent marked out rejoins; then, if the epochs or the topology changed, the agent
        moves to its new view (membership.remap)."""
        from blf_core.protocol import membership as mb

        mem = self.mem
        if self.started_ns is None:
            self.started_ns = int(t_ns)
        self._own_stall(t_ns)
        if self.pending_topology is not None and t_ns >= self.pending_topology[2]:
            self._switch(t_ns)
        if not self.joining:
            for j in self.agent.nbr_ids:
                if j not in self.nbr_all:
                    continue  # an edge the switch just removed: not a departure
                if t_ns - self.heard_ns.get(j, self.started_ns) > self.leave_ns and mem.leave(j):
                    self.events.append(
                        (
                            int(t_ns),
                            "left",
                            {"agent": j, "silent_s": (t_ns - self.heard_ns.get(j, self.started_ns)) / NS},
                        )
                    )
            if not mem.member(self.id):
                # the neighbours took this agent for gone: it rejoins as a new member, filters at 0
                self.events.append((int(t_ns), "marked out", {"agent": self.id}))
                self.joining = True
        if self.joining:
            # it joins once it has heard every neighbour the epochs it learned call a member (a silent
            # one is marked out by the others, and that reaches it too). Having heard nobody, it waits:
            # a new process may take longer than leave_after to be discovered, and joining alone
            # (N = 1, no formation terms) in the middle of a swarm would fly it off its slot
            if not self.heard_ns:
                if t_ns - self.started_ns > self.leave_ns and not self.waiting:
                    self.waiting = True
                    self.events.append(
                        (
                            int(t_ns),
                            "waiting",
                            {"agent": self.id, "for": "a neighbour's row", "neighbours": list(self.nbr_all)},
                        )
                    )
                return False
            if any(mem.member(j) and j not in self.heard_ns for j in self.nbr_all):
                return False
            if self.fresh_after_ns is not None and self.state_ns < self.fresh_after_ns:
                return False  # (its own state from before the stall)
            trial = mb.Membership(mem.topology)
            trial.topology_version, trial.epochs[:] = mem.topology_version, mem.epochs
            trial.join(self.id)
            reason, x5d = self._join_check(trial.view(self.id))
            if reason:
                raise JoinRefused(f"agent {self.id}: join refused: {reason}")
            self.agent.S[:] = 0.0
            self.agent.R[:] = 0.0
            self.last_state_ns = self.h_prev = self.step_taken = None
            self.fresh = True  # a new member: its reference starts where it is (control.shift)
            mem.epochs[:] = trial.epochs
            self.joining = False
            self.fresh_after_ns = None
            self.events.append(
                (
                    int(t_ns),
                    "joined",
                    {"agent": self.id, "epoch": int(mem.epochs[mem.index[self.id]]), "x5d": [float(v) for v in x5d]},
                )
            )
        if self.view is None or mem.key() != self.view.key:
            self._move(t_ns, mem.view(self.id))
        return True

    def _own_stall(self, t_ns):
        """Silence is counted only over time the agent ran. After a gap between its own ticks of
        more than STALL_PERIODS periods and STALL_LEAVE of leave_after (its process or computer
        stalled, paused or starved: the asynchronous schedule's jitter is at most half a period, so
        never offline), recorded as a ``stalled`` event:

        - up to leave_after, the gap beyond one period is credited to every neighbour's silence
          and to its start: a neighbour that really left is found after leave_after of running
          time;
        - longer (consecutive late ticks summed), its neighbours have taken it for gone, its rows
          and its filters are as old as the stall: it forgets what it heard and rejoins (the
          join rules: fresh rows from every member neighbour first, and a fresh state of its
          own, the join check, filters at 0).

        Without it the agent took every neighbour for gone at its first tick after a stall of more
        than leave_after and marked them out (seen: a 1 s pause of one agent marked out its healthy
        neighbour; then its control from rows 1 s old, an Euler step of 1 s, crossed a_e3)."""
        prev, self.prev_tick_ns = self.prev_tick_ns, int(t_ns)
        if prev is None or t_ns - prev <= stall_threshold_ns(self.period_ns, self.leave_ns):
            self.stall_from_ns = None
            return
        if self.stall_from_ns is None:
            self.stall_from_ns = prev
        # consecutive late ticks are one stall (a resumed node may first take clock messages queued
        # during it): its length runs from the last tick on time
        gap = t_ns - prev
        rejoin = t_ns - self.stall_from_ns > self.leave_ns and not self.joining
        self.events.append(
            (
                int(t_ns),
                "stalled",
                {"agent": self.id, "gap_s": gap / NS, "since_s": (t_ns - self.stall_from_ns) / NS, "rejoins": rejoin},
            )
        )
        if rejoin:
            # rows and states sampled during the stall may still be queued: only newer ones count
            self.fresh_after_ns = int(t_ns) - 2 * self.period_ns
            self.heard_ns.clear()
            self.last_row.clear()
            self.started_ns = int(t_ns)
            self.waiting = False
            self.joining = True
            return
        credit = int(gap - self.period_ns)
        for j, s in self.heard_ns.items():
            self.heard_ns[j] = min(int(t_ns), s + credit)
        self.started_ns = min(int(t_ns), self.started_ns + credit)

    def _join_check(self, view):
        """Why joining *view* now would start outside a barrier (the t = 0 conditions of
        blf-check with the view's N, for this agent and from its neighbours' last rows, the
        attitude against the x5d its first control asks for), or '', and that x5d (rad; None
        when a condition before it failed)."""
        a, n = self.agent, view.n
        if self.x is None:
            return "no state of its own yet", None
        K = a.P[kn.P_GAINS : kn.P_GAINS + kn.GAINS_LEN]
        pd, vd, _ = a.traj.agent(a.i, self.tb.seconds(self.state_ns))  # the scenario's: the true barriers
        e1, e3 = self.x[2] - pd[2], self.x[0:2] - pd[0:2]
        G = view.graph
        i = G.index(self.id)
        r1 = r3 = 0.0
        nbrs = []  # (weight, e1, e3) of each neighbour's last row
        for j in G.neighbour_ids(self.id):
            row = self.last_row.get(j)
            if row is None:
                return f"no message from neighbour {j}, a member, yet", None
            w = G.adjacency[i, G.index(j)]
            nbrs.append((w, row[kn.M_E1], row[kn.M_E3 : kn.M_E3 + 2]))
            r1 += w * (e1 - row[kn.M_E1]) ** 2
            r3 += w * float(np.sum((e3 - row[kn.M_E3 : kn.M_E3 + 2]) ** 2))
            for name, kb, v in (
                ("a_b1", K[kn.GAIN_KB1], row[kn.M_QAB1] + row[kn.M_E1] ** 2),
                ("a_b3", K[kn.GAIN_KB3], row[kn.M_QAB3] + float(np.sum(row[kn.M_E3 : kn.M_E3 + 2] ** 2))),
            ):
                if not kb * kb - n * v > 0:
                    return (
                        f"neighbour {j}'s estimate {name} = {kb * kb - n * v:.4g} would not be positive with N = {n}"
                    ), None
        checks = (
            ("N e1^2 < kb1^2 (a_b1)", n * e1 * e1, K[kn.GAIN_KB1] ** 2),
            ("(N/2) r_ae1 < ke1^2 (a_e1)", 0.5 * n * r1, K[kn.GAIN_KE1] ** 2),
            ("N |e3|^2 < kb3^2 (a_b3)", n * float(e3 @ e3), K[kn.GAIN_KB3] ** 2),
            ("(N/2) r_ae3 < ke3^2 (a_e3)", 0.5 * n * r3, K[kn.GAIN_KE3] ** 2),
            (
                "|(phi, theta)|^2 < kb5^2 (a_b5, level desired attitude)",
                float(self.x[6] ** 2 + self.x[7] ** 2),
                K[kn.GAIN_KB5] ** 2,
            ),
        )
        for name, v, bound in checks:
            if not v < bound:
                return f"{name}: {v:.4g} >= {bound:.4g} at t = {self.tb.seconds(self.state_ns):.3f} s (N = {n})", None
        try:
            x5d = self._first_desired_attitude(view)
        except RunStopped as exc:
            return f"its first control could not be made: {exc}", None
        e5 = self.x[6:9] - x5d
        if not float(e5 @ e5) < K[kn.GAIN_KB5] ** 2:
            return (
                f"|x5 - x5d|^2 < kb5^2 (a_b5): {float(e5 @ e5):.4g} >= {K[kn.GAIN_KB5] ** 2:.4g} at t = "
                f"{self.tb.seconds(self.state_ns):.3f} s, x5d = [{x5d[0]:.4f}, {x5d[1]:.4f}, {x5d[2]:.4f}] rad "
                f"(N = {n})"
            ), x5d
        return self._shift_check(n, K, nbrs, pd, vd), x5d

    def _shift_check(self, n, K, nbrs, pd, vd):
        """Why the robust form's shifted reference of a joiner (control.shift, from its state now)
        would leave a barrier of blf-check's t = 0 conditions before it ends, or ''. An agent that
        tracks its shifted reference has the shift as its true error, so the conditions must
        hold along it, not only at its start: a quadcopter left behind by a moving formation
        starts with a velocity error that first carries the shift further out (seen: a join
        accepted 5.4 m behind crossed the true a_e3 1.5 s later). The neighbours are held where
        their last rows put them (*nbrs*: (a_ij, e1, e3) of each); *pd*, *vd*: the scenario's
        desired position and velocity now."""
        from blf_core.control.shift import InitialShift, path

        a = self.agent
        if a.shift is None:
            return ""
        ts = self.tb.seconds(self.state_ns)
        trial = InitialShift(a.shift.accel, a.shift.jerk)
        trial.begin(ts, self.x, pd, vd)
        t, s = path(trial.e0, trial.v0, trial.T)
        z, xy = s[:, 2], s[:, 0:2]
        r1 = sum((w * (z - e1) ** 2 for w, e1, _ in nbrs), np.zeros_like(z))
        r3 = sum((w * np.sum((xy - e3) ** 2, axis=1) for w, _, e3 in nbrs), np.zeros_like(z))
        checks = (
            ("N e1^2 < kb1^2 (a_b1)", n * z * z, K[kn.GAIN_KB1] ** 2),
            ("(N/2) r_ae1 < ke1^2 (a_e1)", 0.5 * n * r1, K[kn.GAIN_KE1] ** 2),
            ("N |e3|^2 < kb3^2 (a_b3)", n * np.sum(xy * xy, axis=1), K[kn.GAIN_KB3] ** 2),
            ("(N/2) r_ae3 < ke3^2 (a_e3)", 0.5 * n * r3, K[kn.GAIN_KE3] ** 2),
        )
        for name, v, bound in checks:
            bad = np.flatnonzero(~(v < bound))
            if bad.size:
                k = int(bad[0])
                return (
                    f"{name} along its shifted reference: {v[k]:.4g} >= {bound:.4g} at t = {ts + t[k]:.3f} s "
                    f"(the shift from t = {ts:.3f} s lasts {trial.T:.3f} s; N = {n})"
                )
        return ""

    def _first_desired_attitude(self, view):
        """x5d (3,) rad that the agent's first control in *view* asks for, the attitude barrier
        lifted (as blf-check's ``checker.desired_attitude`` at t = 0): from its own state, filters
        at 0, and its neighbours' last rows carried to its state's time, their per-row fields 0 (a
        joiner's rows start there, membership.remap) and, under the ``reset`` remedy, their scalar
        filter states 0 too. Its neighbours' rows in the joined view are not known yet, so this is
        what they will send if nothing moves meanwhile. Raises RunStopped when that control fails
        another check of the law."""
        from blf_core.protocol import membership as mb

        a = self.agent
        b = Agent(
            self.id,
            view.graph,
            checker.lifted_attitude_barrier(a.g),
            a.params,
            a.traj,
            a.dt,
            rows=a.rows,
            control=a.form,
        )
        b.P[kn.P_NF] = view.n
        nominal = self.period_ns / NS
        b.P[kn.P_DT] = b.P[kn.P_H1] = b.P[kn.P_H2] = nominal
        if a.form is not None and a.form.delay_damping:  # the age its first control will answer
            b.P[kn.P_AGE] = self.age_est if self.age_est is not None else self._row_age(self.heard_ns.values())
        ts = self.tb.seconds(self.state_ns)
        pd, vd, ad = b.desired(ts, self.x)
        kn.agent_publish(0, self.id, self.x, pd, vd, b.S, b.me)
        for k, j in enumerate(b.nbr_ids):
            row, out = self.last_row[j], b.nb[k]
            out[kn.M_ID] = j
            out[kn.M_E1 : kn.M_QA2] = row[kn.M_E1 : kn.M_QA2]
            if self.remedy == "reset":
                out[list(mb.M_Q_SCALARS)] = 0.0
            carry_row(out, (self.state_ns - self.heard_ns[j]) / NS)
        code, value = kn.agent_control(
            b.i, self.x, vd, ad, b.me, b.nb, b.wv, b.wfv, b.lam, b.V, b.cols, b.P, b.S, b.u, b.D, b.R
        )
        if code != kn.OK:
            raise_fault(code, value, self.state_ns // self.tb.dt_ns, ts, a.who())
        return b.D[kn.D_X5D : kn.D_X5D + 3].copy()

    def _move(self, t_ns, view):
        """Rebuild the agent on *view* (same arrays, the component's edges and N), its state carried
        over by membership.remap with the remedy."""
        from blf_core.protocol import membership as mb
        from blf_core.control.distributed import Agent

        a, old = self.agent, self.view
        old_epochs = np.array(old.key[1]) if old is not None else self.mem.epochs.copy()
        done = {"departed": [], "joined": list(view.members), "absorbed": {}}
        if old is not None:
            done = mb.remap(
                a.S, old, view, self.id, old_epochs, self.mem.epochs, self.last_row, self.remedy, self.mem.ids
            )
        if view.members:
            b = Agent(self.id, view.graph, a.g, a.params, a.traj, a.dt, state=a.S, rows=a.rows, control=a.form)
            b.P[kn.P_NF] = view.n
            b.R[:] = a.R
            b.shift = a.shift  # the reference it tracks goes on (control.shift), as its state does
            self.agent = b
        self.view = view
        self._slots()
        self.events.append(
            (
                int(t_ns),
                "view",
                {
                    "members": list(view.members),
                    "n": view.n,
                    "departed": done["departed"],
                    "joined": done["joined"],
                    "topology_version": view.key[0],
                },
            )
        )

    def membership_key(self):
        """(topology version, epochs) to send with a row (None without membership)."""
        return None if self.mem is None else (self.mem.topology_version, self.mem.epochs)

    # ------------------------------------------------------------------ the tick
    def publish(self, t_ns):
        """The consensus message row (kernels.msg_len) of the tick at *t_ns*, or None without an
        own state yet. The row is reused at the next call."""
        self.published = False
        if self.x is None:
            return None
        if self.mem is not None and not self._membership(t_ns):
            return None
        a = self.agent
        if self.last_state_ns is not None and self.state_ns > self.last_state_ns:
            # a new sample: the filters stepped by the nominal period at the last control; carry them
            # to the step actually taken before they are published (once: step_taken records it)
            h1 = (self.state_ns - self.last_state_ns) / NS
            if h1 != self.step_taken:
                corr, S = h1 - self.step_taken, a.S
                for c in (kn.S_QAB1, kn.S_QAE1, kn.S_QAB3, kn.S_QAE3):
                    S[c] += corr * a.R[c]
                q = slice(kn.S_QA2, kn.s_rows(a.n))  # the per-row filters' states (not their inputs)
                S[q] += corr * a.R[q]
                self.step_taken = h1
        a.step = self.count
        a.x = self.x
        ts = self.tb.seconds(self.state_ns)
        if self.fresh and a.shift is not None:
            a.shift.restart()  # the errors are zero at the first control, not at the first publish
        pd, a.vd, a.ad = a.desired(ts, self.x)
        kn.agent_publish(self.count, a.id, self.x, pd, a.vd, a.S, a.me)
        self.published = True
        return a.me

    def _row_age(self, stamps):
        """s: the mean age of the rows stamped *stamps* (ns) at the own state's time."""
        ages = [(self.state_ns - s) / NS for s in stamps if s is not None]
        return max(0.0, sum(ages) / len(ages)) if ages else 0.0

    def _age(self, P, h):
        """The robust form's delay damping: P[P_AGE] = the neighbour rows' mean age at the own
        state's time, filtered over AGE_TIME s (a sawtooth of ages would step the gain);
        0 (none) in the paper form or with ``delay_damping: false``."""
        form = self.agent.form
        if form is None or not form.delay_damping:
            return
        age = self._row_age(self.row_ns)
        if self.age_est is None:
            self.age_est = age
        else:
            self.age_est += (1.0 - math.exp(-h / AGE_TIME)) * (age - self.age_est)
        P[kn.P_AGE] = self.age_est

    def _blend_rows(self, nb, h):
        """The robust form's row blend (``row_blend: tau_b``): the neighbour errors of the rows
        *nb*, carried to the own state's time, are replaced by a value that starts where the last
        control's was (carried by its rates over *h* s) and moves to them as exp(-h / tau_b),
        so that a late or lost row's successor does not step the law (docs/DERIVATIONS.md,
        "Rows with their age"). Nothing in the paper form, at the first control or after a
        change of neighbours."""
        form = self.agent.form
        tau = 0.0 if form is None else form.row_blend
        if not tau > 0.0:
            return
        now = nb[:, HELD]
        if self.held is not None:
            last, rates = self.held
            nb[:, HELD] = now + (last + h * rates - now) * math.exp(-h / tau)
        self.held = (nb[:, HELD].copy(), nb[:, HELD_RATES].copy())

    def control(self, t_ns):
        """The control of the tick at *t_ns* after :meth:`publish`: (u (4,), D, stats) or None (no
        own state, or a neighbour never heard from). *stats*: dict of the tick (s): ``h`` elapsed
        since the previous control, ``state_age``, ``nbr_age_max``, ``nbr_age_mean``, ``stale``.
        Raises RunStopped (with the time) when a check of the law fails."""
        a = self.agent
        if not self.published or self.heard < len(self.row_ns):
            self.skipped += 1
            return None
        if self.last_state_ns is not None and self.state_ns <= self.last_state_ns:
            self.same_state += 1  # nothing new to control from: the plant holds the last
            return None
        P, S = a.P, a.S
        nominal = self.period_ns / NS
        tick_h = (t_ns - self.last_ns) / NS if self.last_ns is not None else nominal
        # the filters' Euler step was corrected to h1 by publish()
        h1 = nominal if self.last_state_ns is None else (self.state_ns - self.last_state_ns) / NS
        h2 = h1 if self.h_prev is None else self.h_prev
        if h1 * self.wsum > 1.0:
            self.euler_exceeded += 1
        P[kn.P_DT], P[kn.P_H1], P[kn.P_H2] = nominal, h1, h2
        a.nb[:] = self.rows
        a.nb[:, kn.M_STEP] = self.count
        for k, s in enumerate(self.row_ns):  # the neighbours' errors at this state's time
            carry_row(a.nb[k], (self.state_ns - s) / NS)
        self._blend_rows(a.nb, h1)
        self._age(P, h1)
        code, value = kn.agent_control(
            a.i, a.x, a.vd, a.ad, a.me, a.nb, a.wv, a.wfv, a.lam, a.V, a.cols, P, S, a.u, a.D, a.R
        )
        if code != kn.OK:
            raise_fault(code, value, self.state_ns // self.tb.dt_ns, self.tb.seconds(t_ns), a.who())
        self.step_taken = nominal
        self.h_prev, self.last_ns, self.last_state_ns = h1, int(t_ns), self.state_ns
        self.count += 1
        self.fresh = False
        ages = [(t_ns - s) / NS for s in self.row_ns]
        stats = {
            "h": tick_h,
            "state_age": (t_ns - self.state_ns) / NS,
            "nbr_age_max": max(ages) if ages else 0.0,
            "nbr_age_mean": sum(ages) / len(ages) if ages else 0.0,
            "stale": sum(1 for s in self.row_ns if t_ns - s > self.stale_ns),
        }
        return a.u, a.D, stats


HELD = [kn.M_E1, kn.M_E3, kn.M_E3 + 1]
"""The columns of a message row the row blend holds continuous (the errors e1, e3)."""
HELD_RATES = [kn.M_E1D, kn.M_E3D, kn.M_E3D + 1]
STALL_PERIODS, STALL_LEAVE = 3, 0.2
"""A gap between an agent's own ticks of more than this many control periods and this fraction
of timing.leave_after is its own stall (:meth:`AsyncAgent._own_stall`): the silence of its
neighbours over it is not counted. (A clock step of some tens of ms on a busy host is not; a
silence it adds to can reach leave_after only from 80 % of it.)"""


def stall_threshold_ns(period_ns, leave_ns):
    """ns: the longest gap between one's own ticks (or a simulator's lag behind the wall clock)
    that is not a stall (STALL_PERIODS control periods of *period_ns*, STALL_LEAVE of *leave_ns*)."""
    return max(STALL_PERIODS * period_ns, STALL_LEAVE * leave_ns)


AGE_TIME = 1.0
"""s: the time constant of the estimate of the neighbour rows' age the delay damping answers."""


class JoinRefused(RuntimeError):
    """A started agent would join outside a barrier (the message says which and by how much)."""


class HeldControls:
    """The plant side of the asynchronous protocol: every agent's latest control, held, with the
    fallback for a control that is missing or older than *timeout_ns* (module docstring).

    Parameters
    ----------
    agent_ids : list of int
    pa : dynamics.ParamArrays
    timeout_ns : int
    """

    def __init__(self, agent_ids, pa, timeout_ns):
        n = len(agent_ids)
        self.ids = list(agent_ids)
        self.index = {a: i for i, a in enumerate(self.ids)}
        self.pa, self.timeout_ns = pa, int(timeout_ns)
        self.U = np.zeros((n, 4))
        self.D = np.full((n, kn.D_LEN), np.nan)
        self.tick_ns = [None] * n  # tick time of the held control
        self.fallback_steps = np.zeros(n, dtype=np.int64)
        self.applied = np.zeros((n, 4))

    @classmethod
    def of(cls, scn, pa):
        """The plant side of scenario *scn* (its agents, timing.control_timeout) for parameters *pa*."""
        return cls(scn.graph.agent_ids, pa, round(scn.timing.control_timeout * NS))

    def offer(self, agent_id, tick_ns, u, D=None):
        """Hold agent *agent_id*'s control made at *tick_ns* if newer than the held one; returns whether held."""
        i = self.index.get(agent_id)
        if i is None or (self.tick_ns[i] is not None and tick_ns <= self.tick_ns[i]):
            return False
        self.U[i] = u
        if D is not None:
            self.D[i] = D
        self.tick_ns[i] = int(tick_ns)
        return True

    def controls(self, t_ns, x, count=True):
        """The inputs (N, 4) to integrate with from *t_ns* on, for states x (N, 12): the held
        controls, the fallback where one is missing or stale (counted unless not *count*: the
        last row, after which nothing is integrated)."""
        out = self.applied
        for i, s in enumerate(self.tick_ns):
            if s is not None and t_ns - s <= self.timeout_ns:
                out[i] = self.U[i]
            else:
                out[i] = fallback_control(x[i], self.pa, i)
                self.fallback_steps[i] += 1 if count else 0
        return out


def agent_side(scn, agent, start_ns=0, incarnation=0, latest=None):
    """The asynchronous parts of one agent of scenario *scn*, as the offline engine and the ROS
    agent node both build them: its :class:`AsyncAgent` around *agent* (a distributed.Agent) and
    its :class:`Schedule`, drawn from ``timing.seed`` (:func:`seeds`), so both have the same clocks.

    The agent knows the swarm's membership (blf_core.protocol.membership): an agent running at t = 0
    (*start_ns* 0 and *incarnation* 0) starts with the initial members; one started later (a
    scheduled start, a restart: *incarnation* counts them) knows nobody and joins; *latest*:
    (graph, version, at_ns) of the last accepted topology change, which it takes first."""
    from blf_core.protocol import membership as mb

    tm = scn.timing
    dt_ns, _, period_ns = periods_ns(tm, scn.dt)
    clock_seed = seeds(tm.seed, scn.n, len(directed_links(scn.graph)))["clock"][agent.i]
    if incarnation:
        clock_seed = np.random.SeedSequence([int(tm.seed), 0x6A6F696E, agent.i, int(incarnation)])
    initial = initial_members(tm.faults, scn.graph)
    first = start_ns == 0 and incarnation == 0 and agent.id in initial
    mem = mb.Membership(scn.graph, initial if first else None)
    ag = AsyncAgent(
        agent,
        period_ns,
        round(tm.stale_after * NS),
        TimeBase(scn.dt, dt_ns),
        membership=mem,
        leave_after_ns=round(tm.leave_after * NS),
        remedy=tm.remedy,
    )
    if latest is not None:
        ag.take_topology(*latest)
    return ag, Schedule(period_ns, tm, clock_seed, start_ns)
