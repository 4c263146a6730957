"""The interface package and the Python message converters.

What is checked: the frozen .msg files are the text of the contract; the
typestore holds every hubbeam_msgs type with the fields of its .msg/.srv file
(field order is the wire order, so it is checked exactly); converters put the
values where the ROS definitions say and read them back; CDR round trips keep
every value bit for bit (float64 is carried unchanged by CDR: tolerance 0).
"""

from __future__ import annotations

import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from hubbeam_ros.nodes import messages as M
from hubbeam_ros.errors import HubbeamError, InterfaceError, MsgDefsNotFoundError

ROOT = Path(__file__).resolve().parents[1]
MSG_DEFS = ROOT / "msg_defs"
INTERFACES = ROOT.parent / "shared" / "contract" / "INTERFACES.md"
FROZEN = ("StrainGauges", "PsdSpot", "MotorCommand")


def _contract_blocks() -> dict[str, str]:
    """The indented code block after each `msg_defs/msg/X.msg` line of INTERFACES.md."""
    lines = INTERFACES.read_text(encoding="utf-8").splitlines()
    blocks: dict[str, str] = {}
    for i, line in enumerate(lines):
        m = re.fullmatch(r"`msg_defs/msg/(\w+)\.msg`", line.strip())
        if not m:
            continue
        body: list[str] = []
        for nxt in lines[i + 1 :]:
            if nxt.startswith("    "):
                body.append(nxt[4:])
            elif nxt.strip() == "" and not body:
                continue
            else:
                break
        blocks[m.group(1)] = "\n".join(body) + "\n"
    return blocks


# -- the interface package ----------------------------------------------------------
@pytest.mark.skipif(not INTERFACES.is_file(), reason="shared/contract/INTERFACES.md not present")
def test_frozen_messages_equal_the_contract_text_exactly():
    blocks = _contract_blocks()
    assert set(FROZEN) <= set(blocks), f"contract blocks found: {sorted(blocks)}"
    for name in FROZEN:
        assert (MSG_DEFS / "msg" / f"{name}.msg").read_text(encoding="utf-8") == blocks[name], name


def test_package_files_declare_every_interface():
    cmake = (MSG_DEFS / "CMakeLists.txt").read_text()
    xml = (MSG_DEFS / "package.xml").read_text()
    files = sorted(p.relative_to(MSG_DEFS).as_posix() for p in MSG_DEFS.glob("*/*.*") if p.suffix in (".msg", ".srv"))
    assert files == sorted(
        ["msg/StrainGauges.msg", "msg/PsdSpot.msg", "msg/MotorCommand.msg", "msg/PlantTruth.msg",
         "msg/PointingStatus.msg", "msg/StageCommand.msg", "msg/StageRequest.msg", "msg/DaqSample.msg", "srv/Point.srv"]
    )
    for f in files:
        assert f'"{f}"' in cmake, f
    assert "rosidl_generate_interfaces(${PROJECT_NAME}" in cmake and "project(hubbeam_msgs)" in cmake
    for tag in ("<name>hubbeam_msgs</name>", 'format="3"', "<buildtool_depend>ament_cmake</buildtool_depend>",
                "<buildtool_depend>rosidl_default_generators</buildtool_depend>", "<depend>std_msgs</depend>",
                "<depend>builtin_interfaces</depend>", "<exec_depend>rosidl_default_runtime</exec_depend>",
                "<member_of_group>rosidl_interface_packages</member_of_group>"):
        assert tag in xml, tag


def _fields(msgtype: str) -> list[tuple[str, str]]:
    out = []
    for name, desc in M.typestore().fielddefs[msgtype][1]:
        typ = desc[1] if isinstance(desc[1], str) else desc[1][0]
        out.append((name, typ))
    return out


def test_typestore_has_every_interface_with_its_field_order():
    assert _fields(M.STRAIN_GAUGES) == [("header", M.HEADER), ("strain_a", "float64"), ("strain_b", "float64")]
    assert _fields(M.PSD_SPOT) == [("header", M.HEADER), ("x", "float64"), ("y", "float64"), ("in_range", "bool")]
    assert _fields(M.MOTOR_COMMAND) == [("header", M.HEADER), ("voltage", "float64")]
    assert _fields(M.PLANT_TRUTH) == [("header", M.HEADER)] + [
        (f, "float64") for f in ("hub_angle", "hub_rate", "strain_a", "strain_b", "spot_x", "spot_y")
    ] + [("hub_stuck", "bool")]
    assert _fields(M.POINTING_STATUS) == [
        ("header", M.HEADER), ("phase", "string"), ("detail", "string"), ("spot_x", "float64"),
        ("spot_valid", "bool"), ("in_spec", "bool"), ("hub_angle", "float64"), ("command", "float64"),
        ("phase_time", "float64"), ("target_x", "float64"), ("active_stage", "string"), ("fine_mode", "string"),
    ]
    assert _fields(M.STAGE_COMMAND) == [("header", M.HEADER), ("voltage", "float64"), ("stage", "string"), ("mode", "string")]
    assert _fields(M.STAGE_REQUEST) == [("header", M.HEADER), ("action", "string"), ("stage", "string"),
                                        ("reason", "string")] + [(f, "float64") for f in ("hub_angle", "u_applied", "target_x", "target_angle")]
    assert _fields(M.POINT_REQUEST) == [("target_x", "float64")]
    assert _fields(M.POINT_RESPONSE) == [("accepted", "bool"), ("message", "string")]
    assert _fields(M.TRIGGER_RESPONSE) == [("success", "bool"), ("message", "string")]
    # rosidl gives an empty structure one uint8 member; so does the typestore
    assert _fields(M.TRIGGER_REQUEST) == [("structure_needs_at_least_one_member", "uint8")]
    assert M.msgclass(M.JOINT_STATE) is M.typestore().types[M.JOINT_STATE]  # Jazzy store kept


def test_typestore_is_cached_and_rebuilt_identically():
    assert M.typestore() is M.typestore()
    fresh = M.build_typestore(MSG_DEFS)
    assert fresh is not M.typestore()
    for t in M.HUBBEAM_MESSAGES:
        assert fresh.hash_rihs01(t) == M.typestore().hash_rihs01(t)


def test_msgclass_unknown_type_is_a_typed_error():
    with pytest.raises(InterfaceError, match="did you mean hubbeam_msgs/msg/PsdSpot"):
        M.msgclass("hubbeam_msgs/msg/Psdspot")


def test_msg_defs_found_from_env_and_error_lists_searched_paths(tmp_path, monkeypatch):
    copy = tmp_path / "defs"
    shutil.copytree(MSG_DEFS, copy)
    monkeypatch.setenv(M.MSG_DEFS_ENV, str(copy))
    assert M.msg_defs_dir() == copy
    # an installed copy under <sys.prefix>/share/hubbeam_ros/msg_defs is searched
    monkeypatch.setattr(M.sys, "prefix", str(tmp_path / "prefix"))
    assert tmp_path / "prefix" / "share" / "hubbeam_ros" / "msg_defs" in M._candidates()
    # nothing found: the error names every place it looked
    monkeypatch.setattr(M, "_candidates", lambda: [tmp_path / "nowhere", tmp_path / "elsewhere"])
    with pytest.raises(MsgDefsNotFoundError) as err:
        M.msg_defs_dir()
    assert str(tmp_path / "nowhere") in str(err.value) and str(tmp_path / "elsewhere") in str(err.value)
    assert isinstance(err.value, FileNotFoundError) and isinstance(err.value, HubbeamError)


def test_broken_srv_is_reported_with_its_file(tmp_path):
    copy = tmp_path / "defs"
    shutil.copytree(MSG_DEFS, copy)
    (copy / "srv" / "Point.srv").write_text("float64 target_x\n")  # no '---'
    with pytest.raises(InterfaceError, match=r"Point\.srv.*'---'"):
        M.interface_types(copy)


# -- time -------------------------------------------------------------------------
@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_733_990_400_123_456_789, -1, -1_500_000_000])
def test_time_round_trip_floors_seconds(ns):
    t = M.time_msg(ns)
    assert 0 <= t.nanosec < 1_000_000_000
    assert t.sec == ns // 1_000_000_000
    assert M.time_ns(t) == ns
    assert M.stamp_ns(M.motor_command(ns, 0.0)) == ns


# -- converters ---------------------------------------------------------------------
def _cdr_round_trip(msg, msgtype):
    ts = M.typestore()
    return ts.deserialize_cdr(ts.serialize_cdr(msg, msgtype), msgtype)


def test_joint_state_layout_and_round_trip():
    msg = M.joint_state(2_000_000_123, -0.125)
    assert msg.header.frame_id == "hub" and msg.name == ["hub"]
    assert msg.position.dtype == np.float64 and msg.position.tolist() == [-0.125]
    assert msg.velocity.dtype == np.float64 and msg.velocity.size == 0 and msg.effort.size == 0
    back = _cdr_round_trip(msg, M.JOINT_STATE)
    assert M.joint_state_values(back) == (2_000_000_123, -0.125)
    # the hub joint is found among others; a missing one is a typed error
    back.name = ["other", "hub"]
    back.position = np.array([1.0, 2.0])
    assert M.joint_state_values(back).angle == 2.0
    back.name = ["other"]
    with pytest.raises(InterfaceError, match="no joint 'hub'"):
        M.joint_state_values(back)


def test_sensor_and_command_converters_round_trip():
    ts_ns = 12_345_678_901
    s = _cdr_round_trip(M.strain_gauges(ts_ns, 1.5e-5, -2.5e-5), M.STRAIN_GAUGES)
    assert s.header.frame_id == "hub" and M.strain_gauges_values(s) == (ts_ns, 1.5e-5, -2.5e-5)
    p = _cdr_round_trip(M.psd_spot(ts_ns, 1e-3, -2e-4, True), M.PSD_SPOT)
    assert p.header.frame_id == "psd" and M.psd_spot_values(p) == (ts_ns, 1e-3, -2e-4, True)
    c = _cdr_round_trip(M.motor_command(ts_ns, -3.25), M.MOTOR_COMMAND)
    assert c.header.frame_id == "" and M.motor_command_values(c) == (ts_ns, -3.25)


def test_psd_out_of_range_carries_nan():
    v = M.psd_spot_values(_cdr_round_trip(M.psd_spot(5, 0.004, 0.001, False), M.PSD_SPOT))
    assert v.in_range is False and math.isnan(v.x) and math.isnan(v.y)


def test_plant_truth_and_status_round_trip():
    truth = M.plant_truth(7, 0.1, -0.2, 1e-5, -1e-5, 3e-3, -1e-4, True)
    assert M.plant_truth_values(_cdr_round_trip(truth, M.PLANT_TRUTH)) == (7, 0.1, -0.2, 1e-5, -1e-5, 3e-3, -1e-4, True)
    from_plugin = M.plant_truth_from_outputs(8, {"hub_angle": 0.1, "strain_a": 1.0, "strain_b": 2.0, "spot_x": 3.0, "spot_y": 4.0})
    v = M.plant_truth_values(from_plugin)
    assert v.hub_angle == 0.1 and math.isnan(v.hub_rate) and v.hub_stuck is False
    with pytest.raises(InterfaceError, match="spot_y"):
        M.plant_truth_from_outputs(8, {"hub_angle": 0.1, "strain_a": 1.0, "strain_b": 2.0, "spot_x": 3.0})
    status = M.pointing_status(9, "fine", "settling", 2e-5, True, False, 0.3, -1.0, 4.5, 1e-3, "fine", "hold")
    assert M.pointing_status_values(_cdr_round_trip(status, M.POINTING_STATUS)) == (
        9, "fine", "settling", 2e-5, True, False, 0.3, -1.0, 4.5, 1e-3, "fine", "hold")
    cmd = M.stage_command(11, -0.25, "fine", "step")
    assert M.stage_command_values(_cdr_round_trip(cmd, M.STAGE_COMMAND)) == (11, -0.25, "fine", "step")
    rq = M.stage_request(12, "start", "fine", "captured", 1e-4, 0.3, 1e-3, 1e-3 / 10.13)
    assert M.stage_request_values(_cdr_round_trip(rq, M.STAGE_REQUEST)) == (
        12, "start", "fine", "captured", 1e-4, 0.3, 1e-3, 1e-3 / 10.13)


def test_diagnostics_converter():
    arr = M.diagnostic_array(10, [("encoder", "warn", "slow", {"rate_hz": 990.5}),
                                  M.diagnostic_status("psd", M.DIAG_OK, "ok", hardware_id="psd0")])
    stamp, statuses = M.diagnostic_array_values(_cdr_round_trip(arr, M.DIAGNOSTIC_ARRAY))
    assert stamp == 10
    assert statuses[0] == M.DiagnosticValues("encoder", 1, "slow", "", {"rate_hz": "990.5"})
    assert statuses[1] == M.DiagnosticValues("psd", 0, "ok", "psd0", {})
    with pytest.raises(InterfaceError, match="level"):
        M.diagnostic_status("x", 7, "bad")


def test_service_halves_round_trip():
    assert _cdr_round_trip(M.point_request(-1e-4), M.POINT_REQUEST).target_x == -1e-4
    r = _cdr_round_trip(M.point_response(False, "fault: reset first"), M.POINT_RESPONSE)
    assert (r.accepted, r.message) == (False, "fault: reset first")
    t = _cdr_round_trip(M.trigger_response(True, "stopped"), M.TRIGGER_RESPONSE)
    assert (t.success, t.message) == (True, "stopped")
    # an empty request is one placeholder byte on the wire, as rosidl makes it
    assert len(M.typestore().serialize_cdr(M.trigger_request(), M.TRIGGER_REQUEST)) == 4 + 1
