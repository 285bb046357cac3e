"""The lockstep's own CDR codec (blf_agent.cdr) against rclpy's serializer.

The nodes publish bytes made by Codec.encode and read bytes with Codec.decode;
every other subscriber (recorder, ros2 topic echo) uses rclpy's typesupport.
Both directions must agree on every field, for random contents and lengths.
"""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from blf_agent import ros_common as rc
from blf_agent.cdr import Codec
from blf_core.distributed import ConsensusMsg
from blf_swarm_msgs.msg import AgentControl, AgentState, ConsensusState
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

TYPES = [AgentState, ConsensusState, AgentControl, String, Clock]


def random_values(msg_type, rng):
    """A dict of random field values (nested messages as dicts) for *msg_type*."""
    out = {}
    for name, t in msg_type.get_fields_and_field_types().items():
        if t in ("double", "float"):
            out[name] = float(rng.normal() * 10.0 ** int(rng.integers(-300, 300))) if t == "double" else float(
                np.float32(rng.normal()))
        elif t in ("uint64", "uint32", "int32"):
            bits = {"uint64": 64, "uint32": 32, "int32": 31}[t]
            v = int(rng.integers(0, 2 ** 32)) << (bits - 32) | int(rng.integers(0, 2 ** 32)) if bits == 64 else \
                int(rng.integers(0, 2 ** bits))
            out[name] = -v if t == "int32" and rng.integers(2) else v
        elif t == "boolean":
            out[name] = bool(rng.integers(2))
        elif t == "string":
            out[name] = "".join(rng.choice(list("abcxyz/_ä"), rng.integers(0, 12)))
        elif t.startswith("double["):
            out[name] = rng.normal(size=int(t[7:-1]))
        elif t == "sequence<double>":
            out[name] = rng.normal(size=rng.integers(0, 40))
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
        elif isinstance(v, np.ndarray):
            np.testing.assert_array_equal(np.asarray(got), v, err_msg=k)
        else:
            assert got == v, (k, got, v)


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_codec_agrees_with_rclpy_both_ways(msg_type):
    rng = np.random.default_rng(11)
    codec = Codec(msg_type)
    for _ in range(200):
        values = random_values(msg_type, rng)
        ours = codec.encode(values)
        theirs = serialize_message(fill(msg_type(), values))
        assert len(ours) == len(theirs)
        assert_same(deserialize_message(ours, msg_type), values)      # rclpy reads our bytes
        assert_same(codec.decode(theirs), values)                     # we read rclpy's bytes


def test_consensus_round_trip_is_bit_exact():
    rng = np.random.default_rng(5)
    n = 6
    c = ConsensusMsg(step=41, agent_id=3, e1=rng.normal(), e3=rng.normal(size=2), e1_dot=rng.normal(),
                     e3_dot=rng.normal(size=2), q_ab1=rng.normal(), q_ae1=rng.normal(), r_ae1=rng.normal(),
                     q_alpha2=rng.normal(size=n), q_ab3=rng.normal(), q_ae3=rng.normal(), r_ae3=rng.normal(),
                     q_alpha4=rng.normal(size=2 * n))
    data = rc.consensus_to_cdr(c, 0.41)
    for m in (rc.CONSENSUS.decode(data), deserialize_message(data, ConsensusState)):
        back = rc.msg_to_consensus(m)
        for f in ConsensusMsg.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(back, f), getattr(c, f), err_msg=f)
    m = deserialize_message(data, ConsensusState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (0, 410_000_000, "world")


def test_codec_rejects_what_it_cannot_encode():
    with pytest.raises(ValueError, match="torque: expected 3 values"):
        Codec(AgentControl).encode({**random_values(AgentControl, np.random.default_rng(1)), "torque": [1.0, 2.0]})
    with pytest.raises(ValueError, match="not little-endian CDR"):
        Codec(AgentState).decode(b"\x00\x00\x00\x00" + bytes(128))
