"""The plant side of the asynchronous protocol, once: the offline asynchronous engine
(:mod:`blf_core.engine.asynchronous`) and the ROS simulator node's real-time mode both drive
one :class:`AsyncPlant`.

Per physics step p (t = p h, integer ns): at a row (t = k dt) the state is checked and
sampled (:meth:`AsyncPlant.begin`) and its true margins computed (:meth:`AsyncPlant.observe`);
the driver then hands the sample to the agents (events in simulated time offline, AgentState
messages on ROS) and gives the plant the controls that arrived (:meth:`AsyncPlant.deliver`);
:meth:`AsyncPlant.step` holds each agent's newest control, puts the fallback where one is
missing or stale (:class:`blf_core.protocol.asynchronous.HeldControls`), records the row and
integrates one physics step. The record, ``ticks.csv`` and the ``timing`` and ``membership``
metrics of an offline asynchronous run and of a ROS real-time run come from this class.
"""

from blf_core.engine.logs import SwarmLog, TickLog
from blf_core.errors import SWARM_LOST, SwarmLost
from blf_core.model.dynamics import Plant
from blf_core.protocol.asynchronous import HeldControls, TimeBase, fallback_controls
from blf_core.protocol.stepping import StepSequence
from blf_core.scenario.timing import NS, periods_ns


class AsyncPlant:
    """The plant of scenario *scn* on its physics step, with each agent's control held.

    Parameters
    ----------
    scn : blf_core.scenario.config.Scenario
        Its ``timing`` gives the record step dt, the physics step h (dt a multiple of h) and
        the control timeout of the fallback.
    recorder : blf_core.record.store.Recorder
        Receives one row per record step k = 0..K.
    """

    def __init__(self, scn, recorder):
        self.scn = scn
        self.dt_ns, self.h_ns, _ = periods_ns(scn.timing, scn.dt)
        self.h = self.h_ns / NS
        self.per_row = self.dt_ns // self.h_ns
        self.K = scn.steps
        self.tb = TimeBase(scn.dt, self.dt_ns)
        self.plant = Plant(scn.x0, scn.params, scn.ground)
        self.held = HeldControls.of(scn, self.plant.pa)
        self.seq = StepSequence(scn, self.plant, recorder, check_barriers=True)
        self.ticks = TickLog(scn.graph)
        self.swarm = SwarmLog(scn)
        if scn.timing.faults:
            self.seq.views = self.swarm.views
        self.ids = list(scn.graph.agent_ids)
        self.p = 0  # physics steps integrated: the plant is at t = p h
        self.leave_ns = round(scn.timing.leave_after * NS)
        self.heard_from = dict.fromkeys(self.swarm.initial, 0)  # agent -> ns it (re)started at
        self.emergency_ns = None  # from then on every agent flies the fallback (an emergency stop)

    @property
    def t_ns(self):
        """The plant's time, ns."""
        return self.p * self.h_ns

    @property
    def row(self):
        """The record step k of the plant's time, or None between rows."""
        return self.p // self.per_row if self.p % self.per_row == 0 else None

    @property
    def x(self):
        """The plant state (N, 12)."""
        return self.plant.x

    def begin(self):
        """At a row: check the state (raises RunStopped) and return it, (N, 12), to be sampled."""
        return self.seq.begin(self.row)

    def fault(self, t_ns, kind, agent):
        """A scheduled fault (kill, start) carried out at *t_ns*: recorded; a started agent counts as
        heard from at its start (:meth:`check_present`)."""
        self.swarm.fault(t_ns, kind, agent)
        if kind == "start":
            self.heard_from[agent] = t_ns

    def present(self):
        """The agents heard from within ``timing.leave_after``: whose newest control that reached the
        plant, or whose start, is at most that old (the rule by which neighbours find one gone)."""
        t, out = self.t_ns, []
        for i, a in enumerate(self.ids):
            last = max((s for s in (self.held.tick_ns[i], self.heard_from.get(a)) if s is not None), default=None)
            if last is not None and t - last <= self.leave_ns:
                out.append(a)
        return out

    def check_present(self):
        """Raise SwarmLost when fewer agents than ``timing.min_agents`` are :meth:`present` (killed,
        or silent for ``leave_after``): the plant would fly on the fallback alone. The offline engine
        asks at every row; the ROS simulator at each physics callback, before it integrates (the
        controls that came meanwhile are held by then)."""
        here, need = self.present(), self.scn.timing.min_agents
        if len(here) >= need:
            return
        k = self.p // self.per_row
        gone = [a for a in self.ids if a not in here]
        raise SwarmLost(
            f"{SWARM_LOST}: {len(here)} of {len(self.ids)} agents heard from within timing.leave_after = "
            f"{self.scn.timing.leave_after:g} s (silent: {gone}), fewer than timing.min_agents = {need}, "
            f"at step {k} (t = {self.tb.seconds(self.t_ns):.6g} s)",
            step=k,
            t=self.tb.seconds(self.t_ns),
        )

    def observe(self):
        """At a row: the true margins of the state (raises RunStopped on a crossed barrier)."""
        self.seq.observe(self.row)

    def deliver(self, agent_id, tick_ns, u, D=None):
        """An agent's control made at its tick *tick_ns* reached the plant; returns whether it is
        held (it is newer than the held one)."""
        return self.held.offer(agent_id, tick_ns, u, D)

    def step(self):
        """Integrate one physics step with the held controls (the fallback where one is missing
        or stale), recording the row first at a multiple of dt. Returns the row recorded, or
        None; at the last row (k = K) nothing is integrated."""
        k = self.row
        U = self.held.controls(self.t_ns, self.plant.x, count=k != self.K)
        if self.emergency_ns is not None and self.t_ns >= self.emergency_ns:
            fallback_controls(self.plant.x, self.plant.pa, out=U)
        if k is not None:
            self.seq.record(k, U, self.held.D)
            if k == self.K:
                return k
        self.plant.step(U, self.h)
        self.p += 1
        return k

    def merge(self, t_ns, epochs):
        """The membership epochs a control carried; returns whether the members changed (the true
        margins then follow the new components)."""
        if not self.swarm.merge(t_ns, epochs):
            return False
        self.seq.views = self.swarm.views
        return True

    def switch(self, t_ns):
        """Put the accepted topology changes due by *t_ns* into effect; returns whether they did."""
        if not self.swarm.switch(t_ns):
            return False
        self.seq.views = self.swarm.views
        return True

    def fallback_metrics(self):
        """Per agent id: the physics steps flown on the fallback, and their time (s)."""
        f = self.held.fallback_steps
        return {a: {"fallback_steps": int(f[i]), "fallback_s": float(f[i] * self.h)} for i, a in enumerate(self.ids)}

    def timing_metrics(self, mode, duration, per_agent, **head):
        """metrics.json ``timing``: *head* after the mode, physics step and control rate, then the
        tick statistics per agent (TickLog.summary over *duration* s, with *per_agent*: agent id ->
        dict merged into its entry, e.g. :meth:`fallback_metrics`) and the timing settings."""
        tm = self.scn.timing
        return {
            "mode": mode,
            "physics_step_s": self.h,
            "control_rate_hz": tm.control_rate,
            **head,
            "agents": self.ticks.summary(duration, tm.control_rate, per_agent),
            "settings": tm.as_dict(),
        }

    def write_ticks(self, out_dir, log):
        """ticks.csv into *out_dir*; a failure is logged (the run record is kept)."""
        try:
            self.ticks.write(out_dir)
        except OSError as exc:
            log(f"warning: cannot write {out_dir / 'ticks.csv'}: {exc.strerror or exc} (the run record is kept)")

    def membership_metrics(self, recorder):
        """metrics.json ``membership`` ({} when nobody left, joined or changed the graph)."""
        return self.swarm.summary(recorder.cols, recorder.data())
