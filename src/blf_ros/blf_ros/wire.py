"""The lockstep messages on the wire: (step, agent id, float64 values, flag) <-> CDR bytes.

The nodes publish and read their lockstep messages as CDR bytes (no generated
message objects on the hot path); the bytes are ordinary ``blf_swarm_msgs``
messages for every other reader (``ros2 topic echo``, the recorder, the relay).
``cdr.py`` holds the general codec and the fixed-offset layouts this builds on.
"""

import functools
import math
import struct
from collections import namedtuple

import numpy as np
from rosgraph_msgs.msg import Clock

from blf_core import kernels as kn
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState

from .cdr import Layout


def stamp_parts(t):
    """(sec, nanosec) of a builtin_interfaces/Time for t seconds."""
    sec = int(math.floor(t))
    return sec, int(round((t - sec) * 1e9)) % 1_000_000_000


def stamp_of(node_clock_msg, t):
    node_clock_msg.sec, node_clock_msg.nanosec = stamp_parts(t)
    return node_clock_msg


def _header(t):
    sec, nanosec = stamp_parts(t)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": FRAME_ID}


FRAME_ID = "world"
_STAMP, _U64, _U32 = struct.Struct("<iI"), struct.Struct("<Q"), struct.Struct("<I")


Message = namedtuple("Message", "step agent_id values flag run_id")
"""A decoded lockstep message: step, sender, float64 values (a copy), flag, run id."""


class Wire:
    """One lockstep message type as (step, agent_id, float64 values, flag, run_id) <-> CDR bytes.

    *floats* are the message's float64 fields (arrays expanded) in the order of the
    values; *flag* an optional boolean field. Bytes with the layout of our own
    publishers (frame_id "world", the run's sequence lengths) are read and written
    through one float64 view (cdr.Layout); any other layout, e.g. a message typed
    by hand with ``ros2 topic pub``, goes through the generic :class:`cdr.Codec`. Both
    give the values bit for bit (test_cdr.py).
    """

    def __init__(self, msg_type, floats, flag=None, ints=None, u32=(), **sequences):
        sample = {"header": _header(0.0)}
        for name, t in msg_type.get_fields_and_field_types().items():
            if name != "header":
                if t.startswith("sequence"):
                    sample[name] = np.zeros(sequences.get(name, 0), dtype=np.uint32 if "int" in t else float)
                elif t.endswith("]"):
                    sample[name] = np.zeros(int(t[t.index("[") + 1 : -1]))
                else:
                    sample[name] = 0
        self.layout = Layout(msg_type, sample)
        self.floats, self.flag = list(floats), flag
        self.idx = self.layout.doubles(self.floats)
        self.size = len(self.idx)
        self.o_stamp = self.layout.offset("header.stamp.sec")  # nanosec follows it
        self.o_step, self.o_id = self.layout.offset("step"), self.layout.offset("agent_id")
        self.o_run = self.layout.offset("run_id")
        self.o_flag = self.layout.offset(flag) if flag else None
        # an unsigned 32-bit sequence (the membership epochs) and scalar uint32 fields besides the ids
        self.ints, self.n_ints = ints, sequences.get(ints, 0) if ints else 0
        self.o_ints = self.layout.offset(ints) if ints else None
        self.o_u32 = {name: self.layout.offset(name) for name in u32}

    def encode(self, t, step, agent_id, values, flag=False, run_id=0, stamp_ns=None, ints=None, **u32):
        """CDR bytes of a message of run *run_id* stamped t (s), or *stamp_ns* (int ns) if given,
        for *step* from *agent_id* with *values* (size,); *ints* the uint32 sequence (n_ints,) and
        *u32* the named uint32 fields, where the wire has them."""
        buf = bytearray(self.layout.template)
        if ints is not None and self.n_ints:
            np.frombuffer(buf, "<u4", self.n_ints, self.o_ints)[:] = ints
        for name, v in u32.items():
            _U32.pack_into(buf, self.o_u32[name], int(v))
        _STAMP.pack_into(
            buf, self.o_stamp, *(stamp_parts(t) if stamp_ns is None else divmod(int(stamp_ns), 1_000_000_000))
        )
        _U64.pack_into(buf, self.o_step, step)
        _U32.pack_into(buf, self.o_id, agent_id)
        _U32.pack_into(buf, self.o_run, run_id)
        if self.o_flag is not None:
            buf[self.o_flag] = 1 if flag else 0
        np.frombuffer(buf, "<f8", self.layout.n_doubles, 4)[self.idx] = values
        return bytes(buf)

    def stamp_ns(self, data):
        """header.stamp of CDR bytes in integer ns (the asynchronous protocol's time)."""
        if self.layout.matches(data):
            sec, nsec = _STAMP.unpack_from(data, self.o_stamp)
            return sec * 1_000_000_000 + nsec
        st = self.layout.codec.decode(data).header.stamp
        return int(st.sec) * 1_000_000_000 + int(st.nanosec)

    def decode(self, data):
        """The :data:`Message` of CDR bytes."""
        if self.layout.matches(data):
            v = np.frombuffer(data, "<f8", self.layout.n_doubles, 4)[self.idx]
            return Message(
                _U64.unpack_from(data, self.o_step)[0],
                _U32.unpack_from(data, self.o_id)[0],
                v,
                bool(data[self.o_flag]) if self.o_flag is not None else False,
                _U32.unpack_from(data, self.o_run)[0],
            )
        m = self.layout.codec.decode(data)
        v = np.concatenate([np.asarray(getattr(m, f), dtype=float).reshape(-1) for f in self.floats])
        return Message(
            int(m.step), int(m.agent_id), v, bool(getattr(m, self.flag)) if self.flag else False, int(m.run_id)
        )

    def int_fields(self, data):
        """(the uint32 sequence (a copy; empty if the bytes carry none), {name: value} of the
        uint32 fields) of CDR bytes."""
        if self.layout.matches(data):
            seq = np.frombuffer(data, "<u4", self.n_ints, self.o_ints).copy() if self.n_ints else np.zeros(0, np.uint32)
            return seq, {n: _U32.unpack_from(data, o)[0] for n, o in self.o_u32.items()}
        m = self.layout.codec.decode(data)
        seq = np.asarray(getattr(m, self.ints), dtype=np.uint32).copy() if self.ints else np.zeros(0, np.uint32)
        return seq, {n: int(getattr(m, n)) for n in self.o_u32}

    def head(self, data):
        """(step, agent_id, run_id) of CDR bytes without their values (what the recorder
        reads), or None if they do not decode."""
        if self.layout.matches(data):
            return (
                _U64.unpack_from(data, self.o_step)[0],
                _U32.unpack_from(data, self.o_id)[0],
                _U32.unpack_from(data, self.o_run)[0],
            )
        try:
            m = self.layout.codec.decode(data)
        except (ValueError, IndexError, struct.error):
            return None
        return int(m.step), int(m.agent_id), int(m.run_id)

    def run_of(self, data):
        """The run id of CDR bytes, or None if they do not decode."""
        h = self.head(data)
        return None if h is None else h[2]


_CLOCK = Layout(Clock, {"clock": {"sec": 0, "nanosec": 0}})


def clock_cdr(t):
    """The serialized rosgraph_msgs/Clock of simulated time t (s)."""
    buf = bytearray(_CLOCK.template)
    _STAMP.pack_into(buf, _CLOCK.offset("clock.sec"), *stamp_parts(t))
    return bytes(buf)


STATE_WIRE = Wire(AgentState, ["position", "velocity", "euler", "body_rates"])
"""AgentState: values = the (12,) state row (blf_core.model.dynamics layout)."""

CONTROL_TIMING = ("state_stamp", "lateness", "neighbour_age_max", "neighbour_age_mean", "stale")
"""AgentControl's timing fields (real-time mode), in the order of the values' tail."""
CONTROL_FLOATS = [
    "thrust",
    "torque",
    "desired_euler",
    "ab5",
    "ab1",
    "ae1",
    "ab3",
    "ae3",
    "alpha2",
    "alpha4",
    *CONTROL_TIMING,
]
CONTROL_WIRE = Wire(AgentControl, CONTROL_FLOATS, flag="saturated")
"""AgentControl: values = [u (4), the diagnostics CONTROL_D of a kernels.D_* row, CONTROL_TIMING],
flag = saturated (:func:`control_values`, :func:`control_parts`)."""
CONTROL_D = np.array(
    [
        kn.D_X5D,
        kn.D_X5D + 1,
        kn.D_X5D + 2,
        kn.D_AB5,
        kn.D_AB1,
        kn.D_AE1,
        kn.D_AB3,
        kn.D_AE3,
        kn.D_ALPHA2,
        kn.D_ALPHA4,
        kn.D_ALPHA4 + 1,
    ]
)
_ND = len(CONTROL_D)


def control_values(u, D, timing=None):
    """The values of an AgentControl: control u (4,), diagnostics row D (kernels.D_LEN), and the
    timing fields (CONTROL_TIMING; zeros in the lockstep)."""
    return np.concatenate([u, D[CONTROL_D], np.zeros(len(CONTROL_TIMING)) if timing is None else timing])


def control_parts(v):
    """(u (4,), diagnostics in CONTROL_D order, timing (CONTROL_TIMING order)) of decoded AgentControl values."""
    return v[0:4], v[4 : 4 + _ND], v[4 + _ND :]


CONSENSUS_FLOATS = [
    "e1",
    "e3",
    "e1_dot",
    "e3_dot",
    "q_ab1",
    "q_ae1",
    "r_ae1",
    "q_ab3",
    "q_ae3",
    "r_ae3",
    "q_alpha2",
    "q_alpha4",
    "r_alpha2",
    "r_alpha4",
]
"""ConsensusState's float64 fields in the order of a kernel message row from kernels.M_E1 on."""


@functools.lru_cache(maxsize=None)
def consensus_wire(n, members=False, rows=False):
    """ConsensusState of an N-agent run: values = message row[M_E1:M_E1 + size], size =
    kernels.wire_len(N, rows): with *rows* (the sum-preserving form) the per-row inputs too,
    else they are empty. With *members* (real time) the N membership epochs and the topology
    version as well."""
    return Wire(
        ConsensusState,
        CONSENSUS_FLOATS,
        ints="membership",
        u32=("topology_version",),
        q_alpha2=n,
        q_alpha4=2 * n,
        r_alpha2=n if rows else 0,
        r_alpha4=2 * n if rows else 0,
        membership=n if members else 0,
    )


def consensus_wire_of(scn, members=False):
    """:func:`consensus_wire` of scenario *scn* (its N and ``consensus.row_inputs``)."""
    return consensus_wire(scn.n, members, scn.row_inputs != "paper")


@functools.lru_cache(maxsize=None)
def control_wire(n):
    """AgentControl of the real-time mode of an N-agent run: CONTROL_WIRE's values, and the
    sender's N membership epochs."""
    return Wire(AgentControl, CONTROL_FLOATS, flag="saturated", ints="membership", membership=n)
