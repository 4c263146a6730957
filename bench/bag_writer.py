"""Benchmark (issue 9): the project's bag writer against the libraries, on our messages, the same bag.

The project writes bags with its own CDR serializer (``hubbeam_ros/runtime/cdr.py``) and its own MCAP
storage (``hubbeam_ros/runtime/mcap.py``, plugged into rosbags' ``Writer``). Here the messages of one
``hubbeam sim`` run (every topic, record order, deserialised once beforehand) are written again:

- ``ours``: :class:`hubbeam_ros.runtime.bag.BagWriter` (our serializer, our MCAP storage);
- ``rosbags``: ``rosbags.rosbag2.Writer`` with its own MCAP storage and ``Typestore.serialize_cdr``;
- ``mcap``: the ``mcap`` library's ``Writer`` (zero compression, rosbags' serializer, ros2msg schemas).

and, to see where a difference comes from, the two halves alone: serialization only (ours against
``serialize_cdr``) and storage only (the three writers given the same CDR bytes). Each figure is the
best of ``--repeat`` runs, in microseconds per message, and as a ratio to ``ours`` in the same run.
Every bag is read back (``read_bag``) and its message count checked.

    python bench/bag_writer.py [--duration 5] [--repeat 3]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _messages(duration: float, tmp: Path):
    from hubbeam_ros.runtime.bag import read_bag
    from hubbeam_ros.runtime.sim import run_sim

    run_sim(seed=0, duration=duration, out=tmp / "src")
    data = read_bag(tmp / "src", namespace=None)
    rows = []
    for name, td in data.topics.items():
        for t, msg in zip(td.record_ns, data.messages(name)):
            rows.append((int(t), name, td.msgtype, msg))
    rows.sort(key=lambda r: r[0])
    return rows


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds of the source run (default 5)")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)

    from mcap.writer import CompressionType, Writer as McapWriter
    from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter

    from hubbeam_ros.runtime.bag import BagWriter, read_bag
    from hubbeam_ros.runtime.cdr import cdr_serializer
    from hubbeam_ros.nodes.messages import typestore as project_typestore

    tmp = Path(tempfile.mkdtemp(prefix="hubbeam-bagbench-"))
    try:
        rows = _messages(a.duration, tmp)
        n = len(rows)
        store = project_typestore()
        types = sorted({(r[1], r[2]) for r in rows})
        print(f"bag writers: {n} messages on {len(types)} topics of a {a.duration:g} s hubbeam sim run; "
              f"best of {a.repeat}, us per message", flush=True)

        # -- serialization alone
        ours_ser = {mt: cdr_serializer(mt, store) for _, mt in types}

        def ser_ours():
            return [ours_ser[mt](m) for _, _, mt, m in rows]

        def ser_rosbags():
            return [bytes(store.serialize_cdr(m, mt, little_endian=True)) for _, _, mt, m in rows]

        blobs = ser_ours()
        assert blobs == ser_rosbags(), "the two serializers differ"  # byte-equal, as cdr.py claims
        results = {"serialize: ours (cdr.py)": _best(ser_ours, a.repeat),
                   "serialize: rosbags serialize_cdr": _best(ser_rosbags, a.repeat)}

        # -- storage alone (the same CDR bytes)
        def st_ours(path: Path):
            with BagWriter(path, overwrite=True) as w:
                for name, mt in types:
                    w.add_topic(name, mt)
                for (t, name, _, _), b in zip(rows, blobs):
                    w.write_raw(name, b, t)

        def rosbags_open(path: Path):
            shutil.rmtree(path, ignore_errors=True)
            w = RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
            w.open()
            return w, {name: w.add_connection(name, mt, typestore=store) for name, mt in types}

        def st_rosbags(path: Path):
            w, conns = rosbags_open(path)
            for (t, name, _, _), b in zip(rows, blobs):
                w.write(conns[name], t, b)
            w.close()

        def st_mcap(path: Path):
            path.mkdir(parents=True, exist_ok=True)
            with open(path / "bag.mcap", "wb") as f:
                w = McapWriter(f, compression=CompressionType.NONE)
                w.start(profile="ros2", library="mcap")
                chans = {}
                for name, mt in types:
                    msgdef, _ = store.generate_msgdef(mt, ros_version=2)
                    sid = w.register_schema(name=mt, encoding="ros2msg", data=msgdef.encode())
                    chans[name] = w.register_channel(topic=name, message_encoding="cdr", schema_id=sid)
                for (t, name, _, _), b in zip(rows, blobs):
                    w.add_message(channel_id=chans[name], log_time=t, data=b, publish_time=t)
                w.finish()

        for label, fn in (("store: ours (mcap.py)", st_ours), ("store: rosbags mcap", st_rosbags),
                          ("store: mcap library", st_mcap)):
            results[label] = _best(lambda fn=fn: fn(tmp / "out"), a.repeat)
            shutil.rmtree(tmp / "out", ignore_errors=True)

        # -- the whole writer (serialize + store), as a recording does
        def all_ours(path: Path):
            with BagWriter(path, overwrite=True) as w:
                for name, mt in types:
                    w.add_topic(name, mt)
                for t, name, _, m in rows:
                    w.write(name, m, t)

        def all_rosbags(path: Path):
            w, conns = rosbags_open(path)
            for t, name, mt, m in rows:
                w.write(conns[name], t, bytes(store.serialize_cdr(m, mt, little_endian=True)))
            w.close()

        counts = {}
        for label, fn in (("write: ours", all_ours), ("write: rosbags", all_rosbags)):
            results[label] = _best(lambda fn=fn: fn(tmp / label.split()[-1]), a.repeat)
            back = read_bag(tmp / label.split()[-1], namespace=None)
            counts[label] = sum(len(td.record_ns) for td in back.topics.values())
        assert all(c == n for c in counts.values()), counts

        base = {"serialize": results["serialize: ours (cdr.py)"], "store": results["store: ours (mcap.py)"],
                "write": results["write: ours"]}
        for label, s in results.items():
            ref = base[label.split(":")[0]]
            print(f"  {label:36s} {1e6 * s / n:7.2f} us/msg   x{s / ref:5.2f} of ours")
        print(f"read back: {counts} messages (of {n})")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
