"""The ROS interface of a blf swarm: topic names, QoS profiles and node parameters.

Topics (``<name>`` is an agent's ROS name, ``topology.names``, default
``agent_<id>``; every name is relative to the swarm's namespace, ``/`` unless
the nodes are started in another)::

    /<name>/state          blf_swarm_msgs/AgentState      simulator -> agent
    /<name>/consensus      blf_swarm_msgs/ConsensusState  agent     -> its graph neighbours
    /<name>/control        blf_swarm_msgs/AgentControl    agent     -> simulator
    /<name>/fault          std_msgs/String                agent     -> simulator (why it stopped; in real time
                                                          also "ready" and "membership {JSON}", its own
                                                          membership events, for the record)
    /<name>/pose           geometry_msgs/PoseStamped      simulator (RViz)
    /<name>/path           nav_msgs/Path                  simulator (RViz: the agent's trail)
    /blf/markers           visualization_msgs/MarkerArray simulator (desired positions, formation edges)
    /blf/sim/status        std_msgs/String                simulator: "run R: running", "run R: completed",
                                                          "run R: stopped: ..."
    /blf/sim/topology      std_msgs/String                simulator (real time): "run R: {JSON}", an accepted
                                                          topology change
                                                          (blf_core.protocol.membership.topology_payload)
    /blf/bag/status        std_msgs/String                MCAP recorder: "run R: ready" (every lockstep
                                                          publisher matched)
    /blf/bag/progress      std_msgs/String                MCAP recorder: "run R: recorded K" (it holds
                                                          every lockstep message of steps <= K)
    /clock                 rosgraph_msgs/Clock            simulator (simulated time)

An agent node's namespace is its own: ``/<name>`` when it is started without
one, or whatever ``-r __ns:=/...`` (or a launch file's ``namespace``) gives it;
its own topics are under it, and the swarm's namespace is the one above it, where
it finds its neighbours (``<swarm>/<neighbour>/consensus``) and the simulator's
status. The simulator and the recorder live in the swarm's namespace.

The lockstep messages travel serialized (``wire.py``): nodes subscribe with
``raw=True`` and publish bytes.

Run identity: every lockstep message carries the run id R (field ``run_id``) and
every status or fault string starts with ``run R:``. A node acts only on its own
run's messages; another run's are dropped and named once per run id
(:class:`RunIdentity`), so two swarms that share a domain and its topics cannot
mix. ``blf-launch`` draws R at random for every run; a simulator started by hand
without ``run_id`` draws its own, and agents without one take the run id of the
first state of step 0 they receive.
"""

import math
import os

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from blf_core.scenario import config as cfg
from blf_core.errors import ConfigError
from blf_core.limits import LAUNCH_TIMEOUTS, MISSION_MAX_COMMANDS

from .identity import RUN_ID_MAX, new_run_id, tag, untag  # noqa: F401 (part of this module's interface)

AGENT_TOPICS = ("state", "consensus", "control", "fault", "pose", "odom", "path")
"""The topics under an agent's namespace."""


def join(*parts):
    """Absolute ROS name of namespace and name parts: ``join("/", "cf1", "state")`` is ``/cf1/state``."""
    tokens = [t for p in parts for t in str(p).split("/") if t]
    return "/" + "/".join(tokens)


def parent(ns):
    """The namespace above *ns* (``/swarm`` for ``/swarm/cf1``, ``/`` for ``/cf1``)."""
    return join(*join(ns).split("/")[:-1])


MEMBERSHIP_EVENT = "membership "
"""Prefix of a real-time agent's membership event on its fault topic: ``membership {JSON}``
with ``t_ns``, ``event`` and the event's details (blf_core.protocol.asynchronous.AsyncAgent.events)."""


STATUS_TOPIC = "blf/sim/status"
"""The simulator's status topic, under the swarm's namespace."""
COMMAND_SERVICE = "swarm/command"
"""The simulator's mission command service, under the swarm's namespace."""
FLY_ACTION = "swarm/fly"
"""The simulator's mission command action (blf_swarm_msgs/action/Fly), under the swarm's namespace."""
PROGRESS_TOPIC = "swarm/progress"
"""blf_swarm_msgs/SwarmProgress, SWARM_PROGRESS_QOS: the swarm's margins and errors as it flies."""
OUTCOME_TOPIC = "swarm/outcome"
"""blf_swarm_msgs/CommandOutcome, PLAN_QOS: what became of each accepted command."""


class SwarmTopics:
    """Topic names of one swarm in namespace *ns*.

    ``agent(a, kind)`` is agent *a*'s topic *kind* (one of ``AGENT_TOPICS``);
    ``status``, ``markers`` and ``recorder`` are the swarm-wide ones.
    """

    def __init__(self, graph, ns="/"):
        self.ns = join(ns)
        self.names = dict(zip(graph.agent_ids, graph.names))

    def agent(self, a, kind):
        return join(self.ns, self.names[a], kind)

    @property
    def status(self):
        return join(self.ns, STATUS_TOPIC)

    @property
    def topology(self):
        """std_msgs/String, STATUS_QOS: the accepted run-time topology changes (real time), each
        ``run R: {JSON}`` (blf_core.protocol.membership.topology_payload); a late joiner gets the last ones."""
        return join(self.ns, "blf/sim/topology")

    @property
    def markers(self):
        return join(self.ns, "blf/markers")

    @property
    def plan(self):
        """blf_swarm_msgs/PlanUpdate, PLAN_QOS: every version of the shared plan, from the simulator."""
        return join(self.ns, "swarm/plan")

    @property
    def command(self):
        """blf_swarm_msgs/srv/Command: a mission command for the running swarm (the simulator's service)."""
        return join(self.ns, COMMAND_SERVICE)

    @property
    def fly(self):
        """blf_swarm_msgs/action/Fly: a mission command with feedback and cancel (the simulator's action)."""
        return join(self.ns, FLY_ACTION)

    @property
    def swarm_progress(self):
        return join(self.ns, PROGRESS_TOPIC)

    @property
    def swarm_outcome(self):
        return join(self.ns, OUTCOME_TOPIC)

    @property
    def swarm_status(self):
        """blf_swarm_msgs/SwarmStatus, STATUS_QOS: the typed twin of :attr:`status` (and the members
        and plan version), from the simulator."""
        return join(self.ns, "swarm/status")

    @property
    def swarm_topology(self):
        """blf_swarm_msgs/TopologyChange, STATUS_QOS: every judged run-time graph change, typed."""
        return join(self.ns, "swarm/topology")

    @property
    def plan_ack(self):
        """blf_swarm_msgs/PlanAck, PLAN_QOS: each agent's answer to a PlanUpdate."""
        return join(self.ns, "swarm/plan_ack")

    @property
    def recorder(self):
        """std_msgs/String, STATUS_QOS: the MCAP recorder says "ready" once every lockstep topic's
        publisher is matched to it (the simulator waits for that with wait_for_recorder)."""
        return join(self.ns, "blf/bag/status")

    @property
    def progress(self):
        """std_msgs/String, PROGRESS_QOS: the MCAP recorder's ``recorded K`` (it holds every lockstep
        message of steps <= K); the simulator paces itself to it (recorder_window)."""
        return join(self.ns, "blf/bag/progress")


def check_namespace(value, key):
    """ConfigError unless *value* is an absolute ROS namespace of names (``/blf_relay``); *key*
    names the parameter in the message."""
    from blf_core.model.graph import NAME_RE

    if not value.startswith("/") or any(not NAME_RE.fullmatch(p) for p in value.split("/") if p):
        raise ConfigError(f"parameter {key}: {value!r} is not an absolute namespace (e.g. /blf_relay)")


def agent_namespace(node, name):
    """The namespace an agent node's topics go under: the node's own, or ``/<name>`` at the root.

    A node whose namespace (from ``__ns``) does not end in its topology *name* is told so:
    the simulator and its neighbours look for its topics under ``<swarm>/<name>``.
    """
    ns = node.get_namespace()
    if ns in ("", "/"):
        return join(name)
    if ns.rstrip("/").split("/")[-1] != name:
        node.get_logger().warning(
            f"namespace {ns} does not end in this agent's topology name {name!r}: its topics are under {ns}, "
            f"but the simulator and its neighbours use {join(parent(ns), name)}/... (topology.names gives the "
            "names)"
        )
    return join(ns)


def param_services(simulator=False):
    """Whether a node offers the ROS parameter services (``ros2 param``): the simulator always
    (its six services cost nothing measurable: 725-739 against 697-741 lockstep steps/s at N = 3),
    the agents with ``BLF_PARAM_SERVICES=1``.

    Off by default for the agents: the six services per node enlarge every wait set the executor
    builds and slowed the lockstep to half its rate with every node offering them
    (docs/PERFORMANCE.md). Their parameters are read-only and written to the run directory's
    params.yaml anyway.
    """
    return simulator or os.environ.get("BLF_PARAM_SERVICES", "0") == "1"


def lockstep_qos(depth, watchdog=None, reader=False):
    """Reliable, transient-local, keep-last(depth): a message published before a
    subscriber matched is still delivered to it, so start-up order does not matter.

    With *reader*, the subscriber's history is keep-all instead: a message that
    arrived is never replaced by a newer one before the node takes it. A lockstep
    writer is at most a step or two ahead of its readers, but another run that
    shares the topics (one domain, same agent ids) floods them with messages the
    node drops by run id; a keep-last reader that the scheduler holds up for a
    moment would lose the one message of its own run among them.

    With *watchdog* (s), also a deadline and an automatic liveliness lease of that
    length, so that DDS reports a silent or vanished neighbour (the agents use it on
    the consensus topics, publisher and subscriber alike: the offered values must not
    be looser than the requested ones). Readers without it (recorder, blf-topic)
    request nothing and stay compatible.
    """
    q = QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reader else HistoryPolicy.KEEP_LAST,
        depth=int(depth),
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    if watchdog:
        q.deadline = Duration(seconds=float(watchdog))
        q.liveliness = LivelinessPolicy.AUTOMATIC
        q.liveliness_lease_duration = Duration(seconds=float(watchdog))
    return q


def link_qos(timing, depth, reader=False):
    """QoS of a run's links, state, consensus and control, for its ``timing``: the lockstep's
    (:func:`lockstep_qos`) in the lockstep; in real time ``timing.qos``: ``reliable`` is the
    lockstep's (keep-all readers), ``best_effort`` is what swarms over
    Wi-Fi use: best effort, volatile, keep-last 1 (a lost or superseded message is gone; the
    reader uses the newest it holds). Under datagram loss a reliable stream also delays every
    message after a lost one until the writer resends it (in order delivery), which the
    asynchronous protocol does not need: it keeps only the newest message anyway."""
    if timing.mode == "realtime" and timing.qos == "best_effort":
        # readers keep all: a reader that lags a message period keeps what arrived (the recorder
        # records it; an agent takes the newest); depth does not enter the QoS match
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL if reader else HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.VOLATILE,
        )
    return lockstep_qos(depth, reader=reader)


def matched_peers(node, topic, publisher, recorder="blf_bag", counts=None):
    """Readers matched to *publisher* of *topic* that are not the MCAP recorder (nor, with *counts*,
    a reader whose node name it refuses): the matched count minus those subscriptions the node has
    discovered on the topic (one discovered but not matched yet only makes this stricter)."""
    others = sum(
        1
        for i in node.get_subscriptions_info_by_topic(topic)
        if i.node_name == recorder or (counts is not None and not counts(i.node_name))
    )
    return publisher.get_subscription_count() - others


STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


PLAN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=MISSION_MAX_COMMANDS,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""The plan's versions and their acknowledgements: reliable, and transient local with room for a
mission's every command, so that an agent that starts late still gets every version."""


SWARM_PROGRESS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
"""The swarm's progress (/swarm/progress): frequent, each superseding the last."""


PROGRESS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
"""The recorder's progress reports: frequent, each superseding the last, so volatile; keep-all so that
another run's reports on a shared topic cannot push one of this run's out before it is read."""


class RunIdentity:
    """A node's run id and the other runs it has seen on its topics.

    ``ours(run_id, topic)`` is True for this run's messages; a message of another run
    is to be dropped, and the first one of each other run is reported as a warning
    naming that run, the topic and the domain. ``foreign`` lists them (the simulator
    writes them into metrics.json). While ``run_id`` is None (an agent started
    without one, before its first state), nothing is ours.
    """

    def __init__(self, node, run_id=None):
        self.node = node
        self.run_id = run_id or None
        self.foreign = []  # [{"run_id", "topic", "step"}], first sighting of each other run
        self._seen = set()
        self.domain = node.context.get_domain_id()

    def ours(self, run_id, topic, step=None):
        if run_id == self.run_id and run_id is not None:
            return True
        if self.run_id is not None and run_id not in self._seen:
            self._seen.add(run_id)
            self.foreign.append({"run_id": run_id, "topic": topic, "step": step})
            who = f"run id {run_id}" if run_id is not None else "with no run id"
            at = f" (its step {step})" if step is not None else ""
            self.node.get_logger().warning(
                f"another swarm, {who}, is publishing on {topic}{at} in domain {self.domain}: this run "
                f"({self.run_id}) ignores its messages"
            )
        return False


def describe(text, fmin=None, fmax=None, imin=None, imax=None, read_only=True):
    d = ParameterDescriptor(description=text, read_only=read_only)
    if fmin is not None:
        d.floating_point_range = [FloatingPointRange(from_value=fmin, to_value=fmax, step=0.0)]
    if imin is not None:
        d.integer_range = [IntegerRange(from_value=imin, to_value=imax, step=1)]
    return d


def optional(node, name):
    """Value of a declared parameter, or None where it was declared without a value and not set."""
    try:
        return node.get_parameter(name).value
    except ParameterUninitializedException:
        return None


def refuse_undeclared(node):
    """Refuse parameters given to *node* (``-p``, a params file) that it does not declare.

    rclpy ignores them silently, so ``-p horizon:=5.0`` (a scenario key, not a node
    parameter) would run the scenario's horizon unchanged. Called by every node once
    it has declared all of its parameters.

    Raises
    ------
    ConfigError naming the first unknown parameter and how scenario keys are set.
    """
    given = getattr(node, "_parameter_overrides", {})  # rclpy keeps no public list of them
    unknown = sorted(set(given) - set(node._parameters))
    if unknown:
        raise ConfigError(
            f"parameter {unknown[0]}: not a parameter of node {node.get_fully_qualified_name()}"
            + (f" (nor {', '.join(unknown[1:4])})" if len(unknown) > 1 else "")
            + f"; a scenario key is set with -p \"overrides:=['{unknown[0]}=VALUE']\" (as blf-run "
            "--set), a gain with -p gains.NAME:=VALUE"
        )


def declare_run_parameters(node):
    """Declare the parameters every blf node reads and build the validated Scenario.

    Parameters (all read-only)
    --------------------------
    scenario : string          the scenario: a name installed with blf_sim (``s1_distributed``: its
                               share/blf_sim/config/s1_distributed.yaml) or a YAML file
    overrides : string[]       KEY=VALUE entries as blf-run --set
    topology.agent_ids, topology.edges : int[];  topology.weights, topology.adjacency : double[];
    topology.names : string[]  the topology (a ROS 2 params YAML via --params-file); when
                               given it replaces the scenario's topology
    gains.<name> : double      overrides of single gains (NaN: the scenario's value)
    step_timeout : double      s to wait for any expected message before giving up
    qos_depth : int            history depth of the lockstep topics
    run_id : int               identity of the run, 1..2^32-1 (0: the simulator draws one, the
                               agents take the simulator's); see RunIdentity

    Returns
    -------
    (Scenario, step_timeout, qos_depth, run_id or None)

    Raises
    ------
    ConfigError naming the parameter or key and the value.
    """
    node.declare_parameter("scenario", "", describe("scenario: an installed name (s1_distributed) or a YAML file"))
    node.declare_parameter(
        "overrides", Parameter.Type.STRING_ARRAY, describe("KEY=VALUE overrides of the scenario, as blf-run --set")
    )
    node.declare_parameter("topology.agent_ids", Parameter.Type.INTEGER_ARRAY, describe("agent ids of the topology"))
    node.declare_parameter("topology.edges", Parameter.Type.INTEGER_ARRAY, describe("flat list of id pairs"))
    node.declare_parameter("topology.weights", Parameter.Type.DOUBLE_ARRAY, describe("one weight per edge, > 0"))
    node.declare_parameter("topology.adjacency", Parameter.Type.DOUBLE_ARRAY, describe("row-major N*N adjacency"))
    node.declare_parameter(
        "topology.names",
        Parameter.Type.STRING_ARRAY,
        describe("the agents' ROS names (namespaces), default agent_<id>"),
    )
    for name in cfg.GAIN_NAMES:
        node.declare_parameter(
            f"gains.{name}", float("nan"), describe(f"override of gain {name} (NaN: the scenario's value)")
        )
    node.declare_parameter(
        "step_timeout", 10.0, describe("seconds to wait for an expected message", *LAUNCH_TIMEOUTS["step_timeout"])
    )
    node.declare_parameter("qos_depth", 50, describe("history depth of the lockstep topics", imin=1, imax=10000))
    node.declare_parameter(
        "run_id",
        0,
        describe(
            "identity of the run (0: drawn by the simulator, taken from its first state by the agents)",
            imin=0,
            imax=RUN_ID_MAX,
        ),
    )

    from .share import find_scenario

    spec = node.get_parameter("scenario").value
    if not spec:
        raise ConfigError("parameter scenario: not set (--ros-args -p scenario:=s1_distributed, or a YAML file)")
    path = find_scenario(spec)
    overrides = list(optional(node, "overrides") or [])
    for name in cfg.GAIN_NAMES:
        v = node.get_parameter(f"gains.{name}").value
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            overrides.append(f"gains.{name}={v!r}")
    topo = {}
    for key in ("agent_ids", "edges", "weights", "adjacency", "names"):
        v = optional(node, f"topology.{key}")
        if v is not None:
            topo[key] = list(v)
    scn = cfg.load_scenario(path, overrides, topology=topo or None, require_mode="distributed")
    timeout = float(node.get_parameter("step_timeout").value)
    depth = int(node.get_parameter("qos_depth").value)
    return scn, timeout, depth, int(node.get_parameter("run_id").value) or None
