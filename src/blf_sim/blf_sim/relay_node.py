"""Fault-injecting relay for tests and studies: delays, reorders or drops consensus messages.

Subscribes ``<swarm>/<name>/consensus`` of the given agents (``<swarm>``: the
relay's namespace; names from ``names``, default ``agent_<id>``) and republishes
each message on ``<prefix>/<name>/consensus`` after a delay: ``delay_s`` seconds,
or one drawn from ``delay_model`` (``uniform:0.005,0.03``, ``normal:0.02,0.005``,
``exponential:0.01``: :mod:`blf_core.model.links`; messages whose delays cross are
republished out of order). It drops every ``drop_every``-th message of each agent
(0: none; 40 drops steps 39, 79, ...) and those ``loss_model`` loses
(``bernoulli:0.05``, Gilbert-Elliott ``ge:0.01,0.3``). Each agent's link has its
own generator from ``seed``, so a seed fixes which messages are delayed how much
and which are lost. Agents started with ``-p consensus_prefix:=<prefix>`` then hear
their neighbours only through it.

Defined behaviour of the swarm (tests in test_reliability.py): a delay shorter
than the agents' step_timeout only slows the lockstep, the results stay bit for
bit the same; a dropped message (reliable QoS would have retransmitted it, the
relay does not) stops the run within step_timeout with a message naming the
agent, the neighbour and the step.
"""

import heapq
import itertools
import sys
import time

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from blf_core.errors import BlfError, ConfigError
from blf_core.limits import MAX_AGENT_ID, MAX_DELAY, MAX_SEED
from blf_core.model.graph import NAME_RE, default_name
from blf_core.model.links import Delay, Loss, link_seeds
from blf_ros import interface as ri
from blf_ros.runtime import node_arguments, wall_timer
from blf_swarm_msgs.msg import ConsensusState


class RelayNode(Node):
    def __init__(self):
        super().__init__("blf_relay", start_parameter_services=ri.param_services())
        self._declare_parameters()
        ri.refuse_undeclared(self)
        ids = list(self.get_parameter("agents").value)
        bad = [a for a in ids if not 0 <= a <= MAX_AGENT_ID]
        if not ids or bad or len(set(ids)) != len(ids):
            why = f"{bad[0]} is not in [0, {MAX_AGENT_ID}]" if bad else "empty" if not ids else "an id twice"
            raise ConfigError(f"parameter agents: {why}, got {ids}")
        names = list(ri.optional(self, "names") or [default_name(a) for a in ids])
        if len(names) != len(ids):
            raise ConfigError(f"parameter names: {len(names)} names for agents {ids}")
        for n in names:
            if not NAME_RE.fullmatch(n):
                raise ConfigError(f"parameter names: {n!r} is not a name (a letter, then letters, digits or _)")
        ns = self.get_namespace()
        prefix = self.get_parameter("prefix").value
        ri.check_namespace(prefix, "prefix")
        if ri.join(prefix) == ri.join(ns):
            raise ConfigError(f"parameter prefix: {prefix!r} is the relay's own namespace: it would relay its output")
        self.delay = float(self.get_parameter("delay_s").value)
        self.drop_every = int(self.get_parameter("drop_every").value)
        delay_spec = self.get_parameter("delay_model").value or f"fixed:{self.delay!r}"
        loss_spec = self.get_parameter("loss_model").value
        seeds = link_seeds(self.get_parameter("seed").value, 2 * len(names))
        self.delays = {a: Delay(delay_spec, seeds[2 * k]) for k, a in enumerate(ids)}
        self.losses = {a: Loss(loss_spec, seeds[2 * k + 1]) for k, a in enumerate(ids)}
        self.order = itertools.count()  # ties of the delivery time keep the arrival order
        depth = int(self.get_parameter("qos_depth").value)
        qos_in, qos_out = self._qos(depth)
        self.queue = []  # heap of (due time, arrival number, publisher, message)
        self.count = {}
        self.dropped = []
        for name in names:
            pub = self.create_publisher(ConsensusState, ri.join(prefix, name, "consensus"), qos_out)
            self.create_subscription(
                ConsensusState, ri.join(ns, name, "consensus"), lambda m, pub=pub: self.on_msg(pub, m), qos_in
            )
        wall_timer(self, 0.001, self.flush)
        self.get_logger().info(
            f"relaying consensus of agents {ids} to {prefix}: delay {delay_spec}, losses "
            f"{loss_spec or 'none'}, dropping every {self.drop_every or 'no'} message "
            f"(seed {self.get_parameter('seed').value})"
        )

    def _declare_parameters(self):
        """The relay's parameters: which agents, where to, and the links' delays and losses."""
        self.declare_parameter("agents", [1], ri.describe("agent ids whose consensus topics are relayed"))
        self.declare_parameter(
            "names", Parameter.Type.STRING_ARRAY, ri.describe("the agents' names (topology.names; default agent_<id>)")
        )
        self.declare_parameter("prefix", "/blf_relay", ri.describe("namespace of the relayed topics"))
        self.declare_parameter("delay_s", 0.0, ri.describe("delay of every message, s", 0.0, MAX_DELAY))
        self.declare_parameter("drop_every", 0, ri.describe("drop every n-th message (0: none)", imin=0, imax=10**9))
        self.declare_parameter(
            "delay_model",
            "",
            ri.describe(
                "delay distribution of each message (blf_core.model.links: fixed:D, uniform:LO,HI, normal:MEAN,STD, "
                "exponential:MEAN; empty: delay_s)"
            ),
        )
        self.declare_parameter(
            "loss_model",
            "",
            ri.describe("losses (blf_core.model.links: bernoulli:P, ge:P,R[,H,K]; empty: none besides drop_every)"),
        )
        self.declare_parameter("seed", 0, ri.describe("seed of the links' delays and losses", imin=0, imax=MAX_SEED))
        self.declare_parameter("qos_depth", 50, ri.describe("history depth", imin=1, imax=10000))
        self.declare_parameter(
            "qos",
            "reliable",
            ri.describe(
                "QoS of both sides: reliable (the lockstep's, and real time's default) or best_effort (to relay a "
                "real-time swarm run with timing.qos best_effort)"
            ),
        )
        self.declare_parameter(
            "watchdog",
            5.0,
            ri.describe(
                "deadline / liveliness lease offered, s: at most what the agents request (step_timeout / 2, "
                "5 s by default), or DDS does not match them",
                0.01,
                3600.0,
            ),
        )

    def _qos(self, depth):
        """(reader, writer) QoS of parameter qos: the lockstep's reliable pair (the writer with the
        watchdog's deadline and lease) or real time's best effort; ConfigError for another value."""
        qos = self.get_parameter("qos").value
        if qos not in ("reliable", "best_effort"):
            raise ConfigError(f"parameter qos: must be reliable or best_effort, got {qos!r}")
        if qos == "best_effort":
            from blf_core.scenario.timing import Timing

            qos_in = ri.link_qos(Timing(mode="realtime", qos=qos), depth, reader=True)
            qos_out = ri.link_qos(Timing(mode="realtime", qos=qos), depth)
        else:
            qos_in = ri.lockstep_qos(depth, reader=True)
            qos_out = ri.lockstep_qos(depth, watchdog=float(self.get_parameter("watchdog").value))
        return qos_in, qos_out

    def on_msg(self, pub, m):
        a = m.agent_id
        n = self.count[a] = self.count.get(a, 0) + 1
        link_loss = a in self.losses and self.losses[a].lost()
        if (self.drop_every and n % self.drop_every == 0) or link_loss:
            self.dropped.append((a, m.step))
            if len(self.dropped) <= 20:
                self.get_logger().warning(
                    f"dropped consensus of agent {a} step {m.step}"
                    + (" (and from now on not every loss is logged)" if len(self.dropped) == 20 else "")
                )
            return
        delay = self.delays[a].sample() if a in self.delays else self.delay
        heapq.heappush(self.queue, (time.monotonic() + delay, next(self.order), pub, m))
        self.flush()

    def flush(self):
        now = time.monotonic()
        while self.queue and self.queue[0][0] <= now:
            _, _, pub, m = heapq.heappop(self.queue)
            pub.publish(m)


def main(args=None):
    argv = sys.argv if args is None else args
    ap, own = node_arguments(
        argv,
        "relay",
        "The fault-injecting relay of consensus messages: republishes the "
        "given agents' consensus topics under another prefix, delayed (fixed or random, so also "
        "reordered) or with some dropped "
        "(for tests and studies; runs until Ctrl-C).",
    )
    ap.parse_args(own)
    rclpy.init(args=argv)
    node = None
    code = 0
    try:
        node = RelayNode()
        rclpy.spin(node)
    except (BlfError, ParameterException) as exc:
        print(f"blf_relay: error: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
