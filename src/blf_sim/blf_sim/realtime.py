"""The simulator node's real-time side (``timing.mode realtime``): the plant on its own timer over
blf_core.engine.plant.AsyncPlant, every agent's newest control held, /clock in simulated time,
the membership and topology events of a running swarm.

:class:`RealtimeSim` is a part of :class:`blf_sim.sim_node.SimNode` (a mixin): the node's
parameters, topics, record and lockstep stay there; what only real time does is here.
"""

import json
import os
import time

import numpy as np
from std_msgs.msg import String

from blf_core import kernels
from blf_core.errors import RunStopped
from blf_core.protocol import membership as mb
from blf_core.protocol import asynchronous as an
from blf_core.scenario.timing import NS, periods_ns
from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.runtime import profile_mark, wall_timer
from blf_swarm_msgs.msg import TopologyChange


class RealtimeSim:
    """The real-time methods of SimNode (they use its attributes: scn, ap, rec, topics, ...)."""

    def _init_realtime(self):
        """Real-time mode (timing.mode realtime): the plant on its own timer, each agent's newest
        control held with its fallback: blf_core.engine.plant.AsyncPlant, made in __init__)."""
        tm = self.scn.timing
        self.rtf = tm.rtf
        self.slip_ns = 0  # simulated time given up against the wall clock (overruns)
        self.announced_slip_ns = 0  # the slip of the last announced epoch (SwarmStatus.epoch_ns)
        self.announce_after = 0.0  # monotonic s before which no slip is announced again
        self.overruns = 0
        # behind the wall clock by more than this, the simulator itself stalled: catching up would
        # integrate that long on held controls, which every agent would take for its own silence
        # (the agents' own stall rule)
        _, _, period_ns = periods_ns(tm, self.scn.dt)
        self.stall_ns = an.stall_threshold_ns(period_ns, tm.leave_after * NS)
        self.stalls = 0
        self.callbacks = 0
        self.last_tick = {}
        self.ready = set()  # agents that said READY: nobody waits once the clock runs
        self.Drow = np.zeros(kernels.D_LEN)
        self.control_wire = bw.control_wire(len(self.ids))
        # who is in the swarm (the epochs the controls carry), the fault schedule carried out by the
        # launcher (kill, start: written to the file descriptor BLF_FAULT_FD at their simulated time)
        self.swarm = self.ap.swarm
        self.faults = [(round(t * NS), kind, a) for kind, a, t in tm.faults]
        fd = os.environ.get("BLF_FAULT_FD")
        self.fault_fd = int(fd) if fd and fd.isdigit() else None
        if any(kind != "graph" for _, kind, _ in self.faults) and self.fault_fd is None:
            self.get_logger().warning(
                "simulator: timing.faults given but no launcher to carry them out "
                "(BLF_FAULT_FD unset): they are recorded only"
            )
        # run-time topology changes: scheduled ("graph FILE@T") or by the parameter topology_file
        self.pub_topology = self.create_publisher(String, self.topics.topology, ri.STATUS_QOS)
        self.topologies_published = 0
        self.pub_swarm_topology = self.create_publisher(TopologyChange, self.topics.swarm_topology, ri.STATUS_QOS)
        self.swarm_topologies_published = 0
        # made now, started at the run's start (the executor sees only entities made before its first spin)
        self.physics_timer = wall_timer(self, max(self.ap.h / self.rtf, self.MIN_PERIOD), self.on_physics)
        self.physics_timer.cancel()

    @property
    def t_ns(self):
        return self.ap.t_ns

    def clock_epoch(self):
        """SwarmStatus's clock fields: the system time (ns) of simulated t = 0 (the wall clock's start
        and the slip so far) and the rtf, from which an agent on its own clock reads the simulated
        time; before the start, none (0)."""
        if self.wall0 is None:
            return {"epoch_ns": 0, "rtf": float(self.rtf)}
        m0 = self.wall0 + self.slip_ns / NS / self.rtf  # monotonic s of simulated t = 0
        self.announced_slip_ns = self.slip_ns
        return {"epoch_ns": int(time.time_ns() - time.monotonic_ns() + m0 * NS), "rtf": float(self.rtf)}

    def announce_slip(self):
        """After the simulated time slipped against the wall clock by more than SLIP_ANNOUNCE_NS since
        the last announcement, announce the new epoch (every agent's clock follows it), at most every
        SLIP_ANNOUNCE_PERIOD s of wall time."""
        now = time.monotonic()
        if self.slip_ns - self.announced_slip_ns > self.SLIP_ANNOUNCE_NS and now >= self.announce_after:
            self.announce_after = now + self.SLIP_ANNOUNCE_PERIOD
            self.publish_swarm_status()

    def sim_now_ns(self):
        """The simulated time the wall clock asks for now (rtf, minus the slip)."""
        return int((time.monotonic() - self.wall0) * self.rtf * NS) - self.slip_ns

    def rt_start(self):
        profile_mark()
        try:
            self.ap.begin()
            self.publish_states(0)
            self.ap.observe()
            self.mission_row(0)
        except RunStopped as exc:
            self.stop(str(exc))
        self.pub_clock.publish(bw.clock_cdr(0.0))
        self.clocks_published += 1
        self.physics_timer.reset()

    def on_physics(self):
        if self.done:
            return
        self.callbacks += 1
        target = self.sim_now_ns()
        if target - self.t_ns > self.stall_ns:
            # the simulator did not run (stalled, paused, starved): its simulated time resumes
            # where it stopped, as a suspended machine's would; the rest is given up as slip
            self.slip_ns += target - self.t_ns - self.ap.h_ns
            target = self.t_ns + self.ap.h_ns
            self.stalls += 1
        n = 0
        try:
            self.ap.check_present()
            while self.t_ns + self.ap.h_ns <= target:
                if n == self.MAX_BATCH:
                    self.slip_ns += target - self.t_ns
                    self.overruns += 1
                    break
                self.rt_step()
                n += 1
        except RunStopped as exc:
            self.stop(str(exc))
        if n:
            self.pub_clock.publish(bw.clock_cdr(self.ap.tb.seconds(self.t_ns)))
            self.clocks_published += 1
        if self.slip_ns != self.announced_slip_ns and not self.done:
            self.announce_slip()

    def rt_step(self):
        """One physics step of the asynchronous plant (blf_core.engine.plant.AsyncPlant.step: held
        controls, the row recorded at multiples of dt); then the faults due, the topology changes due,
        and at a row the states published."""
        ap = self.ap
        if ap.step() == self.K:
            self.finish()
        while self.faults and self.faults[0][0] <= ap.t_ns:
            self.carry_out(*self.faults.pop(0))
        if self.swarm.accepted:
            ap.switch(ap.t_ns)
        k = ap.row
        if k is not None:
            ap.begin()
            self.publish_states(k)
            ap.observe()  # the true margins of x_k, as the lockstep: after publishing
            self.mission_row(k)
            self.publish_progress(k, ap.held.D)

    def carry_out(self, t_ns, kind, a):
        """A scheduled fault at its simulated time: told to the launcher, which kills or starts the
        agent's process; recorded (metrics.json membership). A topology change is asked for here."""
        if kind == "graph":
            self.ask_topology(self.scn.topology_changes[a], a)
            return
        self.ap.fault(t_ns, kind, a)
        self.get_logger().info(f"simulator: fault schedule: {kind} agent {a} at t = {t_ns / NS:.3f} s")
        if self.fault_fd is not None:
            try:
                os.write(self.fault_fd, f"{kind} {a} {t_ns}\n".encode())
            except OSError as exc:
                self.get_logger().error(f"simulator: cannot tell the launcher to {kind} agent {a}: {exc}")

    def ask_topology(self, graph, source):
        """Judge a topology change now (blf_core.protocol.asynchronous.SwarmLog.ask_topology, with the plant's
        true errors); announce an accepted one to the agents. Returns the reason of a refusal, or ''."""
        version, at = self.swarm.ask_topology(self.t_ns, graph, source, self.plant.x)
        self.publish_topology_change(graph, source, version, at)
        if version is None:
            self.get_logger().warning(
                f"simulator: topology change {source} at t = {self.t_ns / NS:.3f} s refused: {at}"
            )
            return at
        payload = mb.topology_payload(graph, version, at, source)
        self.pub_topology.publish(String(data=ri.tag(self.run.run_id, json.dumps(payload))))
        self.topologies_published += 1
        self.get_logger().info(
            f"simulator: topology change {source} accepted at t = {self.t_ns / NS:.3f} s: version "
            f"{version} from t = {at / NS:.3f} s, edges {graph.to_dict()['edges']}"
        )
        return ""

    def publish_topology_change(self, graph, source, version, at):
        """The typed twin of a judged change (blf_swarm_msgs/TopologyChange): *version* None is a
        refusal, *at* then its reason (else the time it takes effect, ns)."""
        d = graph.to_dict()
        m = TopologyChange(
            run_id=self.run.run_id,
            source=str(source),
            t_asked=self.t_ns / NS,
            accepted=version is not None,
            reason="" if version is not None else str(at),
            version=int(version or 0),
            t_effective=at / NS if version is not None else 0.0,
            agent_ids=[int(a) for a in d["agent_ids"]],
            edges=[int(a) for a in d["edges"]],
            weights=[float(w) for w in d["weights"]],
        )
        self.pub_swarm_topology.publish(m)
        self.swarm_topologies_published += 1

    def rt_control(self, a, tick_ns, v, sat):
        """An agent's control arrives: held from the next physics step on, and its tick logged. A
        tick stamped past the wall clock's simulated time (an agent that ticked on while this
        simulator stalled, before the new epoch reached it) counts as made now."""
        if a not in self.index:
            return
        tick_ns = min(tick_ns, self.sim_now_ns())
        u, d, tv = bw.control_parts(v)
        self.Drow[bw.CONTROL_D] = d
        self.Drow[kernels.D_SAT] = 1.0 if sat else 0.0
        state_ns = int(round(tv[0] * NS))
        self.controls_received[a] += 1  # every one of the run (the MCAP count), held or not
        if not self.ap.deliver(a, tick_ns, u, self.Drow):
            return
        prev = self.last_tick.get(a)
        self.last_tick[a] = tick_ns
        arrival = max(self.sim_now_ns(), tick_ns)
        stats = {
            "h": (tick_ns - prev) / NS if prev is not None else float("nan"),
            "state_age": (tick_ns - state_ns) / NS,
            "nbr_age_max": tv[2],
            "nbr_age_mean": tv[3],
            "stale": tv[4],
        }
        self.ap.ticks.add(a, self.ap.tb.seconds(tick_ns), tv[1], stats, (arrival - state_ns) / NS)

    def rt_summary(self, wall):
        """metrics.json ``timing`` of a real-time run: the achieved rtf, overruns (a catch-up cut at
        MAX_BATCH steps), stalls (the simulator behind by more than stall_ns: resumed without a
        catch-up), the simulated time given up by both (slip_s), and per agent the tick statistics
        (TickLog.summary) with the fallback steps."""
        tm, ap = self.scn.timing, self.ap
        sim = self.t_ns / NS
        return ap.timing_metrics(
            "realtime",
            sim,
            ap.fallback_metrics(),
            rtf_asked=self.rtf,
            rtf_achieved=sim / wall if wall else None,
            overruns=self.overruns,
            stalls=self.stalls,
            slip_s=self.slip_ns / NS,
            physics_callbacks=self.callbacks,
            qos=tm.qos,
        )
