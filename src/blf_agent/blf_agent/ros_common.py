"""ROS glue shared by the agent and simulator nodes: topic names, QoS, parameters,
and conversions between blf_core data and blf_swarm_msgs messages.

Topics (``<a>`` is the agent id)::

    /blf/agent_<a>/state      blf_swarm_msgs/AgentState      simulator -> agent a
    /blf/agent_<a>/consensus  blf_swarm_msgs/ConsensusState  agent a   -> a's graph neighbours
    /blf/agent_<a>/control    blf_swarm_msgs/AgentControl    agent a   -> simulator
    /blf/agent_<a>/fault      std_msgs/String                agent a   -> simulator (why it stopped)
    /blf/agent_<a>/pose       geometry_msgs/PoseStamped      simulator (RViz)
    /blf/markers              visualization_msgs/MarkerArray simulator (desired positions, formation edges)
    /blf/sim/status           std_msgs/String                simulator: "running", "completed", "stopped: ..."
    /clock                    rosgraph_msgs/Clock            simulator (simulated time)
"""
import functools
import math
import pathlib
import struct
import time

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from blf_core import config as cfg
from blf_core import kernels as kn
from blf_core.errors import ConfigError
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState
from rosgraph_msgs.msg import Clock

from .cdr import Layout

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


# the lockstep messages travel serialized: nodes subscribe with raw=True and publish bytes
# (STATE_WIRE, CONTROL_WIRE, consensus_wire below; cdr.py)

MARKERS_TOPIC = f"{NS}/markers"
STATUS_TOPIC = f"{NS}/sim/status"


def param_services():
    """Whether nodes offer the ROS parameter services (``ros2 param``): ``BLF_PARAM_SERVICES=1``.

    Off by default: the six services per node enlarge every wait set the executor
    builds, and halved the lockstep rate (92 vs 180 steps/s for N = 3 here). The
    parameters are read-only and written to the run directory's params.yaml anyway.
    """
    import os
    return os.environ.get("BLF_PARAM_SERVICES", "0") == "1"


class Finished(Exception):
    """A node's normal or faulty end: *code* is the process exit code, the message says why."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


def linger(ex, seconds=0.5):
    """Keep spinning briefly after a node finished, so that reliable messages in flight
    (its last control, the simulator's status) reach their readers."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            ex.spin_once(timeout_sec=0.05)
        except Finished:
            pass


def profiled(main, name):
    """Run ``main()``; with ``BLF_PROFILE_DIR`` set, under cProfile, the statistics
    written to ``$BLF_PROFILE_DIR/<name>-<pid>.prof`` (read them with ``python -m pstats``).
    ``BLF_PROFILE_CLOCK=cpu`` profiles process CPU time instead of wall time (with more
    processes than cores, wall time also counts the time a process was preempted)."""
    import os
    d = os.environ.get("BLF_PROFILE_DIR")
    if not d:
        return main()
    import cProfile
    prof = cProfile.Profile(time.process_time) if os.environ.get("BLF_PROFILE_CLOCK") == "cpu" else cProfile.Profile()
    try:
        return prof.runcall(main)
    finally:
        pathlib.Path(d).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(pathlib.Path(d) / f"{name}-{os.getpid()}.prof"))


def make_executor():
    """The executor of a blf node, chosen by ``BLF_EXECUTOR``:

    - ``lean`` (default): :class:`LeanExecutor`, one reused wait set, no tasks;
    - ``single``: rclpy's SingleThreadedExecutor;
    - ``events``: rclpy.experimental.EventsExecutor (stalled at 100 % CPU in the
      simulator here and ignored SIGTERM: not recommended).
    """
    import os
    kind = os.environ.get("BLF_EXECUTOR", "lean")
    if kind == "lean":
        return LeanExecutor()
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind != "single":
        raise ConfigError(f"BLF_EXECUTOR: must be 'lean', 'single' or 'events', got {kind!r}")
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


class LeanExecutor:
    """A single-threaded executor for nodes whose entities are fixed after construction.

    rclpy's SingleThreadedExecutor rebuilds its wait set in Python on every
    ``spin_once`` and wraps each callback in a Task; in the lockstep that was about
    half of every node's CPU time (profile: docs/ARCHITECTURE.md, Performance). This
    one builds the entity lists once (at the first spin after ``add_node``), re-adds
    the same handles to one ``rcl`` wait set per wait, and, for each ready
    subscription, takes *every* queued message and calls the callback directly.
    Callbacks run in the order: timers, subscriptions, services, QoS events,
    guard conditions; an exception raised by a callback leaves ``spin_once``, as
    with rclpy's executors.

    Waitables (rclpy's QoS event handlers: two or three per publisher and
    subscription, 32 in the simulator) cost about 3 us each to add to a wait set in
    Python, more than a lockstep message; they are added only to one wait every
    *event_period* seconds (0.1 s). QoS events are level-triggered (the status stays
    set until taken), so none is lost; a deadline-missed or liveliness report comes
    at most *event_period* later.

    Supported: subscriptions (plain callbacks), timers, services, guard conditions
    and waitables that follow rclpy's protocol (QoS event handlers). Clients and
    coroutine callbacks are not (use ``BLF_EXECUTOR=single``). Entities created
    after the first spin are not seen.
    """

    def __init__(self, context=None, event_period=0.1):
        from rclpy.signals import SignalHandlerGuardCondition
        from rclpy.utilities import get_default_context
        self._context = context or get_default_context()
        self._sigint_gc = SignalHandlerGuardCondition(self._context)
        self._nodes = []
        self._ws = None
        self._event_period = float(event_period)
        self._next_events = 0.0

    def add_node(self, node):
        if node in self._nodes:
            return False
        self._nodes.append(node)
        self._ws = None
        return True

    def remove_node(self, node):
        if node in self._nodes:
            self._nodes.remove(node)
            self._ws = None

    def get_nodes(self):
        return list(self._nodes)

    def _build(self):
        import inspect
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.subscription import Subscription
        subs, timers, srvs, guards, waitables = [], [], [], [], []
        for n in self._nodes:
            if list(n.clients):
                raise ConfigError(f"LeanExecutor: node {n.get_name()} has service clients; use BLF_EXECUTOR=single")
            subs += list(n.subscriptions)
            timers += list(n.timers)
            srvs += list(n.services)
            guards += list(n.guards)
            waitables += list(n.waitables)
        for e in subs + timers + srvs:
            if inspect.iscoroutinefunction(e.callback):
                raise ConfigError(f"LeanExecutor: coroutine callback {e.callback!r}; use BLF_EXECUTOR=single")
        counts = [w.get_num_entities() for w in waitables]
        self._ws = _rclpy.WaitSet(len(subs) + sum(c.num_subscriptions for c in counts),
                                  len(guards) + 1 + sum(c.num_guard_conditions for c in counts),
                                  len(timers) + sum(c.num_timers for c in counts),
                                  sum(c.num_clients for c in counts),
                                  len(srvs) + sum(c.num_services for c in counts),
                                  sum(c.num_events for c in counts), self._context.handle)
        with_info = Subscription.CallbackType.WithMessageInfo
        self._subs = [(s.handle, s.handle.pointer, s.msg_type, s.raw, s.callback,
                       s._callback_type is with_info) for s in subs]
        self._timers = [(t.handle, t.handle.pointer, t.callback) for t in timers]
        self._srvs = [(s, s.handle.pointer) for s in srvs]
        self._guards = [(g, g.handle.pointer) for g in guards]
        self._waitables = waitables

    def spin_once(self, timeout_sec=None):
        """Wait up to *timeout_sec* (None: forever) for work and do all of it."""
        if self._ws is None:
            self._build()
        if not self._context.ok():
            raise ExternalShutdownException()
        ws = self._ws
        ws.clear_entities()
        for h, *_ in self._subs:
            ws.add_subscription(h)
        for h, _, _ in self._timers:
            ws.add_timer(h)
        for s, _ in self._srvs:
            ws.add_service(s.handle)
        for g, _ in self._guards:
            ws.add_guard_condition(g.handle)
        ws.add_guard_condition(self._sigint_gc.handle)
        now = time.monotonic()
        events = bool(self._waitables) and now >= self._next_events
        if events:
            self._next_events = now + self._event_period
            for w in self._waitables:
                w.add_to_wait_set(ws)
        elif self._waitables:
            left = self._next_events - now
            timeout_sec = left if timeout_sec is None else min(timeout_sec, left)
        ws.wait(-1 if timeout_sec is None else int(timeout_sec * 1e9))
        if not self._context.ok():
            raise ExternalShutdownException()
        if self._timers:
            ready = ws.get_ready_entities("timer")
            for h, ptr, cb in self._timers:
                if ptr in ready and h.is_timer_ready():
                    h.call_timer()
                    cb()
        ready = ws.get_ready_entities("subscription")
        for h, ptr, mtype, raw, cb, info in self._subs:
            if ptr in ready:
                while True:
                    taken = h.take_message(mtype, raw)
                    if taken is None:
                        break
                    cb(*taken) if info else cb(taken[0])
        if self._srvs:
            ready = ws.get_ready_entities("service")
            for s, ptr in self._srvs:
                if ptr in ready:
                    request, header = s.handle.service_take_request(s.srv_type.Request)
                    if header is not None:
                        s.send_response(s.callback(request, s.srv_type.Response()), header)
        for w in (self._waitables if events else ()):
            if w.is_ready(ws):
                _run_coroutine(w.execute(w.take_data()))
        if self._guards:
            ready = ws.get_ready_entities("guard_condition")
            for g, ptr in self._guards:
                if ptr in ready and g.callback is not None:
                    g.callback()

    def spin(self):
        while self._context.ok():
            self.spin_once()

    def shutdown(self, timeout_sec=None):
        if self._sigint_gc is not None:
            self._sigint_gc.destroy()
            self._sigint_gc = None
        self._nodes, self._ws = [], None
        return True


def _run_coroutine(coro):
    """Run a coroutine that never awaits a pending future (rclpy's waitable execute())."""
    try:
        coro.send(None)
    except StopIteration:
        return
    coro.close()
    raise ConfigError("LeanExecutor: a waitable's execute() awaited a future; use BLF_EXECUTOR=single")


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


def _desc(text, fmin=None, fmax=None, imin=None, imax=None, read_only=True):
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
    node.declare_parameter("scenario_file", "", _desc("scenario YAML file"))
    node.declare_parameter("overrides", Parameter.Type.STRING_ARRAY,
                           _desc("KEY=VALUE overrides of the scenario, as blf-run --set"))
    node.declare_parameter("topology.agent_ids", Parameter.Type.INTEGER_ARRAY, _desc("agent ids of the topology"))
    node.declare_parameter("topology.edges", Parameter.Type.INTEGER_ARRAY, _desc("flat list of id pairs"))
    node.declare_parameter("topology.weights", Parameter.Type.DOUBLE_ARRAY, _desc("one weight per edge, > 0"))
    node.declare_parameter("topology.adjacency", Parameter.Type.DOUBLE_ARRAY, _desc("row-major N*N adjacency"))
    for name in cfg.GAIN_NAMES:
        node.declare_parameter(f"gains.{name}", float("nan"),
                               _desc(f"override of gain {name} (NaN: the scenario's value)"))
    node.declare_parameter("step_timeout", 10.0, _desc("seconds to wait for an expected message", 0.01, 3600.0))
    node.declare_parameter("qos_depth", 50, _desc("history depth of the lockstep topics", imin=1, imax=10000))

    path = node.get_parameter("scenario_file").value
    if not path:
        raise ConfigError("parameter scenario_file: not set (--ros-args -p scenario_file:=config/....yaml)")
    p = pathlib.Path(path)
    raw = cfg.read_yaml(p, "scenario file")
    overrides = list(optional(node, "overrides") or [])
    for name in cfg.GAIN_NAMES:
        v = node.get_parameter(f"gains.{name}").value
        if v is not None and not (isinstance(v, float) and math.isnan(v)):
            overrides.append(f"gains.{name}={v!r}")
    raw = cfg.apply_overrides(raw, overrides)
    topo = {}
    for key in ("agent_ids", "edges", "weights", "adjacency"):
        v = optional(node, f"topology.{key}")
        if v is not None:
            topo[key] = list(v)
    if topo:
        raw["topology"] = topo
    scn = cfg.Scenario(raw, base_dir=p.resolve().parent, source=str(p), mode="distributed")
    timeout = float(node.get_parameter("step_timeout").value)
    depth = int(node.get_parameter("qos_depth").value)
    return scn, timeout, depth


def _stamp(t):
    """(sec, nanosec) of a builtin_interfaces/Time for t seconds."""
    sec = int(math.floor(t))
    return sec, int(round((t - sec) * 1e9)) % 1_000_000_000


def stamp_of(node_clock_msg, t):
    node_clock_msg.sec, node_clock_msg.nanosec = _stamp(t)
    return node_clock_msg



def _header(t):
    sec, nanosec = _stamp(t)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": FRAME_ID}


FRAME_ID = "world"
_STAMP, _U64, _U32 = struct.Struct("<iI"), struct.Struct("<Q"), struct.Struct("<I")


class Wire:
    """One lockstep message type as (step, agent_id, float64 values, flag) <-> CDR bytes.

    *floats* are the message's float64 fields (arrays expanded) in the order of the
    values; *flag* an optional boolean field. Bytes with the layout of our own
    publishers (frame_id "world", the run's sequence lengths) are read and written
    through one float64 view (cdr.Layout); any other layout, e.g. a message typed
    by hand with ``ros2 topic pub``, goes through the generic :class:`cdr.Codec`. Both
    give the values bit for bit (test_cdr.py).
    """

    def __init__(self, msg_type, floats, flag=None, **sequences):
        sample = {"header": _header(0.0)}
        for name, t in msg_type.get_fields_and_field_types().items():
            if name != "header":
                if t.startswith("sequence"):
                    sample[name] = np.zeros(sequences[name])
                elif t.endswith("]"):
                    sample[name] = np.zeros(int(t[t.index("[") + 1:-1]))
                else:
                    sample[name] = 0
        self.layout = Layout(msg_type, sample)
        self.floats, self.flag = list(floats), flag
        self.idx = self.layout.doubles(self.floats)
        self.size = len(self.idx)
        self.o_stamp = self.layout.offset("header.stamp.sec")       # nanosec follows it
        self.o_step, self.o_id = self.layout.offset("step"), self.layout.offset("agent_id")
        self.o_flag = self.layout.offset(flag) if flag else None

    def encode(self, t, step, agent_id, values, flag=False):
        """CDR bytes of a message stamped t (s) for *step* from *agent_id* with *values* (size,)."""
        buf = bytearray(self.layout.template)
        _STAMP.pack_into(buf, self.o_stamp, *_stamp(t))
        _U64.pack_into(buf, self.o_step, step)
        _U32.pack_into(buf, self.o_id, agent_id)
        if self.o_flag is not None:
            buf[self.o_flag] = 1 if flag else 0
        np.frombuffer(buf, "<f8", self.layout.n_doubles, 4)[self.idx] = values
        return bytes(buf)

    def decode(self, data):
        """(step, agent_id, values (a float64 copy), flag) of CDR bytes."""
        if self.layout.matches(data):
            v = np.frombuffer(data, "<f8", self.layout.n_doubles, 4)[self.idx]
            return (_U64.unpack_from(data, self.o_step)[0], _U32.unpack_from(data, self.o_id)[0], v,
                    bool(data[self.o_flag]) if self.o_flag is not None else False)
        m = self.layout.codec.decode(data)
        v = np.concatenate([np.asarray(getattr(m, f), dtype=float).reshape(-1) for f in self.floats])
        return int(m.step), int(m.agent_id), v, bool(getattr(m, self.flag)) if self.flag else False


_CLOCK = Layout(Clock, {"clock": {"sec": 0, "nanosec": 0}})


def clock_cdr(t):
    """The serialized rosgraph_msgs/Clock of simulated time t (s)."""
    buf = bytearray(_CLOCK.template)
    _STAMP.pack_into(buf, _CLOCK.offset("clock.sec"), *_stamp(t))
    return bytes(buf)


STATE_WIRE = Wire(AgentState, ["position", "velocity", "euler", "body_rates"])
"""AgentState: values = the (12,) state row (blf_core.dynamics layout)."""

CONTROL_WIRE = Wire(AgentControl, ["thrust", "torque", "desired_euler", "ab5", "ab1", "ae1", "ab3", "ae3",
                                   "alpha2", "alpha4"], flag="saturated")
"""AgentControl: values = [u (4), then the diagnostics CONTROL_D of a kernels.D_* row], flag = saturated."""
CONTROL_D = np.array([kn.D_X5D, kn.D_X5D + 1, kn.D_X5D + 2, kn.D_AB5, kn.D_AB1, kn.D_AE1, kn.D_AB3, kn.D_AE3,
                      kn.D_ALPHA2, kn.D_ALPHA4, kn.D_ALPHA4 + 1])

CONSENSUS_FLOATS = ["e1", "e3", "e1_dot", "e3_dot", "q_ab1", "q_ae1", "r_ae1", "q_ab3", "q_ae3", "r_ae3",
                    "q_alpha2", "q_alpha4"]
"""ConsensusState's float64 fields in the order of a kernel message row from kernels.M_E1 on."""


@functools.lru_cache(maxsize=None)
def consensus_wire(n):
    """ConsensusState of an N-agent run: values = message row[M_E1:] (kernels.msg_len(N) - 2)."""
    return Wire(ConsensusState, CONSENSUS_FLOATS, q_alpha2=n, q_alpha4=2 * n)
