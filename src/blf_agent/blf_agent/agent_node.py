"""Agent node: one rclpy node per quadcopter, the distributed BLF controller.

It subscribes to its own state (``<ns>/state``) and to its graph neighbours'
consensus topics only (``<swarm>/<neighbour>/consensus``); it publishes its own
consensus state and its own control (``<ns>/consensus``, ``<ns>/control``). Its
namespace ``<ns>`` is ``/<name>`` (``topology.names``, default ``agent_<id>``)
unless ``-r __ns:=...`` gives another; the swarm's is the one above it
(``blf_ros.interface``). The mathematics is :class:`blf_core.control.distributed.Agent`; this node
only moves messages in and out of it; when a step may advance is decided by
:class:`blf_core.protocol.lockstep.AgentLockstep`.

    ros2 run blf_agent agent --ros-args -p agent_id:=2 -p scenario:=s1_distributed \\
        --params-file config/topology_path3.yaml

With ``--agents 1,2,3`` (before ``--ros-args``) one process hosts several agent
nodes, still one node per agent with the same topics and results, spun by one
executor (blf-launch ``--agents-per-process``; for large N on few cores).

Exit codes (as every blf command and node): 0 after the control of the last step
(of every hosted agent), 1 when the run stopped (barrier, numerical fault,
timeout, simulator stopped, SIGINT/SIGTERM), 2 on bad parameters.
"""

import sys
import time
from collections import deque

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from blf_core import kernels as kn
from blf_core.control.distributed import Agent
from blf_core.model.plan import Plan
from blf_core.errors import BlfError, ConfigError, RunStopped
from blf_core.limits import MAX_AGENT_ID
from blf_core.protocol.lockstep import AgentLockstep, JoinedRunningSwarm, Offer
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

from blf_ros import interface as ri
from blf_ros import wire as bw
from blf_ros.executor import make_executor
from blf_ros.runtime import Finished, RCLError, cancel_hang_dump, exit_guard, hang_dump, launcher_gone, linger
from blf_ros.runtime import node_arguments, profiled, wall_timer

from blf_agent.plan_side import PlanSide
from blf_agent.realtime import RealtimeAgent


class AgentNode(PlanSide, RealtimeAgent, Node):
    """Thin glue around one :class:`Agent`: ROS I/O, parameters, the lockstep (the real-time side:
    blf_agent.realtime)."""

    def __init__(self, agent_id=None, parameter_overrides=None):
        if agent_id is not None and not 0 <= agent_id <= MAX_AGENT_ID:
            raise ConfigError(f"agent id: {agent_id} is not in [0, {MAX_AGENT_ID}]")
        super().__init__(
            f"blf_agent_{agent_id}" if agent_id is not None else "blf_agent",
            start_parameter_services=ri.param_services(),
            parameter_overrides=parameter_overrides,
        )
        self.result = None  # (exit code, message) once this agent finished
        self._declare_own_parameters()
        self.aid = int(self.get_parameter("agent_id").value)
        self.incarnation = int(self.get_parameter("incarnation").value)
        prefix = self.get_parameter("consensus_prefix").value
        if prefix:
            ri.check_namespace(prefix, "consensus_prefix")
        scn, self.timeout, depth, run_id = ri.declare_run_parameters(self)
        self.run = ri.RunIdentity(self, run_id)
        self.early = deque(maxlen=10000)  # consensus bytes that came before the run id was known
        self.adopted = False  # the run id was taken from the first state, not given
        if self.aid not in scn.graph.agent_ids:
            raise ConfigError(
                f"parameter agent_id: {self.aid} is not in topology.agent_ids {list(scn.graph.agent_ids)}"
            )
        ri.refuse_undeclared(self)
        self.scn = scn
        ns = ri.agent_namespace(self, scn.graph.name(self.aid))
        swarm = ri.SwarmTopics(scn.graph, ri.parent(ns))
        via = ri.SwarmTopics(scn.graph, prefix) if prefix else swarm
        self.topic = {kind: ri.join(ns, kind) for kind in ("state", "consensus", "control", "fault")}
        self.topic.update(status=swarm.status, swarm_status=swarm.swarm_status)
        self.topology_topic = swarm.topology
        i = scn.graph.index(self.aid)
        plan = Plan(scn.trajectory)  # version 0 is the trajectory bit for bit; the simulator sends the next
        self.agent = Agent(
            self.aid,
            scn.graph,
            scn.gains,
            scn.params[i],
            plan,
            scn.dt,
            rows=scn.row_inputs,
            control=scn.control,
        )
        kn.warm_up()  # load the compiled kernels before connecting (not in step 0)
        self.realtime = scn.timing.mode == "realtime"
        self.wire = bw.consensus_wire_of(scn, members=self.realtime)
        self.control_wire = bw.control_wire(self.agent.n) if self.realtime else bw.CONTROL_WIRE
        self.K = scn.steps
        self.dt = scn.dt
        qos = ri.link_qos(scn.timing, depth)
        # lockstep: deadline + liveliness on neighbour links, at half the step timeout so that DDS
        # reports a silent or vanished neighbour before the watchdog ends the run; real time:
        # timing.qos, and a silent neighbour is a stale one (its age is measured per tick)
        cqos = qos if self.realtime else ri.lockstep_qos(depth, watchdog=self.timeout / 2)
        self.pub_consensus = self.create_publisher(ConsensusState, self.topic["consensus"], cqos)
        self.pub_control = self.create_publisher(AgentControl, self.topic["control"], qos)
        self.pub_fault = self.create_publisher(String, self.topic["fault"], ri.STATUS_QOS)
        self.via, self.depth = via, depth
        self.nbr_topic = {j: via.agent(j, "consensus") for j in self.agent.nbr_ids}
        self.nbr_subs = {}  # real time: neighbour id -> its consensus subscription
        self.via_relay = bool(prefix)
        self.create_subscription(
            AgentState, self.topic["state"], self.on_state, ri.link_qos(scn.timing, depth, reader=True), raw=True
        )
        for j in self.agent.nbr_ids:
            if self.realtime:
                self._subscribe(j)
                continue
            self._subscribe_lockstep(j, depth)
        self.create_subscription(String, self.topic["status"], self.on_status, ri.STATUS_QOS)
        self._init_plan(swarm, plan, scn)
        self.lockstep = AgentLockstep(self.aid, self.agent.nbr_ids, self.K)
        if self.realtime:
            self._start_realtime(scn)
        wall_timer(self, min(0.5, self.timeout / 4), self.on_watchdog)
        self.get_logger().info(
            f"agent {self.aid}: topics {ns}/..., neighbours {self.agent.nbr_ids} "
            f"({', '.join(self.nbr_topic.values()) or 'none'}), {self.K} steps of {self.dt} s, "
            f"step timeout {self.timeout} s"
        )

    def _declare_own_parameters(self):
        """Declare agent_id, consensus_prefix and incarnation (the run's parameters are ri.declare_run_parameters')."""
        self.declare_parameter(
            "agent_id", 0, ri.describe("id of this quadcopter in the topology", imin=0, imax=MAX_AGENT_ID)
        )
        self.declare_parameter(
            "consensus_prefix",
            "",
            ri.describe(
                "namespace of the neighbours' consensus topics (<prefix>/<name>/consensus; empty: the swarm's "
                "namespace); another value routes them through a relay, e.g. the fault-injecting "
                "blf_sim.relay_node"
            ),
        )
        self.declare_parameter(
            "incarnation",
            0,
            ri.describe(
                "real time: 0 for an agent of the swarm's start; k > 0 for the k-th start of this agent in a running "
                "swarm (blf-launch --start), which then joins it (blf_core.protocol.membership)",
                imin=0,
                imax=MAX_AGENT_ID,
            ),
        )

    def _subscribe_lockstep(self, j, depth):
        """Lockstep: subscribe to neighbour j's consensus with deadline and liveliness at half the step
        timeout, each reported in the log."""
        events = SubscriptionEventCallbacks(
            deadline=lambda info, j=j: self.get_logger().warning(
                f"agent {self.aid}: QoS deadline missed: no consensus from neighbour {j} for {self.timeout / 2} s "
                f"(step {self.step}, {info.total_count} misses)"
            ),
            liveliness=lambda info, j=j: (
                info.not_alive_count_change > 0
                and self.get_logger().warning(
                    f"agent {self.aid}: QoS liveliness lost: neighbour {j}'s consensus publisher is gone "
                    f"(step {self.step})"
                )
            ),
        )
        self.create_subscription(
            ConsensusState,
            self.nbr_topic[j],
            self.on_consensus,
            ri.lockstep_qos(depth, watchdog=self.timeout / 2, reader=True),
            event_callbacks=events,
            raw=True,
        )

    @property
    def step(self):
        return (self.rt.count if self.rt is not None else 0) if self.realtime else self.lockstep.step

    def finish(self, code, message):
        """End this agent: remember why and leave the executor's spin."""
        self.result = (code, message)
        raise Finished(code, message)

    def fail(self, message):
        """End this agent on a fault of the run, telling the simulator why first."""
        self.pub_fault.publish(String(data=ri.tag(self.run.run_id or 0, message)))
        self.finish(1, message)

    # -------------------------------------------------------------- callbacks

    def on_state(self, data):
        k, aid, x, _, run = bw.STATE_WIRE.decode(data)
        if self.run.run_id is None:
            if k != 0:
                # whether it is this agent's own run (restarted) or another swarm's, it does not join;
                # nobody else is told (its run is unknown, and another swarm must not be stopped)
                self.finish(
                    1,
                    f"agent {self.aid}: found a running swarm (run id {run}, step {k}) on "
                    f"{self.topic['state']} in domain {self.run.domain} and has no run id of its "
                    "own: an agent does not join a running swarm; start a new run (blf-launch), or give "
                    "every node of a run the same -p run_id",
                )
            self.run.run_id = run  # started without a run id: the first simulator to start a run
            self.adopted = True
            self.get_logger().info(f"agent {self.aid}: run id {run} (from the simulator's state of step 0)")
            while self.early:
                self.on_consensus(self.early.popleft())
        if run != self.run.run_id:
            if self.adopted and k == 0:
                # a second simulator started a run on this agent's topic: which one is this agent's
                # is unknowable without a run id, so the run it joined stops too (no silent mix)
                self.fail(
                    f"agent {self.aid}: two simulators (run ids {self.run.run_id} and {run}) started runs "
                    f"on {self.topic['state']} in domain {self.run.domain}; started without a run id, "
                    "this agent cannot tell which is its own: give every node of a run the same -p run_id, "
                    "or each run its own ROS_DOMAIN_ID"
                )
            self.run.ours(run, self.topic["state"], k)
            return
        if aid != self.aid:
            self.get_logger().warning(f"ignoring state for agent {aid} on my topic")
            return
        if self.realtime:
            if self.rt is None:
                self._start_joining(k * self.dt_ns)
            self.last_state = time.monotonic()
            self.rt.offer_state(k * self.dt_ns, x)  # states are published at the record's rows, t = k dt
            return
        try:
            accepted = self.lockstep.offer_state(k, x) is Offer.ACCEPTED
        except JoinedRunningSwarm as exc:
            self.fail(str(exc))
        if accepted:
            self.advance()

    def on_consensus(self, data):
        k, j, row, _, run = self.wire.decode(data)
        if run != self.run.run_id:
            if self.run.run_id is None:
                self.early.append(data)
            else:
                self.run.ours(run, self.nbr_topic.get(j, f"agent {j}'s consensus"), k)
            return
        if len(row) != self.wire.size:
            self.get_logger().warning(
                f"agent {self.aid}: ignoring a consensus message of agent {j} with "
                f"{len(row)} values (expected {self.wire.size}: N = {self.agent.n})"
            )
            return
        if self.realtime:
            if self.rt is None:
                return  # a joining agent before its first state
            epochs, u32 = self.wire.int_fields(data)
            self.rt.offer_neighbour(
                j, self.wire.stamp_ns(data), row, epochs if len(epochs) else None, u32["topology_version"]
            )
        elif self.lockstep.offer_neighbour(k, j, row) is Offer.ACCEPTED:
            self.advance()

    def on_status(self, m):
        run, text = ri.untag(m.data)
        if self.run.run_id is None or not self.run.ours(run, self.topic["status"]):
            return
        if text.startswith("stopped"):
            self.finish(1, f"agent {self.aid}: simulator {text}")
        if self.realtime and text == "completed" and self.rt is not None:
            self.finish(
                0,
                f"agent {self.aid}: completed {self.rt.count} controls in real time "
                f"({self.rt.skipped} ticks skipped, {self.missed} missed, {self.rt.euler_exceeded} over the "
                "Euler bound)",
            )

    def on_watchdog(self):
        gone = launcher_gone()
        if gone:
            self.finish(1, f"agent {self.aid}: stopping at step {self.step}: {gone}")
        if self.realtime:
            since = self.last_state if self.last_state is not None else self.created
            if time.monotonic() - since > self.timeout:
                self.finish(
                    1,
                    f"agent {self.aid}: no state from the simulator for {self.timeout} s (after {self.step} controls)",
                )
            return
        what = self.lockstep.overdue(self.timeout)
        if what is None:
            return
        msg = f"agent {self.aid}: timed out after {self.timeout} s waiting for {what}"
        if self.lockstep.published:
            # waiting for a neighbour: told to the simulator, whose own timeout is longer, since
            # this names the silent neighbour and the step (the simulator could only list the
            # agents whose controls it misses)
            self.fail(msg)
        # waiting for the simulator's state: an effect, not the cause (the simulator is gone,
        # or waits for another agent, whose neighbours report it), so not sent as the run's fault
        self.finish(1, msg)

    def flush_reliable(self, timeout=5.0):
        """Before a completed agent exits: wait (at most *timeout* s) until every reader has
        acknowledged its last messages. A datagram of the last control lost on the wire is
        resent only after the writer's next heartbeat (Fast DDS: up to 3 s); an agent that left
        before that would leave the simulator waiting for a control nobody can resend."""
        from rclpy.duration import Duration

        end = time.monotonic() + timeout  # one deadline for all: a gone reader must not cost it thrice
        for pub in (self.pub_control, self.pub_consensus, self.pub_fault):
            left = end - time.monotonic()
            if left <= 0:
                return
            try:
                pub.wait_for_all_acked(Duration(seconds=left))
            except Exception:  # noqa: BLE001 (best effort: a context shut down by a signal)
                return

    # -------------------------------------------------------------- real time

    def advance(self):
        """Carry out what the lockstep allows now: publish consensus k, then control k."""
        while (work := self.lockstep.next_work()) is not None:
            k = work.step
            if work.kind == "publish":
                row = self.agent.publish_row(k, work.payload)
                self.pub_consensus.publish(
                    self.wire.encode(
                        k * self.dt, k, self.aid, row[kn.M_E1 : kn.M_E1 + self.wire.size], run_id=self.run.run_id
                    )
                )
                continue
            try:
                u = self.agent.control_rows(work.payload)
            except RunStopped as exc:
                self.fail(str(exc))
            D = self.agent.D
            self.pub_control.publish(
                bw.CONTROL_WIRE.encode(
                    k * self.dt, k, self.aid, bw.control_values(u, D), D[kn.D_SAT] != 0, run_id=self.run.run_id
                )
            )
            if self.lockstep.finished:
                self.finish(0, f"agent {self.aid}: completed {self.K} steps")


def main(args=None):
    argv = sys.argv if args is None else args
    rclpy.init(args=argv)
    ap, own = node_arguments(
        argv,
        "agent",
        "The agent node of one quadcopter (or several, with --agents): the "
        "distributed BLF controller, configured by ROS parameters (exit 0 completed, 1 stopped, "
        "2 bad parameters).",
    )
    ap.add_argument(
        "--agents",
        help="comma-separated agent ids to host in this process, one node each (default: the agent_id parameter)",
    )
    opts = ap.parse_args(own)
    nodes = []
    code = 0
    ex = make_executor()
    try:
        if opts.agents:
            try:
                ids = [int(v) for v in opts.agents.split(",")]
            except ValueError:
                raise ConfigError(f"--agents: expected comma-separated integer ids, got {opts.agents!r}") from None
            bad = [a for a in ids if not 0 <= a <= MAX_AGENT_ID]
            if bad:
                raise ConfigError(f"--agents: id {bad[0]} is not in [0, {MAX_AGENT_ID}]")
            for a in ids:
                nodes.append(AgentNode(a, [Parameter("agent_id", value=a)]))
        else:
            nodes.append(AgentNode(_agent_id_hint(argv)))
        for n in nodes:
            ex.add_node(n)
        hang_dump(nodes[0])
        live = list(nodes)
        while live:
            try:
                ex.spin()
            except Finished as f:
                for n in [n for n in live if n.result is not None]:
                    c, msg = n.result
                    (n.get_logger().info if c == 0 else n.get_logger().error)(msg)
                    live.remove(n)
                    ex.remove_node(n)
                if f.code != 0:
                    code = f.code
                    break
        cancel_hang_dump()
        exit_guard(code, 15.0 + 5.0 * len(nodes), "blf_agent")  # the flushes (5 s each at most), linger, shutdown
        if code == 0:
            for n in nodes:
                n.flush_reliable()
        linger(ex)
    except (BlfError, ParameterException) as exc:
        print(f"blf_agent: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException, RCLError) as exc:
        if isinstance(exc, RCLError) and rclpy.ok():
            raise  # a real rcl failure, not a shutdown by a signal
        code = 1
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code


def _agent_id_hint(argv):
    """The agent_id given as ``-p agent_id:=N`` (for the node name only; validated by the parameter:
    None for one outside its range, whose node would have no valid name)."""
    for k, a in enumerate(argv):
        if a.startswith("agent_id:="):
            try:
                v = int(a.split(":=", 1)[1])
            except ValueError:
                return None
            return v if 0 <= v <= MAX_AGENT_ID else None
    return None


def run():
    """The console entry point (``ros2 run``): ``main()`` as ``python -m`` runs it (profiling,
    output streams that never raise)."""
    return profiled(main, "agent")


if __name__ == "__main__":
    sys.exit(run())
