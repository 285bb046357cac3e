"""Simulator node: integrates every quadcopter (eqs. 6-8) in lockstep with the agents.

Step k: publish every agent's state k; wait for every agent's control k; record
the row; integrate one RK4 step; k + 1. In real time (``timing.mode realtime``) the
plant runs on its own timer instead, each agent's newest control held (blf_sim.realtime):
the plant side is blf_core.engine.plant.AsyncPlant, the offline asynchronous engine's.
Also publishes ``/clock``, the RViz topics (blf_sim.viz), and at the end the run record
(the same files as ``blf-run``; a partial one marked incomplete when stopped). Topic
names: ``blf_ros.interface``.

    ros2 run blf_sim sim --ros-args -p scenario:=s1_distributed -p out_dir:=runs/x \\
        --params-file config/topology_path3.yaml

Frame: poses and markers are in ``world``, the paper's inertial frame of eqs.
(6)-(8) unchanged: x, y horizontal, z up (gravity is -g along z in (8)),
right-handed, i.e. REP 103's ENU convention.

Exit codes: 0 completed, 1 stopped (fault, timeout, barrier, signal) with the
partial record written, 2 bad parameters.
"""

import json
import os
import pathlib
import sys
import time

import numpy as np
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.executor import make_executor
from blf_core.model.plan import Plan
from blf_sim.mission_side import MissionSim
from blf_ros.runtime import Finished, RCLError, cancel_hang_dump, exit_guard, hang_dump, launcher_gone, linger
from blf_ros.runtime import node_arguments, profiled, wall_timer
from blf_core.engine.plant import AsyncPlant
from blf_core.model.dynamics import Plant
from blf_core.control import checker
from blf_core import kernels
from blf_core.scenario.timing import NS
from blf_core.protocol.stepping import StepSequence
from blf_core.protocol.lockstep import Offer, PlantLockstep
from blf_core.limits import LAUNCH_TIMEOUTS
from blf_core.record.store import FLUSH_INTERVAL, Recorder
from blf_core.errors import EXIT_LOST, SWARM_LOST, BlfError, ConfigError, RunStopped
from blf_sim.realtime import RealtimeSim
from blf_sim.viz import Viz
from blf_swarm_msgs.msg import AgentControl, AgentState, SwarmStatus


READY = "ready"
"""What a real-time agent says on its fault topic once it hears every neighbour's consensus
publisher: in real time nobody waits after the start, so the start waits for the links."""

SIM_TIMEOUT_FACTOR = 1.5
"""The simulator waits this many step timeouts: an agent that waits for a silent neighbour
times out first and names it (on its fault topic), which the simulator cannot."""

RECORDER_WAIT_FACTOR = 0.5
"""The simulator holds a step for a silent MCAP recorder at most this many step timeouts. The
agents wait one step timeout for their next state, counted from their last control: a longer
hold would time them out (and stop the run) in the same instant the simulator gives up on the
recorder."""


class SimNode(MissionSim, RealtimeSim, Node):
    """The simulator: ROS I/O over the plant (Plant and StepSequence in the lockstep, AsyncPlant in
    real time: blf_sim.realtime), the lockstep's step protocol, the record, the RViz topics."""

    def __init__(self):
        super().__init__("blf_sim", start_parameter_services=ri.param_services(simulator=True))
        scn, self.timeout, depth, run_id = ri.declare_run_parameters(self)
        self.run = ri.RunIdentity(self, run_id or ri.new_run_id())
        self._declare_parameters()
        ri.refuse_undeclared(self)
        self._refuse_bad_start(scn)
        self.startup_timeout = float(self.get_parameter("startup_timeout").value)
        self.viz_every = int(self.get_parameter("viz_every").value)
        self.wait_for_recorder = bool(self.get_parameter("wait_for_recorder").value)
        self.window = int(self.get_parameter("recorder_window").value) or max(1, depth // 2)
        if self.wait_for_recorder and self.window >= depth:
            raise ConfigError(
                f"parameter recorder_window: {self.window} must be below qos_depth {depth} (a writer could drop a "
                "message before the recorder holds it)"
            )
        self.recorded = -1  # the recorder holds every lockstep message of steps <= this
        self.pending = None  # (step, since): the next step waits for the recorder
        self.recorder_waits = 0  # steps held back for the recorder (metrics.json)
        self.scn = scn
        scn.trajectory = Plan(scn.trajectory)  # version 0 is the trajectory bit for bit; a mission changes it
        self.ids = list(scn.graph.agent_ids)
        # what this run published and received (metrics.json "published"): counted by kind, named at the end
        self.states_published = 0  # publish_states calls: one state per agent each
        self.clocks_published = 0
        self.statuses_published = 0
        self.controls_received = dict.fromkeys(self.ids, 0)
        self.faults_received = dict.fromkeys(self.ids, 0)
        self.K, self.dt = scn.steps, scn.dt
        self.realtime = scn.timing.mode == "realtime"
        # written as the run goes: a killed simulator leaves its rows. In real time each row as it
        # comes: formatting a second's rows at once blocked the plant's timer for 35 ms (N = 3) to
        # 130 ms (N = 10) once a second, a step in the clock every agent ticks on
        self.rec = Recorder(
            scn,
            self.out_dir,
            flush_interval=0.0 if self.realtime else FLUSH_INTERVAL,
            head={"engine": "ros", "run_id": self.run.run_id},
        )
        if self.realtime:  # the plant side of the asynchronous protocol, as the offline engine's
            self.ap = AsyncPlant(scn, self.rec)
            self.plant, self.seq = self.ap.plant, self.ap.seq
        else:
            self.plant = Plant(scn.x0, scn.params, scn.ground)
            self.seq = StepSequence(scn, self.plant, self.rec)
        kernels.warm_up()  # load the compiled kernels before the agents connect (not in step 0)
        self.D = np.zeros((len(scn.graph.agent_ids), kernels.D_LEN))  # diagnostics of the current step
        self.U = np.zeros((len(scn.graph.agent_ids), 4))  # controls of the current step
        self.index = {a: i for i, a in enumerate(scn.graph.agent_ids)}
        self.lockstep = PlantLockstep(self.ids, self.K)
        self.topics = tp = ri.SwarmTopics(scn.graph, self.get_namespace())
        qos = ri.link_qos(scn.timing, depth)
        self.pub_state = {a: self.create_publisher(AgentState, tp.agent(a, "state"), qos) for a in self.ids}
        self.viz = Viz(self, tp, scn.graph, depth, self.get_parameter("trail_length").value)
        self.pub_clock = self.create_publisher(Clock, "/clock", depth)
        self.pub_status = self.create_publisher(String, tp.status, ri.STATUS_QOS)
        self.pub_swarm_status = self.create_publisher(SwarmStatus, tp.swarm_status, ri.STATUS_QOS)
        self.swarm_state, self.swarm_statuses_published = ("starting", ""), 0
        # the viz topics and /clock with the lockstep's depth: the recorder may lag that far (recorder_window)
        self._subscribe(tp, depth)
        self._init_mission(scn, tp)
        self.t_start = time.monotonic()
        self.wall0 = None
        self.next_report = 0
        self.done = False
        self.add_on_set_parameters_callback(self.on_set_parameters)
        if self.realtime:
            self._init_realtime()
        wall_timer(self, 0.05, self.on_timer)
        self.get_logger().info(
            f"simulator: run id {self.run.run_id}, {len(self.ids)} agents {self.ids}, {self.K} "
            f"steps of {self.dt} s, topics {tp.agent(self.ids[0], 'state')} ..., record -> "
            f"{self.out_dir}"
        )

    def _refuse_bad_start(self, scn):
        """ConfigError for a topology_file set at the start, a missing out_dir or a t = 0 barrier
        that fails, an out_dir that holds a run record (both unless force); keeps the t = 0 checks
        (self.conds) for the record."""
        if self.get_parameter("topology_file").value:
            raise ConfigError(
                "parameter topology_file: a change of the running swarm's graph, so empty at the start "
                f"(got {self.get_parameter('topology_file').value!r}); the run's topology is the "
                "topology.* parameters (--params-file)"
            )
        self.out_dir = self.get_parameter("out_dir").value
        if not self.out_dir:
            raise ConfigError("parameter out_dir: not set (-p out_dir:=runs/NAME)")
        held = [f for f in ("metrics.json", "timeseries.csv") if (pathlib.Path(self.out_dir) / f).exists()]
        if held and not self.get_parameter("force").value:
            raise ConfigError(
                f"parameter out_dir: {self.out_dir} holds a run record ({', '.join(held)}): give a new folder, "
                "or -p force:=true to replace it"
            )
        self.conds = checker.check(scn)  # the t = 0 barriers: refused here, recorded at the end
        fail = checker.first_failure(self.conds)
        if fail and not self.get_parameter("force").value:
            raise ConfigError(f"refusing to run: {fail} (blf-check shows every barrier; -p force:=true runs anyway)")

    def _subscribe(self, tp, depth):
        """The agents' controls and faults, and the recorder's readiness and progress when the
        simulator waits for it."""
        scn = self.scn
        self.recorder_ready = False
        if self.wait_for_recorder:
            self.create_subscription(String, tp.recorder, lambda m: self.on_recorder(m, tp.recorder), ri.STATUS_QOS)
            self.create_subscription(String, tp.progress, lambda m: self.on_recorder(m, tp.progress), ri.PROGRESS_QOS)
        for a in self.ids:
            self.create_subscription(
                AgentControl,
                tp.agent(a, "control"),
                self.on_control,
                ri.link_qos(scn.timing, depth, reader=True),
                raw=True,
            )
            self.create_subscription(String, tp.agent(a, "fault"), lambda m, a=a: self.on_fault(m, a), ri.STATUS_QOS)

    def _declare_parameters(self):
        """The simulator's own parameters (the run's, shared with the agents: blf_ros.interface)."""
        self.declare_parameter("out_dir", "", ri.describe("directory of the run record"))
        self.declare_parameter(
            "startup_timeout",
            60.0,
            ri.describe("s to wait for every agent to connect", *LAUNCH_TIMEOUTS["startup_timeout"]),
        )
        self.declare_parameter(
            "wait_for_recorder", False, ri.describe("start only once the MCAP recorder (blf_bag) is subscribed too")
        )
        self.declare_parameter(
            "viz_every", 10, ri.describe("publish poses and markers every this many steps", imin=1, imax=10**9)
        )
        self.declare_parameter("force", False, ri.describe("start even if a barrier is violated at t = 0"))
        self._declare_mission_parameter()
        self.declare_parameter(
            "recorder_window",
            0,
            ri.describe(
                "with wait_for_recorder: steps the simulator may run ahead of the last step the MCAP recorder holds "
                "completely (0: qos_depth / 2; it must stay below qos_depth, or a writer may drop a message before "
                "the recorder has it)",
                imin=0,
                imax=10**6,
            ),
        )
        self.declare_parameter(
            "trail_length",
            1000,
            ri.describe("poses in each agent's nav_msgs/Path trail (one every viz_every steps)", imin=1, imax=10**6),
        )
        self.declare_parameter(
            "topology_file",
            "",
            ri.describe(
                "real time: set it on the running swarm (ros2 param set /blf_sim topology_file FILE) to change "
                "the graph: FILE is a topology YAML as topology: takes; refused with the reason if it is not "
                "connected over the members or starts outside an a_e barrier "
                "(blf_core.protocol.membership.judge_change); empty at the start",
                read_only=False,
            ),
        )

    # -------------------------------------------------------------- start-up
    def _missing_agents(self):
        missing = []
        for a in self.swarm.initial if self.realtime else self.ids:
            if (
                (
                    ri.matched_peers(self, self.topics.agent(a, "state"), self.pub_state[a]) < 1
                    if self.realtime
                    else self.pub_state[a].get_subscription_count() < 1
                )
                or self.count_publishers(self.topics.agent(a, "control")) < 1
                or (self.realtime and a not in self.ready)
            ):
                missing.append(a)
        # real time: each agent ticks on its own clock from the epoch of /swarm/status; one matched
        # late gets it late (transient local) and its neighbours find it silent meanwhile
        if self.realtime and ri.matched_peers(
            self, self.topics.swarm_status, self.pub_swarm_status, counts=lambda name: name.startswith("blf_agent_")
        ) < len(self.swarm.initial):
            missing.append("/swarm/status readers")
        if self.wait_for_recorder:
            # the recorder must be matched on the volatile topics too, or their first messages are lost
            volatile = [self.pub_clock, self.pub_swarm_status, *self.viz.volatile()]
            # and it must have matched every agent's lockstep publishers (it says so itself)
            if (
                not self.recorder_ready
                or self.pub_status.get_subscription_count() < len(self.ids) + 1
                or any(p.get_subscription_count() < 1 for p in volatile)
            ):
                missing.append("recorder")
        return missing

    def on_timer(self):
        if self.done:
            return
        gone = launcher_gone()
        if gone:
            self.stop(f"simulator: stopped at step {self.step}: {gone}")
        now = time.monotonic()
        if not self.lockstep.started:
            missing = self._missing_agents()
            if not missing:
                self.get_logger().info("simulator: every agent connected; starting")
                self.wall0 = now  # simulated t = 0 (real time: the epoch the running status announces)
                self.publish_status("running")
                self.lockstep.start()
                if self.realtime:
                    self.rt_start()
                else:
                    self.start_step(0)
            elif now - self.t_start > self.startup_timeout:
                self.stop(
                    f"simulator: timed out after {self.startup_timeout} s at start-up waiting for agent(s) "
                    f"{missing} to connect"
                )
            return
        if self.realtime:
            return  # real time waits for nobody: there is nothing overdue
        if self.pending is not None:
            wait = self.timeout * RECORDER_WAIT_FACTOR
            if now - self.pending[1] > wait:
                self.get_logger().warning(
                    f"simulator: the MCAP recorder holds nothing past step {self.recorded} after {wait:g} s: "
                    "the run goes on without waiting for it (run.mcap will miss messages)"
                )
                self.wait_for_recorder = False
                self.start_step(self.pending[0])
            return
        late = self.mission_overdue(now, self.timeout * SIM_TIMEOUT_FACTOR)
        if late is not None:
            self.stop(late)
            return
        what = self.lockstep.overdue(self.timeout * SIM_TIMEOUT_FACTOR)
        if what is not None:
            self.stop(
                f"simulator: timed out after {self.timeout * SIM_TIMEOUT_FACTOR:g} s at step {self.step} "
                f"waiting for {what}"
            )

    # -------------------------------------------------------------- lockstep
    @property
    def step(self):
        return self.ap.p // self.ap.per_row if self.realtime else self.lockstep.step

    def start_step(self, k):
        """Check state k, publish it, compute its true margins; or, while the MCAP recorder is
        more than recorder_window steps behind, leave that to when it has caught up."""
        if self.wait_for_recorder and k - self.recorded > self.window:
            if self.pending is None:
                self.pending = (k, time.monotonic())
                self.recorder_waits += 1
            return
        self.pending = None
        if not self.mission_gate(k):
            return  # on_plan_ack starts the step once every agent holds the plan's newest version
        try:
            self.seq.begin(k)
            # the agents start on step k while the true margins of k (recorded with that
            # step; off the critical path of the lockstep) are computed here
            self.publish_states(k)
            self.lockstep.progressed()  # the agents' time to answer starts now (not at take())
            self.twin_catch_up()  # the mission twin's step k - 1, while the agents compute step k
            self.seq.observe(k)
        except RunStopped as exc:
            self.stop(str(exc))

    def publish_states(self, k):
        """Every agent's state of row k (t = k dt), and in the lockstep /clock (real time publishes it
        per physics callback); poses and markers every viz_every rows; a progress line every K / 50."""
        x, t, run = self.plant.x, k * self.dt, self.run.run_id
        for i, a in enumerate(self.ids):
            self.pub_state[a].publish(bw.STATE_WIRE.encode(t, k, a, x[i], run_id=run))
        self.states_published += 1
        if not self.realtime:
            self.pub_clock.publish(bw.clock_cdr(t))
            self.clocks_published += 1
        if k % self.viz_every == 0:
            self.viz.publish(t, self.plant.x, self.seq.desired[0])
        if k >= self.next_report:
            wall = time.monotonic() - self.wall0
            speed = (
                f"real-time factor {t / wall if wall else 0:.2f}"
                if self.realtime
                else f"{k / wall if k else 0.0:.0f} steps/s"
            )
            print(f"progress: step {k}/{self.K} t = {t:.2f} s ({speed})", flush=True)
            self.next_report = k + max(1, self.K // 50)

    def on_control(self, data):
        if self.done:
            return
        k, a, v, sat, run = (self.control_wire if self.realtime else bw.CONTROL_WIRE).decode(data)
        if run != self.run.run_id:
            self.run.ours(run, self.topics.agent(a, "control") if a in self.index else f"agent {a}'s control", k)
            return
        if self.realtime:
            epochs, _ = self.control_wire.int_fields(data)
            if len(epochs) == len(self.ids) and self.ap.merge(self.t_ns, epochs):
                self.publish_swarm_status()
                self.get_logger().info(
                    f"simulator: members {self.swarm.mem.members()} at t = {self.t_ns / NS:.3f} s "
                    f"(components {[list(v.members) for v in self.seq.views]})"
                )
            self.rt_control(a, self.control_wire.stamp_ns(data), v, sat)
            return
        offer = self.lockstep.offer_control(k, a, (v, sat))
        if offer is Offer.ACCEPTED:
            self.controls_received[a] += 1
        if offer is not Offer.ACCEPTED or not self.lockstep.complete():
            return
        k, controls = self.lockstep.take()
        for i, (v, sat) in enumerate(controls):
            self.U[i], self.D[i, bw.CONTROL_D], _ = bw.control_parts(v)
            self.D[i, kernels.D_SAT] = 1.0 if sat else 0.0
        try:
            U, D = self.mission_controls(k, self.U, self.D)
            self.seq.record(k, U, D)
            self.publish_progress(k, D)
            if k == self.K:
                self.finish()
            self.seq.advance(U)
        except RunStopped as exc:
            self.stop(str(exc))
        self.start_step(k + 1)

    def publish_status(self, text):
        self.pub_status.publish(String(data=ri.tag(self.run.run_id, text)))
        self.statuses_published += 1
        state, _, reason = text.partition(": ")
        self.swarm_state = (state, reason)
        self.publish_swarm_status()

    def publish_swarm_status(self):
        """The typed status (blf_swarm_msgs/SwarmStatus): the last state, the step, the plan's
        version, the members."""
        state, reason = self.swarm_state
        members = self.swarm.mem.members() if self.realtime else self.ids
        k = min(self.step if self.step is not None else 0, self.K)  # None before the start, K + 1 after the end
        self.pub_swarm_status.publish(
            SwarmStatus(
                run_id=self.run.run_id,
                state=state,
                reason=reason,
                step=max(int(k), 0),
                t=float(k * self.dt),
                plan_version=int(self.scn.trajectory.version),
                members=[int(a) for a in members],
                **(self.clock_epoch() if self.realtime else {}),
            )
        )
        self.swarm_statuses_published += 1

    def on_recorder(self, m, topic):
        run, text = ri.untag(m.data)
        # run 0: a recorder started without a run id, which records whatever runs (it is ours too)
        if run == 0 or self.run.ours(run, topic):
            self.recorder_ready = self.recorder_ready or text == "ready"
            if text.startswith("recorded "):
                self.recorded = max(self.recorded, int(text.split()[1]))
                if self.pending is not None and self.pending[0] - self.recorded <= self.window:
                    self.start_step(self.pending[0])

    def on_fault(self, m, a):
        run, text = ri.untag(m.data)
        if text == READY and self.realtime:
            # a real-time agent has matched every neighbour's consensus publisher (run 0: it has no
            # run id yet; it takes the simulator's from the first state)
            if run == 0 or self.run.ours(run, self.topics.agent(a, "fault")):
                self.faults_received[a] += 1
                self.ready.add(a)
            return
        if not self.done and self.run.ours(run, self.topics.agent(a, "fault")):
            self.faults_received[a] += 1
            if self.realtime and text.startswith(ri.MEMBERSHIP_EVENT):
                try:
                    ev = json.loads(text[len(ri.MEMBERSHIP_EVENT) :])
                    self.swarm.event(a, ev.pop("t_ns") / NS, ev.pop("event"), ev)
                except (ValueError, KeyError, TypeError) as exc:
                    self.get_logger().warning(f"simulator: agent {a}: malformed membership event ({exc}): {text!r}")
                return
            if self.realtime and "join refused" in text:
                # a started agent that would join outside a barrier: it stays out, the swarm goes on
                self.swarm.refused(self.t_ns, a, text, self.get_logger().warning)
                return
            self.stop(text)

    # -------------------------------------------------------------- end
    def write(self, completed, reason):
        self.done = True
        wall = time.monotonic() - self.wall0 if self.wall0 else 0.0
        steps = max(self.rec.rows - 1, 0)
        extra = {
            "wall_time_s": wall,
            "real_time_factor": steps * self.dt / wall if wall else None,
            "steps_per_s": steps / wall if wall else None,
            "barrier_check_t0": checker.as_records(self.conds),
            "foreign_runs": self.run.foreign,  # engine and run_id: the Recorder's head
            "published": self.published_counts(),
            "recorder_waits": self.recorder_waits,
        }
        if self.plant.ground is not None:
            extra["ground"] = self.plant.ground_summary(self.rec.ids)
        self.mission_metrics(extra)
        if self.realtime:
            extra["timing"] = self.rt_summary(wall)
            memb = self.ap.membership_metrics(self.rec)
            if memb:
                extra["membership"] = memb
            self.ap.write_ticks(self.rec.out, self.get_logger().error)
        return self.rec.write(self.out_dir, completed, reason, extra)

    def published_counts(self):
        """Messages of this run on every recorded topic, as the simulator knows them: what it
        published, the controls and faults it received, and for each agent's consensus topic
        as many as its controls (an agent publishes consensus k before control k: a lower
        bound after a stop, exact for a completed run). The status count includes the
        final status, published after these metrics are written."""
        tp = self.topics
        out = {
            "/clock": self.clocks_published,
            tp.markers: self.viz.markers_published,
            tp.status: self.statuses_published + 1,
            tp.swarm_status: self.swarm_statuses_published + 1,
        }  # + 1: the final one
        for a in self.ids:
            out.update(
                {
                    tp.agent(a, "state"): self.states_published,
                    tp.agent(a, "pose"): self.viz.poses_published[a],
                    tp.agent(a, "odom"): self.viz.odom_published[a],
                    tp.agent(a, "control"): self.controls_received[a],
                    tp.agent(a, "fault"): self.faults_received[a],
                }
            )
            if not self.realtime:  # in real time a tick may publish consensus and no control
                out[tp.agent(a, "consensus")] = self.controls_received[a]
        if self.realtime:
            out[tp.topology] = self.topologies_published
            out[tp.swarm_topology] = self.swarm_topologies_published
        return dict(sorted(out.items()))

    def finish(self):
        m = self.write(True, None)
        if m.get("record_error"):  # the last rows did not fit on the disk
            self.publish_status(f"stopped: {m['record_error']}")
            raise Finished(1, f"run stopped: {m['record_error']}; partial record in {self.out_dir}")
        self.publish_status("completed")
        raise Finished(0, f"simulator: completed {self.K} steps; record in {self.out_dir}")

    def stop(self, reason):
        self.write(False, reason)
        self.publish_status(f"stopped: {reason}")
        code = EXIT_LOST if reason.startswith(SWARM_LOST) else 1
        raise Finished(code, f"run stopped: {reason}; partial record in {self.out_dir}")

    # -------------------------------------------------------------- real time
    MIN_PERIOD = 0.001
    """s of wall time between physics callbacks at least: above rtf = physics_step / MIN_PERIOD a
    callback integrates several steps and /clock advances by as many (the agents' ticks then
    fall on that coarser grid of simulated time)."""

    SLIP_ANNOUNCE_NS = 1_000_000
    """ns: a slip of the simulated time against the wall clock beyond this since the last announced
    epoch is announced (SwarmStatus.epoch_ns): the agents' own clocks follow it."""
    SLIP_ANNOUNCE_PERIOD = 0.1
    """s of wall time between two announcements of a slip at least."""

    MAX_BATCH = 200
    """Physics steps one timer callback may integrate to catch up; beyond, the simulated time
    slips against the wall clock (counted as an overrun; the achieved rtf shows it)."""

    def on_set_parameters(self, params):
        """``topology_file`` set on the running swarm: a topology change, judged now."""
        from rcl_interfaces.msg import SetParametersResult

        for p in params:
            if p.name != "topology_file":
                continue
            if not self.realtime:
                return SetParametersResult(
                    successful=False,
                    reason="topology_file: the lockstep runs on a fixed "
                    "graph; a run-time change needs timing.mode realtime",
                )
            if not isinstance(p.value, str) or not p.value:
                return SetParametersResult(
                    successful=False, reason="topology_file: expected the path of a topology YAML"
                )
            if not self.lockstep.started or self.done:
                return SetParametersResult(successful=False, reason="topology_file: the run is not running")
            try:
                g = self.scn.change_topology(p.value, os.getcwd(), where="topology_file")
                why = self.ask_topology(g, p.value)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            except Exception as exc:  # a request must not end the running swarm: refused, logged in full
                import traceback

                self.get_logger().error(f"topology_file {p.value}: {traceback.format_exc()}")
                why = f"could not be judged: {type(exc).__name__}: {exc}"
                return SetParametersResult(successful=False, reason=f"topology_file {p.value}: {why}")
            if why:
                return SetParametersResult(successful=False, reason=f"topology_file {p.value}: refused: {why}")
        return SetParametersResult(successful=True)


def main(args=None):
    argv = sys.argv if args is None else args
    ap, own = node_arguments(
        argv,
        "sim",
        "The simulator node of a blf swarm: integrates every quadcopter in "
        "lockstep with the agent nodes and writes the run record (exit 0 completed, 1 stopped, "
        "2 bad parameters).",
    )
    ap.parse_args(own)
    rclpy.init(args=argv)
    node = None
    code = 0
    ex = make_executor()
    try:
        node = SimNode()
        hang_dump(node)
        ex.add_node(node)
        ex.spin()
    except Finished as f:
        cancel_hang_dump()
        code = f.code
        (node.get_logger().info if code == 0 else node.get_logger().error)(str(f))
        print(str(f), flush=True)
        exit_guard(code, who="blf_sim")  # the record is written: the linger and shutdown below
        linger(ex)
    except (BlfError, ParameterException) as exc:
        print(f"blf_sim: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException, RCLError) as exc:
        if isinstance(exc, RCLError) and rclpy.ok():
            raise  # a real rcl failure, not a shutdown by a signal
        # (a SIGINT/SIGTERM that shuts the context down while a callback publishes surfaces
        # as RCLError "context is invalid" instead of ExternalShutdownException)
        cancel_hang_dump()
        code = 1
        if node is not None and not node.done:
            at = f"at step {node.step}" if node.lockstep.started else "before the run started"
            node.write(False, f"interrupted by a signal {at}")
            print(f"run stopped: interrupted {at}; partial record in {node.out_dir}", flush=True)
    finally:
        if node is not None:
            node.close_mission()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def run():
    """The console entry point (``ros2 run``): ``main()`` as ``python -m`` runs it (profiling,
    output streams that never raise)."""
    return profiled(main, "sim")


if __name__ == "__main__":
    sys.exit(run())
