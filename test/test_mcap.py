"""MCAP: the files the bag writer stores are valid MCAP, and MCAP from other writers reads the same.

What is checked: the ``mcap`` library reads schemas, channels, statistics and
metadata with CRC validation; every chunk and message index offset points at
its record (indexed readers seek by them); zstd chunks round trip; the same
bag re-written by the ``mcap`` library (its chunking, lz4/zstd/no compression)
reads back identically through the scanner.
"""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from hubbeam_ros.runtime import bag as B
from hubbeam_ros.nodes import messages as M
from test_bag import _write_run


def test_mcap_library_reads_schemas_channels_and_crcs(tmp_path):
    path = tmp_path / "bag"
    v = _write_run(path, "mcap", n=3000)
    with open(path / "bag.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {M.JOINT_STATE, M.STRAIN_GAUGES, M.PSD_SPOT, M.MOTOR_COMMAND, M.PLANT_TRUTH,
                                M.POINTING_STATUS, M.DIAGNOSTIC_ARRAY}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        assert schemas[M.PSD_SPOT].data.decode().startswith("std_msgs/Header header\nfloat64 x\nfloat64 y\nbool in_range")
        channels = {c.topic: c for c in summary.channels.values()}
        assert channels["/hubbeam/psd"].message_encoding == "cdr"
        assert "reliability: best_effort" in channels["/hubbeam/psd"].metadata["offered_qos_profiles"]
        counts = summary.statistics.channel_message_counts
        assert counts[channels["/hubbeam/strain"].id] == 3000 and summary.statistics.chunk_count >= 2
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]
        got = [M.typestore().deserialize_cdr(msg.data, M.STRAIN_GAUGES).strain_a
               for _, _, msg in reader.iter_messages(topics=["/hubbeam/strain"])]
    assert got == v["sa"].tolist()


def test_mcap_indexes_point_at_their_records(tmp_path):
    """Indexed readers (ros2 bag's C++ reader) seek by chunk and message indexes: check every offset."""
    import struct

    from mcap.records import Chunk, ChunkIndex
    from mcap.stream_reader import StreamReader

    path = tmp_path / "idx"
    _write_run(path, "mcap", n=3000)
    raw = (path / "idx.mcap").read_bytes()
    with open(path / "idx.mcap", "rb") as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    index = [r for r in records if isinstance(r, ChunkIndex)]
    assert len(chunks) == len(index) >= 2
    checked = 0
    for ci, chunk in zip(index, chunks):
        assert raw[ci.chunk_start_offset] == 0x06
        assert struct.unpack_from("<Q", raw, ci.chunk_start_offset + 1)[0] + 9 == ci.chunk_length
        assert (ci.message_start_time, ci.message_end_time) == (chunk.message_start_time, chunk.message_end_time)
        for cid, off in ci.message_index_offsets.items():
            assert raw[off] == 0x07
            ch, nbytes = struct.unpack_from("<HI", raw, off + 9)
            assert ch == cid
            for log_time, offset in struct.iter_unpack("<QQ", raw[off + 15 : off + 15 + nbytes]):
                assert chunk.data[offset] == 0x05
                ch, _seq, t = struct.unpack_from("<HIQ", chunk.data, offset + 9)
                assert (ch, t) == (cid, log_time)
                assert chunk.message_start_time <= t <= chunk.message_end_time
                checked += 1
    assert checked == 3000 * 6 + 30  # every message of every channel (30 diagnostics)


def test_zstd_chunks_round_trip(tmp_path):
    path = tmp_path / "z"
    v = _write_run(path, "mcap", n=500, compression="zstd")
    assert np.array_equal(B.read_bag(path, ["motor/cmd"])["motor/cmd"]["voltage"], v["v"])
    with open(path / "z.mcap", "rb") as f:
        assert sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages(topics=["/hubbeam/psd"])) == 500
    with AnyReader([path]) as reader:
        assert reader.topics["/hubbeam/psd"].msgcount == 500


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_mcap_from_another_writer_reads_the_same(tmp_path, compression):
    """The same bag re-written by the mcap library (its chunking, lz4/zstd) reads identically."""
    from mcap.writer import CompressionType, Writer

    src = tmp_path / "src"
    _write_run(src, "mcap", n=400)
    dst = tmp_path / "dst"
    dst.mkdir()
    (dst / "metadata.yaml").write_text((src / "metadata.yaml").read_text().replace("src.mcap", "dst.mcap"))
    with open(src / "src.mcap", "rb") as f, open(dst / "dst.mcap", "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g, chunk_size=64 * 1024, compression=CompressionType[compression.upper()])
        w.start(profile="ros2", library="mcap-python")
        for s in summary.schemas.values():
            assert w.register_schema(s.name, s.encoding, s.data) == s.id
        for c in summary.channels.values():
            assert w.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata) == c.id
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            w.add_message(ch.id, msg.log_time, msg.data, msg.publish_time)
        w.finish()
    a, b = B.read_bag(src), B.read_bag(dst)
    for name, td in a.topics.items():
        assert np.array_equal(td.record_ns, b.topics[name].record_ns) and td._raws == b.topics[name]._raws, name
