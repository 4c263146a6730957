"""Bags: write rosbag2 directories as ``ros2 bag record`` does on Jazzy, read them into arrays.

Writing
-------
:class:`BagWriter` writes a rosbag2 directory (``metadata.yaml`` plus one
``.mcap`` or ``.db3`` file, metadata version 9, the Jazzy format) through
rosbags' :class:`rosbags.rosbag2.Writer`. Each topic records its offered QoS
profile as the Jazzy recorder does (history ``unknown``, depth 0, infinite
deadline/lifespan/lease: what DDS discovery reports), so ``ros2 bag play``
offers the same reliability and durability again.

Two fast paths keep 1 kHz x ~8 topics cheap:

- :func:`cdr_serializer` (from :mod:`hubbeam_ros.runtime.cdr`) compiles, per
  message type, a serializer built on one cached :class:`struct.Struct` per
  shape (string and sequence lengths); it is tested byte-for-byte against
  ``typestore.serialize_cdr``. Types it cannot flatten (sequences of
  messages) use rosbags' serializer.
- MCAP storage is written by :class:`hubbeam_ros.runtime.mcap.McapStorage`, a
  plain implementation of the MCAP spec (chunks, message indexes, summary
  with CRCs) plugged into rosbags' Writer in place of its own MCAP storage.

Reading
-------
:func:`read_bag` reads MCAP or sqlite3 bags with our typestore (types it does
not know, or knows with another hash, come from the bag's embedded
definitions) and returns :class:`BagData`: per topic, integer ``stamp_ns``
(header stamp; record time for types without a header), ``record_ns``,
``t`` = ``(stamp_ns - BagData.start_ns) * 1e-9`` seconds where ``start_ns`` is
the bag's earliest record time, and one numpy column per scalar field
(``strain_a``, ``x``, ``in_range``, ``voltage``, ...; ``position`` of joint
``'hub'`` for JointState). Any topic's deserialized messages are available
too (:meth:`TopicData.messages`, lazily). Plain MCAP bags are read by
:func:`hubbeam_ros.runtime.mcap.mcap_scan`, others through rosbags' Reader;
flat types are decoded column-wise by
:func:`hubbeam_ros.runtime.cdr.decode_columns`.
"""

from __future__ import annotations

import functools
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from rosbags.interfaces import (
    Connection,
    MessageDefinitionFormat,
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionMode, Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from ..nodes import messages as M
from .cdr import cdr_serializer, decode_columns
from ..errors import (
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagWriteError,
    EmptyTopicError,
    MessageDecodeError,
    NotABagError,
    TopicNotFoundError,
    TopicTypeError,
)
from .mcap import McapStorage, mcap_scan

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "BagWriter",
    "read_bag",
    "BagData",
    "TopicData",
    "cdr_serializer",
    "offered_qos",
    "QOS_PROFILES",
    "EXPECTED_TYPES",
    "DEFAULT_NAMESPACE",
    "STORAGES",
]

DEFAULT_NAMESPACE = "/hubbeam"
STORAGES = ("mcap", "sqlite3")

#: Message types of the project's topics, by name relative to the namespace
#: (absolute names start with '/'). read_bag checks them (``check_types``).
EXPECTED_TYPES: Mapping[str, str] = {
    "encoder": M.JOINT_STATE,
    "strain": M.STRAIN_GAUGES,
    "psd": M.PSD_SPOT,
    "motor/cmd": M.MOTOR_COMMAND,
    "plant/truth": M.PLANT_TRUTH,
    "pointing/status": M.POINTING_STATUS,
    "/diagnostics": M.DIAGNOSTIC_ARRAY,
}

# -- QoS --------------------------------------------------------------------------
#: RMW_DURATION_INFINITE as the Jazzy recorder writes it.
_INFINITE = QosTime(9223372036, 854775807)


def offered_qos(reliability: QosReliability, durability: QosDurability) -> Qos:
    """An offered QoS profile as ``ros2 bag record`` (Jazzy) stores it.

    DDS discovery does not report history and depth, so the recorder stores
    ``history: unknown, depth: 0``; ``ros2 bag play`` uses only reliability and
    durability of the recorded offers.
    """
    return Qos(
        QosHistory.UNKNOWN,
        0,
        reliability,
        durability,
        _INFINITE,
        _INFINITE,
        QosLiveliness.AUTOMATIC,
        _INFINITE,
        False,
    )


#: The QoS names of :mod:`hubbeam_ros.nodes.base` as recorded offers.
QOS_PROFILES: Mapping[str, Qos] = {
    "sensor": offered_qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE),
    "reliable": offered_qos(QosReliability.RELIABLE, QosDurability.VOLATILE),
    "latched": offered_qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL),
}


# =============================================================================
# BagWriter
# =============================================================================
class _Rosbag2Writer(Writer):
    """rosbags' Writer with :class:`~hubbeam_ros.runtime.mcap.McapStorage` for MCAP."""

    def __init__(self, path: Path, *, storage_plugin: StoragePlugin, chunk_compression: str) -> None:
        super().__init__(path, version=9, storage_plugin=storage_plugin)
        self.STORAGE_PLUGINS = {  # type: ignore[misc]
            **Writer.STORAGE_PLUGINS,
            StoragePlugin.MCAP: functools.partial(McapStorage, chunk_compression=chunk_compression),
        }


_BAG_ARTEFACTS = (".mcap", ".db3", ".db3-shm", ".db3-wal", ".db3-journal", ".zstd", ".tmp")


def _prepare_dir(path: Path, overwrite: bool) -> None:
    if path.is_file():
        raise BagExistsError(f"{path} is a file; a bag is a directory")
    if not path.exists():
        return
    entries = list(path.iterdir())
    if entries and not overwrite:
        raise BagExistsError(
            f"{path} exists and is not empty ({len(entries)} entries); "
            "choose another path or pass overwrite=True"
        )
    strangers = [
        e.name for e in entries if e.is_dir() or not (e.name == "metadata.yaml" or e.name.endswith(_BAG_ARTEFACTS))
    ]
    if strangers:
        raise BagExistsError(
            f"refusing to overwrite {path}: it holds files that are not bag files ({', '.join(sorted(strangers)[:5])})"
        )
    shutil.rmtree(path)


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3), as ``ros2 bag record`` on Jazzy would.

    Parameters
    ----------
    path : path
        Bag directory to create; the storage file is ``<name>.mcap`` / ``<name>.db3``.
    storage : {'mcap', 'sqlite3'}
    typestore : rosbags Typestore, optional
        Default :func:`hubbeam_ros.nodes.messages.typestore`.
    overwrite : bool
        Replace an existing non-empty directory, but only one that holds
        nothing but bag files (metadata.yaml, .mcap, .db3).
    compression : {None, 'zstd'}
        MCAP chunk compression (readers: ros2 bag, rosbags, mcap with zstandard).
    custom_data : mapping of str to str, optional
        Stored in metadata.yaml ``custom_data``.

    Use as a context manager; on an exception the bag is aborted (no
    metadata.yaml is written)::

        with BagWriter('out/run1') as bag:
            bag.add_topic('/hubbeam/strain', STRAIN_GAUGES, qos='sensor')
            bag.write('/hubbeam/strain', msg, t_ns)
    """

    def __init__(
        self,
        path: Path | str,
        storage: str = "mcap",
        typestore: Typestore | None = None,
        *,
        overwrite: bool = False,
        compression: str | None = None,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {STORAGES}, got {storage!r}")
        if compression not in (None, "zstd"):
            raise BagError(f"compression must be None or 'zstd', got {compression!r}")
        if compression and storage != "mcap":
            raise BagError("compression is supported for MCAP storage only")
        self.path = Path(path)
        self.storage = storage
        self.typestore = typestore if typestore is not None else M.typestore()
        self.overwrite = overwrite
        self.compression = compression or ""
        self.custom_data = dict(custom_data or {})
        self._writer: _Rosbag2Writer | None = None
        # topic -> (connection, message class, serializer)
        self._topics: dict[str, tuple[Connection, type, Callable[[Any], bytes]]] = {}
        self._qos: dict[str, Qos] = {}
        self._closed = False
        self._direct = False

    # -- lifecycle
    def open(self) -> BagWriter:
        if self._writer is not None or self._closed:
            raise BagWriteError(f"bag {self.path} is already {'closed' if self._closed else 'open'}")
        _prepare_dir(self.path, self.overwrite)
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            writer = _Rosbag2Writer(self.path, storage_plugin=plugin, chunk_compression=self.compression)
            for k, v in self.custom_data.items():
                writer.set_custom_data(str(k), str(v))
            writer.open()
        except WriterError as exc:
            raise BagWriteError(f"cannot open bag {self.path}: {exc}") from None
        self._writer = writer
        # Write straight to the storage when rosbags' Writer keeps the
        # bookkeeping this module knows (rosbags 0.10.9 ... 0.11.x).
        self._direct = all(hasattr(writer, a) for a in ("storage", "counts", "min_timestamp", "max_timestamp")) and (
            getattr(writer, "compression_mode", None) in (None, CompressionMode.NONE)
        )
        return self

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        self._topics.clear()
        self._closed = True
        writer.close()

    def abort(self) -> None:
        """Stop without writing metadata.yaml (the bag stays unreadable)."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        self._topics.clear()
        self._closed = True
        storage = writer.storage
        writer.storage = None
        if storage is not None:
            storage.abort() if hasattr(storage, "abort") else None

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- topics
    @property
    def topics(self) -> dict[str, str]:
        """Topics added so far: name -> message type."""
        return {t: c.msgtype for t, (c, _, _) in self._topics.items()}

    def add_topic(self, topic: str, msgtype: str, qos: str | Qos = "reliable") -> None:
        """Declare a topic (absolute name) with its type and offered QoS.

        ``qos`` is 'sensor', 'reliable', 'latched' (see :data:`QOS_PROFILES`)
        or a rosbags ``Qos``. Adding the same topic again with the same type
        and QoS does nothing; with another, raises BagWriteError.
        """
        if self._writer is None:
            raise BagWriteError(f"bag {self.path} is not open; use 'with BagWriter(...)' or open()")
        if not topic.startswith("/"):
            raise BagWriteError(f"topic {topic!r} must be an absolute name (e.g. '/hubbeam/{topic}')")
        if isinstance(qos, str):
            try:
                profile = QOS_PROFILES[qos]
            except KeyError:
                raise BagWriteError(f"unknown QoS {qos!r}; use one of {sorted(QOS_PROFILES)}") from None
        else:
            profile = qos
        if topic in self._topics:
            have = self._topics[topic][0].msgtype
            if have != msgtype or self._qos[topic] != profile:
                raise BagWriteError(f"topic {topic!r} was added as {have} with other QoS; cannot add it as {msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise BagWriteError(f"unknown message type {msgtype!r} for {topic!r} (not in the typestore)")
        conn = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=[profile]
        )
        self._topics[topic] = (conn, self.typestore.types[msgtype], cdr_serializer(msgtype, self.typestore))
        self._qos[topic] = profile

    # -- writing
    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Serialize ``msg`` (CDR) and record it on ``topic`` at ``t_ns`` (integer ns)."""
        try:
            conn, cls, ser = self._topics[topic]
        except KeyError:
            raise self._unknown(topic) from None
        if type(msg) is not cls:
            if getattr(msg, "__msgtype__", None) != conn.msgtype:
                raise BagWriteError(
                    f"topic {topic!r} records {conn.msgtype}, got {getattr(msg, '__msgtype__', type(msg).__name__)}"
                )
            data = bytes(self.typestore.serialize_cdr(msg, conn.msgtype, little_endian=True))
        else:
            try:
                data = ser(msg)
            except (struct.error, AttributeError, TypeError, ValueError, UnicodeEncodeError) as exc:
                raise BagWriteError(f"cannot serialize {conn.msgtype} for {topic!r}: {exc}") from None
        self._write(conn, data, t_ns)

    def write_raw(self, topic: str, data: bytes, t_ns: int) -> None:
        """Record already CDR-serialized ``data`` on ``topic``."""
        try:
            conn = self._topics[topic][0]
        except KeyError:
            raise self._unknown(topic) from None
        self._write(conn, bytes(data), t_ns)

    def _write(self, conn: Connection, data: bytes, t_ns: int) -> None:
        t = int(t_ns)
        if t < 0:
            raise BagWriteError(f"record time must be >= 0 ns, got {t}")
        w = self._writer
        if self._direct:
            # rosbags' Writer.write without its per-call list search (same bookkeeping)
            w.storage.write(conn, t, data)  # type: ignore[union-attr]
            w.counts[conn.id] += 1  # type: ignore[union-attr]
            if t < w.min_timestamp:  # type: ignore[union-attr]
                w.min_timestamp = t  # type: ignore[union-attr]
            if t > w.max_timestamp:  # type: ignore[union-attr]
                w.max_timestamp = t  # type: ignore[union-attr]
        else:
            w.write(conn, t, data)  # type: ignore[union-attr]

    def _unknown(self, topic: str) -> BagWriteError:
        if self._writer is None:
            return BagWriteError(f"bag {self.path} is not open (closed or never opened)")
        return BagWriteError(
            f"topic {topic!r} was not added to {self.path}; call add_topic() first "
            f"(added: {', '.join(sorted(self._topics)) or 'none'})"
        )


# =============================================================================
# Reading
# =============================================================================
def _mcap_files(bagdir: Path) -> list[Path] | None:
    """The bag's MCAP files in order, if it is a plain (not file/message-compressed) MCAP bag."""
    import yaml

    try:
        meta = yaml.safe_load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception:  # noqa: BLE001 - rosbags has parsed it already; be conservative
        return None
    if meta.get("storage_identifier") != "mcap" or meta.get("compression_mode", "") not in ("", None):
        return None
    files = [bagdir / f for f in meta.get("relative_file_paths", [])]
    if not files or not all(f.suffix == ".mcap" and f.is_file() for f in files):
        return None
    return files


@dataclass
class TopicData:
    """One topic of a bag, as arrays.

    Attributes
    ----------
    topic : str
        Full topic name in the bag.
    msgtype : str
    stamp_ns : ndarray of int64
        Header stamps (record times for types without a header), record order.
    record_ns : ndarray of int64
        Bag record (log) times.
    t : ndarray of float64
        ``(stamp_ns - start_ns) * 1e-9``, seconds since the bag's first record.
    fields : dict of str to ndarray
        One column per non-header field: numeric and bool columns as numpy
        arrays, strings as object arrays, sequences as (n, k) arrays. Nested
        fields are named 'a.b'. JointState: ``position`` (and ``velocity``,
        ``effort`` when recorded) of joint ``'hub'`` as 1-D arrays when every
        message names it; otherwise ``name`` and (n, k) arrays.
    """

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    record_ns: np.ndarray
    t: np.ndarray
    fields: dict[str, np.ndarray]
    _raws: list[bytes] = field(repr=False, default_factory=list)
    _store: Any = field(repr=False, default=None)
    _messages: list[Any] | None = field(repr=False, default=None)

    def __len__(self) -> int:
        return len(self.record_ns)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(
                f"{self.topic} ({self.msgtype}) has no field {name!r}; fields: {', '.join(self.fields) or 'none'}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.fields

    def messages(self) -> list[Any]:
        """The deserialized messages (typestore instances), in record order; cached."""
        if self._messages is None:
            self._messages = _deserialize(self._store, self._raws, self.msgtype, self.topic, range(len(self._raws)))
        return self._messages


@dataclass
class BagData:
    """The topics read from one bag (see :func:`read_bag`).

    ``data['encoder']`` resolves relative names under ``namespace``;
    ``data['/diagnostics']`` takes absolute names as they are.
    """

    path: Path
    storage: str
    namespace: str
    start_ns: int  #: earliest record time in the bag (all topics)
    end_ns: int  #: latest record time in the bag
    available: dict[str, str]  #: every topic in the bag -> message type
    topics: dict[str, TopicData]  #: the topics read, by full name

    def resolve(self, name: str) -> str:
        return _resolve(name, self.namespace)

    def __getitem__(self, name: str) -> TopicData:
        full = self.resolve(name)
        try:
            return self.topics[full]
        except KeyError:
            if full in self.available:
                raise TopicNotFoundError(f"{full} is in the bag but was not read (pass it in topics=)") from None
            raise _missing(full, self.path, self.available) from None

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self.resolve(name) in self.topics

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def messages(self, name: str) -> list[Any]:
        """Deserialized messages of topic ``name``."""
        return self[name].messages()


def _resolve(name: str, namespace: str) -> str:
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def _missing(full: str, path: Path, available: Mapping[str, str]) -> TopicNotFoundError:
    have = ", ".join(f"{t} [{ty}]" for t, ty in sorted(available.items())) or "none"
    tail = full.rsplit("/", 1)[-1]
    near = [t for t in available if t.endswith("/" + tail)]
    rel = None
    hint = ""
    if near:
        hint = f"; did you mean {', '.join(sorted(near))}"
        for ns_rel in EXPECTED_TYPES:
            if not ns_rel.startswith("/") and full.endswith("/" + ns_rel):
                rel = ns_rel
        if rel:
            namespaces = sorted({t[: -len(rel) - 1] for t in available if t.endswith("/" + rel)})
            if namespaces:
                hint += f" (namespace={namespaces[0]!r})"
        hint += "?"
    return TopicNotFoundError(f"bag {path} has no topic {full}{hint} Topics in the bag: {have}")


def _bag_dir(path: Path) -> Path:
    if not path.exists():
        raise BagNotFoundError(f"bag {path} does not exist")
    if path.is_file() and (path.parent / "metadata.yaml").is_file():
        return path.parent  # metadata.yaml or a storage file inside a bag directory
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        stores = sorted(p.name for p in path.glob("*") if p.suffix in (".mcap", ".db3"))
        if stores:
            raise NotABagError(
                f"{path} has no metadata.yaml (storage files: {', '.join(stores)}); "
                f"run 'ros2 bag reindex {path}' to rebuild it"
            )
        raise NotABagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
    return path


def _detect_namespace(available: Mapping[str, str]) -> str:
    found = set()
    for rel, typ in EXPECTED_TYPES.items():
        if rel.startswith("/"):
            continue
        for t, ty in available.items():
            if t.endswith("/" + rel) and ty == typ:
                found.add(t[: -len(rel) - 1] or "/")
    if len(found) > 1:
        raise BagError(f"the bag holds several hubbeam namespaces ({', '.join(sorted(found))}); pass namespace=")
    return found.pop() if found else DEFAULT_NAMESPACE


def _reader_store(connections: Sequence[Connection], base: Typestore) -> tuple[Typestore, set[str]]:
    """The typestore to read with; types unknown to ``base`` (or hashed differently) come from the bag."""
    foreign = set()
    for c in connections:
        if c.msgtype not in base.fielddefs:
            foreign.add(c.msgtype)
        elif c.digest and c.digest.startswith("RIHS01_") and c.msgdef.format != MessageDefinitionFormat.NONE:
            try:
                if base.hash_rihs01(c.msgtype) != c.digest:
                    foreign.add(c.msgtype)
            except Exception:  # noqa: BLE001 - hashing is a check, not a requirement
                pass
    if not foreign:
        return base, foreign
    typs: dict = {}
    for c in connections:
        if c.msgtype not in foreign:
            continue
        if c.msgdef.format == MessageDefinitionFormat.NONE:
            if c.msgtype in base.fielddefs:
                foreign.discard(c.msgtype)
                continue
            raise NotABagError(f"the bag has no definition of {c.msgtype} (topic {c.topic}) and the typestore lacks it")
        try:
            if c.msgdef.format == MessageDefinitionFormat.MSG:
                typs.update(get_types_from_msg(c.msgdef.data, c.msgtype))
            else:
                sep = "=" * 80 + "\n"
                data = c.msgdef.data
                if data.startswith(f"{sep}IDL: "):
                    for part in data.split(sep)[1:]:
                        typs.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    typs.update(get_types_from_idl(data))
        except TypesysError as exc:
            raise NotABagError(f"cannot parse the bag's definition of {c.msgtype}: {exc}") from None
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
        # Every other type keeps its definition from the base store.
        store.register({k: v for k, v in base.fielddefs.items() if k not in store.fielddefs})
    except TypesysError as exc:
        raise NotABagError(f"cannot register the bag's message definitions: {exc}") from None
    return store, foreign


def read_bag(
    path: Path | str,
    topics: Iterable[str] | None = None,
    namespace: str | None = DEFAULT_NAMESPACE,
    *,
    typestore: Typestore | None = None,
    check_types: bool = True,
) -> BagData:
    """Read a rosbag2 bag (MCAP or sqlite3) into arrays.

    Parameters
    ----------
    path : path
        The bag directory (or its metadata.yaml or storage file).
    topics : iterable of str, optional
        Names relative to ``namespace`` (``'encoder'``, ``'motor/cmd'``) or
        absolute (``'/diagnostics'``). Default: every topic in the bag
        (empty ones included, with zero rows).
    namespace : str or None
        Namespace of relative names, default ``'/hubbeam'``; None detects it
        from the frozen topics in the bag (e.g. ``'/bench1/hubbeam'``).
    typestore : rosbags Typestore, optional
        Default :func:`hubbeam_ros.nodes.messages.typestore`.
    check_types : bool
        Check topics listed in :data:`EXPECTED_TYPES` have their expected type.

    Returns
    -------
    BagData

    Raises
    ------
    BagNotFoundError, NotABagError
        Missing path; not a readable rosbag2 directory.
    TopicNotFoundError
        A requested topic is absent (the message lists the bag's topics).
    TopicTypeError
        A topic has another type than expected (expected vs found).
    EmptyTopicError
        A requested topic holds no message.
    """
    bagdir = _bag_dir(Path(path))
    base = typestore if typestore is not None else M.typestore()
    try:
        reader = Reader(bagdir)
        reader.open()
    except FileNotFoundError as exc:
        raise NotABagError(f"{bagdir} is not a readable bag: {exc}") from None
    except ReaderError as exc:
        raise NotABagError(f"{bagdir} is not a readable bag: {exc}") from None
    try:
        return _read(reader, bagdir, topics, namespace, base, check_types)
    finally:
        reader.close()


def _read(
    reader: Reader,
    bagdir: Path,
    topics: Iterable[str] | None,
    namespace: str | None,
    base: Typestore,
    check_types: bool,
) -> BagData:
    by_topic: dict[str, list[Connection]] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, []).append(c)
    available: dict[str, str] = {}
    for t, conns in by_topic.items():
        types = sorted({c.msgtype for c in conns})
        if len(types) > 1:
            available[t] = " | ".join(types)
        else:
            available[t] = types[0]
    if namespace is None:
        ns = _detect_namespace(available)
    else:
        ns = "/" + namespace.strip("/")
    explicit = topics is not None
    wanted = [_resolve(t, ns) for t in topics] if topics is not None else sorted(available)
    wanted = list(dict.fromkeys(wanted))
    for full in wanted:
        if full not in available:
            raise _missing(full, bagdir, available)
        if " | " in available[full]:
            raise TopicTypeError(f"topic {full} has several message types in the bag: {available[full]}")
        if check_types:
            expected = _expected_type(full, ns)
            if expected and available[full] != expected:
                raise TopicTypeError(f"topic {full} has type {available[full]}, expected {expected}")
    conns = [c for t in wanted for c in by_topic[t]]
    counts = {t: sum(c.msgcount for c in by_topic[t]) for t in wanted}
    store, _ = _reader_store(conns, base)

    per_topic: dict[str, tuple[list[int], list[bytes]]] | None = None
    files = _mcap_files(bagdir) if wanted else None
    if files:
        per_topic = mcap_scan(files, set(wanted))
    if per_topic is None:
        per_topic = {t: ([], []) for t in wanted}
        if conns:
            for c, t, raw in reader.messages(connections=conns):
                lists = per_topic[c.topic]
                lists[0].append(t)
                lists[1].append(raw)
    start = reader.start_time if reader.message_count else 0
    end = reader.end_time - 1 if reader.message_count else 0  # rosbags: "after the latest message"

    out: dict[str, TopicData] = {}
    for full in wanted:
        rec, data = per_topic[full]
        rec_ns = np.asarray(rec, dtype=np.int64)
        if len(rec_ns) > 1 and (np.diff(rec_ns) < 0).any():  # record-time order, as rosbags yields
            order = np.argsort(rec_ns, kind="stable")
            rec_ns = rec_ns[order]
            data = [data[i] for i in order]
        if explicit and not data:
            raise EmptyTopicError(
                f"topic {full} [{available[full]}] in bag {bagdir} holds no message"
                + (f" (metadata counts {counts[full]})" if counts[full] else "")
            )
        out[full] = _topic_data(full, available[full], rec_ns, data, store, start)
    return BagData(
        path=bagdir,
        storage=_storage_id(bagdir),
        namespace=ns,
        start_ns=int(start),
        end_ns=int(end),
        available=available,
        topics=out,
    )


def _expected_type(full: str, ns: str) -> str | None:
    if full in EXPECTED_TYPES:
        return EXPECTED_TYPES[full]
    prefix = ns.rstrip("/") + "/"
    if full.startswith(prefix):
        return EXPECTED_TYPES.get(full[len(prefix) :])
    return None


def _storage_id(bagdir: Path) -> str:
    if any(bagdir.glob("*.mcap*")):
        return "mcap"
    if any(bagdir.glob("*.db3*")):
        return "sqlite3"
    return "unknown"


def _has_header(store: Typestore, msgtype: str) -> bool:
    fields = store.get_msgdef(msgtype).fields
    return bool(fields) and fields[0][1][0] == Nodetype.NAME and fields[0][1][1] == M.HEADER


def _topic_data(
    topic: str, msgtype: str, record_ns: np.ndarray, raws: list[bytes], store: Typestore, start_ns: int
) -> TopicData:
    slow_path = functools.partial(_deserialize, store, raws, msgtype, topic)
    columns = decode_columns(store, msgtype, raws, slow_path) or {}
    if _has_header(store, msgtype):
        if columns:
            sec = columns["header.stamp.sec"].astype(np.int64)
            nsec = columns["header.stamp.nanosec"].astype(np.int64)
        else:  # non-flat type: the stamp is the first 8 bytes of every body
            head = np.frombuffer(b"".join([r[4:12] for r in raws]), dtype=np.dtype([("s", "<i4"), ("n", "<u4")]))
            sec, nsec = head["s"].astype(np.int64), head["n"].astype(np.int64)
        stamp = sec * 1_000_000_000 + nsec
    else:
        stamp = record_ns.copy()
    fields = {k: v for k, v in columns.items() if not k.startswith("header.")}
    if msgtype == M.JOINT_STATE:
        _joint_columns(fields, M.JOINT_NAME)
    return TopicData(
        topic=topic,
        msgtype=msgtype,
        stamp_ns=stamp,
        record_ns=record_ns,
        t=(stamp - int(start_ns)) * 1e-9,
        fields=fields,
        _raws=raws,
        _store=store,
    )


def _deserialize(store: Typestore, raws: Sequence[bytes], msgtype: str, topic: str, rows: Iterable[int]) -> list[Any]:
    de = store.deserialize_cdr
    out = []
    for i in rows:
        try:
            out.append(de(raws[i], msgtype))
        except (SerdeError, struct.error, ValueError, IndexError, UnicodeDecodeError) as exc:
            raise MessageDecodeError(f"{topic}: message {i} cannot be deserialized as {msgtype}: {exc}") from None
    return out


def _joint_columns(fields: dict[str, np.ndarray], joint: str) -> None:
    """Replace JointState's (n, k) position/velocity/effort by the 1-D column of ``joint``."""
    names = fields.get("name")
    if names is None or not len(names):
        for key in ("position", "velocity", "effort"):
            if key in fields and getattr(fields[key], "ndim", 1) == 2:
                fields[key] = fields[key][:, 0] if fields[key].shape[1] else np.empty(0)
        return
    idx = {tuple(x).index(joint) if joint in x else -1 for x in set(names)}
    if len(idx) != 1 or -1 in idx:
        return  # joint absent or moving around: keep the (n, k) arrays and 'name'
    i = idx.pop()
    del fields["name"]  # every message names the joint: its columns say it all
    for key in ("position", "velocity", "effort"):
        col = fields.get(key)
        if col is not None and getattr(col, "ndim", 1) == 2:
            if col.shape[1] > i:
                fields[key] = col[:, i]
            else:
                del fields[key]  # empty sequences (no velocity/effort)
