"""Serialized (CDR) form of the lockstep messages, without rclpy message objects.

Creating a generated Python message object and converting it to and from C costs
more than a lockstep message's whole trip through DDS (docs/PERFORMANCE.md). The nodes therefore subscribe with
``raw=True`` and publish ``bytes``; :class:`Codec` reads and writes the wire
format directly, field by field, and :class:`Layout` gives the fixed offsets of
one layout (one frame_id, one set of sequence lengths) so that the nodes'
``blf_ros.wire.Wire`` moves all float64 fields with one numpy view. The bytes are
exactly what rclpy's ``serialize_message`` makes
(``test/ros/test_cdr.py`` checks both directions on random messages), so recorders,
``ros2 topic echo`` and every other subscriber see ordinary messages.

Wire format: the RTPS encapsulation header ``00 01 00 00`` (CDR, little endian),
then the fields in declaration order, each primitive aligned to its size (at most
8) counted from the end of that header; a string is a uint32 length including the
terminating NUL, the bytes and the NUL; an unbounded sequence a uint32 count and
the elements (aligned to their size; an empty one is not aligned, as Fast CDR
serializes it: the next field follows its count directly); a fixed array just the
elements. rclpy's ``serialize_message`` sizes its buffer as if an empty sequence were
aligned, so its bytes can end in padding our encoding does not have (same fields,
more bytes: read through the generic path). Nested messages (std_msgs/Header,
builtin_interfaces/Time) are laid out inline.

Supported field types: the numeric primitives, boolean, string, fixed arrays and
unbounded sequences of numeric primitives, and nested messages of these.
"""

import importlib
import re
import struct
from types import SimpleNamespace

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"
_PRIM = {
    "boolean": "?",
    "octet": "B",
    "char": "B",
    "uint8": "B",
    "int8": "b",
    "uint16": "H",
    "int16": "h",
    "uint32": "I",
    "int32": "i",
    "uint64": "Q",
    "int64": "q",
    "float": "f",
    "double": "d",
}
_ARRAY = re.compile(r"^(\w+)\[(\d+)\]$")
_SEQ = re.compile(r"^sequence<(\w+)>$")


def _type_of(name):
    pkg, typ = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), typ)


def _plan(msg_type):
    """[(name, kind, arg)] with kind prim / array / seq / string / nested."""
    out = []
    for name, t in msg_type.get_fields_and_field_types().items():
        if t in _PRIM:
            out.append((name, "prim", struct.Struct("<" + _PRIM[t])))
        elif t == "string":
            out.append((name, "string", None))
        elif (m := _ARRAY.match(t)) and m.group(1) in _PRIM:
            out.append((name, "array", (np.dtype("<" + _PRIM[m.group(1)]), int(m.group(2)))))
        elif (m := _SEQ.match(t)) and m.group(1) in _PRIM:
            out.append((name, "seq", np.dtype("<" + _PRIM[m.group(1)])))
        elif "/" in t and "<" not in t and "[" not in t:
            out.append((name, "nested", _plan(_type_of(t))))
        else:
            raise TypeError(f"cdr: field {name} of {msg_type.__name__}: type {t} is not supported")
    return out


_U32 = struct.Struct("<I")


def _pad(n, align):
    return (-n) % align


def _encode(plan, values, buf):
    for name, kind, arg in plan:
        v = values[name]
        if kind == "prim":
            buf += b"\x00" * _pad(len(buf) - 4, arg.size)
            buf += arg.pack(v)
        elif kind == "array":
            dt, n = arg
            a = np.asarray(v, dtype=dt)
            if a.shape != (n,):
                raise ValueError(f"cdr: field {name}: expected {n} values, got shape {a.shape}")
            buf += b"\x00" * _pad(len(buf) - 4, dt.itemsize)
            buf += a.tobytes()
        elif kind == "seq":
            a = np.asarray(v, dtype=arg).reshape(-1)
            buf += b"\x00" * _pad(len(buf) - 4, 4)
            buf += _U32.pack(a.size)
            if a.size:  # Fast CDR does not align an empty one
                buf += b"\x00" * _pad(len(buf) - 4, arg.itemsize)
                buf += a.tobytes()
        elif kind == "string":
            s = v.encode()
            buf += b"\x00" * _pad(len(buf) - 4, 4)
            buf += _U32.pack(len(s) + 1) + s + b"\x00"
        else:
            _encode(arg, v, buf)


def _decode(plan, data, off):
    out = SimpleNamespace()
    for name, kind, arg in plan:
        if kind == "prim":
            off += _pad(off - 4, arg.size)
            setattr(out, name, arg.unpack_from(data, off)[0])
            off += arg.size
        elif kind == "array":
            dt, n = arg
            off += _pad(off - 4, dt.itemsize)
            setattr(out, name, np.frombuffer(data, dt, n, off))
            off += n * dt.itemsize
        elif kind == "seq":
            off += _pad(off - 4, 4)
            n = _U32.unpack_from(data, off)[0]
            off += 4
            if n:
                off += _pad(off - 4, arg.itemsize)
                setattr(out, name, np.frombuffer(data, arg, n, off))
                off += n * arg.itemsize
            else:
                setattr(out, name, np.empty(0, arg))
        elif kind == "string":
            off += _pad(off - 4, 4)
            n = _U32.unpack_from(data, off)[0]
            setattr(out, name, bytes(data[off + 4 : off + 3 + n]).decode())
            off += 4 + n
        else:
            sub, off = _decode(arg, data, off)
            setattr(out, name, sub)
    return out, off


class Codec:
    """Encoder and decoder of one message type's CDR bytes.

    ``encode(values)`` takes a mapping field -> value (nested messages as mappings;
    arrays as sequences or numpy arrays) and returns the bytes to publish;
    ``decode(data)`` returns a namespace with the same attribute names as the message
    (arrays and sequences as read-only float64/int numpy arrays over *data*).
    """

    def __init__(self, msg_type):
        self.msg_type = msg_type
        self.plan = _plan(msg_type)

    def encode(self, values):
        buf = bytearray(ENCAPSULATION)
        _encode(self.plan, values, buf)
        return bytes(buf)

    def decode(self, data):
        if data[:2] != ENCAPSULATION[:2]:
            raise ValueError(f"cdr: {self.msg_type.__name__}: not little-endian CDR (header {bytes(data[:4])!r})")
        return _decode(self.plan, data, 4)[0]


def _walk(plan, values, off, prefix, slots, checks):
    """Offsets of every field of *values* laid out from byte *off* (as _encode lays them out)."""
    for name, kind, arg in plan:
        v, key = values[name], prefix + name
        if kind == "prim":
            off += _pad(off - 4, arg.size)
            slots[key] = (off, arg.size, 1)
            off += arg.size
        elif kind == "array":
            dt, n = arg
            off += _pad(off - 4, dt.itemsize)
            slots[key] = (off, dt.itemsize, n)
            off += n * dt.itemsize
        elif kind == "seq":
            n = np.asarray(v).size
            off += _pad(off - 4, 4)
            checks.append((off, _U32.pack(n)))
            off += 4 + (_pad(off + 4 - 4, arg.itemsize) if n else 0)
            slots[key] = (off, arg.itemsize, n)
            off += n * arg.itemsize
        elif kind == "string":
            s = v.encode()
            off += _pad(off - 4, 4)
            checks.append((off, _U32.pack(len(s) + 1) + s + b"\x00"))
            off += 4 + len(s) + 1
        else:
            off = _walk(arg, v, off, key + ".", slots, checks)
    return off


class Layout:
    """The fixed byte layout of one message type for given string contents and sequence
    lengths (those of *sample*): every field at a known offset, so that the float64
    fields can be read and written as one numpy view instead of field by field.

    A CDR double sits at an offset that is a multiple of 8 counted from the end of the
    4-byte encapsulation header, so all of them are elements of one float64 view of
    the bytes from offset 4; :meth:`doubles` gives their indices in that view.
    """

    def __init__(self, msg_type, sample):
        self.codec = Codec(msg_type)
        self.template = self.codec.encode(sample)
        self.slots, self.checks = {}, []
        end = _walk(self.codec.plan, sample, 4, "", self.slots, self.checks)
        assert end == len(self.template), (end, len(self.template))
        self.n_doubles = (len(self.template) - 4) // 8
        # rclpy's serialize_message sizes its buffer as if each empty sequence were aligned: its
        # bytes of this layout can carry up to that much trailing padding (module docstring)
        self.slack = 8 * sum(1 for off, b in self.checks if b == _U32.pack(0))

    def offset(self, name):
        """Byte offset of a primitive field (dotted name for nested ones, e.g. 'header.stamp.sec')."""
        return self.slots[name][0]

    def doubles(self, names):
        """Indices in the float64 view of the float64 fields *names*, arrays expanded, in order."""
        out = []
        for name in names:
            off, size, n = self.slots[name]
            if size == 8 and n == 0:
                continue  # an empty float64 sequence: nothing to move, not aligned
            if size != 8 or (off - 4) % 8:
                raise TypeError(f"cdr: field {name} is not a float64 field of {self.codec.msg_type.__name__}")
            out.extend(range((off - 4) // 8, (off - 4) // 8 + n))
        return np.array(out, dtype=np.intp)

    def matches(self, data):
        """True if *data* has this layout (same string and sequence lengths, the same length up to
        the trailing padding rclpy adds after empty sequences)."""
        if not 0 <= len(data) - len(self.template) <= self.slack or data[:2] != ENCAPSULATION[:2]:
            return False
        return all(data[o : o + len(b)] == b for o, b in self.checks)
