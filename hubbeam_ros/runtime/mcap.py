"""MCAP: a plain writer of rosbag2 storage files and a linear scanner of them.

- :class:`McapStorage` writes one ``.mcap`` file of a rosbag2 directory and
  implements rosbags' ``StorageWriter`` protocol (``add_msgtype``,
  ``add_connection``, ``write``, ``close``), so it plugs into
  :class:`rosbags.rosbag2.Writer` in place of its own MCAP storage. It follows
  the MCAP spec: chunks (1 MiB, optionally zstd) with message indexes, the
  ``rosbag2`` metadata record, a summary with chunk indexes and statistics,
  data and summary CRCs.
- :func:`mcap_scan` reads the messages of some topics from MCAP files in file
  order, decompressing chunks (zstd, lz4) in turn; several times faster than a
  time-merged read. :func:`mcap_read` (which it uses) also returns schemas and
  channels and tolerates damage: chunks that fail to decompress or their CRC
  are skipped, unframeable records skipped to the next chunk that parses, a
  file cut mid-chunk read up to the cut; each damaged region is one
  :class:`Damage` (file, offset, what).

Chunks close at 1 MiB or 1 s of log time and are flushed as they close, so a
file whose writer was killed holds every chunk but the last second's.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from rosbags.interfaces import Connection, MessageDefinitionFormat

from ..errors import NotABagError

__all__ = ["McapStorage", "mcap_scan", "mcap_read", "McapContents", "Damage"]

# =============================================================================
# Writing (rosbags StorageWriter protocol)
# =============================================================================
_MAGIC = b"\x89MCAP0\r\n"
_CHUNK_SIZE = 1 << 20
#: A chunk is also closed once it spans this much log time, and every closed chunk is
#: flushed to the OS at once: a recording killed mid-write (SIGKILL) loses at most
#: the last second of messages, and the file reads up to there (:func:`mcap_read`).
_CHUNK_SPAN_NS = 1_000_000_000
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time
_MSG_OVERHEAD = _MSG_HEAD.size


def _zstd_compress() -> Callable[[bytes], bytes]:
    try:  # same chain as rosbags
        from compression import zstd  # type: ignore[import-not-found]
    except ImportError:
        try:
            from backports import zstd  # type: ignore[no-redef]
        except ImportError:
            import zstandard  # type: ignore[import-untyped]

            return zstandard.ZstdCompressor().compress
    return zstd.compress


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _b(data: bytes) -> bytes:
    return struct.pack("<I", len(data)) + data


def _map(items: Iterable[tuple[str, str]]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in items)
    return _b(body)


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


class McapStorage:
    """MCAP writer implementing rosbags' ``StorageWriter`` protocol.

    Layout: header; schema and channel records in the data section; chunks
    (1 MiB, optionally zstd) each followed by its message indexes; the rosbag2
    metadata record; data end (CRC); summary (schemas, channels, chunk
    indexes, metadata index, statistics); summary offsets; footer (CRC).
    """

    def __init__(self, path: Path, compression: Any = None, *, chunk_compression: str = "") -> None:
        self.path = path / f"{path.name}.mcap"
        self._file = self.path.open("xb")
        self._crc = 0
        self._pos = 0
        self._compression = chunk_compression
        self._compress = _zstd_compress() if chunk_compression == "zstd" else None
        self._schemas: dict[str, int] = {}
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._start = 2**64 - 1
        self._end = 0
        self._new_chunk()
        self._out(_MAGIC + _record(0x01, _s("ros2") + _s("hubbeam_ros")))

    # -- low level
    def _out(self, data: bytes) -> None:
        self._file.write(data)
        self._crc = zlib.crc32(data, self._crc)
        self._pos += len(data)

    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0
        self._index: dict[int, array] = {}
        self._cstart = 2**64 - 1
        self._cend = 0

    # -- protocol
    def add_msgtype(self, connection: Connection) -> None:
        fmt = "ros2idl" if connection.msgdef.format == MessageDefinitionFormat.IDL else "ros2msg"
        sid = len(self._schemas) + 1
        self._schemas[connection.msgtype] = sid
        rec = _record(0x03, struct.pack("<H", sid) + _s(connection.msgtype) + _s(fmt) + _b(connection.msgdef.data.encode()))
        self._schema_records.append(rec)
        self._out(rec)

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        cid = connection.id
        body = (
            struct.pack("<HH", cid, self._schemas[connection.msgtype])
            + _s(connection.topic)
            + _s(connection.ext.serialization_format)  # type: ignore[union-attr]
            + _map([("offered_qos_profiles", offered_qos_profiles)])
        )
        rec = _record(0x04, body)
        self._channel_records.append(rec)
        self._counts[cid] = 0
        self._out(rec)
        self._file.flush()  # header, schemas and channels reach the file before any message

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        cid = connection.id
        idx = self._index.get(cid)
        if idx is None:
            idx = self._index[cid] = array("Q")
        idx.append(timestamp)
        idx.append(self._size)
        n = len(data)
        self._parts.append(_MSG_HEAD.pack(0x05, 22 + n, cid, 0, timestamp, timestamp))
        self._parts.append(data)
        self._size += _MSG_OVERHEAD + n
        self._counts[cid] += 1
        if timestamp < self._cstart:
            self._cstart = timestamp
        if timestamp > self._cend:
            self._cend = timestamp
        if self._size > _CHUNK_SIZE or self._cend - self._cstart >= _CHUNK_SPAN_NS:
            self._flush_chunk()

    def _flush_chunk(self) -> None:
        if not self._size:
            return
        raw = b"".join(self._parts)
        data = self._compress(raw) if self._compress else raw
        chunk_start = self._pos
        self._out(
            _record(
                0x06,
                struct.pack("<QQQI", self._cstart, self._cend, len(raw), zlib.crc32(raw))
                + _s(self._compression)
                + struct.pack("<Q", len(data))
                + data,
            )
        )
        chunk_end = self._pos
        offsets = []
        for cid in sorted(self._index):
            offsets.append(struct.pack("<HQ", cid, self._pos))
            entries = self._index[cid]
            if sys.byteorder != "little":  # pragma: no cover
                entries.byteswap()
            self._out(_record(0x07, struct.pack("<HI", cid, len(entries) * 8) + entries.tobytes()))
        index_end = self._pos
        self._chunk_indexes.append(
            _record(
                0x08,
                struct.pack("<QQQQ", self._cstart, self._cend, chunk_start, chunk_end - chunk_start)
                + _b(b"".join(offsets))
                + struct.pack("<Q", index_end - chunk_end)
                + _s(self._compression)
                + struct.pack("<QQ", len(data), len(raw)),
            )
        )
        self._start = min(self._start, self._cstart)
        self._end = max(self._end, self._cend)
        self._new_chunk()
        self._file.flush()  # a killed recording keeps every closed chunk

    def close(self, version: int, metadata: str) -> None:
        self._flush_chunk()
        meta_start = self._pos
        self._out(_record(0x0C, _s("rosbag2") + _map([("serialized_metadata", metadata)])))
        meta_len = self._pos - meta_start
        self._out(_record(0x0F, struct.pack("<I", self._crc)))

        summary_start = self._pos
        self._crc = 0
        groups: list[tuple[int, int, int]] = []

        def group(opcode: int, records: Sequence[bytes]) -> None:
            if records:
                start = self._pos
                for rec in records:
                    self._out(rec)
                groups.append((opcode, start, self._pos - start))

        group(0x03, self._schema_records)
        group(0x04, self._channel_records)
        group(0x08, self._chunk_indexes)
        group(0x0D, [_record(0x0D, struct.pack("<QQ", meta_start, meta_len) + _s("rosbag2"))])
        count = sum(self._counts.values())
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in sorted(self._counts.items()))
        stats = struct.pack(
            "<QHIIIIQQ",
            count,
            len(self._schema_records),
            len(self._channel_records),
            0,
            1,
            len(self._chunk_indexes),
            self._start if count else 0,
            self._end if count else 0,
        ) + _b(counts)
        group(0x0B, [_record(0x0B, stats)])
        offsets_start = self._pos
        for opcode, start, length in groups:
            self._out(_record(0x0E, struct.pack("<BQQ", opcode, start, length)))
        footer = struct.pack("<BQQQ", 0x02, 20, summary_start, offsets_start)
        self._out(footer)
        self._file.write(struct.pack("<I", self._crc) + _MAGIC)
        self._file.close()

    def abort(self) -> None:
        """Close the file as it is: the closed chunks stay, the open one and the summary are lost."""
        self._file.close()


# =============================================================================
# Scanning (damage-tolerant)
# =============================================================================
def _zstd_decompress() -> Callable[[bytes], bytes]:
    try:
        from compression import zstd  # type: ignore[import-not-found]
    except ImportError:
        try:
            from backports import zstd  # type: ignore[no-redef]
        except ImportError:
            import zstandard  # type: ignore[import-untyped]

            return zstandard.ZstdDecompressor().decompress
    return zstd.decompress


def _zstd_partial(data: bytes) -> bytes:
    """What a streaming zstd decoder yields from the first bytes of a frame (a cut chunk)."""
    try:
        import zstandard  # type: ignore[import-untyped]

        return zstandard.ZstdDecompressor().decompressobj().decompress(data)
    except Exception:  # noqa: BLE001 - best effort on a cut frame
        pass
    try:
        try:
            from compression import zstd  # type: ignore[import-not-found]
        except ImportError:
            from backports import zstd  # type: ignore[no-redef]
        return zstd.ZstdDecompressor().decompress(data)
    except Exception:  # noqa: BLE001
        return b""


def _lz4_decompress() -> Callable[[bytes], bytes] | None:
    try:  # lz4 comes with rosbags, which uses it for MCAP chunks
        from rosbags.rosbag2.storage_mcap import lz4_decompress  # type: ignore[attr-defined]
    except ImportError:
        return None
    return lz4_decompress  # type: ignore[no-any-return]


_DECOMPRESSORS: dict[str, Callable[[], Callable[[bytes], bytes] | None]] = {
    "zstd": _zstd_decompress,
    "lz4": _lz4_decompress,
}

_OPS = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
    0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
    0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end",
}


@dataclass(frozen=True)
class Damage:
    """One damaged region of a bag's storage file: ``file: offset N: what``."""

    file: str
    offset: int
    what: str

    def __str__(self) -> str:
        return f"{self.file}: offset {self.offset}: {self.what}" if self.offset >= 0 else f"{self.file}: {self.what}"


@dataclass
class McapContents:
    """What :func:`mcap_read` found in one MCAP file."""

    path: Path
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  #: id -> (name, encoding, data)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    #: ^ id -> (topic, schema id, message encoding, metadata)
    messages: dict[str, tuple[list[int], list[bytes]]] = field(default_factory=dict)  #: wanted topic -> (log times, payloads)
    counts: dict[int, int] = field(default_factory=dict)  #: channel id -> messages read
    damage: list[Damage] = field(default_factory=list)
    data_end: bool = False  #: the data end record was reached (the writer closed the file)
    start: int | None = None  #: earliest log time read
    end: int | None = None  #: latest log time read


class _Unsupported(Exception):
    """A chunk compression this reader has no decompressor for (the caller reads through rosbags)."""


def _chunk_header(buf: Any, body: int, ln: int) -> tuple[int, int, int, int, str, int, int] | None:
    """(start, end, uncompressed size, crc, compression, records start, records length) of a chunk
    record whose body starts at ``body``, or None when its fields do not add up to ``ln``."""
    if ln < 40:
        return None
    start, end, size, crc, clen = struct.unpack_from("<QQQII", buf, body)
    if clen > 16 or body + 32 + clen + 8 > body + ln:
        return None
    try:
        comp = bytes(buf[body + 32 : body + 32 + clen]).decode()
    except UnicodeDecodeError:
        return None
    (rlen,) = struct.unpack_from("<Q", buf, body + 32 + clen)
    if 40 + clen + rlen != ln:
        return None
    return start, end, size, crc, comp, body + 40 + clen, rlen


def _resync(data: bytes, pos: int) -> int | None:
    """The offset of the next record after ``pos`` that parses as a whole chunk (or the data end), or None."""
    n = len(data)
    first = pos
    while True:
        q = data.find(b"\x06", pos)
        if q < 0 or q + 9 > n:
            break
        (ln,) = struct.unpack_from("<Q", data, q + 1)
        if q + 9 + ln <= n:
            h = _chunk_header(data, q + 9, ln)
            if h is not None and h[4] in ("", "zstd", "lz4") and h[2] < (1 << 32):
                return q
        pos = q + 1
    q = data.find(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", first)
    return q if q >= 0 and q + 13 <= n else None


def _secs(t: int) -> str:
    return f"{t * 1e-9:.3f} s"


def mcap_read(path: Path, topics: set[str] | None = None, *, data: bytes | None = None) -> McapContents:
    """Read schemas, channels and the messages of ``topics`` (None: all) from one MCAP file, in file order.

    Damage does not stop the read: a chunk that cannot be decompressed or fails
    its CRC is skipped; a record that cannot be framed is skipped up to the
    next chunk that parses; a file cut inside a chunk yields the messages of
    the part that is there. Each damaged region is one :class:`Damage` in
    ``.damage``. Raises NotABagError if the file is not MCAP at all and
    :class:`_Unsupported` for a chunk compression without a decompressor.
    """
    if data is None:
        data = path.read_bytes()
    out = McapContents(path)
    if len(data) < 8 or data[:8] != _MAGIC:
        raise NotABagError(f"{path}: not an MCAP file (its first bytes are not the MCAP magic)")
    if topics is not None:
        out.messages = {t: ([], []) for t in topics}
    wanted: dict[int, tuple[list[int], list[bytes]]] = {}
    counts = out.counts
    unknown: dict[int, int] = {}
    u64 = struct.Struct("<Q").unpack_from
    msg_head = struct.Struct("<HIQ").unpack_from
    lo, hi = 2**64 - 1, -1
    fname = str(path)

    def damage(offset: int, what: str) -> None:
        out.damage.append(Damage(fname, offset, what))

    def channel(buf: Any, body: int) -> None:
        cid, sid = struct.unpack_from("<HH", buf, body)
        p = body + 4
        (tlen,) = struct.unpack_from("<I", buf, p)
        topic = bytes(buf[p + 4 : p + 4 + tlen]).decode()
        p += 4 + tlen
        (elen,) = struct.unpack_from("<I", buf, p)
        enc = bytes(buf[p + 4 : p + 4 + elen]).decode()
        p += 4 + elen
        (mlen,) = struct.unpack_from("<I", buf, p)
        meta: dict[str, str] = {}
        q, mend = p + 4, p + 4 + mlen
        while q < mend:
            (kl,) = struct.unpack_from("<I", buf, q)
            k = bytes(buf[q + 4 : q + 4 + kl]).decode()
            q += 4 + kl
            (vl,) = struct.unpack_from("<I", buf, q)
            meta[k] = bytes(buf[q + 4 : q + 4 + vl]).decode()
            q += 4 + vl
        out.channels[cid] = (topic, sid, enc, meta)
        counts.setdefault(cid, 0)
        if topics is None:
            out.messages.setdefault(topic, ([], []))
        if topic in out.messages:
            wanted[cid] = out.messages[topic]

    def schema(buf: Any, body: int) -> None:
        (sid,) = struct.unpack_from("<H", buf, body)
        p = body + 2
        (nlen,) = struct.unpack_from("<I", buf, p)
        name = bytes(buf[p + 4 : p + 4 + nlen]).decode()
        p += 4 + nlen
        (elen,) = struct.unpack_from("<I", buf, p)
        enc = bytes(buf[p + 4 : p + 4 + elen]).decode()
        p += 4 + elen
        (dlen,) = struct.unpack_from("<I", buf, p)
        out.schemas[sid] = (name, enc, bytes(buf[p + 4 : p + 4 + dlen]))

    def records(buf: Any, pos: int, end: int) -> int:
        """Parse the records of a chunk's (decompressed) data; the number of bytes left unparsed."""
        nonlocal lo, hi
        while pos + 9 <= end:
            op = buf[pos]
            (ln,) = u64(buf, pos + 1)
            body = pos + 9
            nxt = body + ln
            if nxt > end or op not in _OPS:
                return end - pos
            if op == 0x05:
                cid, _, log = msg_head(buf, body)
                tgt = wanted.get(cid)
                if tgt is not None:
                    tgt[0].append(log)
                    tgt[1].append(bytes(buf[body + 22 : nxt]))
                c = counts.get(cid)
                if c is None:
                    unknown[cid] = unknown.get(cid, 0) + 1
                else:
                    counts[cid] = c + 1
                    if log < lo:
                        lo = log
                    if log > hi:
                        hi = log
            elif op == 0x04:
                channel(buf, body)
            elif op == 0x03:
                schema(buf, body)
            pos = nxt
        return end - pos

    n = len(data)
    buf = memoryview(data)
    pos = 8
    while pos < n:
        if pos + 9 > n:
            damage(pos, f"the file ends {n - pos} bytes into a record header (cut at {n} bytes)")
            break
        op = data[pos]
        (ln,) = u64(data, pos + 1)
        body = pos + 9
        nxt = body + ln
        if op not in _OPS or (op == 0x06 and nxt <= n and _chunk_header(data, body, ln) is None):
            q = _resync(data, pos + 1)
            what = f"unreadable record (opcode 0x{op:02x}, length {ln})"
            if q is None:
                damage(pos, f"{what}: nothing readable after it ({n - pos} bytes skipped to the end of the file)")
                break
            damage(pos, f"{what}: {q - pos} bytes skipped to the next readable record")
            pos = q
            continue
        if nxt > n:
            closed = n >= 16 and data[n - 8 :] == _MAGIC  # the file is whole: the length field is damaged
            if closed:
                what = (f"{_OPS[op]} record whose length field ({ln} bytes) runs past the end of the file "
                        "(a damaged length)")
            else:
                what = f"the file ends inside a {_OPS[op]} record ({n - body} of its {ln} bytes are there; cut at {n} bytes)"
            if op == 0x06 and n - body >= 40:
                before = sum(counts.values())
                try:
                    start, end_t, size, crc, clen = struct.unpack_from("<QQQII", data, body)
                    comp = bytes(data[body + 32 : body + 32 + clen]).decode()
                    rstart = body + 40 + clen
                    part = bytes(data[rstart:n])
                    raw = part if comp == "" else (_zstd_partial(part) if comp == "zstd" else b"")
                    records(memoryview(raw), 0, len(raw))
                except (struct.error, UnicodeDecodeError, IndexError):
                    pass
                got = sum(counts.values()) - before
                what += f"; {got} of its messages read" if got else "; none of its messages could be read"
            if closed:
                q = _resync(data, pos + 1)
                damage(pos, what + (f"; {q - pos} bytes skipped to the next readable record" if q else "; nothing readable after it"))
                if q is None:
                    break
                pos = q
                continue
            damage(pos, what)
            break
        try:
            if op == 0x06:
                start, end_t, size, crc, comp, rstart, rlen = _chunk_header(data, body, ln)  # type: ignore[misc]
                span = f"log times {_secs(start)} to {_secs(end_t)}"
                if comp:
                    make = _DECOMPRESSORS.get(comp)
                    decompress = make() if make is not None else None
                    if decompress is None:
                        raise _Unsupported(comp)
                    try:
                        raw = decompress(bytes(data[rstart : rstart + rlen]))
                    except Exception as exc:  # noqa: BLE001 - any decoder error is damage of this chunk
                        damage(pos, f"chunk ({span}) cannot be decompressed ({comp}: {type(exc).__name__}: {exc}); "
                                    "its messages are skipped")
                        pos = nxt
                        continue
                else:
                    raw = bytes(data[rstart : rstart + rlen])
                if len(raw) != size:
                    damage(pos, f"chunk ({span}) holds {len(raw)} bytes, its header says {size}; its messages are skipped")
                elif crc and zlib.crc32(raw) != crc:
                    damage(pos, f"chunk ({span}) fails its CRC check (damaged data); its messages are skipped")
                else:
                    left = records(memoryview(raw), 0, len(raw))
                    if left:
                        damage(pos, f"chunk ({span}): its last {left} bytes are not whole records; skipped")
            elif op == 0x05:
                records(buf, pos, nxt)
            elif op == 0x04:
                channel(buf, body)
            elif op == 0x03:
                schema(buf, body)
            elif op == 0x0F:
                out.data_end = True
                break
        except _Unsupported:
            raise
        except (struct.error, IndexError, UnicodeDecodeError, TypeError) as exc:
            damage(pos, f"malformed {_OPS[op]} record ({exc}); skipped")
        pos = nxt
    if unknown:
        ids = ", ".join(f"{c} ({k})" for c, k in sorted(unknown.items()))
        damage(8, f"messages on channels whose channel record is missing (id (count): {ids}); skipped")
    if hi >= 0:
        out.start, out.end = lo, hi
    return out


def mcap_scan(
    files: Sequence[Path], topics: set[str], damage: list[Damage] | None = None
) -> dict[str, tuple[list[int], list[bytes]]] | None:
    """Messages of ``topics`` from MCAP files, in file order: {topic: (log times, payloads)}.

    A linear scan of the data section (chunks decompressed in turn), several
    times faster than a time-merged read; None if a file is not plain MCAP
    (the caller then reads through rosbags). Damaged regions are skipped and
    appended to ``damage`` (see :func:`mcap_read`).
    """
    out: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in topics}
    for path in files:
        data = path.read_bytes()
        if data[:8] != _MAGIC:
            return None
        try:
            got = mcap_read(path, topics, data=data)
        except _Unsupported:
            return None
        for t, (rec, raws) in got.messages.items():
            out[t][0].extend(rec)
            out[t][1].extend(raws)
        if damage is not None:
            damage.extend(got.damage)
    return out
