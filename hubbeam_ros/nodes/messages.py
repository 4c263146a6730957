"""The messages of hubbeam_ros, for Python: one typestore, one converter per message.

Every message the package publishes, subscribes or records is an instance of a
class of :func:`typestore` (rosbags' ROS 2 Jazzy store plus the hubbeam_msgs
interfaces, read from the ``.msg``/``.srv`` files of ``msg_defs/``, never
duplicated here). Field names are those of the ROS definitions, so an rclpy
message, a typestore message and a bag record mean the same thing.

Build messages with the converters (``strain_gauges(stamp_ns, a, b)``) and read
them back with their ``*_values`` counterparts, which return named tuples. The
converters are on the simulator's 1 kHz path: they call the dataclasses
positionally and share read-only empty arrays; do not mutate message arrays
in place.

Times are integer nanoseconds (``stamp_ns``); a ``builtin_interfaces/Time`` is
``sec = floor(ns / 1e9)``, ``nanosec = ns - sec * 1e9`` (also for negative ns).

Frame ids: encoder and strain ``'hub'``, PSD ``'psd'``, motor command ``''``.
"""

from __future__ import annotations

import functools
import math
import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, NamedTuple

import numpy as np

# rosbags is imported where the typestore is built (_parse, build_typestore), not
# here: node modules import without it (fast, and the rclpy binding can say what
# to do when the Python running a node lacks it).

from ..errors import InterfaceError, MsgDefsNotFoundError

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

__all__ = [
    # typestore
    "typestore",
    "build_typestore",
    "interface_types",
    "msg_defs_dir",
    "msgclass",
    "MSG_DEFS_ENV",
    # type names
    "TIME",
    "HEADER",
    "JOINT_STATE",
    "STRAIN_GAUGES",
    "PSD_SPOT",
    "MOTOR_COMMAND",
    "PLANT_TRUTH",
    "DAQ_SAMPLE",
    "CLOCK",
    "daq_sample",
    "daq_sample_values",
    "clock",
    "POINTING_STATUS",
    "DIAGNOSTIC_ARRAY",
    "DIAGNOSTIC_STATUS",
    "KEY_VALUE",
    "TF_MESSAGE",
    "STAGE_COMMAND",
    "STAGE_REQUEST",
    "stage_command",
    "stage_command_values",
    "stage_request",
    "stage_request_values",
    "tf_message",
    "tf_message_values",
    "POINT_SRV",
    "POINT_REQUEST",
    "POINT_RESPONSE",
    "TRIGGER_SRV",
    "TRIGGER_REQUEST",
    "TRIGGER_RESPONSE",
    "HUBBEAM_MESSAGES",
    # frames
    "FRAME_HUB",
    "FRAME_PSD",
    "FRAME_CMD",
    "FRAME_TRUTH",
    "JOINT_NAME",
    # time and header
    "time_msg",
    "time_ns",
    "header",
    "stamp_ns",
    # converters
    "joint_state",
    "joint_state_values",
    "JointStateValues",
    "strain_gauges",
    "strain_gauges_values",
    "StrainGaugesValues",
    "psd_spot",
    "psd_spot_values",
    "PsdSpotValues",
    "motor_command",
    "motor_command_values",
    "MotorCommandValues",
    "plant_truth",
    "plant_truth_from_outputs",
    "plant_truth_values",
    "PlantTruthValues",
    "pointing_status",
    "pointing_status_values",
    "PointingStatusValues",
    "diagnostic_status",
    "diagnostic_array",
    "diagnostic_array_values",
    "DiagnosticValues",
    "DIAG_OK",
    "DIAG_WARN",
    "DIAG_ERROR",
    "DIAG_STALE",
    "point_request",
    "point_response",
    "trigger_request",
    "trigger_response",
]

# -- type names ------------------------------------------------------------------
PACKAGE = "hubbeam_msgs"
TIME = "builtin_interfaces/msg/Time"
HEADER = "std_msgs/msg/Header"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRAIN_GAUGES = "hubbeam_msgs/msg/StrainGauges"
PSD_SPOT = "hubbeam_msgs/msg/PsdSpot"
MOTOR_COMMAND = "hubbeam_msgs/msg/MotorCommand"
PLANT_TRUTH = "hubbeam_msgs/msg/PlantTruth"
POINTING_STATUS = "hubbeam_msgs/msg/PointingStatus"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"
KEY_VALUE = "diagnostic_msgs/msg/KeyValue"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STAGE_COMMAND = "hubbeam_msgs/msg/StageCommand"
STAGE_REQUEST = "hubbeam_msgs/msg/StageRequest"
DAQ_SAMPLE = "hubbeam_msgs/msg/DaqSample"
CLOCK = "rosgraph_msgs/msg/Clock"
POINT_SRV = "hubbeam_msgs/srv/Point"
POINT_REQUEST = POINT_SRV + "_Request"
POINT_RESPONSE = POINT_SRV + "_Response"
TRIGGER_SRV = "std_srvs/srv/Trigger"
TRIGGER_REQUEST = TRIGGER_SRV + "_Request"
TRIGGER_RESPONSE = TRIGGER_SRV + "_Response"

#: The hubbeam_msgs messages this module expects to find in ``msg_defs/msg``.
HUBBEAM_MESSAGES = (STRAIN_GAUGES, PSD_SPOT, MOTOR_COMMAND, PLANT_TRUTH, POINTING_STATUS, STAGE_COMMAND, STAGE_REQUEST,
                    DAQ_SAMPLE)

# -- frames ----------------------------------------------------------------------
FRAME_HUB = "hub"  # encoder and strain gauges
FRAME_PSD = "psd"  # the PSD sensor frame
FRAME_CMD = ""  # motor command (no frame)
FRAME_TRUTH = ""  # plant truth: mixed quantities, each field names its own frame
JOINT_NAME = "hub"  # the one joint of /hubbeam/encoder

#: Environment variable that, when set, names the msg_defs directory to use.
MSG_DEFS_ENV = "HUBBEAM_MSG_DEFS"

# std_srvs is an external package (not in rosbags' stores); its Trigger
# service halves, as in std_srvs/srv/Trigger.srv.
_TRIGGER_SRV_TEXT = "---\nbool success   # indicate successful run of triggered service\nstring message # informational, e.g. for error messages\n"

_EMPTY_MEMBER = "structure_needs_at_least_one_member"  # rosidl: (Nodetype.BASE, ("uint8", 0))
_SRV_SEPARATOR = re.compile(r"^---[ \t]*$", re.MULTILINE)
_NS = 1_000_000_000


# -- locating msg_defs ---------------------------------------------------------
def _is_msg_defs(path: Path) -> bool:
    return (path / "msg" / "StrainGauges.msg").is_file()


def _candidates() -> list[Path]:
    here = Path(__file__).resolve()
    out: list[Path] = []
    env = os.environ.get(MSG_DEFS_ENV)
    if env:
        out.append(Path(env))
    # Source tree and editable installs (incl. colcon --symlink-install).
    out.append(here.parents[2] / "msg_defs")
    # The installed copy of this very install (setup.py data_files), found by
    # walking up from <prefix>/lib/python3.X/site-packages/hubbeam_ros/runtime/:
    # a colcon install space or a pip prefix.
    for parent in here.parents:
        out.append(parent / "share" / "hubbeam_ros" / "msg_defs")
    # The running interpreter's prefixes.
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        out.append(Path(prefix) / "share" / "hubbeam_ros" / "msg_defs")
    # A built hubbeam_msgs package installs its .msg/.srv files the same way.
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            out.append(Path(prefix) / "share" / "hubbeam_ros" / "msg_defs")
            out.append(Path(prefix) / "share" / PACKAGE)
    return list(dict.fromkeys(out))


def msg_defs_dir() -> Path:
    """Return the directory holding ``msg/*.msg`` and ``srv/*.srv`` of hubbeam_msgs.

    Searched in order: ``$HUBBEAM_MSG_DEFS``; the source tree (``msg_defs/``
    next to the package, also for editable installs); ``share/hubbeam_ros/msg_defs``
    under every parent of this file (the install it belongs to: a colcon
    install space or a pip prefix), then under ``sys.prefix``;
    ``share/hubbeam_ros/msg_defs`` and ``share/hubbeam_msgs`` under each
    ``$AMENT_PREFIX_PATH`` entry.

    Raises
    ------
    MsgDefsNotFoundError
        None of these holds ``msg/StrainGauges.msg``; the message lists them all.
    """
    candidates = _candidates()
    for path in candidates:
        if _is_msg_defs(path):
            return path
    searched = "\n  ".join(str(p) for p in candidates)
    raise MsgDefsNotFoundError(
        "cannot find the hubbeam_msgs definitions (a directory with msg/StrainGauges.msg); "
        f"searched:\n  {searched}\n"
        f"set {MSG_DEFS_ENV}=<dir> or install msg_defs/ to share/hubbeam_ros/msg_defs"
    )


# -- typestore -------------------------------------------------------------------
def _parse(text: str, name: str, origin: str) -> Typesdict:
    """Parse one message definition; ``name`` may be a ``pkg/srv/X_Request`` half."""
    from rosbags.interfaces import Nodetype
    from rosbags.typesys import TypesysError, get_types_from_msg

    pkg, kind, short = name.split("/")
    parse_name = f"{pkg}/msg/{short}"  # rosbags normalizes 'srv' away; rename after
    try:
        types = get_types_from_msg(text, parse_name)
    except TypesysError as exc:
        raise InterfaceError(f"cannot parse {origin} as {name}: {exc}") from None
    consts, fields = types.pop(parse_name)
    if not fields:  # rosidl gives empty structures one uint8 member
        fields = [(_EMPTY_MEMBER, (Nodetype.BASE, ("uint8", 0)))]
    types[name] = (consts, fields)
    return types


def _split_srv(text: str, origin: str) -> tuple[str, str]:
    parts = _SRV_SEPARATOR.split(text)
    if len(parts) != 2:
        raise InterfaceError(f"{origin}: a .srv needs exactly one '---' line, found {len(parts) - 1}")
    return parts[0], parts[1]


def interface_types(msg_defs: Path | str | None = None) -> Typesdict:
    """Parse the hubbeam_msgs definitions (and std_srvs/Trigger) into rosbags typesdicts.

    Parameters
    ----------
    msg_defs : path, optional
        Directory with ``msg/`` and ``srv/``; default :func:`msg_defs_dir`.

    Returns
    -------
    dict
        ``{'hubbeam_msgs/msg/StrainGauges': (constants, fields), ...,
        'hubbeam_msgs/srv/Point_Request': ..., 'std_srvs/srv/Trigger_Response': ...}``.
    """
    root = Path(msg_defs) if msg_defs is not None else msg_defs_dir()
    if not _is_msg_defs(root):
        raise MsgDefsNotFoundError(f"{root} holds no msg/StrainGauges.msg")
    types: Typesdict = {}
    for path in sorted((root / "msg").glob("*.msg")):
        types.update(_parse(path.read_text(encoding="utf-8"), f"{PACKAGE}/msg/{path.stem}", str(path)))
    srvs = [(p.read_text(encoding="utf-8"), f"{PACKAGE}/srv/{p.stem}", str(p)) for p in sorted((root / "srv").glob("*.srv"))]
    srvs.append((_TRIGGER_SRV_TEXT, TRIGGER_SRV, "std_srvs/srv/Trigger.srv"))
    for text, name, origin in srvs:
        request, response = _split_srv(text, origin)
        types.update(_parse(request, name + "_Request", origin))
        types.update(_parse(response, name + "_Response", origin))
    missing = [t for t in HUBBEAM_MESSAGES if t not in types]
    if missing:
        raise InterfaceError(f"{root / 'msg'} lacks {', '.join(missing)}")
    return types


def build_typestore(msg_defs: Path | str | None = None) -> Typestore:
    """A new typestore: ROS 2 Jazzy plus :func:`interface_types` (uncached).

    Raises ImportError (``name == 'rosbags'``) when rosbags is not installed.
    """
    from rosbags.typesys import Stores, TypesysError, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    try:
        store.register(interface_types(msg_defs))
    except TypesysError as exc:
        raise InterfaceError(f"cannot register the hubbeam_msgs types: {exc}") from None
    return store


@functools.lru_cache(maxsize=None)
def typestore() -> Typestore:
    """The package's typestore (built once, then cached): Jazzy + hubbeam_msgs + srv halves."""
    return build_typestore()


def msgclass(msgtype: str) -> type:
    """The typestore dataclass of ``msgtype`` (``'pkg/msg/Name'`` or ``'pkg/srv/Name_Request'``)."""
    try:
        return typestore().types[msgtype]
    except KeyError:
        short = msgtype.rsplit("/", 1)[-1].lower()
        near = sorted(t for t in typestore().types if short and short in t.lower())
        hint = f"; did you mean {', '.join(near[:5])}?" if near else ""
        raise InterfaceError(f"unknown message type {msgtype!r}{hint}") from None


class _Classes:
    """The hot classes, looked up once on first use (keeps import cheap)."""

    def __getattr__(self, name: str) -> Any:
        names = {
            "Time": TIME,
            "Header": HEADER,
            "JointState": JOINT_STATE,
            "StrainGauges": STRAIN_GAUGES,
            "PsdSpot": PSD_SPOT,
            "MotorCommand": MOTOR_COMMAND,
            "PlantTruth": PLANT_TRUTH,
            "DaqSample": DAQ_SAMPLE,
            "Clock": CLOCK,
            "PointingStatus": POINTING_STATUS,
            "DiagnosticArray": DIAGNOSTIC_ARRAY,
            "DiagnosticStatus": DIAGNOSTIC_STATUS,
            "KeyValue": KEY_VALUE,
            "PointRequest": POINT_REQUEST,
            "PointResponse": POINT_RESPONSE,
            "TriggerRequest": TRIGGER_REQUEST,
            "TriggerResponse": TRIGGER_RESPONSE,
        }
        if name not in names:
            raise AttributeError(name)
        types = typestore().types
        for attr, msgtype in names.items():
            setattr(self, attr, types[msgtype])
        return getattr(self, name)


_C = _Classes()


def _empty() -> np.ndarray:
    a = np.empty(0, dtype=np.float64)
    a.flags.writeable = False
    return a


_EMPTY_F64 = _empty()  # shared by every JointState's velocity and effort


# -- time and header -------------------------------------------------------------
def time_msg(ns: int) -> Any:
    """``builtin_interfaces/msg/Time`` for ``ns`` nanoseconds."""
    sec, nsec = divmod(int(ns), _NS)
    return _C.Time(sec, nsec)


def time_ns(t: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/msg/Time``."""
    return t.sec * _NS + t.nanosec


def header(stamp_ns: int, frame_id: str = "") -> Any:
    """``std_msgs/msg/Header`` stamped ``stamp_ns`` (integer ns) in ``frame_id``."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.Header(_C.Time(sec, nsec), frame_id)


def stamp_ns(msg: Any) -> int:
    """``msg.header.stamp`` in integer nanoseconds."""
    st = msg.header.stamp
    return st.sec * _NS + st.nanosec


# -- sensor_msgs/JointState (/hubbeam/encoder) -----------------------------------
class JointStateValues(NamedTuple):
    stamp_ns: int
    angle: float  #: rad, position of joint ``'hub'``


def joint_state(stamp_ns: int, angle: float, frame_id: str = FRAME_HUB, name: str = JOINT_NAME) -> Any:
    """Encoder reading: ``name=['hub']``, ``position=[angle]`` (rad), no velocity/effort."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.JointState(
        _C.Header(_C.Time(sec, nsec), frame_id),
        [name],
        np.array((angle,), dtype=np.float64),
        _EMPTY_F64,
        _EMPTY_F64,
    )


def joint_state_values(msg: Any, name: str = JOINT_NAME) -> JointStateValues:
    """Stamp and position of joint ``name``; raises InterfaceError if it is absent."""
    names = msg.name
    if len(names) == 1 and names[0] == name:
        i = 0
    else:
        try:
            i = list(names).index(name)
        except ValueError:
            raise InterfaceError(f"JointState has no joint {name!r} (names: {list(names)})") from None
    if i >= len(msg.position):
        raise InterfaceError(f"JointState joint {name!r} has no position ({len(msg.position)} given)")
    return JointStateValues(stamp_ns(msg), float(msg.position[i]))


# -- hubbeam_msgs/StrainGauges (/hubbeam/strain) ------------------------------------
class StrainGaugesValues(NamedTuple):
    stamp_ns: int
    strain_a: float
    strain_b: float


def strain_gauges(stamp_ns: int, strain_a: float, strain_b: float, frame_id: str = FRAME_HUB) -> Any:
    """Strain gauge readings of beams A and B (dimensionless)."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.StrainGauges(_C.Header(_C.Time(sec, nsec), frame_id), strain_a, strain_b)


def strain_gauges_values(msg: Any) -> StrainGaugesValues:
    st = msg.header.stamp
    return StrainGaugesValues(st.sec * _NS + st.nanosec, msg.strain_a, msg.strain_b)


# -- hubbeam_msgs/PsdSpot (/hubbeam/psd) ------------------------------------------
class PsdSpotValues(NamedTuple):
    stamp_ns: int
    x: float  #: m, NaN when not in range
    y: float  #: m, NaN when not in range
    in_range: bool


def psd_spot(stamp_ns: int, x: float, y: float, in_range: bool, frame_id: str = FRAME_PSD) -> Any:
    """PSD spot reading (m); when ``in_range`` is false, x and y are set to NaN."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    if not in_range:
        return _C.PsdSpot(_C.Header(_C.Time(sec, nsec), frame_id), math.nan, math.nan, False)
    return _C.PsdSpot(_C.Header(_C.Time(sec, nsec), frame_id), x, y, True)


def psd_spot_values(msg: Any) -> PsdSpotValues:
    st = msg.header.stamp
    return PsdSpotValues(st.sec * _NS + st.nanosec, msg.x, msg.y, bool(msg.in_range))


# -- hubbeam_msgs/MotorCommand (/hubbeam/motor/cmd) ---------------------------------
class MotorCommandValues(NamedTuple):
    stamp_ns: int
    voltage: float  #: V


def motor_command(stamp_ns: int, voltage: float, frame_id: str = FRAME_CMD) -> Any:
    """Armature voltage command (V)."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.MotorCommand(_C.Header(_C.Time(sec, nsec), frame_id), voltage)


def motor_command_values(msg: Any) -> MotorCommandValues:
    st = msg.header.stamp
    return MotorCommandValues(st.sec * _NS + st.nanosec, msg.voltage)


# -- hubbeam_msgs/PlantTruth (simulation only) -------------------------------------
class PlantTruthValues(NamedTuple):
    stamp_ns: int
    hub_angle: float
    hub_rate: float
    strain_a: float
    strain_b: float
    spot_x: float
    spot_y: float
    hub_stuck: bool


def plant_truth(
    stamp_ns: int,
    hub_angle: float,
    hub_rate: float,
    strain_a: float,
    strain_b: float,
    spot_x: float,
    spot_y: float,
    hub_stuck: bool = False,
    frame_id: str = FRAME_TRUTH,
) -> Any:
    """The plant stand-in's noise-free values (rad, rad/s, -, -, m, m, bool)."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.PlantTruth(
        _C.Header(_C.Time(sec, nsec), frame_id),
        hub_angle,
        hub_rate,
        strain_a,
        strain_b,
        spot_x,
        spot_y,
        bool(hub_stuck),
    )


def plant_truth_from_outputs(stamp_ns: int, outputs: Mapping[str, Any]) -> Any:
    """PlantTruth from a plant plug-in's ``outputs()`` dict.

    ``hub_angle, strain_a, strain_b, spot_x, spot_y`` are required (the plug-in
    contract); ``hub_rate`` (NaN) and ``hub_stuck`` (False) are optional.
    """
    try:
        return plant_truth(
            stamp_ns,
            float(outputs["hub_angle"]),
            float(outputs.get("hub_rate", math.nan)),
            float(outputs["strain_a"]),
            float(outputs["strain_b"]),
            float(outputs["spot_x"]),
            float(outputs["spot_y"]),
            bool(outputs.get("hub_stuck", False)),
        )
    except KeyError as exc:
        raise InterfaceError(f"plant outputs() lacks {exc.args[0]!r} (has {sorted(outputs)})") from None


def plant_truth_values(msg: Any) -> PlantTruthValues:
    st = msg.header.stamp
    return PlantTruthValues(
        st.sec * _NS + st.nanosec,
        msg.hub_angle,
        msg.hub_rate,
        msg.strain_a,
        msg.strain_b,
        msg.spot_x,
        msg.spot_y,
        bool(msg.hub_stuck),
    )


# -- hubbeam_msgs/PointingStatus (/hubbeam/pointing/status) ---------------------------
class PointingStatusValues(NamedTuple):
    stamp_ns: int
    phase: str
    detail: str
    spot_x: float
    spot_valid: bool
    in_spec: bool
    hub_angle: float
    command: float
    phase_time: float
    target_x: float
    active_stage: str
    fine_mode: str


def pointing_status(
    stamp_ns: int,
    phase: str,
    detail: str,
    spot_x: float,
    spot_valid: bool,
    in_spec: bool,
    hub_angle: float,
    command: float,
    phase_time: float,
    target_x: float = 0.0,
    active_stage: str = "",
    fine_mode: str = "",
    frame_id: str = "",
) -> Any:
    """Supervisor status: phase (lower-case), detail, last readings, command (V), time in phase (s),
    target (m), the driving stage and the fine stage's mode."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    return _C.PointingStatus(
        _C.Header(_C.Time(sec, nsec), frame_id),
        phase,
        detail,
        spot_x,
        bool(spot_valid),
        bool(in_spec),
        hub_angle,
        command,
        phase_time,
        float(target_x),
        active_stage,
        fine_mode,
    )


def pointing_status_values(msg: Any) -> PointingStatusValues:
    st = msg.header.stamp
    return PointingStatusValues(
        st.sec * _NS + st.nanosec,
        msg.phase,
        msg.detail,
        msg.spot_x,
        bool(msg.spot_valid),
        bool(msg.in_spec),
        msg.hub_angle,
        msg.command,
        msg.phase_time,
        msg.target_x,
        msg.active_stage,
        msg.fine_mode,
    )


# -- diagnostic_msgs/DiagnosticArray (/diagnostics) ----------------------------------
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3
_LEVELS = {"ok": DIAG_OK, "warn": DIAG_WARN, "error": DIAG_ERROR, "stale": DIAG_STALE}


class DiagnosticValues(NamedTuple):
    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]


def _level(level: int | str) -> int:
    if isinstance(level, str):
        try:
            return _LEVELS[level.lower()]
        except KeyError:
            raise InterfaceError(f"diagnostic level {level!r} is not one of {sorted(_LEVELS)}") from None
    lv = int(level)
    if lv not in (0, 1, 2, 3):
        raise InterfaceError(f"diagnostic level {level!r} is not 0 (OK), 1 (WARN), 2 (ERROR) or 3 (STALE)")
    return lv


def diagnostic_status(
    name: str,
    level: int | str,
    message: str,
    values: Mapping[str, Any] | None = None,
    hardware_id: str = "",
) -> Any:
    """One ``diagnostic_msgs/DiagnosticStatus``; ``level`` 0..3 or 'ok'/'warn'/'error'/'stale'.

    ``values`` become KeyValue pairs, each value turned into ``str``.
    """
    kv = [_C.KeyValue(str(k), str(v)) for k, v in (values or {}).items()]
    return _C.DiagnosticStatus(_level(level), name, message, hardware_id, kv)


def diagnostic_array(stamp_ns: int, statuses: Iterable[Any], frame_id: str = "") -> Any:
    """``diagnostic_msgs/DiagnosticArray`` of ``statuses``.

    Each status is a DiagnosticStatus (see :func:`diagnostic_status`), a
    :class:`DiagnosticValues`, or a tuple ``(name, level, message[, values[, hardware_id]])``.
    """
    out = []
    for s in statuses:
        if isinstance(s, _C.DiagnosticStatus):
            out.append(s)
        elif isinstance(s, DiagnosticValues):
            out.append(diagnostic_status(s.name, s.level, s.message, s.values, s.hardware_id))
        else:
            out.append(diagnostic_status(*s))
    return _C.DiagnosticArray(header(stamp_ns, frame_id), out)


def diagnostic_array_values(msg: Any) -> tuple[int, list[DiagnosticValues]]:
    """``(stamp_ns, [DiagnosticValues, ...])`` of a DiagnosticArray."""
    return stamp_ns(msg), [
        DiagnosticValues(s.name, int(s.level), s.message, s.hardware_id, {kv.key: kv.value for kv in s.values})
        for s in msg.status
    ]


# -- hubbeam_msgs/StageCommand (coarse/cmd, fine/cmd) ----------------------------------
class StageCommandValues(NamedTuple):
    stamp_ns: int
    voltage: float
    stage: str
    mode: str


def stage_command(stamp_ns: int, voltage: float, stage: str, mode: str = "") -> Any:
    """A stage's proposed command for the sample ``stamp_ns``."""
    return typestore().types[STAGE_COMMAND](header(stamp_ns), float(voltage), stage, mode)


def stage_command_values(msg: Any) -> StageCommandValues:
    return StageCommandValues(stamp_ns(msg), msg.voltage, msg.stage, msg.mode)


# -- hubbeam_msgs/StageRequest (pointing/stage_request) ------------------------------------
class StageRequestValues(NamedTuple):
    stamp_ns: int
    action: str
    stage: str
    reason: str
    hub_angle: float
    u_applied: float
    target_x: float
    target_angle: float


def stage_request(stamp_ns: int, action: str, stage: str, reason: str = "", hub_angle: float = math.nan,
                  u_applied: float = 0.0, target_x: float = 0.0, target_angle: float = 0.0) -> Any:
    """The supervisor's request to a stage (see hubbeam_ros.control.supervisor.StageRequest)."""
    return typestore().types[STAGE_REQUEST](header(stamp_ns), action, stage, reason, float(hub_angle),
                                            float(u_applied), float(target_x), float(target_angle))


def stage_request_values(msg: Any) -> StageRequestValues:
    return StageRequestValues(stamp_ns(msg), msg.action, msg.stage, msg.reason, msg.hub_angle, msg.u_applied,
                              msg.target_x, msg.target_angle)


# -- tf2_msgs/TFMessage (/tf) --------------------------------------------------------
def tf_message(stamp_ns: int, transforms: Iterable[tuple[str, str, float, float, float]]) -> Any:
    """``tf2_msgs/msg/TFMessage`` of planar transforms ``(parent, child, x, y, yaw)``.

    Each becomes a ``geometry_msgs/TransformStamped`` in the horizontal plane:
    translation ``(x, y, 0)`` m, rotation ``yaw`` rad about z.
    """
    types = typestore().types
    TS = types["geometry_msgs/msg/TransformStamped"]
    Tr = types["geometry_msgs/msg/Transform"]
    V3 = types["geometry_msgs/msg/Vector3"]
    Q = types["geometry_msgs/msg/Quaternion"]
    out = []
    for parent, child, x, y, yaw in transforms:
        out.append(TS(header(stamp_ns, parent), child,
                      Tr(V3(float(x), float(y), 0.0), Q(0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)))))
    return types[TF_MESSAGE](out)


def tf_message_values(msg: Any) -> list[tuple[str, str, float, float, float]]:
    """``[(parent, child, x, y, yaw), ...]`` of a planar TFMessage."""
    return [(t.header.frame_id, t.child_frame_id, t.transform.translation.x, t.transform.translation.y,
             2.0 * math.atan2(t.transform.rotation.z, t.transform.rotation.w)) for t in msg.transforms]


# -- services ----------------------------------------------------------------------
def point_request(target_x: float = 0.0) -> Any:
    """``hubbeam_msgs/srv/Point`` request: spot target on the PSD, m (0 = centre)."""
    return _C.PointRequest(float(target_x))


def point_response(accepted: bool, message: str = "") -> Any:
    return _C.PointResponse(bool(accepted), message)


def trigger_request() -> Any:
    """``std_srvs/srv/Trigger`` request (empty; rosidl's one-byte placeholder member)."""
    return _C.TriggerRequest(0)


def trigger_response(success: bool, message: str = "") -> Any:
    return _C.TriggerResponse(bool(success), message)


# -- hubbeam_msgs/DaqSample (/hubbeam/daq/sample) --------------------------------------
class DaqSampleValues(NamedTuple):
    stamp_ns: int
    counter: int
    hub_angle: float
    strain_a: float
    strain_b: float
    psd_x: float
    psd_y: float
    psd_in_range: bool


def daq_sample(stamp_ns: int, counter: int, hub_angle: float, strain_a: float, strain_b: float,
               psd_x: float, psd_y: float, psd_in_range: bool, frame_id: str = FRAME_HUB) -> Any:
    """One acquisition of the DAQ: digitised readings (rad, -, -, m, m, bool) and its sample counter."""
    return _C.DaqSample(header(stamp_ns, frame_id), int(counter), float(hub_angle), float(strain_a),
                        float(strain_b), float(psd_x), float(psd_y), bool(psd_in_range))


def daq_sample_values(msg: Any) -> DaqSampleValues:
    return DaqSampleValues(stamp_ns(msg), int(msg.counter), msg.hub_angle, msg.strain_a, msg.strain_b,
                           msg.psd_x, msg.psd_y, bool(msg.psd_in_range))


# -- rosgraph_msgs/Clock (/clock) --------------------------------------------------------
def clock(stamp_ns: int) -> Any:
    """``rosgraph_msgs/msg/Clock`` at ``stamp_ns`` (the simulated time that use_sim_time nodes follow)."""
    return _C.Clock(time_msg(stamp_ns))
