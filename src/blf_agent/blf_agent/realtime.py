"""The agent node's real-time side (``timing.mode realtime``): the asynchronous protocol
(blf_core.protocol.asynchronous) on this agent's own timer over /clock, the neighbour
subscriptions that follow the membership and the topology, and the start of a restarted agent
that joins a running swarm.

:class:`RealtimeAgent` is a part of :class:`blf_agent.agent_node.AgentNode` (a mixin): the
node's parameters, topics and lockstep stay there; what only real time does is here.
"""

import json
import time

from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from blf_core import kernels as kn
from blf_core.errors import ConfigError, RunStopped
from blf_core.protocol import asynchronous as an
from blf_core.scenario.timing import NS, periods_ns
from blf_swarm_msgs.msg import ConsensusState

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.executor import entities_changed
from blf_ros.runtime import profile_mark, wall_timer


class RealtimeAgent:
    """The real-time methods of AgentNode (they use its attributes: scn, agent, wire, ...)."""

    def _start_realtime(self, scn):
        """Real-time mode: the asynchronous protocol (blf_core.protocol.asynchronous.AsyncAgent) driven by this
        agent's own timer on the simulated time of /clock, with the clock phase, jitter and skew the
        offline engine draws for the same seed."""
        self.dt_ns = periods_ns(scn.timing, scn.dt)[0]
        self.rt = self.schedule = None
        if not self.incarnation:
            self.rt, self.schedule = an.agent_side(scn, self.agent)
            self.due, self.fire = self.schedule.next()
        self.last_clock = None  # steady time the latest /clock arrived
        self.created = time.monotonic()
        self.missed = 0  # ticks that came due while an earlier one was still late
        self.create_subscription(Clock, "/clock", self.on_clock, ri.CLOCK_QOS)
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

    def on_clock(self, msg):
        """A tick of this agent's timer whenever the simulated time passes its next firing time."""
        now = msg.clock.sec * NS + msg.clock.nanosec
        self.last_clock = time.monotonic()
        if self.run.run_id is None or self.rt is None or now < self.fire:
            return
        self.tick(now, self.due)
        self.due, self.fire = self.schedule.next()
        while self.fire <= now:  # the clock jumped over later ticks: they are missed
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
            now = rt.state_ns  # a state stamped after the last /clock seen: the time is at least that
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
