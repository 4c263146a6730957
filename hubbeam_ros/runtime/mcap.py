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
  time-merged read.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from rosbags.interfaces import Connection, MessageDefinitionFormat

from ..errors import NotABagError

__all__ = ["McapStorage", "mcap_scan"]

# =============================================================================
# Writing (rosbags StorageWriter protocol)
# =============================================================================
_MAGIC = b"\x89MCAP0\r\n"
_CHUNK_SIZE = 1 << 20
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
        if self._size > _CHUNK_SIZE:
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
        self._file.close()


# =============================================================================
# Scanning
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


def mcap_scan(files: Sequence[Path], topics: set[str]) -> dict[str, tuple[list[int], list[bytes]]] | None:
    """Messages of ``topics`` from MCAP files, in file order: {topic: (log times, payloads)}.

    A linear scan of the data section (chunks decompressed in turn), several
    times faster than a time-merged read; None if a file is not plain MCAP
    (the caller then reads through rosbags).
    """
    out: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in topics}
    u64 = struct.Struct("<Q").unpack_from
    msg_head = struct.Struct("<HIQ").unpack_from
    for path in files:
        data = path.read_bytes()
        if data[:8] != _MAGIC:
            return None
        wanted: dict[int, tuple[list[int], list[bytes]]] = {}
        stack = [(memoryview(data), 8, len(data))]
        try:
            while stack:
                buf, pos, end = stack.pop()
                while pos + 9 <= end:
                    op = buf[pos]
                    (ln,) = u64(buf, pos + 1)
                    body = pos + 9
                    pos = body + ln
                    if op == 0x05:
                        cid, _, log = msg_head(buf, body)
                        tgt = wanted.get(cid)
                        if tgt is not None:
                            tgt[0].append(log)
                            tgt[1].append(bytes(buf[body + 22 : pos]))
                    elif op == 0x06:
                        size, crc = struct.unpack_from("<QI", buf, body + 16)
                        (clen,) = struct.unpack_from("<I", buf, body + 28)
                        comp = bytes(buf[body + 32 : body + 32 + clen]).decode()
                        (rlen,) = u64(buf, body + 32 + clen)
                        rstart = body + 40 + clen
                        records = bytes(buf[rstart : rstart + rlen])
                        if comp:
                            decompress = _DECOMPRESSORS[comp]() if comp in _DECOMPRESSORS else None
                            if decompress is None:
                                return None
                            records = decompress(records)
                        if len(records) != size or (crc and zlib.crc32(records) != crc):
                            raise NotABagError(f"{path}: corrupt MCAP chunk at offset {body - 9}")
                        # finish this buffer after the chunk
                        stack.append((buf, pos, end))
                        buf, pos, end = memoryview(records), 0, len(records)
                    elif op == 0x04:
                        cid, _sid = struct.unpack_from("<HH", buf, body)
                        (tlen,) = struct.unpack_from("<I", buf, body + 4)
                        topic = bytes(buf[body + 8 : body + 8 + tlen]).decode()
                        if topic in out:
                            wanted[cid] = out[topic]
                    elif op == 0x0F:  # data end: the summary follows
                        break
        except (struct.error, IndexError, UnicodeDecodeError) as exc:
            raise NotABagError(f"{path}: truncated or corrupt MCAP ({exc})") from None
    return out
