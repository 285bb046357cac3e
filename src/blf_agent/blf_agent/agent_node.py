"""Agent node: one rclpy node per quadcopter, the distributed BLF controller.

It subscribes to its own state (``/blf/agent_<a>/state``) and to its graph
neighbours' consensus topics only; it publishes its own consensus state and its
own control. The mathematics is :class:`blf_core.distributed.Agent`; this node
only moves messages in and out of it (lockstep protocol: docs/ARCHITECTURE.md).

    ros2 run blf_agent agent --ros-args -p agent_id:=2 -p scenario_file:=config/s1_distributed.yaml \\
        --params-file config/topology_path3.yaml

With ``--agents 1,2,3`` (before ``--ros-args``) one process hosts several agent
nodes, still one node per agent with the same topics and results, spun by one
executor (blf-launch ``--agents-per-process``; for large N on few cores).

Exit codes: 0 after the control of the last step (of every hosted agent), 1 on a
fault of the run (barrier, numerical, timeout, simulator stopped), 2 on bad
parameters.
"""
import argparse
import sys
import time

import numpy as np
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from blf_core import kernels as kn
from blf_core.distributed import Agent
from blf_core.errors import BlfError, ConfigError, RunStopped
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

from . import ros_common as rc
from .ros_common import Finished


class AgentNode(Node):
    """Thin glue around one :class:`Agent`."""

    def __init__(self, agent_id=None, parameter_overrides=None):
        super().__init__(f"blf_agent_{agent_id}" if agent_id is not None else "blf_agent",
                         start_parameter_services=rc.param_services(), parameter_overrides=parameter_overrides)
        self.result = None            # (exit code, message) once this agent finished
        self.declare_parameter("agent_id", 0, rc._desc("id of this quadcopter in the topology", imin=0,
                                                       imax=2 ** 31 - 1))
        self.declare_parameter("consensus_prefix", rc.NS, rc._desc(
            "namespace of the neighbours' consensus topics (<prefix>/agent_<j>/consensus); another value "
            "routes them through a relay, e.g. the fault-injecting blf_sim.relay_node"))
        self.aid = int(self.get_parameter("agent_id").value)
        prefix = self.get_parameter("consensus_prefix").value
        scn, self.timeout, depth = rc.declare_run_parameters(self)
        if self.aid not in scn.graph.agent_ids:
            raise ConfigError(f"parameter agent_id: {self.aid} is not in topology.agent_ids "
                              f"{list(scn.graph.agent_ids)}")
        self.scn = scn
        i = scn.graph.index(self.aid)
        self.agent = Agent(self.aid, scn.graph, scn.gains, scn.params[i], scn.trajectory, scn.dt)
        kn.warm_up()                  # load the compiled kernels before connecting (not in step 0)
        self.wire = rc.consensus_wire(self.agent.n)
        self.K = scn.steps
        self.dt = scn.dt
        qos = rc.lockstep_qos(depth)
        # deadline + liveliness on neighbour links, at half the step timeout so that DDS reports
        # a silent or vanished neighbour before the watchdog ends the run
        cqos = rc.lockstep_qos(depth, watchdog=self.timeout / 2)
        self.pub_consensus = self.create_publisher(ConsensusState, rc.consensus_topic(self.aid), cqos)
        self.pub_control = self.create_publisher(AgentControl, rc.control_topic(self.aid), qos)
        self.pub_fault = self.create_publisher(String, rc.fault_topic(self.aid), rc.STATUS_QOS)
        self.create_subscription(AgentState, rc.state_topic(self.aid), self.on_state, qos, raw=True)
        for j in self.agent.nbr_ids:
            events = SubscriptionEventCallbacks(
                deadline=lambda info, j=j: self.get_logger().warning(
                    f"agent {self.aid}: QoS deadline missed: no consensus from neighbour {j} for {self.timeout / 2} s "
                    f"(step {self.step}, {info.total_count} misses)"),
                liveliness=lambda info, j=j: info.not_alive_count_change > 0 and self.get_logger().warning(
                    f"agent {self.aid}: QoS liveliness lost: neighbour {j}'s consensus publisher is gone "
                    f"(step {self.step})"))
            self.create_subscription(ConsensusState, rc.consensus_topic(j, prefix), self.on_consensus, cqos,
                                     event_callbacks=events, raw=True)
        self.create_subscription(String, rc.STATUS_TOPIC, self.on_status, rc.STATUS_QOS)
        self.step = 0                 # the step whose state we wait for / whose control we owe
        self.published = False        # consensus of self.step published
        self.states = {}              # step -> own state (12,)
        self.inbox = {}               # step -> {neighbour id: its message row from kernels.M_E1 on}
        self.last_progress = time.monotonic()
        self.create_timer(min(0.5, self.timeout / 4), self.on_watchdog)
        self.get_logger().info(f"agent {self.aid}: neighbours {self.agent.nbr_ids}, {self.K} steps of "
                               f"{self.dt} s, step timeout {self.timeout} s")

    def finish(self, code, message):
        """End this agent: remember why and leave the executor's spin."""
        self.result = (code, message)
        raise Finished(code, message)

    # -------------------------------------------------------------- callbacks
    def on_state(self, data):
        k, aid, x, _ = rc.STATE_WIRE.decode(data)
        if aid != self.aid:
            self.get_logger().warning(f"ignoring state for agent {aid} on my topic")
            return
        if k < self.step or (k == self.step and self.published):
            return                    # late or duplicate
        if self.step == 0 and not self.published and k > 0:
            # a fresh agent that sees a running swarm (it was restarted): its filters and
            # derivative memories are gone, so rejoining would break the lockstep's results
            msg = (f"agent {self.aid}: joined a running swarm at step {k} (expected step 0): restarting an agent "
                   "mid-run is not supported; restart the whole run")
            self.pub_fault.publish(String(data=msg))
            self.finish(1, msg)
        self.states[k] = x
        self.advance()

    def on_consensus(self, data):
        k, j, row, _ = self.wire.decode(data)
        if k < self.step or j not in self.agent.nbr_ids:
            return                    # late, duplicate, or not a neighbour
        if len(row) != self.wire.size:
            self.get_logger().warning(f"agent {self.aid}: ignoring a consensus message of agent {j} with "
                                      f"{len(row)} values (expected {self.wire.size}: N = {self.agent.n})")
            return
        self.inbox.setdefault(k, {})[j] = row
        self.advance()

    def on_status(self, m):
        if m.data.startswith("stopped"):
            self.finish(1, f"agent {self.aid}: simulator {m.data}")

    def on_watchdog(self):
        if time.monotonic() - self.last_progress <= self.timeout:
            return
        if not self.published:
            what = f"state of step {self.step} from the simulator"
        else:
            have = self.inbox.get(self.step, {})
            missing = [j for j in self.agent.nbr_ids if j not in have]
            what = f"consensus of step {self.step} from neighbour(s) {missing}"
        self.finish(1, f"agent {self.aid}: timed out after {self.timeout} s waiting for {what}")

    # -------------------------------------------------------------- lockstep
    def advance(self):
        while True:
            k = self.step
            if not self.published:
                st = self.states.pop(k, None)
                if st is None:
                    return
                row = self.agent.publish_row(k, st)
                self.pub_consensus.publish(self.wire.encode(k * self.dt, k, self.aid, row[kn.M_E1:]))
                self.published = True
            have = self.inbox.get(k, {})
            if any(j not in have for j in self.agent.nbr_ids):
                return
            try:
                u = self.agent.control_rows([have[j] for j in self.agent.nbr_ids])
            except RunStopped as exc:
                self.pub_fault.publish(String(data=str(exc)))
                self.finish(1, str(exc))
            D = self.agent.D
            self.pub_control.publish(rc.CONTROL_WIRE.encode(k * self.dt, k, self.aid,
                                                            np.concatenate([u, D[rc.CONTROL_D]]), D[kn.D_SAT] != 0))
            self.inbox.pop(k, None)
            self.last_progress = time.monotonic()
            self.step, self.published = k + 1, False
            if k == self.K:
                self.finish(0, f"agent {self.aid}: completed {self.K} steps")


def main(args=None):
    argv = sys.argv if args is None else args
    rclpy.init(args=argv)
    ap = argparse.ArgumentParser(prog="blf_agent", description="distributed BLF agent node(s)")
    ap.add_argument("--agents", help="comma-separated agent ids to host in this process, one node each "
                                     "(default: the agent_id parameter)")
    opts = ap.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    nodes = []
    code = 0
    ex = rc.make_executor()
    try:
        if opts.agents:
            try:
                ids = [int(v) for v in opts.agents.split(",")]
            except ValueError:
                raise ConfigError(f"--agents: expected comma-separated integer ids, got {opts.agents!r}") from None
            for a in ids:
                nodes.append(AgentNode(a, [Parameter("agent_id", value=a)]))
        else:
            nodes.append(AgentNode(_agent_id_hint(argv)))
        for n in nodes:
            ex.add_node(n)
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
        rc.linger(ex)
    except (BlfError, ParameterException) as exc:
        print(f"blf_agent: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return code


def _agent_id_hint(argv):
    """The agent_id given as ``-p agent_id:=N`` (for the node name only; validated by the parameter)."""
    for k, a in enumerate(argv):
        if a.startswith("agent_id:="):
            try:
                return int(a.split(":=", 1)[1])
            except ValueError:
                return None
    return None


if __name__ == "__main__":
    sys.exit(rc.profiled(main, "agent"))
