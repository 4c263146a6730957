"""CDR: the generated serializer is byte-equal to rosbags' for every type of the typestore.

Random values, strings and sequence lengths exercise the alignment; lists are
accepted where arrays are expected, and fixed arrays have their length checked.
"""

from __future__ import annotations

import random
import string

import numpy as np
import pytest
from rosbags.interfaces import Nodetype

from hubbeam_ros.runtime import cdr as C
from hubbeam_ros.nodes import messages as M

_INTS = {"byte": (-128, 127), "char": (0, 255), "int8": (-128, 127), "uint8": (0, 255), "int16": (-2**15, 2**15 - 1),
         "uint16": (0, 2**16 - 1), "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
         "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1)}


def _sample(store, msgtype: str, rnd: random.Random):
    """A message of ``msgtype`` with random values, strings and sequence lengths."""
    def value(desc):
        kind = desc[0]
        if kind == Nodetype.NAME:
            return _sample(store, desc[1], rnd)
        if kind == Nodetype.BASE:
            typ = desc[1][0]
            if typ == "string":
                return "".join(rnd.choices(string.ascii_letters, k=rnd.randint(0, 9)))
            if typ == "bool":
                return rnd.random() < 0.5
            if typ in ("float32", "float64"):
                return float(np.float32(rnd.uniform(-1e3, 1e3))) if typ == "float32" else rnd.uniform(-1e3, 1e3)
            return rnd.randint(*_INTS[typ])
        sub, length = desc[1]
        count = length if kind == Nodetype.ARRAY else rnd.randint(0, 3)
        if sub[0] == Nodetype.BASE and sub[1][0] != "string":
            typ = sub[1][0]
            dt = C._PRIM[typ][2]
            if typ in ("float32", "float64"):
                return np.array([rnd.uniform(-1e3, 1e3) for _ in range(count)], dtype=dt)
            if typ == "bool":
                return np.array([rnd.random() < 0.5 for _ in range(count)], dtype=dt)
            lo, hi = _INTS[typ]
            return np.array([rnd.randint(lo, hi) for _ in range(count)], dtype=dt)
        return [value(sub) for _ in range(count)]

    fields = store.get_msgdef(msgtype).fields
    return store.types[msgtype](*[value(desc) for _, desc in fields])


def test_generated_serializer_is_byte_equal_to_rosbags_for_every_type():
    store = M.typestore()
    rnd = random.Random(3)
    generated = 0
    for msgtype in sorted(store.fielddefs):
        ser = C.cdr_serializer(msgtype, store)
        generated += hasattr(ser, "source")
        for _ in range(3):  # different string/sequence lengths exercise the alignment
            msg = _sample(store, msgtype, rnd)
            assert ser(msg) == bytes(store.serialize_cdr(msg, msgtype, little_endian=True)), msgtype
    assert generated > 100  # most Jazzy types are flat
    assert hasattr(C.cdr_serializer(M.JOINT_STATE), "source") and not hasattr(C.cdr_serializer(M.DIAGNOSTIC_ARRAY), "source")


def test_generated_serializer_accepts_lists_and_checks_array_length():
    store = M.typestore()
    ser = C.cdr_serializer(M.JOINT_STATE, store)
    msg = M.joint_state(3, 0.5)
    as_list = M.joint_state(3, 0.5)
    as_list.position = [0.5]
    assert ser(as_list) == ser(msg)
    imu = _sample(store, "sensor_msgs/msg/Imu", random.Random(1))
    imu.orientation_covariance = np.zeros(8)
    with pytest.raises(ValueError, match="array of 9 expected"):
        C.cdr_serializer("sensor_msgs/msg/Imu", store)(imu)
