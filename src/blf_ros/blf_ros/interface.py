"""The ROS interface of a blf swarm: topic names, QoS profiles and node parameters.

Topics (``<a>`` is the agent id)::

    /blf/agent_<a>/state      blf_swarm_msgs/AgentState      simulator -> agent a
    /blf/agent_<a>/consensus  blf_swarm_msgs/ConsensusState  agent a   -> a's graph neighbours
    /blf/agent_<a>/control    blf_swarm_msgs/AgentControl    agent a   -> simulator
    /blf/agent_<a>/fault      std_msgs/String                agent a   -> simulator (why it stopped)
    /blf/agent_<a>/pose       geometry_msgs/PoseStamped      simulator (RViz)
    /blf/markers              visualization_msgs/MarkerArray simulator (desired positions, formation edges)
    /blf/sim/status           std_msgs/String                simulator: "running", "completed", "stopped: ..."
    /clock                    rosgraph_msgs/Clock            simulator (simulated time)
    /blf/bag/status           std_msgs/String                MCAP recorder: "ready" (every lockstep publisher matched)

The lockstep messages travel serialized (``wire.py``): nodes subscribe with
``raw=True`` and publish bytes.
"""
import math
import os

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from blf_core import config as cfg
from blf_core.errors import ConfigError

NS = "/blf"


def state_topic(a):
    return f"{NS}/agent_{a}/state"


def consensus_topic(a, prefix=NS):
    return f"{prefix}/agent_{a}/consensus"


def control_topic(a):
    return f"{NS}/agent_{a}/control"


def fault_topic(a):
    return f"{NS}/agent_{a}/fault"


def pose_topic(a):
    return f"{NS}/agent_{a}/pose"


MARKERS_TOPIC = f"{NS}/markers"
STATUS_TOPIC = f"{NS}/sim/status"
RECORDER_TOPIC = f"{NS}/bag/status"
"""std_msgs/String, STATUS_QOS: the MCAP recorder says "ready" once every lockstep topic's
publisher is matched to it (the simulator waits for that with wait_for_recorder)."""


def param_services():
    """Whether nodes offer the ROS parameter services (``ros2 param``): ``BLF_PARAM_SERVICES=1``.

    Off by default: the six services per node enlarge every wait set the executor
    builds and slow the lockstep (docs/PERFORMANCE.md). The parameters are
    read-only and written to the run directory's params.yaml anyway.
    """
    return os.environ.get("BLF_PARAM_SERVICES", "0") == "1"



def lockstep_qos(depth, watchdog=None):
    """Reliable, transient-local, keep-last(depth): a message published before a
    subscriber matched is still delivered to it, so start-up order does not matter.

    With *watchdog* (s), also a deadline and an automatic liveliness lease of that
    length, so that DDS reports a silent or vanished neighbour (the agents use it on
    the consensus topics, publisher and subscriber alike: the offered values must not
    be looser than the requested ones). Readers without it (recorder, blf-topic)
    request nothing and stay compatible.
    """
    q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
    if watchdog:
        q.deadline = Duration(seconds=float(watchdog))
        q.liveliness = LivelinessPolicy.AUTOMATIC
        q.liveliness_lease_duration = Duration(seconds=float(watchdog))
    return q


STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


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


def declare_run_parameters(node):
    """Declare the parameters every blf node reads and build the validated Scenario.

    Parameters (all read-only)
    --------------------------
    scenario_file : string     scenario YAML (config/*.yaml)
    overrides : string[]       KEY=VALUE entries as blf-run --set
    topology.agent_ids, topology.edges : int[];  topology.weights, topology.adjacency : double[]
                               the topology (a ROS 2 params YAML via --params-file); when
                               given it replaces the scenario's topology
    gains.<name> : double      overrides of single gains (NaN: the scenario's value)
    step_timeout : double      s to wait for any expected message before giving up
    qos_depth : int            history depth of the lockstep topics

    Raises
    ------
    ConfigError naming the parameter or key and the value.
    """
    node.declare_parameter("scenario_file", "", describe("scenario YAML file"))
    node.declare_parameter("overrides", Parameter.Type.STRING_ARRAY,
                           describe("KEY=VALUE overrides of the scenario, as blf-run --set"))
    node.declare_parameter("topology.agent_ids", Parameter.Type.INTEGER_ARRAY, describe("agent ids of the topology"))
    node.declare_parameter("topology.edges", Parameter.Type.INTEGER_ARRAY, describe("flat list of id pairs"))
    node.declare_parameter("topology.weights", Parameter.Type.DOUBLE_ARRAY, describe("one weight per edge, > 0"))
    node.declare_parameter("topology.adjacency", Parameter.Type.DOUBLE_ARRAY, describe("row-major N*N adjacency"))
    for name in cfg.GAIN_NAMES:
        node.declare_parameter(f"gains.{name}", float("nan"),
                               describe(f"override of gain {name} (NaN: the scenario's value)"))
    node.declare_parameter("step_timeout", 10.0, describe("seconds to wait for an expected message", 0.01, 3600.0))
    node.declare_parameter("qos_depth", 50, describe("history depth of the lockstep topics", imin=1, imax=10000))

    path = node.get_parameter("scenario_file").value
    if not path:
        raise ConfigError("parameter scenario_file: not set (--ros-args -p scenario_file:=config/....yaml)")
    overrides = list(optional(node, "overrides") or [])
    for name in cfg.GAIN_NAMES:
        v = node.get_parameter(f"gains.{name}").value
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            overrides.append(f"gains.{name}={v!r}")
    topo = {}
    for key in ("agent_ids", "edges", "weights", "adjacency"):
        v = optional(node, f"topology.{key}")
        if v is not None:
            topo[key] = list(v)
    scn = cfg.load_scenario(path, overrides, mode="distributed", topology=topo or None)
    timeout = float(node.get_parameter("step_timeout").value)
    depth = int(node.get_parameter("qos_depth").value)
    return scn, timeout, depth
