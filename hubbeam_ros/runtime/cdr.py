"""CDR: a compiled serializer and a columnar decoder for flat ROS 2 message types.

A message type is *flat* when :func:`_flatten` can list its fields as
primitive leaves in CDR order: primitives, strings, nested messages, fixed
arrays and sequences of primitives, sequences of strings (not sequences of
messages, arrays of strings or wstrings).

- :func:`cdr_serializer` compiles, per message type, a serializer built on one
  cached :class:`struct.Struct` per shape (string and sequence lengths); it is
  byte-equal to ``typestore.serialize_cdr`` (little endian). Types that are not
  flat use rosbags' serializer.
- :func:`decode_columns` decodes the payloads of one flat type column-wise,
  vectorized per layout (string lengths and sequence counts), and hands the
  rows it cannot lay out to a deserializer the caller gives.

Both write and read little-endian CDR (encapsulation ``00 01 00 00``) only.
"""

from __future__ import annotations

import struct
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from rosbags.interfaces import Nodetype

from ..nodes import messages as M
from ..errors import BagWriteError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["cdr_serializer", "decode_columns"]

# =============================================================================
# Flattening a message type into primitive leaves (shared by write and read)
# =============================================================================
_PRIM = {  # ros type -> (struct code, size, numpy dtype); as rosbags' primitives
    "bool": ("?", 1, np.bool_),
    "byte": ("b", 1, np.int8),
    "char": ("B", 1, np.uint8),
    "int8": ("b", 1, np.int8),
    "uint8": ("B", 1, np.uint8),
    "int16": ("h", 2, np.dtype("<i2")),
    "uint16": ("H", 2, np.dtype("<u2")),
    "int32": ("i", 4, np.dtype("<i4")),
    "uint32": ("I", 4, np.dtype("<u4")),
    "int64": ("q", 8, np.dtype("<i8")),
    "uint64": ("Q", 8, np.dtype("<u8")),
    "float32": ("f", 4, np.dtype("<f4")),
    "float64": ("d", 8, np.dtype("<f8")),
}

# leaf kinds
_P, _S, _QP, _QS, _AP = "prim", "str", "seqprim", "seqstr", "arrprim"


@dataclass(frozen=True)
class _Leaf:
    kind: str
    path: tuple[str, ...]  # attribute chain from the message
    ros: str = ""  # primitive type name (prim, seqprim, arrprim)
    n: int = 0  # array length (arrprim)

    @property
    def name(self) -> str:
        return ".".join(self.path)


def _flatten(store: Typestore, msgtype: str, prefix: tuple[str, ...] = ()) -> list[_Leaf] | None:
    """Primitive leaves of ``msgtype`` in CDR order, or None if not flat.

    Supported: primitives, strings, nested messages, fixed arrays and sequences
    of primitives, sequences of strings. Not: arrays/sequences of messages,
    arrays of strings, wstrings.
    """
    leaves: list[_Leaf] = []
    for fname, desc in store.get_msgdef(msgtype).fields:
        path = (*prefix, fname)
        kind = desc[0]
        if kind == Nodetype.NAME:
            sub = _flatten(store, desc[1], path)
            if sub is None:
                return None
            leaves.extend(sub)
        elif kind == Nodetype.BASE:
            typ = desc[1][0]
            if typ == "string":
                leaves.append(_Leaf(_S, path))
            elif typ in _PRIM:
                leaves.append(_Leaf(_P, path, typ))
            else:
                return None
        elif kind == Nodetype.SEQUENCE:
            sub = desc[1][0]
            if sub[0] != Nodetype.BASE:
                return None
            typ = sub[1][0]
            if typ == "string":
                leaves.append(_Leaf(_QS, path))
            elif typ in _PRIM:
                leaves.append(_Leaf(_QP, path, typ))
            else:
                return None
        elif kind == Nodetype.ARRAY:
            sub, length = desc[1]
            if sub[0] != Nodetype.BASE or sub[1][0] not in _PRIM:
                return None
            leaves.append(_Leaf(_AP, path, sub[1][0], length))
        else:  # pragma: no cover - rosbags has no other node types
            return None
    return leaves


# =============================================================================
# Fast CDR serializer
# =============================================================================
_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR little endian, no options
_MAX_SHAPES = 4096  # Struct cache per type (distinct string/sequence lengths)


def _struct_builder(leaves: list[_Leaf]) -> Callable[[tuple], struct.Struct]:
    """Function shape-key -> Struct, where the key holds the variable lengths in order."""
    cache: dict[tuple, struct.Struct] = {}

    def build(key: tuple) -> struct.Struct:
        it = iter(key)
        fmt = ["<4s"]
        pos = 0

        def pad(align: int) -> None:
            nonlocal pos
            p = -pos % align
            if p:
                fmt.append(f"{p}x")
                pos += p

        for leaf in leaves:
            if leaf.kind == _P:
                code, size, _ = _PRIM[leaf.ros]
                pad(size)
                fmt.append(code)
                pos += size
            elif leaf.kind == _S:
                n = next(it)
                pad(4)
                fmt.append(f"I{n + 1}s")
                pos += 5 + n
            elif leaf.kind in (_QP, _AP):
                code, size, _ = _PRIM[leaf.ros]
                if leaf.kind == _QP:
                    count = next(it)
                    pad(4)
                    fmt.append("I")
                    pos += 4
                else:
                    count = leaf.n
                if count:
                    pad(size)
                fmt.append(f"{count * size}s")  # the array's bytes (little endian dtype)
                pos += count * size
            else:  # _QS
                lens = next(it)
                pad(4)
                fmt.append("I")
                pos += 4
                for n in lens:
                    pad(4)
                    fmt.append(f"I{n + 1}s")
                    pos += 5 + n
        st = struct.Struct("".join(fmt))
        if len(cache) >= _MAX_SHAPES:
            cache.clear()
        cache[key] = st
        return st

    build.cache = cache  # type: ignore[attr-defined]
    return build


def _array_bytes(i: int) -> str:
    """Expression for the little-endian bytes of array/sequence ``q{i}`` (ndarray fast, lists too)."""
    return f"(q{i}.tobytes() if type(q{i}) is NDARRAY and q{i}.dtype is DT{i} else asarray(q{i}, dtype=DT{i}).tobytes())"


def _compile_serializer(leaves: list[_Leaf], msgtype: str) -> Callable[[Any], bytes]:
    """Generate ``serialize(msg) -> bytes`` for a flat message type."""
    build = _struct_builder(leaves)
    lines: list[str] = []
    objs: dict[tuple[str, ...], str] = {(): "m"}

    def obj(path: tuple[str, ...]) -> str:
        """Local variable holding the object at ``path`` (parents first)."""
        if path not in objs:
            parent = obj(path[:-1])
            var = f"o{len(objs)}"
            lines.append(f"    {var} = {parent}.{path[-1]}")
            objs[path] = var
        return objs[path]

    keys: list[str] = []
    args: list[str] = ["HDR"]
    for i, leaf in enumerate(leaves):
        acc = f"{obj(leaf.path[:-1])}.{leaf.path[-1]}"
        if leaf.kind == _P:
            args.append(acc)
        elif leaf.kind == _S:
            lines.append(f"    s{i} = {acc}.encode()")
            keys.append(f"len(s{i})")
            args += [f"len(s{i}) + 1", f"s{i}"]
        elif leaf.kind == _QP:
            lines.append(f"    q{i} = {acc}")
            keys.append(f"len(q{i})")
            args.append(f"len(q{i})")
            args.append(_array_bytes(i))
        elif leaf.kind == _AP:
            lines.append(f"    q{i} = {acc}")
            lines.append(f"    if len(q{i}) != {leaf.n}:")
            lines.append(
                f"        raise ValueError('{msgtype}.{leaf.name}: array of {leaf.n} expected, got %d' % len(q{i}))"
            )
            args.append(_array_bytes(i))
        else:  # _QS
            lines.append(f"    l{i} = [x.encode() for x in {acc}]")
            keys.append(f"tuple(map(len, l{i}))")
            args += [f"len(l{i})", f"*[y for x in l{i} for y in (len(x) + 1, x)]"]
    body = ["def serialize(m):", *lines]
    if keys:
        body += [
            f"    k = ({', '.join(keys)},)",
            "    st = CACHE.get(k)",
            "    if st is None:",
            "        st = BUILD(k)",
            f"    return st.pack({', '.join(args)})",
        ]
    else:
        body.append(f"    return ST.pack({', '.join(args)})")
    env: dict[str, Any] = {"HDR": _CDR_LE, "CACHE": build.cache, "BUILD": build, "asarray": np.asarray, "NDARRAY": np.ndarray}  # type: ignore[attr-defined]
    for i, leaf in enumerate(leaves):
        if leaf.kind in (_QP, _AP):
            env[f"DT{i}"] = np.dtype(_PRIM[leaf.ros][2])
    if not keys:
        env["ST"] = build(())
    exec("\n".join(body), env)  # noqa: S102 - generated from the typestore's field list
    fn = env["serialize"]
    fn.__doc__ = f"CDR (little endian) serializer of {msgtype}, generated."
    fn.source = "\n".join(body)  # type: ignore[attr-defined]
    return fn


_SERIALIZERS: weakref.WeakKeyDictionary[Any, dict[str, Callable[[Any], bytes]]] = weakref.WeakKeyDictionary()


def cdr_serializer(msgtype: str, store: Typestore | None = None) -> Callable[[Any], bytes]:
    """A function ``msg -> bytes`` giving the CDR serialization of a ``msgtype`` message.

    The bytes equal ``store.serialize_cdr(msg, msgtype)`` (little endian).
    Flat types (primitives, strings, nested messages, sequences of primitives
    or strings) get a generated serializer (about 1 us per message); others
    fall back to rosbags' serializer. Cached per store and type.
    """
    store = store if store is not None else M.typestore()
    per_store = _SERIALIZERS.setdefault(store, {})
    fn = per_store.get(msgtype)
    if fn is None:
        if msgtype not in store.fielddefs:
            raise BagWriteError(f"unknown message type {msgtype!r} (not in the typestore)")
        leaves = _flatten(store, msgtype)
        if leaves is None:
            ser = store.serialize_cdr

            def fn(msg: Any, _t: str = msgtype) -> bytes:
                return bytes(ser(msg, _t, little_endian=True))

        else:
            fn = _compile_serializer(leaves, msgtype)
        per_store[msgtype] = fn
    return fn


# =============================================================================
# Columnar decoding
# =============================================================================
_MAX_LAYOUTS = 64  # distinct layouts tried per message length before the slow path


def _columns_fast(
    leaves: list[_Leaf], raws: Sequence[bytes]
) -> tuple[dict[str, list[tuple[np.ndarray, Any]]], np.ndarray]:
    """Decode flat messages column-wise, vectorized per layout.

    Messages are grouped by length; within a group, each layout (the values
    of every string length and sequence count, found by scanning one message)
    is checked against all rows at once, and the rows that match are decoded
    by slicing. Returns ({leaf name: [(rows, values), ...]}, mask of the rows
    left for the slow path).
    """
    n = len(raws)
    lengths = np.fromiter(map(len, raws), dtype=np.int64, count=n)
    slow = np.zeros(n, dtype=bool)
    parts: dict[str, list[tuple[np.ndarray, Any]]] = {}
    for length in np.unique(lengths):
        rows = np.flatnonzero(lengths == length)
        A = np.frombuffer(b"".join([raws[i] for i in rows]), dtype=np.uint8).reshape(len(rows), int(length))
        todo = np.arange(len(rows))
        for _ in range(_MAX_LAYOUTS):
            if not len(todo):
                break
            layout = _scan(leaves, raws[rows[todo[0]]])
            if layout is None:
                slow[rows[todo[0]]] = True
                todo = todo[1:]
                continue
            offsets, checks = layout
            cols = np.concatenate([np.arange(0, 2), *[np.arange(4 + c, 8 + c) for c in checks]])
            sub = A[todo]
            ok = (sub[:, cols] == sub[0, cols]).all(axis=1)
            good = todo[ok]
            block = sub[ok] if not ok.all() else sub
            for leaf, off in zip(leaves, offsets):
                parts.setdefault(leaf.name, []).append((rows[good], _extract(leaf, block, off)))
            todo = todo[~ok]
        slow[rows[todo]] = True
    return parts, slow


def _scan(leaves: list[_Leaf], raw: bytes) -> tuple[list[Any], list[int]] | None:
    """Offsets (in the body, after the 4-byte encapsulation) of each leaf of one message."""
    if raw[:2] != b"\x00\x01":  # only CDR little endian here
        return None
    body = memoryview(raw)[4:]
    end = len(body)
    pos = 0
    offsets: list[Any] = []
    checks: list[int] = []
    u32 = struct.Struct("<I").unpack_from
    try:
        for leaf in leaves:
            if leaf.kind == _P:
                size = _PRIM[leaf.ros][1]
                pos += -pos % size
                offsets.append(pos)
                pos += size
            elif leaf.kind == _S:
                pos += -pos % 4
                (ln,) = u32(body, pos)
                checks.append(pos)
                offsets.append((pos + 4, ln))
                pos += 4 + ln
            elif leaf.kind in (_QP, _AP):
                size = _PRIM[leaf.ros][1]
                if leaf.kind == _QP:
                    pos += -pos % 4
                    (count,) = u32(body, pos)
                    checks.append(pos)
                    pos += 4
                else:
                    count = leaf.n
                if count:
                    pos += -pos % size
                offsets.append((pos, count))
                pos += count * size
            else:
                pos += -pos % 4
                (count,) = u32(body, pos)
                checks.append(pos)
                pos += 4
                strs = []
                for _ in range(count):
                    pos += -pos % 4
                    (ln,) = u32(body, pos)
                    checks.append(pos)
                    strs.append((pos + 4, ln))
                    pos += 4 + ln
                offsets.append(strs)
            if pos > end:
                return None
    except struct.error:
        return None
    if end - pos > 3:  # at most the 4-byte alignment padding some RMWs append
        return None
    return offsets, checks


def _strings(A: np.ndarray, start: int, ln: int) -> np.ndarray:
    """Column of strings at body offset ``start`` of length ``ln`` (incl. NUL)."""
    s = 4 + start
    block = A[:, s : s + max(ln - 1, 0)]
    out = np.empty(len(A), dtype=object)
    if len(A) and (block == block[0]).all():
        out[:] = bytes(block[0]).decode()
    else:
        out[:] = [bytes(r).decode() for r in block]
    return out


def _extract(leaf: _Leaf, A: np.ndarray, off: Any) -> Any:
    if leaf.kind == _P:
        _, size, dt = _PRIM[leaf.ros]
        return np.ascontiguousarray(A[:, 4 + off : 4 + off + size]).view(dt).reshape(len(A))
    if leaf.kind == _S:
        return _strings(A, *off)
    if leaf.kind in (_QP, _AP):
        start, count = off
        _, size, dt = _PRIM[leaf.ros]
        s = 4 + start
        return np.ascontiguousarray(A[:, s : s + count * size]).view(dt).reshape(len(A), count)
    cols = [_strings(A, start, ln) for start, ln in off]
    return _objects(list(zip(*cols)) if cols else [()] * len(A))


def _objects(values: Sequence[Any]) -> np.ndarray:
    """A 1-D object array holding ``values`` as they are (tuples stay tuples)."""
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


def _getattr_path(msg: Any, path: tuple[str, ...]) -> Any:
    for p in path:
        msg = getattr(msg, p)
    return msg


def _assemble(leaf: _Leaf, n: int, chunks: list[tuple[np.ndarray, Any]]) -> np.ndarray:
    """One column of n rows from (rows, values) chunks."""
    if leaf.kind == _P:
        out = np.empty(n, dtype=_PRIM[leaf.ros][2])
        for rows, vals in chunks:
            out[rows] = vals
        return out
    if leaf.kind in (_QP, _AP):
        widths = {np.shape(v)[1] for _, v in chunks}
        if len(widths) == 1:
            out = np.empty((n, widths.pop()), dtype=_PRIM[leaf.ros][2])
            for rows, vals in chunks:
                out[rows] = vals
            return out
        obj = np.empty(n, dtype=object)
        for rows, vals in chunks:
            for r, v in zip(rows, vals):
                obj[r] = np.asarray(v)
        return obj
    out = np.empty(n, dtype=object)
    for rows, vals in chunks:
        out[rows] = vals
    return out


def decode_columns(
    store: Typestore,
    msgtype: str,
    raws: Sequence[bytes],
    deserialize_rows: Callable[[np.ndarray], list[Any]],
) -> dict[str, np.ndarray] | None:
    """Columns of the CDR payloads ``raws`` of a ``msgtype`` message, by leaf name.

    Parameters
    ----------
    store : rosbags Typestore
        Holds the definition of ``msgtype``.
    msgtype : str
    raws : sequence of bytes
        CDR payloads (encapsulation header included), one per row.
    deserialize_rows : callable
        ``rows -> messages``: the deserialized messages of the given row
        indices, for the rows the vectorized path cannot lay out (big endian,
        unexpected trailing bytes, more layouts than tried per length).

    Returns
    -------
    dict of str to ndarray, or None
        None if ``msgtype`` is not flat. Otherwise one column of ``len(raws)``
        rows per leaf (nested fields named 'a.b'): numeric and bool columns as
        numpy arrays, strings as object arrays, sequences as (n, k) arrays
        (object arrays of arrays when k varies), sequences of strings as object
        arrays of tuples.
    """
    leaves = _flatten(store, msgtype)
    if leaves is None:
        return None
    n = len(raws)
    columns: dict[str, np.ndarray] = {}
    if n:
        parts, mask = _columns_fast(leaves, raws)
        slow_rows = np.flatnonzero(mask)
        if len(slow_rows):
            msgs = deserialize_rows(slow_rows)
            for leaf in leaves:
                vals = [_getattr_path(m, leaf.path) for m in msgs]
                if leaf.kind == _S:
                    arr: Any = np.empty(len(vals), dtype=object)
                    arr[:] = vals
                elif leaf.kind == _QS:
                    arr = _objects([tuple(v) for v in vals])
                elif leaf.kind == _P:
                    arr = np.asarray(vals, dtype=_PRIM[leaf.ros][2])
                else:
                    widths = {len(v) for v in vals}
                    if len(widths) == 1:
                        arr = np.asarray(vals, dtype=_PRIM[leaf.ros][2]).reshape(len(vals), widths.pop())
                    else:
                        arr = _objects([np.asarray(v) for v in vals])
                parts.setdefault(leaf.name, []).append((slow_rows, arr))
        for leaf in leaves:
            columns[leaf.name] = _assemble(leaf, n, parts[leaf.name])
    else:
        for leaf in leaves:
            columns[leaf.name] = _assemble(leaf, 0, [])
    return columns
