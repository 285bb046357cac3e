"""The lockstep's own CDR codec (blf_ros.cdr) against rclpy's serializer.

The nodes publish and read bytes through blf_ros.wire.Wire (cdr.Layout for their own
layout, Codec for any other); every other subscriber (recorder, ros2 topic echo)
uses rclpy's typesupport.
Both directions must agree on every field, for random contents and lengths.
"""

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from blf_ros import wire as bw
from blf_ros.cdr import Codec
from blf_core.control.distributed import ConsensusMsg
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

TYPES = [AgentState, ConsensusState, AgentControl, String, Clock]


def random_values(msg_type, rng):
    """A dict of random field values (nested messages as dicts) for *msg_type*."""
    out = {}
    for name, t in msg_type.get_fields_and_field_types().items():
        if t in ("double", "float"):
            out[name] = (
                float(rng.normal() * 10.0 ** int(rng.integers(-300, 300)))
                if t == "double"
                else float(np.float32(rng.normal()))
            )
        elif t in ("uint64", "uint32", "int32"):
            bits = {"uint64": 64, "uint32": 32, "int32": 31}[t]
            v = (
                int(rng.integers(0, 2**32)) << (bits - 32) | int(rng.integers(0, 2**32))
                if bits == 64
                else int(rng.integers(0, 2**bits))
            )
            out[name] = -v if t == "int32" and rng.integers(2) else v
        elif t == "boolean":
            out[name] = bool(rng.integers(2))
        elif t == "string":
            out[name] = "".join(rng.choice(list("abcxyz/_ä"), rng.integers(0, 12)))
        elif t.startswith("double["):
            out[name] = rng.normal(size=int(t[7:-1]))
        elif t == "sequence<double>":  # empty a quarter of the time: Fast CDR does not align those
            out[name] = rng.normal(size=0 if rng.random() < 0.25 else rng.integers(1, 40))
        elif t == "sequence<uint32>":
            out[name] = rng.integers(0, 2**32, size=rng.integers(0, 6), dtype=np.uint64).astype(np.uint32)
        else:
            pkg, typ = t.split("/")
            import importlib

            out[name] = random_values(getattr(importlib.import_module(f"{pkg}.msg"), typ), rng)
    return out


def fill(msg, values):
    for k, v in values.items():
        if isinstance(v, dict):
            fill(getattr(msg, k), v)
        else:
            setattr(msg, k, v)
    return msg


def assert_same(decoded, values):
    for k, v in values.items():
        got = getattr(decoded, k)
        if isinstance(v, dict):
            assert_same(got, v)
        elif isinstance(v, (np.ndarray, list)):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(v), err_msg=k)
        else:
            assert got == v, (k, got, v)


def _empty_sequences(values):
    return sum(
        _empty_sequences(v)
        if isinstance(v, dict)
        else int(isinstance(v, (np.ndarray, list)) and np.asarray(v).ndim == 1 and len(v) == 0)
        for v in values.values()
    )


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_codec_agrees_with_rclpy_both_ways(msg_type):
    """Random messages, empty sequences among them: rclpy reads our bytes and we read rclpy's.
    rclpy sizes its buffer as if every empty sequence were aligned (it is not), so its bytes
    may be longer by that padding, never otherwise (cdr module docstring)."""
    rng = np.random.default_rng(11)
    codec = Codec(msg_type)
    empties = 0
    for _ in range(200):
        values = random_values(msg_type, rng)
        ours = codec.encode(values)
        theirs = serialize_message(fill(msg_type(), values))
        e = _empty_sequences(values)
        empties += e
        assert len(ours) == len(theirs) if e == 0 else len(ours) <= len(theirs) <= len(ours) + 8 * e
        assert_same(deserialize_message(ours, msg_type), values)  # rclpy reads our bytes
        assert_same(codec.decode(theirs), values)  # we read rclpy's bytes
    if msg_type.__name__ == "ConsensusState":
        assert empties > 50  # the case that matters was drawn


def _fields_of(wire, m):
    return np.concatenate([np.asarray(getattr(m, f), dtype=float).reshape(-1) for f in wire.floats])


@pytest.mark.parametrize("which", ["state", "control", "consensus"])
def test_fixed_layout_wire_agrees_with_rclpy_both_ways(which):
    """The nodes' fast path (blf_ros.wire.Wire over cdr.Layout): our bytes read by rclpy and
    rclpy's bytes read by us, every float bit for bit, for our layout and for foreign ones."""
    rng = np.random.default_rng(7)
    n = 6
    wire, msg_type = {
        "state": (bw.STATE_WIRE, AgentState),
        "control": (bw.CONTROL_WIRE, AgentControl),
        "consensus": (bw.consensus_wire(n), ConsensusState),
    }[which]
    for trial in range(100):
        values = rng.normal(size=wire.size) * 10.0 ** rng.integers(-300, 300, size=wire.size)
        step, aid, t, flag = int(rng.integers(0, 2**62)), int(rng.integers(0, 2**32)), trial * 0.01, bool(trial % 2)
        run = int(rng.integers(0, 2**32))
        data = wire.encode(t, step, aid, values, flag, run_id=run)
        m = deserialize_message(data, msg_type)
        np.testing.assert_array_equal(_fields_of(wire, m), values)
        assert (m.step, m.agent_id, m.run_id, m.header.frame_id) == (step, aid, run, "world")
        assert wire.run_of(data) == run
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == bw.stamp_parts(t)
        if wire.flag:
            assert getattr(m, wire.flag) == flag
        assert wire.layout.matches(serialize_message(m))  # rclpy's bytes have our layout
        k, a, back, f, r = wire.decode(serialize_message(m))
        assert (k, a, f, r) == (step, aid, flag if wire.flag else False, run)
        np.testing.assert_array_equal(back, values)
        m.header.frame_id = "map"  # a foreign publisher: generic path
        if which == "consensus":
            m.q_alpha2 = rng.normal(size=n + 1)
        assert not wire.layout.matches(serialize_message(m))
        k, a, back, _, r = wire.decode(serialize_message(m))
        np.testing.assert_array_equal(back, _fields_of(wire, m))
        assert r == run and wire.run_of(serialize_message(m)) == run
    assert wire.run_of(b"\x00\x01\x00\x00" + bytes(6)) is None  # truncated: not a run's


@pytest.mark.parametrize("rows", [False, True])
def test_consensus_wire_carries_the_kernel_message_row(rows):
    """ConsensusState's floats in CONSENSUS_FLOATS order are a kernel message row from M_E1 on:
    all of it in the sum-preserving form, without the per-row inputs (empty) in the paper's."""
    from blf_core import kernels as kn
    from blf_core.control.distributed import message_from_row, message_row

    rng = np.random.default_rng(5)
    n = 4
    row = rng.normal(size=kn.msg_len(n))
    row[kn.M_STEP], row[kn.M_ID] = 41, 3
    c = message_from_row(row)
    wire = bw.consensus_wire(n, rows=rows)
    assert wire.size == kn.wire_len(n, rows) == (kn.msg_len(n) - kn.M_E1 if rows else kn.m_rows(n) - kn.M_E1)
    m = deserialize_message(wire.encode(0.41, 41, 3, row[kn.M_E1 : kn.M_E1 + wire.size]), ConsensusState)
    for f in ConsensusMsg.__dataclass_fields__:
        if f.startswith("r_alpha") and not rows:
            assert len(getattr(m, f)) == 0, f
            continue
        np.testing.assert_array_equal(np.asarray(getattr(m, f)), getattr(c, f), err_msg=f)
    back = np.zeros_like(row)
    message_row(c, back)
    np.testing.assert_array_equal(back, row)


def test_codec_rejects_what_it_cannot_encode():
    with pytest.raises(ValueError, match="torque: expected 3 values"):
        Codec(AgentControl).encode({**random_values(AgentControl, np.random.default_rng(1)), "torque": [1.0, 2.0]})
    with pytest.raises(ValueError, match="not little-endian CDR"):
        Codec(AgentState).decode(b"\x00\x00\x00\x00" + bytes(128))


def test_clock_bytes_are_an_ordinary_clock_message():
    for t in (0.0, 1.25, 59.99, 12345.678):
        m = deserialize_message(bw.clock_cdr(t), Clock)
        assert (m.clock.sec, m.clock.nanosec) == bw.stamp_parts(t)
        assert bw.clock_cdr(t) == serialize_message(m)
