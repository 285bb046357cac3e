"""The agent node's real-time side (``timing.mode realtime``): the asynchronous protocol
(blf_core.protocol.asynchronous) on this agent's own clock, the neighbour subscriptions that
follow the membership and the topology, and the start of a restarted agent that joins a running
swarm.

The agent's clock is its computer's: the simulator announces in its status (SwarmStatus
``epoch_ns``, ``rtf``) the system time of simulated t = 0 and the real-time factor, again when
its simulated time slips against the wall clock; the agent reads the simulated time as
``(steady now - epoch) * rtf`` (the epoch taken onto its steady clock when it arrives) and
ticks when that passes its next firing time (its clock phase, jitter and skew drawn as the
offline engine draws them): one wake-up of its executor per tick (blf_ros.executor.at_deadline),
no ``/clock`` (which the simulator still publishes for RViz and use_sim_time nodes). A tick
waits for the state of its period (stamped at the last multiple of dt) at most STATE_WAIT of dt,
as a tick on ``/clock`` found it (the simulator publishes the states before the clock). Its clock
runs at most CLOCK_HOLD of simulated time past the newest state it holds: a simulator that
stalls (its simulated time then slips, and the next epoch says so) stops the agents' time too,
as ``/clock`` would, so that no agent ticks on for long on a frozen world.

:class:`RealtimeAgent` is a part of :class:`blf_agent.agent_node.AgentNode` (a mixin): the
node's parameters, topics and lockstep stay there; what only real time does is here.
"""

import json
import time

from std_msgs.msg import String

from blf_core import kernels as kn
from blf_core.errors import ConfigError, RunStopped
from blf_core.protocol import asynchronous as an
from blf_core.scenario.timing import NS, periods_ns
from blf_swarm_msgs.msg import ConsensusState, SwarmStatus

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.executor import at_deadline, entities_changed
from blf_ros.runtime import profile_mark, wall_timer


CLOCK_HOLD_NS = 50_000_000
"""ns of simulated time an agent's clock runs past the newest state it holds at most, or two
record steps dt where that is longer (5 control periods at 100 Hz; a state is at most a dt old,
plus its delivery, when the simulator runs)."""

STATE_WAIT = 0.5
"""A tick whose period's state (the one stamped at the last multiple of dt before it) has not
arrived yet waits for it at most this share of dt or of the control period, the shorter: the
state published at k dt reaches the agent a delivery later, and a tick in between would
otherwise find only the state its previous tick used (no new control: ``same_state``), where
the offline engine's tick finds state k."""


class RealtimeAgent:
    """The real-time methods of AgentNode (they use its attributes: scn, agent, wire, ...)."""

    def _start_realtime(self, scn):
        """Real-time mode: the asynchronous protocol (blf_core.protocol.asynchronous.AsyncAgent) driven by this
        agent's own clock (module docstring), with the clock phase, jitter and skew the offline engine
        draws for the same seed."""
        self.dt_ns, _, period_ns = periods_ns(scn.timing, scn.dt)
        self.state_wait_ns = int(STATE_WAIT * min(self.dt_ns, period_ns))
        self.hold_ns = max(CLOCK_HOLD_NS, 2 * self.dt_ns)
        self.rt = self.schedule = None
        if not self.incarnation:
            self.rt, self.schedule = an.agent_side(scn, self.agent)
            self.due, self.fire = self.schedule.next()
        self.last_state = None  # steady time the latest state arrived
        self.created = time.monotonic()
        self.missed = 0  # ticks that came due while an earlier one was still late
        self.epoch_ns = None  # steady ns (time.monotonic_ns) of simulated t = 0, once announced
        self.early_clock = None  # a SwarmStatus with the clock that came before the run id
        self.rtf = float(scn.timing.rtf)
        self.create_subscription(SwarmStatus, self.topic["swarm_status"], self.on_swarm_status, ri.STATUS_QOS)
        at_deadline(self, self.next_tick_ns, self.on_tick_due)
        self.latest_topology = None  # (graph, version, at_ns) of the newest announced change
        self.subscribed_version = 0  # the topology version whose neighbours it subscribes to
        self.create_subscription(String, self.topology_topic, self.on_topology, ri.STATUS_QOS)
        self.ready_timer = wall_timer(self, 0.05, self.on_ready_check)

    def _subscribe(self, j):
        """Real time: subscribe to neighbour *j*'s consensus topic."""
        self.nbr_topic.setdefault(j, self.via.agent(j, "consensus"))
        self.nbr_subs[j] = self.create_subscription(
            ConsensusState,
            self.nbr_topic[j],
            self.on_consensus,
            ri.link_qos(self.scn.timing, self.depth, reader=True),
            raw=True,
        )

    def on_topology(self, m):
        """An accepted run-time topology change (blf_sim.sim_node.ask_topology): taken from the tick
        at its time on; the new neighbours' topics are subscribed to now (their links are made by
        then: the simulator announces it timing.switch_after ahead)."""
        from blf_core.protocol import membership as mb

        run, text = ri.untag(m.data)
        if self.run.run_id is None or not self.run.ours(run, self.topology_topic):
            return
        try:
            g, version, at = mb.topology_of_payload(json.loads(text), self.scn.graph)
        except (ValueError, ConfigError) as exc:
            self.get_logger().error(f"agent {self.aid}: ignoring a topology announcement: {exc}")
            return
        if self.latest_topology is not None and version <= self.latest_topology[1]:
            return
        self.latest_topology = (g, version, at)
        self.get_logger().info(
            f"agent {self.aid}: topology version {version} from t = {at / NS:.3f} s: neighbours "
            f"{g.neighbour_ids(self.aid)}"
        )
        if self.rt is not None:
            self.rt.take_topology(g, version, at)
        self._sync_subscriptions()

    def _sync_subscriptions(self):
        """Subscribe to the neighbours of the held and the announced topology, and to nobody else."""
        if self.rt is not None:
            want = set(self.rt.neighbours_ahead())
            self.subscribed_version = self.rt.mem.topology_version
        else:
            want = set(self.nbr_subs) | set(self.latest_topology[0].neighbour_ids(self.aid))
        changed = False
        for j in sorted(want - set(self.nbr_subs)):
            self._subscribe(j)
            changed = True
        for j in sorted(set(self.nbr_subs) - want):
            self.destroy_subscription(self.nbr_subs.pop(j))
            changed = True
        if changed:
            entities_changed(self)

    def on_ready_check(self):
        """Say READY (blf_sim.sim_node) once every neighbour's consensus publisher is matched: the
        simulator starts the clock only then, since nobody waits for a link afterwards."""
        # both ends of every link: this agent hears each neighbour's publisher, and its own consensus
        # publisher knows its readers (each neighbour; through a relay, the relay), for a best-effort
        # writer sends only to the readers it has discovered
        readers = 1 if self.via_relay else len(self.nbr_subs)
        if (
            all(s.get_publisher_count() >= 1 for s in self.nbr_subs.values())
            and ri.matched_peers(self, self.topic["consensus"], self.pub_consensus) >= readers
        ):
            self.pub_fault.publish(String(data=ri.tag(self.run.run_id or 0, "ready")))
            self.ready_timer.cancel()

    def _start_joining(self, now):
        """A started agent in a running swarm (parameter incarnation > 0): its clock starts now (ns),
        and it knows nobody until its neighbours' rows tell it the members (blf_core.protocol.membership)."""
        self.rt, self.schedule = an.agent_side(
            self.scn, self.agent, start_ns=now, incarnation=self.incarnation, latest=self.latest_topology
        )
        self.due, self.fire = self.schedule.next()
        self.get_logger().info(
            f"agent {self.aid}: joining the running swarm at t = {now / NS:.3f} s (start {self.incarnation})"
        )

    def on_swarm_status(self, m):
        """The simulator's clock (SwarmStatus epoch_ns, rtf) onto this agent's steady clock (kept
        until the run id is known, for an agent that adopts it from its first state)."""
        if m.epoch_ns <= 0:
            return
        if self.run.run_id is None:
            self.early_clock = m
            return
        if not self.run.ours(m.run_id, self.topic["swarm_status"]):
            return
        self.epoch_ns = int(m.epoch_ns) - (time.time_ns() - time.monotonic_ns())
        self.rtf = float(m.rtf) if m.rtf > 0 else self.rtf

    def sim_now_ns(self):
        """The simulated time (ns) of this agent's clock now (its epoch known)."""
        return int((time.monotonic_ns() - self.epoch_ns) * self.rtf)

    def next_tick_ns(self):
        """Steady ns at which the next tick is due, or None (no epoch, no run id or no schedule yet)."""
        if self.rt is None or self.run.run_id is None:
            return None
        if self.epoch_ns is None:
            if self.early_clock is None:
                return None
            m, self.early_clock = self.early_clock, None
            self.on_swarm_status(m)
            if self.epoch_ns is None:
                return None
        state_ns = self.rt.state_ns
        if state_ns is None or self.fire > state_ns + self.hold_ns:
            return None  # held: the next state moves it on
        wait = 0 if state_ns >= self.fire - self.fire % self.dt_ns else self.state_wait_ns
        return self.epoch_ns + int((self.fire + wait) / self.rtf)  # a state arriving meanwhile ends the wait

    def on_tick_due(self):
        """A tick of this agent's timer once its clock has passed its next firing time and its
        period's state is here (or STATE_WAIT passed); the ticks its clock passed meanwhile (a
        process held up) are missed, up to the hold (CLOCK_HOLD_NS)."""
        now = max(min(self.sim_now_ns(), self.rt.state_ns + self.hold_ns), self.fire)
        self.tick(now, self.due)
        self.due, self.fire = self.schedule.next()
        while self.fire <= now:
            self.missed += 1
            self.due, self.fire = self.schedule.next()

    def _tell_events(self, events):
        """Log the membership *events* (t_ns, what, dict) and send them to the simulator."""
        run = self.run.run_id
        for t_ev, what, d in events:
            self.get_logger().info(f"agent {self.aid}: membership: {what} at t = {t_ev / NS:.3f} s: {d}")
            self.pub_fault.publish(
                String(data=ri.tag(run or 0, ri.MEMBERSHIP_EVENT + json.dumps({"t_ns": int(t_ev), "event": what, **d})))
            )

    def tick(self, now, due):
        """Publish the consensus row of the tick at *now* (ns), then the control from the newest
        messages held (blf_core.protocol.asynchronous.AsyncAgent)."""
        profile_mark()
        rt, run = self.rt, self.run.run_id
        if rt.state_ns is not None and rt.state_ns > now:
            now = rt.state_ns  # a state stamped after this clock's time: the time is at least that
        seen = len(rt.events)
        try:
            row = rt.publish(now)
        except an.JoinRefused as exc:
            self._tell_events(rt.events[seen:])  # (what led to it: a stall, being marked out)
            self.pub_fault.publish(String(data=ri.tag(run or 0, str(exc))))
            self.finish(1, str(exc))
        self._tell_events(rt.events[seen:])
        if rt.mem.topology_version != self.subscribed_version:
            self._sync_subscriptions()  # a change taken: the dropped neighbours' topics go
        topo, epochs = rt.membership_key()
        if row is not None:
            vals = row[kn.M_E1 : kn.M_E1 + self.wire.size]
            self.pub_consensus.publish(
                self.wire.encode(
                    0.0,
                    rt.count,
                    self.aid,
                    vals,
                    run_id=run,
                    stamp_ns=rt.state_ns,
                    ints=epochs,  # the time its errors are of
                    topology_version=topo,
                )
            )
        try:
            res = rt.control(now)
        except RunStopped as exc:
            self.fail(str(exc))
        if res is None:
            return
        u, D, st = res
        timing = [rt.state_ns / NS, (now - due) / NS, st["nbr_age_max"], st["nbr_age_mean"], st["stale"]]
        self.pub_control.publish(
            self.control_wire.encode(
                0.0,
                rt.count - 1,
                self.aid,
                bw.control_values(u, D, timing),
                D[kn.D_SAT] != 0,
                run_id=run,
                stamp_ns=now,
                ints=epochs,
            )
        )

    # -------------------------------------------------------------- lockstep
