"""Bags: written as ``ros2 bag record`` (Jazzy) writes them, read back into arrays.

What is checked: round trips through MCAP and sqlite3 give back every value
bit for bit (CDR carries float64 unchanged: tolerance 0) and every time to the
nanosecond; rosbags' AnyReader accepts the bags; metadata.yaml is version 9
with the offered QoS the recorder would store; errors are typed and name what
is wrong; the public names stay importable from this module. The MCAP format
itself is checked in test_mcap.py, the generated CDR serializer in
test_cdr.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hubbeam_ros.runtime import bag as B
from hubbeam_ros.runtime import cdr as C
from hubbeam_ros.nodes import messages as M
from hubbeam_ros.errors import (
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagWriteError,
    EmptyTopicError,
    NotABagError,
    TopicNotFoundError,
    TopicTypeError,
)

MS = 1_000_000
T0 = 1_733_990_400_000_000_000  # a wall-clock epoch, as on the rig
N = 2500  # x 6 topics at 1 kHz: > 1 MiB of MCAP, so several chunks


def _write_run(path: Path, storage: str = "mcap", ns: str = "/hubbeam", n: int = N, **kw) -> dict:
    """A synthetic 1 kHz run; returns the values written, per topic."""
    rng = np.random.default_rng(7)
    ang = rng.normal(0, 0.1, n)
    sa, sb = rng.normal(0, 1e-5, n), rng.normal(0, 1e-5, n)
    x, y = rng.uniform(-5e-3, 5e-3, n), rng.uniform(-5e-3, 5e-3, n)
    inr = rng.random(n) > 0.3
    v = rng.uniform(-10, 10, n)
    phases = ["idle", "coarse", "capture", "fine", "hold"]
    with B.BagWriter(path, storage, **kw) as bag:
        bag.add_topic(f"{ns}/encoder", M.JOINT_STATE, "sensor")
        bag.add_topic(f"{ns}/strain", M.STRAIN_GAUGES, "sensor")
        bag.add_topic(f"{ns}/psd", M.PSD_SPOT, "sensor")
        bag.add_topic(f"{ns}/motor/cmd", M.MOTOR_COMMAND, "reliable")
        bag.add_topic(f"{ns}/plant/truth", M.PLANT_TRUTH, "reliable")
        bag.add_topic(f"{ns}/pointing/status", M.POINTING_STATUS, "latched")
        bag.add_topic("/diagnostics", M.DIAGNOSTIC_ARRAY, "reliable")
        bag.add_topic(f"{ns}/unused", M.MOTOR_COMMAND, "reliable")
        for i in range(n):
            t = T0 + i * MS
            rec = t + 20_000  # recorded shortly after the stamp
            bag.write(f"{ns}/encoder", M.joint_state(t, ang[i]), rec)
            bag.write(f"{ns}/strain", M.strain_gauges(t, sa[i], sb[i]), rec)
            bag.write(f"{ns}/psd", M.psd_spot(t, x[i], y[i], inr[i]), rec)
            bag.write(f"{ns}/motor/cmd", M.motor_command(t, v[i]), rec)
            bag.write(f"{ns}/plant/truth", M.plant_truth(t, ang[i], 2 * ang[i], sa[i], sb[i], x[i], y[i], i % 2 == 0), rec)
            bag.write(f"{ns}/pointing/status",
                      M.pointing_status(t, phases[i % 5], "d" * (i % 11), x[i], inr[i], False, ang[i], v[i], i * 1e-3), rec)
            if i % 100 == 0:
                bag.write("/diagnostics", M.diagnostic_array(t, [("encoder", "ok", f"tick {i}", {"i": i})]), rec)
    return {"ang": ang, "sa": sa, "sb": sb, "x": x, "y": y, "inr": inr, "v": v, "phases": phases, "n": n}


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def run(request, tmp_path_factory):
    path = tmp_path_factory.mktemp(request.param) / "run"
    vals = _write_run(path, request.param)
    return path, request.param, vals


# -- round trip -----------------------------------------------------------------------
def test_round_trip_gives_back_every_value(run):
    path, storage, v = run
    n = v["n"]
    data = B.read_bag(path)
    assert data.storage == storage and data.namespace == "/hubbeam"
    assert data.start_ns == T0 + 20_000  # earliest record time
    stamps = T0 + np.arange(n, dtype=np.int64) * MS
    for rel in ("encoder", "strain", "psd", "motor/cmd", "plant/truth", "pointing/status"):
        td = data[rel]
        assert len(td) == n
        assert td.stamp_ns.dtype == np.int64 and np.array_equal(td.stamp_ns, stamps)
        assert np.array_equal(td.record_ns, stamps + 20_000)
        # t is relative to the bag start: stamps precede their record by 20 us
        assert td.t[0] == pytest.approx(-20e-6, abs=1e-12) and td.t[-1] == pytest.approx((n - 1) * 1e-3 - 20e-6, abs=1e-9)
    assert np.array_equal(data["encoder"]["position"], v["ang"])
    assert set(data["encoder"].fields) == {"position"}
    assert np.array_equal(data["strain"]["strain_a"], v["sa"]) and np.array_equal(data["strain"]["strain_b"], v["sb"])
    psd = data["psd"]
    assert np.array_equal(psd["in_range"], v["inr"]) and psd["in_range"].dtype == np.bool_
    assert np.array_equal(psd["x"][v["inr"]], v["x"][v["inr"]]) and np.isnan(psd["x"][~v["inr"]]).all()
    assert np.isnan(psd["y"][~v["inr"]]).all()
    assert np.array_equal(data["motor/cmd"]["voltage"], v["v"])
    truth = data["plant/truth"]
    assert sorted(truth.fields) == sorted(["hub_angle", "hub_rate", "strain_a", "strain_b", "spot_x", "spot_y", "hub_stuck"])
    assert np.array_equal(truth["hub_rate"], 2 * v["ang"]) and truth["hub_stuck"].tolist() == [i % 2 == 0 for i in range(n)]
    status = data["pointing/status"]
    assert status["phase"].tolist() == [v["phases"][i % 5] for i in range(n)]
    assert status["detail"].tolist() == ["d" * (i % 11) for i in range(n)]
    assert np.array_equal(status["phase_time"], np.arange(n) * 1e-3)
    # a non-flat type: stamps from the header, messages on demand
    diag = data["/diagnostics"]
    assert len(diag) == n // 100 and diag.fields == {}
    assert np.array_equal(diag.stamp_ns, stamps[::100])
    assert M.diagnostic_array_values(diag.messages()[3])[1][0].message == "tick 300"
    # every topic of the bag, the empty one included
    assert len(data["unused"]) == 0 and data.available["/hubbeam/unused"] == M.MOTOR_COMMAND


def test_columns_equal_the_deserialized_messages(run):
    path, _, _ = run
    data = B.read_bag(path, ["pointing/status", "encoder"])
    status = data["pointing/status"]
    msgs = status.messages()
    for i in (0, 1, 7, 1234, len(msgs) - 1):
        assert M.pointing_status_values(msgs[i]) == (
            status.stamp_ns[i], status["phase"][i], status["detail"][i], status["spot_x"][i],
            status["spot_valid"][i], status["in_spec"][i], status["hub_angle"][i], status["command"][i],
            status["phase_time"][i], status["target_x"][i], status["active_stage"][i], status["fine_mode"][i])
    enc = data["encoder"]
    assert [M.joint_state_values(m).angle for m in enc.messages()[:50]] == enc["position"][:50].tolist()


def test_rosbags_anyreader_reads_the_bag(run):
    path, _, v = run
    with AnyReader([path]) as reader:  # definitions from the bag itself
        conns = [c for c in reader.connections if c.topic == "/hubbeam/strain"]
        got = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
        assert reader.topics["/hubbeam/psd"].msgtype == M.PSD_SPOT
    assert [m.strain_a for m in got] == v["sa"].tolist()
    assert got[0].header.frame_id == "hub"


def test_scanner_and_rosbags_reader_agree(run, monkeypatch):
    path, storage, _ = run
    fast = B.read_bag(path)
    monkeypatch.setattr(B, "_mcap_files", lambda _: None)  # force rosbags' reader
    slow = B.read_bag(path)
    for name, td in fast.topics.items():
        other = slow.topics[name]
        assert np.array_equal(td.record_ns, other.record_ns) and td._raws == other._raws, name


def test_metadata_is_jazzy_v9_with_recorded_qos(run):
    path, storage, v = run
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == storage
    assert meta["relative_file_paths"] == [f"run.{'mcap' if storage == 'mcap' else 'db3'}"]
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert topics["/hubbeam/encoder"]["message_count"] == v["n"]
    expect = {"/hubbeam/encoder": ("best_effort", "volatile"), "/hubbeam/motor/cmd": ("reliable", "volatile"),
              "/hubbeam/pointing/status": ("reliable", "transient_local")}
    for name, (rel, dur) in expect.items():
        tm = topics[name]["topic_metadata"]
        assert tm["serialization_format"] == "cdr" and tm["type_description_hash"].startswith("RIHS01_")
        (q,) = tm["offered_qos_profiles"]
        assert (q["reliability"], q["durability"]) == (rel, dur)
        # what DDS discovery reports and the Jazzy recorder stores
        assert (q["history"], q["depth"], q["liveliness"]) == ("unknown", 0, "automatic")
        assert q["deadline"] == q["lifespan"] == q["liveliness_lease_duration"] == {"sec": 9223372036, "nsec": 854775807}


def test_fdds_style_trailing_padding_is_read(tmp_path):
    """RMWs pad the CDR payload to 4 bytes; the reader tolerates up to 3 bytes."""
    path = tmp_path / "pad"
    ser = B.cdr_serializer(M.PSD_SPOT)
    raw = ser(M.psd_spot(5, 1e-3, 2e-3, True))
    assert len(raw) % 4 == 1
    with B.BagWriter(path) as bag:
        bag.add_topic("/hubbeam/psd", M.PSD_SPOT, "sensor")
        bag.write_raw("/hubbeam/psd", raw + b"\x00\x00\x00", 5)
        bag.write_raw("/hubbeam/psd", raw, 6)
    psd = B.read_bag(path, ["psd"])["psd"]
    assert psd["x"].tolist() == [1e-3, 1e-3] and psd["in_range"].tolist() == [True, True]


# -- namespaces and type definitions ----------------------------------------------------
def test_namespaced_topics(tmp_path):
    path = tmp_path / "ns"
    v = _write_run(path, "mcap", ns="/bench1/hubbeam", n=50)
    data = B.read_bag(path, ["encoder", "psd"], namespace="/bench1/hubbeam")
    assert np.array_equal(data["encoder"]["position"], v["ang"])
    assert B.read_bag(path, ["strain"], namespace=None).namespace == "/bench1/hubbeam"
    with pytest.raises(TopicNotFoundError, match=r"namespace='/bench1/hubbeam'"):
        B.read_bag(path, ["encoder"])


def test_types_unknown_or_changed_come_from_the_bag(tmp_path):
    """A bag recorded with another definition of a type is read with that definition."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(M.interface_types())
    store.register(get_types_from_msg("std_msgs/Header header\nfloat64 level\nstring note", "lab_msgs/msg/Extra"))
    # a PlantTruth from a different version of the package (one more field)
    old = get_typestore(Stores.ROS2_JAZZY)
    text = (M.msg_defs_dir() / "msg" / "PlantTruth.msg").read_text() + "float64 motor_current\n"
    old.register(get_types_from_msg(text, M.PLANT_TRUTH))
    path = tmp_path / "foreign"
    with B.BagWriter(path, typestore=store) as bag:
        bag.add_topic("/lab/extra", "lab_msgs/msg/Extra")
        Extra, Header, Time = (store.types[t] for t in ("lab_msgs/msg/Extra", M.HEADER, M.TIME))
        bag.write("/lab/extra", Extra(Header(Time(1, 2), "x"), 0.5, "hello"), 10)
    path2 = tmp_path / "old"
    with B.BagWriter(path2, typestore=old) as bag:
        bag.add_topic("/hubbeam/plant/truth", M.PLANT_TRUTH)
        cls = old.types[M.PLANT_TRUTH]
        bag.write("/hubbeam/plant/truth", cls(old.types[M.HEADER](old.types[M.TIME](0, 5), ""), *[1.0] * 6, True, 2.5), 5)
    extra = B.read_bag(path)["/lab/extra"]
    assert extra["level"].tolist() == [0.5] and extra["note"].tolist() == ["hello"]
    assert extra.stamp_ns.tolist() == [1_000_000_002]
    truth = B.read_bag(path2, ["plant/truth"])["plant/truth"]
    assert truth["motor_current"].tolist() == [2.5] and truth["hub_stuck"].tolist() == [True]


# -- errors -------------------------------------------------------------------------
def test_read_errors_are_typed_and_actionable(run, tmp_path):
    path, _, _ = run
    with pytest.raises(BagNotFoundError):
        B.read_bag(tmp_path / "nope")
    assert issubclass(BagNotFoundError, FileNotFoundError)
    (tmp_path / "empty").mkdir()
    with pytest.raises(NotABagError, match="no metadata.yaml"):
        B.read_bag(tmp_path / "empty")
    (tmp_path / "lost").mkdir()
    (tmp_path / "lost" / "lost.mcap").write_bytes(b"x")
    with pytest.raises(NotABagError, match="ros2 bag reindex"):
        B.read_bag(tmp_path / "lost")
    with pytest.raises(TopicNotFoundError) as err:
        B.read_bag(path, ["fine/cmd"])
    assert "/hubbeam/fine/cmd" in str(err.value) and "/hubbeam/encoder [sensor_msgs/msg/JointState]" in str(err.value)
    with pytest.raises(EmptyTopicError, match="/hubbeam/unused"):
        B.read_bag(path, ["unused"])
    # a bag file inside a bag directory is accepted for the directory
    storage_file = next(p for p in path.iterdir() if p.name != "metadata.yaml")
    assert len(B.read_bag(storage_file, ["strain"])["strain"]) > 0


def test_wrong_type_says_expected_and_found(tmp_path):
    path = tmp_path / "wrong"
    with B.BagWriter(path) as bag:
        bag.add_topic("/hubbeam/motor/cmd", "std_msgs/msg/Float64")
        bag.write("/hubbeam/motor/cmd", M.msgclass("std_msgs/msg/Float64")(1.0), 1)
    with pytest.raises(TopicTypeError, match="has type std_msgs/msg/Float64, expected hubbeam_msgs/msg/MotorCommand"):
        B.read_bag(path, ["motor/cmd"])
    assert B.read_bag(path, ["motor/cmd"], check_types=False)["motor/cmd"]["data"].tolist() == [1.0]


def test_writer_refuses_to_overwrite(tmp_path):
    path = tmp_path / "bag"
    _write_run(path, n=3)
    with pytest.raises(BagExistsError, match="overwrite=True"):
        B.BagWriter(path).open()
    _write_run(path, n=4, overwrite=True)  # a bag directory may be replaced
    assert len(B.read_bag(path, ["strain"])["strain"]) == 4
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(BagExistsError, match="not bag files.*thesis.tex"):
        B.BagWriter(other, overwrite=True).open()
    assert (other / "thesis.tex").read_text() == "precious"


def test_write_errors(tmp_path):
    with B.BagWriter(tmp_path / "w", "sqlite3") as bag:
        bag.add_topic("/hubbeam/strain", M.STRAIN_GAUGES, "sensor")
        bag.add_topic("/hubbeam/strain", M.STRAIN_GAUGES, "sensor")  # idempotent
        with pytest.raises(BagWriteError, match="added as hubbeam_msgs/msg/StrainGauges"):
            bag.add_topic("/hubbeam/strain", M.PSD_SPOT)
        with pytest.raises(BagWriteError, match=r"not added.*added: /hubbeam/strain"):
            bag.write("/hubbeam/psd", M.psd_spot(1, 0, 0, True), 1)
        with pytest.raises(BagWriteError, match="records hubbeam_msgs/msg/StrainGauges, got hubbeam_msgs/msg/PsdSpot"):
            bag.write("/hubbeam/strain", M.psd_spot(1, 0, 0, True), 1)
        with pytest.raises(BagWriteError, match="absolute"):
            bag.add_topic("strain", M.STRAIN_GAUGES)
        with pytest.raises(BagWriteError, match="unknown QoS"):
            bag.add_topic("/x", M.STRAIN_GAUGES, "fast")
        with pytest.raises(BagWriteError, match="unknown message type"):
            bag.add_topic("/x", "nope_msgs/msg/Nope")
        bag.write("/hubbeam/strain", M.strain_gauges(1, 0.5, 0.25), 1)
    with pytest.raises(BagWriteError, match="not open"):
        bag.write("/hubbeam/strain", M.strain_gauges(1, 0.5, 0.25), 1)
    with pytest.raises(BagError, match="storage"):
        B.BagWriter(tmp_path / "x", "rosbag1")


def test_exception_aborts_the_bag(tmp_path):
    """An exception finishes the bag with what was recorded, marked interrupted (issue 8: loses nothing)."""
    path = tmp_path / "aborted"
    with pytest.raises(RuntimeError):
        with B.BagWriter(path) as bag:
            bag.add_topic("/hubbeam/strain", M.STRAIN_GAUGES)
            bag.write("/hubbeam/strain", M.strain_gauges(1, 0.5, 0.25), 1)
            raise RuntimeError("node crashed")
    data = B.read_bag(path)
    assert data["strain"]["strain_a"].tolist() == [0.5]
    assert any("interrupted (RuntimeError: node crashed)" in w for w in data.warnings)


def test_stamp_and_t_for_types_without_header(tmp_path):
    path = tmp_path / "nohdr"
    with B.BagWriter(path) as bag:
        bag.add_topic("/hubbeam/gain", "std_msgs/msg/Float64")
        for i in range(3):
            bag.write("/hubbeam/gain", M.msgclass("std_msgs/msg/Float64")(float(i)), 5 * MS + i * MS)
    td = B.read_bag(path, ["gain"])["gain"]
    assert td.stamp_ns.tolist() == td.record_ns.tolist() == [5 * MS, 6 * MS, 7 * MS]
    assert td.t.tolist() == [0.0, 1e-3, 2e-3] and math.isclose(B.read_bag(path).duration_s, 2e-3)


def test_public_names_are_importable_from_bag():
    from hubbeam_ros.runtime.bag import (  # noqa: F401
        DEFAULT_NAMESPACE,
        EXPECTED_TYPES,
        QOS_PROFILES,
        STORAGES,
        BagData,
        BagWriter,
        TopicData,
        cdr_serializer,
        offered_qos,
        read_bag,
    )

    assert all(hasattr(B, name) for name in B.__all__)
    assert cdr_serializer is C.cdr_serializer
