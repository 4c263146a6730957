"""Bad bags (issue 8): damaged chunks, cut files, missing metadata, a recording killed mid-write.

Every reader reads what can be read, says which file and what is wrong (one
warning per damaged region: file, offset, what), and exits 2 only when nothing
usable is left; no traceback. What "should have been read" is worked out
independently with the ``mcap`` library (chunk indexes of the intact file, its
own stream reader) and sqlite3, never with the reader under test.
"""

from __future__ import annotations

import io
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader

from hubbeam_ros.errors import BagDamagedError, HubbeamError, NotABagError
from hubbeam_ros.gap.recording import recording_from_bag, write_bag
from hubbeam_ros.nodes import messages as M
from hubbeam_ros.runtime import bag as B

PSD = "/hubbeam/psd"


# -- fixtures -------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory) -> Path:
    """A real small bag: 4 s of the whole graph, MCAP with zstd chunks (one per second)."""
    from hubbeam_ros.runtime.sim import run_sim

    out = tmp_path_factory.mktemp("sim") / "run"
    run_sim(seed=1, duration=4.0, out=out, compression="zstd")
    return out


def _copy(src: Path, dst: Path, *, metadata: bool = True) -> Path:
    """Copy a one-file bag to ``dst`` (storage file renamed to the new directory's name)."""
    dst.mkdir(parents=True)
    store = next(p for p in src.iterdir() if p.suffix in (".mcap", ".db3"))
    shutil.copyfile(store, dst / f"{dst.name}{store.suffix}")
    if metadata:
        (dst / "metadata.yaml").write_text((src / "metadata.yaml").read_text().replace(store.name, f"{dst.name}{store.suffix}"))
    return dst / f"{dst.name}{store.suffix}"


def _records(raw: bytes, **kw) -> list:
    """Records of an MCAP fragment (no magic, no footer) by the mcap library's stream reader."""
    from mcap.exceptions import EndOfFile

    out = []
    try:
        for r in StreamReader(io.BytesIO(raw), skip_magic=True, **kw).records:
            out.append(r)
    except EndOfFile:
        pass
    return out


def _chunks(path: Path) -> list[tuple[int, int, dict[str, list[int]]]]:
    """(offset, length, {topic: log times}) of every chunk, by the mcap library and zstandard."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topic = {c.id: c.topic for c in summary.channels.values()}
    raw = path.read_bytes()
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        rec = raw[ci.chunk_start_offset : ci.chunk_start_offset + ci.chunk_length]
        (chunk,) = [r for r in _records(rec, emit_chunks=True) if isinstance(r, Chunk)]
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size) \
            if chunk.compression == "zstd" else chunk.data
        times: dict[str, list[int]] = {}
        for r in _records(data):
            if isinstance(r, Message):
                times.setdefault(topic[r.channel_id], []).append(r.log_time)
        out.append((ci.chunk_start_offset, ci.chunk_length, times))
    return out


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def _warning_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ln.startswith("warning: bag ")]


# -- a damaged chunk --------------------------------------------------------------
@pytest.mark.parametrize("where", ["frame header", "middle"])
def test_damaged_zstd_chunk_is_skipped_with_one_warning(sim_bag, tmp_path, where):
    """Flipped bytes inside one compressed chunk: that chunk's messages are skipped, all others read."""
    chunks = _chunks(next(sim_bag.glob("*.mcap")))
    assert len(chunks) >= 3
    off, length, lost = chunks[1]
    store = _copy(sim_bag, tmp_path / "dmg")
    raw = bytearray(store.read_bytes())
    # chunk record: opcode, length (9 bytes), then start, end, size (24), crc (4), compression "zstd" (4 + 4), size (8)
    data_start = off + 9 + 24 + 4 + 8 + 8
    at = data_start + (4 if where == "frame header" else (length - 53) // 2)
    raw[at : at + 24] = bytes(b ^ 0xFF for b in raw[at : at + 24])
    store.write_bytes(bytes(raw))

    data = B.read_bag(store.parent)
    expected = sorted(t for i, (_, _, times) in enumerate(chunks) if i != 1 for t in times.get(PSD, []))
    assert data[PSD].record_ns.tolist() == expected
    assert len(expected) < sum(len(c[2].get(PSD, [])) for c in chunks)  # something was lost, and only that chunk
    assert len(data.damage) == 1
    d = data.damage[0]
    assert (d.file, d.offset) == (str(store), off) and "chunk" in d.what and "skipped" in d.what

    # the CLI readers: replay reads around the hole; diagnose says what is wrong and exits 2 (too little left)
    r = _cli("replay", str(store.parent), "--node", "coarse_controller")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    (line,) = _warning_lines(r.stderr)
    assert str(store) in line and f"offset {off}" in line
    r = _cli("diagnose", str(store.parent), "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "ZstdError" not in r.stderr or "cannot be decompressed" in r.stderr
    assert "too short" in r.stderr and f"offset {off}" in r.stderr


def test_recording_uses_the_longest_stretch_around_a_hole(sim_bag, tmp_path):
    chunks = _chunks(next(sim_bag.glob("*.mcap")))
    off, length, lost = chunks[1]
    store = _copy(sim_bag, tmp_path / "hole")
    raw = bytearray(store.read_bytes())
    raw[off + 200 : off + 216] = b"\x00" * 16
    store.write_bytes(bytes(raw))
    rec = recording_from_bag(store.parent, min_duration=0.5)
    lost_s = (max(lost[PSD]) - min(lost[PSD])) * 1e-9
    assert any("hole" in w and "longest whole stretch" in w for w in rec.meta["warnings"])
    assert np.isfinite(rec.voltage).all() and np.isfinite(rec.encoder).all()
    whole = sorted(t for _, _, times in chunks for t in times[PSD])
    # the longest run of chunks that survived
    longest = max(((whole[-1] - max(lost[PSD])) * 1e-9, (min(lost[PSD]) - whole[0]) * 1e-9))
    assert abs(rec.duration - longest) < 0.01 and lost_s > 0.5


# -- a cut file -------------------------------------------------------------------
def test_truncated_mcap_reads_up_to_the_cut(sim_bag, tmp_path):
    chunks = _chunks(next(sim_bag.glob("*.mcap")))
    off, length, _ = chunks[2]
    cut = off + length // 2  # inside the third chunk
    store = _copy(sim_bag, tmp_path / "cut")
    store.write_bytes(store.read_bytes()[:cut])
    data = B.read_bag(store.parent)
    before = sorted(t for _, _, times in chunks[:2] for t in times[PSD])
    whole = sorted(t for _, _, times in chunks for t in times[PSD])
    got = data[PSD].record_ns.tolist()
    assert got == whole[: len(got)] and len(got) >= len(before)  # a prefix, at least every whole chunk
    assert any(str(store) in w and f"cut at {cut} bytes" in w for w in data.warnings), data.warnings
    # every 1 kHz topic is cut at the same place (no topic silently shorter)
    ends = [data[t].record_ns[-1] for t in ("encoder", "strain", "psd", "motor/cmd", "plant/truth")]
    assert max(ends) - min(ends) <= 2_000_000


def test_file_cut_in_its_header_exits_2(sim_bag, tmp_path):
    store = _copy(sim_bag, tmp_path / "stub")
    store.write_bytes(store.read_bytes()[:30])
    with pytest.raises(BagDamagedError) as err:
        B.read_bag(store.parent)
    assert str(store) in str(err.value) and "no message could be read" in str(err.value)
    r = _cli("replay", str(store.parent), "--node", "coarse_controller")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert str(store) in r.stderr and "no message could be read" in r.stderr


def test_random_bytes_exit_2_naming_the_file(tmp_path):
    d = tmp_path / "junk"
    d.mkdir()
    (d / "junk.mcap").write_bytes(np.random.default_rng(0).bytes(50_000))
    r = _cli("diagnose", str(d), "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert str(d / "junk.mcap") in r.stderr and "not an MCAP file" in r.stderr


# -- metadata missing ------------------------------------------------------------
def test_missing_metadata_reads_everything_by_scanning(sim_bag, tmp_path):
    store = _copy(sim_bag, tmp_path / "nometa", metadata=False)
    a, b = B.read_bag(sim_bag), B.read_bag(store.parent)
    assert a.available == b.available
    for t, td in a.topics.items():
        assert td.record_ns.tolist() == b.topics[t].record_ns.tolist() and td._raws == b.topics[t]._raws, t
    assert (a.start_ns, a.end_ns) == (b.start_ns, b.end_ns)
    assert b.damage == [] and any("metadata.yaml is missing" in w for w in b.warnings)


def test_unreadable_metadata_falls_back_to_the_storage(sim_bag, tmp_path):
    store = _copy(sim_bag, tmp_path / "badmeta")
    (store.parent / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    data = B.read_bag(store.parent)
    assert len(data[PSD]) == len(B.read_bag(sim_bag)[PSD])
    assert any("metadata.yaml cannot be read" in w for w in data.warnings)


# -- sqlite3 ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def sqlite_bag(sim_bag, tmp_path_factory) -> Path:
    rec = recording_from_bag(sim_bag, min_duration=1.0)
    return write_bag(rec, tmp_path_factory.mktemp("sq") / "sq", storage="sqlite3")


def _sqlite_rows(db: Path) -> dict[int, tuple[int, bytes]]:
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return {i: (ts, bytes(d)) for i, ts, d in con.execute("SELECT id, timestamp, data FROM messages")}
    finally:
        con.close()


@pytest.mark.parametrize("fraction", [0.5, 0.8])
def test_sqlite_db_cut_recovers_the_rows_that_are_there(sqlite_bag, tmp_path, fraction):
    rows = _sqlite_rows(next(sqlite_bag.glob("*.db3")))
    store = _copy(sqlite_bag, tmp_path / "sqcut")
    full = store.read_bytes()
    cut = int(len(full) * fraction) // 4096 * 4096 + 1000  # inside a page
    store.write_bytes(full[:cut])
    data = B.read_bag(store.parent)
    got = {(int(t), r) for td in data.topics.values() for t, r in zip(td.record_ns.tolist(), td._raws)}
    original = set(rows.values())
    assert got <= original  # nothing invented
    assert len(got) >= 0.8 * fraction * len(original)  # about what the kept pages hold
    (line,) = [w for w in data.warnings if w.startswith(f"{store}: ")]
    assert f"offset {cut}" in line and "the file is cut" in line and "recovered" in line


def test_sqlite_db_cut_to_nothing_exits_2(sqlite_bag, tmp_path):
    store = _copy(sqlite_bag, tmp_path / "sqstub")
    store.write_bytes(store.read_bytes()[:4096 + 100])
    r = _cli("replay", str(store.parent), "--node", "coarse_controller")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert str(store) in r.stderr


# -- damaged payloads --------------------------------------------------------------
def test_undecodable_messages_are_skipped_and_counted(tmp_path):
    path = tmp_path / "payload"
    good = [M.strain_gauges(1_000_000 * k, 1e-6 * k, -1e-6 * k) for k in range(10)]
    with B.BagWriter(path) as bag:
        bag.add_topic("/hubbeam/strain", M.STRAIN_GAUGES, "sensor")
        for k, m in enumerate(good):
            if k == 4:
                bag.write_raw("/hubbeam/strain", b"\x00\x01\x00\x00\x05", 1_000_000 * k)  # a cut payload
            else:
                bag.write("/hubbeam/strain", m, 1_000_000 * k)
    data = B.read_bag(path)
    st = data["strain"]
    assert st["strain_a"].tolist() == [1e-6 * k for k in range(10) if k != 4]
    (d,) = data.damage
    assert "/hubbeam/strain: 1 of 10 messages cannot be deserialized" in str(d)


# -- interrupted recordings ---------------------------------------------------------
def test_open_bag_reads_all_but_the_last_second(tmp_path):
    """While recording (or after a kill), the file holds every chunk older than about 1 s."""
    path = tmp_path / "live"
    bag = B.BagWriter(path).open()
    bag.add_topic(PSD, M.PSD_SPOT, "sensor")
    for k in range(1, 5001):
        bag.write(PSD, M.psd_spot(1_000_000 * k, 0.0, 0.0, True), 1_000_000 * k)
        if k % 1000 == 500 and k > 1000:  # (the first second is still in memory)
            got = B.read_bag(path)[PSD].record_ns
            assert got[0] == 1_000_000 and np.all(np.diff(got) == 1_000_000)
            assert got[-1] >= 1_000_000 * k - 1_000_000_000, (k, got[-1])
    bag.close()
    data = B.read_bag(path)
    assert len(data[PSD]) == 5000 and data.warnings == []


def _wait_for_size(path: Path, size: int, proc: subprocess.Popen, timeout: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"hubbeam sim ended early: {proc.stderr.read() if proc.stderr else ''}")
        if path.is_file() and path.stat().st_size >= size:
            return
        time.sleep(0.1)
    raise AssertionError(f"{path} did not reach {size} bytes in {timeout} s")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_sigkill_of_hubbeam_sim_leaves_a_bag_that_reads_up_to_the_cut(tmp_path, storage):
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "hubbeam_ros.cli", "sim", "--duration", "120", "--out", str(out),
                             "--storage", storage, "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        store = out / f"killed.{'mcap' if storage == 'mcap' else 'db3'}"
        _wait_for_size(store, 1_500_000, proc, timeout=240)  # about 2 s of the graph recorded
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    data = B.read_bag(out)
    psd = data[PSD].record_ns
    assert len(psd) >= 1000 and psd[0] == 1_000_000 and np.all(np.diff(psd) == 1_000_000)  # whole, up to the cut
    assert any("was not closed" in w for w in data.warnings), data.warnings
    for t in ("/hubbeam/encoder", "/hubbeam/strain", "/hubbeam/motor/cmd"):  # every sensor up to the same cut
        assert abs(int(data[t].record_ns[-1]) - int(psd[-1])) <= 2_000_000, t
    if storage == "mcap":
        # independently: every message the mcap library finds in the cut file's whole chunks is read
        n_lib = 0
        with open(store, "rb") as f:
            try:
                for r in StreamReader(f, validate_crcs=True).records:
                    n_lib += isinstance(r, Message)
            except Exception:  # noqa: BLE001 - the library stops at the cut
                pass
        assert sum(len(td) for td in data.topics.values()) >= n_lib > 0
    else:
        # independently: sqlite itself, on a copy (it rolls a hot journal back there), counts the same rows
        copy = tmp_path / "copy"
        copy.mkdir()
        for p in out.glob("killed.db3*"):
            shutil.copyfile(p, copy / p.name)
        con = sqlite3.connect(str(copy / "killed.db3"))
        try:
            (n_sql,) = con.execute("SELECT count(*) FROM messages").fetchone()
        finally:
            con.close()
        assert sum(len(td) for td in data.topics.values()) == n_sql > 0
    r = _cli("replay", str(out), "--node", "coarse_controller")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert any("was not closed" in ln and str(out) in ln for ln in _warning_lines(r.stderr))


def test_ctrl_c_of_hubbeam_sim_finishes_the_bag_marked_interrupted(tmp_path):
    out = tmp_path / "stopped"
    proc = subprocess.Popen([sys.executable, "-m", "hubbeam_ros.cli", "sim", "--duration", "120", "--out", str(out),
                             "--quiet"], stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_size(out / "stopped.mcap", 1_000_000, proc, timeout=240)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130 and "interrupted" in err
    data = B.read_bag(out)
    psd = data[PSD].record_ns
    assert np.all(np.diff(psd) == 1_000_000) and len(psd) >= 1000
    assert data.damage == [] and any("recording was interrupted" in w for w in data.warnings)
    with open(out / "stopped.mcap", "rb") as f:  # a whole MCAP file: summary and CRCs
        stats = make_reader(f, validate_crcs=True).get_summary().statistics
    assert stats.message_count == sum(len(td) for td in data.topics.values())


def test_errors_are_typed():
    assert issubclass(BagDamagedError, NotABagError) and issubclass(BagDamagedError, HubbeamError)
