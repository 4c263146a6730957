"""The bench runtime: one node component as one rclpy node.

This is the only module of the package that imports rclpy (node entry points
reach rclpy through it), and it imports it lazily, so the package imports
off the bench. A node module's entry point is one line::

    def main(args=None):
        return run_component(Supervisor, args)

and ``ros2 run hubbeam_ros supervisor --ros-args -r __ns:=/hubbeam
--params-file config/supervisor.yaml`` starts it.

Names
-----
The node is named ``component_cls.node_name``. Its namespace comes from the
ROS arguments: the graph's default namespace is ``/hubbeam``
(:data:`DEFAULT_NAMESPACE`), applied by the launch files or by
``--ros-args -r __ns:=/hubbeam``; without it (or the ``namespace``
argument of :func:`run_component`, which a remap overrides) the node lands
in ``/``. Port
topics are handed to rclpy unchanged, so a relative name (``encoder``)
resolves under the node namespace (``/hubbeam/encoder``) and an absolute one
(``/diagnostics``) stays where it is; ``-r from:=to`` remaps apply as usual.

Parameters
----------
Each :class:`~hubbeam_ros.parameters.ParamSpec` becomes a statically typed ROS
parameter, declared with the value from the node's own parameter file
``config/<node_name>.yaml`` (the one home of its values, also what the
component starts from) and a descriptor carrying the description (with the
unit), the range (``FloatingPointRange``/``IntegerRange`` when both ``low``
and ``high`` are given; a one-sided bound, or a bound on array elements, is
stated in ``additional_constraints`` and enforced by the component) and
``read_only``. Values from ``--params-file`` and ``-p name:=value`` arrive
as overrides when the parameter is declared. ROS typing is strict: a float
parameter must be written ``2.0``, not ``2``, in a file given with
``--params-file``, or the node stops with exit code 1 and says so.
Run-time changes (``ros2 param set``) go through
:meth:`NodeComponent.set_parameters`; a rejected change answers
``successful=False`` with the component's reason. Parameters the component
does not own (``use_sim_time``, ``qos_overrides.*``) pass through untouched.

Time
----
``now`` handed to the callbacks is ``node.get_clock().now().nanoseconds``
and the timer runs on the node clock, so ``use_sim_time:=true`` makes the
component run on ``/clock``. This is the one place where time may come from
the wall.

Messages
--------
Components see rosbags typestore instances; rclpy sees its generated
classes. :class:`MessageConverters` builds one converter per message type,
once, from the typestore's field definitions (recursive over nested types,
numpy arrays to ``array.array``/numpy as rosidl stores them, the empty
message's placeholder field dropped), and resolves the rclpy class by
importing ``<pkg>.msg`` or ``<pkg>.srv`` (``Name_Request`` is
``<pkg>.srv.Name.Request``).

Exit codes of :func:`run_component`
-----------------------------------
0 after a clean stop (Ctrl-C, SIGTERM: rclpy's signal handlers shut the
context down), 1 when a parameter value is rejected at start-up, 2 when rclpy
or a message package is not importable. A component's own exception (a bug)
propagates, after the node is destroyed and the context shut down.
"""

from __future__ import annotations

import array
import importlib
import math
import sys
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from hubbeam_ros.nodes.base import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR, NodeComponent, Publish
from hubbeam_ros.parameters import ParameterError, ParamSpec, node_defaults
from hubbeam_ros.errors import HubbeamError, InterfaceError

if TYPE_CHECKING:  # pragma: no cover - typing only
    from rosbags.typesys.store import Typestore

__all__ = [
    "run_component",
    "ComponentBinding",
    "declare_parameters",
    "parameter_descriptor",
    "qos_profile",
    "MessageConverter",
    "MessageConverters",
    "BindingError",
    "MessageTypeUnavailable",
    "DEFAULT_NAMESPACE",
    "RCLPY_MISSING",
]

#: The namespace the graph runs in (launch files, ``-r __ns:=/hubbeam``).
DEFAULT_NAMESPACE = "/hubbeam"

#: What :func:`run_component` prints when rclpy does not import.
RCLPY_MISSING = (
    "rclpy (ROS 2 Jazzy) is not available in this Python; source "
    "/opt/ros/jazzy/setup.bash on the bench, or run the graph off the bench "
    "with `hubbeam sim`."
)


class BindingError(HubbeamError, RuntimeError):
    """A component does something its declaration does not allow (a bug, not a setting)."""


class MessageTypeUnavailable(BindingError):
    """A message type is missing from the typestore or from the ROS install."""


# -- running --------------------------------------------------------------------


def run_component(
    component_cls: type[NodeComponent],
    args: Sequence[str] | None = None,
    *,
    factory: Callable[[dict[str, Any]], NodeComponent] | None = None,
    typestore: Typestore | None = None,
    namespace: str | None = None,
) -> int:
    """Run one component as an rclpy node until shutdown; return the exit code.

    Parameters
    ----------
    component_cls : type of NodeComponent
        Gives the node name, ports, parameters, services and timer.
    args : sequence of str, optional
        Command line for ``rclpy.init`` (``None``: ``sys.argv``), with the
        ROS part after ``--ros-args``.
    factory : callable, optional
        ``factory(params) -> component``, called with the declared parameter
        values; default ``component_cls(params)``.
    typestore : rosbags Typestore, optional
        Message definitions; default :func:`hubbeam_ros.nodes.messages.typestore`.
    namespace : str, optional
        Namespace given to the node; a ``-r __ns:=...`` remap overrides it.
        Default: none, the ROS arguments decide.

    Returns
    -------
    int
        0 after a clean stop, 1 when a start-up parameter is rejected, 2 when
        rclpy, a message package or the message definitions are missing.
    """
    try:
        import rclpy
        from rclpy.exceptions import ParameterException
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.node import Node
    except ImportError as exc:
        print(f"{component_cls.node_name}: {RCLPY_MISSING} ({exc})", file=sys.stderr)
        return 2

    if typestore is None:
        from hubbeam_ros.nodes.messages import typestore as default_typestore

        try:
            typestore = default_typestore()
        except InterfaceError as exc:
            print(f"{component_cls.node_name}: {exc}", file=sys.stderr)
            return 2

    rclpy.init(args=None if args is None else list(args))
    node = None
    executor = None
    try:
        node = Node(component_cls.node_name, namespace=namespace)
        log = node.get_logger()
        try:
            specs = component_cls.parameters
            defaults = node_defaults(component_cls.node_name, specs) if specs else {}
            values = declare_parameters(node, specs, defaults)
            component = factory(values) if factory is not None else component_cls(values)
        except (ParameterError, ParameterException) as exc:
            log.error(
                f"start-up parameters rejected: {exc} (check --params-file / -p; "
                "ROS parameters are typed: write 2.0 for a float, not 2)"
            )
            return 1
        try:
            binding = ComponentBinding(node, component, MessageConverters(typestore))
        except MessageTypeUnavailable as exc:
            log.error(str(exc))
            return 2
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        log.info(
            f"running {type(binding.component).__name__} as {node.get_fully_qualified_name()}"
        )
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


class ComponentBinding:
    """Wire a constructed component onto an rclpy node.

    Creates a publisher per ``publishes`` port, a subscription per
    ``subscribes`` port, a timer at ``component.period`` on the node clock
    (if the component has one), a service per ``services`` port, and the
    on-set-parameters callback. Used by :func:`run_component`; usable on its
    own to host a component on a node made elsewhere (tests, composition).

    Parameters
    ----------
    node : rclpy.node.Node
        Its parameters must already be declared (:func:`declare_parameters`).
    component : NodeComponent
    converters : MessageConverters
    """

    def __init__(
        self, node: Any, component: NodeComponent, converters: MessageConverters
    ) -> None:
        from rclpy.utilities import ok

        self.node = node
        self.component = component
        self.converters = converters
        self._clock = node.get_clock()
        context = node.context
        self._context_ok = lambda: ok(context=context)
        self.publishers: dict[str, tuple[Any, MessageConverter]] = {}
        self.subscriptions: dict[str, Any] = {}
        self.services: dict[str, Any] = {}
        self.timer: Any = None

        for port in component.publishes:
            conv = converters[port.msgtype]
            pub = node.create_publisher(conv.ros_type, port.topic, qos_profile(port.qos))
            self.publishers[port.topic] = (pub, conv)

        handlers = component.handlers()
        for port in component.subscribes:
            conv = converters[port.msgtype]
            callback = self._subscription_callback(handlers[port.topic], conv)
            self.subscriptions[port.topic] = node.create_subscription(
                conv.ros_type, port.topic, callback, qos_profile(port.qos)
            )

        for sport in component.services:
            self.services[sport.name] = node.create_service(
                converters.ros_class(sport.srvtype),
                sport.name,
                self._service_callback(sport.name, sport.srvtype),
            )

        period = component.period
        if period is not None:
            self.timer = node.create_timer(period, self._on_timer, clock=self._clock)

        node.add_on_set_parameters_callback(self.on_set_parameters)

    # -- time and output ------------------------------------------------------
    def now(self) -> int:
        """The node clock in integer nanoseconds (ROS time: ``/clock`` under use_sim_time)."""
        return int(self._clock.now().nanoseconds)

    def publish(self, outputs: Publish) -> None:
        """Publish each ``(topic, msg)`` of a callback's result on its publisher.

        When the context went down during the callback (Ctrl-C, SIGTERM),
        rclpy refuses to publish; the rest of the output is dropped quietly.
        """
        for topic, msg in outputs or ():
            try:
                pub, conv = self.publishers[topic]
            except KeyError:
                raise BindingError(
                    f"node '{self.component.node_name}' published on '{topic}', which is "
                    f"not among its declared publishes: "
                    f"{', '.join(repr(p.topic) for p in self.component.publishes) or 'none'}"
                ) from None
            ros_msg = conv.to_ros(msg)
            try:
                pub.publish(ros_msg)
            except Exception:
                if self._context_ok():
                    raise
                return

    # -- callbacks ------------------------------------------------------------
    def _on_timer(self) -> None:
        self.publish(self.component.on_timer(self.now()))

    def _subscription_callback(
        self, handler: Callable[[Any, int], Publish], conv: MessageConverter
    ) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            self.publish(handler(conv.from_ros(msg), self.now()))

        return callback

    def _service_callback(self, name: str, srvtype: str) -> Callable[[Any, Any], Any]:
        req_conv = self.converters[f"{srvtype}_Request"]
        res_conv = self.converters[f"{srvtype}_Response"]

        def callback(request: Any, response: Any) -> Any:
            del response  # the component builds its own; same class
            answer = self.component.on_service(name, req_conv.from_ros(request), self.now())
            return res_conv.to_ros(answer)

        return callback

    def on_set_parameters(self, parameters: Sequence[Any]) -> Any:
        """rclpy on-set-parameters callback: validate and apply through the component."""
        from rcl_interfaces.msg import SetParametersResult

        own = {p.name for p in self.component.parameters}
        changes = {p.name: _python_value(p.value) for p in parameters if p.name in own}
        if changes:
            period = self.component.period
            try:
                self.component.set_parameters(changes)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if self.timer is not None and self.component.period != period:
                self.timer.timer_period_ns = int(round(self.component.period * 1e9))
        return SetParametersResult(successful=True)


# -- parameters -------------------------------------------------------------------


def _python_value(value: Any) -> Any:
    """rclpy hands arrays as array.array or tuples; components take lists."""
    if isinstance(value, (array.array, tuple)):
        return list(value)
    return value


def _bounds_text(spec: ParamSpec) -> str:
    unit = f" {spec.unit}" if spec.unit else ""
    if spec.low is not None and spec.high is not None:
        return f"in [{spec.low}, {spec.high}]{unit}"
    if spec.low is not None:
        return f">= {spec.low}{unit}"
    if spec.high is not None:
        return f"<= {spec.high}{unit}"
    return ""


def parameter_descriptor(spec: ParamSpec) -> Any:
    """The ``rcl_interfaces/msg/ParameterDescriptor`` of a ParamSpec.

    Description with the unit in brackets, ``read_only``, and a
    ``FloatingPointRange`` (``'float'``) or ``IntegerRange`` (``'int'``, step 1)
    when both bounds are given; rclpy then rejects values outside it. A
    one-sided bound, or the bound on each element of a ``'float_array'``,
    goes to ``additional_constraints`` (rclpy has no such range; the
    component enforces it).
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    text = spec.description + (f" [{spec.unit}]" if spec.unit else "")
    desc = ParameterDescriptor(name=spec.name, description=text, read_only=bool(spec.read_only))
    low, high = spec.low, spec.high
    if spec.type == "int" and low is not None and high is not None:
        desc.integer_range = [IntegerRange(from_value=math.ceil(low), to_value=math.floor(high), step=1)]
    elif spec.type == "float" and low is not None and high is not None:
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)
        ]
    elif spec.type in ("int", "float", "float_array") and (low is not None or high is not None):
        each = "each element " if spec.type == "float_array" else ""
        desc.additional_constraints = each + _bounds_text(spec)
    return desc


def declare_parameters(
    node: Any, specs: Sequence[ParamSpec], defaults: Mapping[str, Any]
) -> dict[str, Any]:
    """Declare each spec on ``node`` with its value from ``defaults``; return the
    effective values (``--params-file``/``-p`` overrides applied).

    An empty ``'float_array'`` default is declared with ``dynamic_typing``
    (rclpy would type ``[]`` as a byte array); the component checks the type.

    Raises
    ------
    ParameterError
        A spec has no default, or its default does not pass ``spec.check``.
    rclpy.exceptions.InvalidParameterTypeException, InvalidParameterValueException
        An override has the wrong type or lies outside the descriptor's range.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        if spec.name not in defaults:
            raise ParameterError(f"parameter '{spec.name}' has no value to declare")
        value = spec.check(defaults[spec.name])
        desc = parameter_descriptor(spec)
        if isinstance(value, list) and not value:
            desc.dynamic_typing = True
        param = node.declare_parameter(spec.name, value, desc)
        values[spec.name] = _python_value(param.value)
    return values


# -- QoS ----------------------------------------------------------------------------


def qos_profile(name: str) -> Any:
    """Map a port's QoS name to an rclpy QoSProfile.

    ``'sensor'`` is ``qos_profile_sensor_data`` (best effort, keep last 5,
    volatile); ``'reliable'`` is reliable, keep last 10, volatile;
    ``'latched'`` is reliable, keep last 1, transient local.
    """
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    if name == QOS_SENSOR:
        return qos_profile_sensor_data
    if name == QOS_RELIABLE:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    if name == QOS_LATCHED:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    raise BindingError(
        f"unknown QoS profile name {name!r}; use one of "
        f"{QOS_SENSOR!r}, {QOS_RELIABLE!r}, {QOS_LATCHED!r}"
    )


# -- messages -----------------------------------------------------------------------

#: rosbags base type -> (array.array type code, numpy dtype) for the types rosidl
#: stores in array.array (sequences) and numpy arrays (fixed arrays). ROS 2
#: ``char`` is uint8.
_NUMERIC = {
    "int8": ("b", np.int8),
    "uint8": ("B", np.uint8),
    "char": ("B", np.uint8),
    "int16": ("h", np.int16),
    "uint16": ("H", np.uint16),
    "int32": ("i", np.int32),
    "uint32": ("I", np.uint32),
    "int64": ("q", np.int64),
    "uint64": ("Q", np.uint64),
    "float32": ("f", np.float32),
    "float64": ("d", np.float64),
}
_STRINGS = {"string", "wstring"}
_BYTES = {"byte", "octet"}
_EMPTY_MEMBER = "structure_needs_at_least_one_member"

# rosbags' Nodetype values (rosbags.interfaces.Nodetype), compared by value so
# that this module does not depend on where rosbags keeps the enum.
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4

_Pair = tuple[Callable[[Any], Any], Callable[[Any], Any]]


def _byte_to_ros(v: Any) -> bytes:
    return bytes((int(v) & 0xFF,))


def _byte_from_ros(v: Any) -> int:
    return v[0] if isinstance(v, (bytes, bytearray)) else int(v)


class MessageConverter:
    """Converts one message type between its rosbags and rclpy classes.

    Attributes
    ----------
    msgtype : str
        ``'pkg/msg/Name'`` (or ``'pkg/srv/Name_Request'``).
    ros_type : type
        The rclpy message class.
    bag_type : type
        The rosbags dataclass.
    """

    def __init__(self, msgtype: str, ros_type: type, bag_type: type, fields: list[tuple[str, _Pair]]):
        self.msgtype = msgtype
        self.ros_type = ros_type
        self.bag_type = bag_type
        self._names = tuple(name for name, _ in fields)
        self._to = tuple(pair[0] for _, pair in fields)
        self._from = tuple(pair[1] for _, pair in fields)
        self._empty = len(fields) == 0

    def to_ros(self, msg: Any) -> Any:
        """rosbags instance -> rclpy instance."""
        mt = getattr(msg, "__msgtype__", None)
        if mt != self.msgtype:
            raise BindingError(f"expected a {self.msgtype} message, got {mt or type(msg).__name__}")
        return self.ros_type(
            **{n: f(getattr(msg, n)) for n, f in zip(self._names, self._to)}
        )

    def from_ros(self, msg: Any) -> Any:
        """rclpy instance -> rosbags instance."""
        if self._empty:
            return self.bag_type(**{_EMPTY_MEMBER: 0})
        return self.bag_type(
            **{n: f(getattr(msg, n)) for n, f in zip(self._names, self._from)}
        )


class MessageConverters:
    """One :class:`MessageConverter` per message type, built on first use.

    ``converters['sensor_msgs/msg/JointState']`` returns the cached converter;
    nested types share the cache. rclpy classes are imported when a converter
    is built, not when this object is made.
    """

    def __init__(self, typestore: Typestore) -> None:
        self.typestore = typestore
        self._cache: dict[str, MessageConverter] = {}

    def __getitem__(self, msgtype: str) -> MessageConverter:
        conv = self._cache.get(msgtype)
        if conv is None:
            conv = self._build(msgtype)
            self._cache[msgtype] = conv
        return conv

    @staticmethod
    def ros_class(typename: str) -> type:
        """Import the rclpy class of ``'pkg/msg/Name'``, ``'pkg/srv/Name'`` or
        ``'pkg/srv/Name_Request'`` (``<pkg>.srv.Name.Request``)."""
        try:
            pkg, kind, name = typename.split("/")
        except ValueError:
            raise MessageTypeUnavailable(f"not a ROS type name: {typename!r}") from None
        try:
            module = importlib.import_module(f"{pkg}.{kind}")
            if kind == "srv":
                base, _, role = name.rpartition("_")
                if base and role in ("Request", "Response", "Event"):
                    return getattr(getattr(module, base), role)
            return getattr(module, name)
        except (ImportError, AttributeError) as exc:
            raise MessageTypeUnavailable(
                f"the rclpy class of {typename} is not importable ({exc}); on the bench "
                "build the interface packages (colcon build) and source install/setup.bash"
            ) from None

    def _build(self, msgtype: str) -> MessageConverter:
        try:
            _consts, fielddefs = self.typestore.fielddefs[msgtype]
            bag_type = self.typestore.types[msgtype]
        except KeyError:
            raise MessageTypeUnavailable(f"{msgtype} is not in the typestore") from None
        ros_type = self.ros_class(msgtype)
        if len(fielddefs) == 1 and fielddefs[0][0] == _EMPTY_MEMBER:
            fielddefs = []  # rosidl's Python class has no placeholder field
        fields = [(name, self._pair(desc, msgtype, name)) for name, desc in fielddefs]
        return MessageConverter(msgtype, ros_type, bag_type, fields)

    def _pair(self, desc: Any, msgtype: str, field: str) -> _Pair:
        """(to_ros, from_ros) for one field descriptor."""
        kind, arg = int(desc[0]), desc[1]
        if kind == _BASE:
            return self._base_pair(arg[0], msgtype, field)
        if kind == _NAME:
            sub = self[arg]
            return sub.to_ros, sub.from_ros
        if kind not in (_ARRAY, _SEQUENCE):
            raise MessageTypeUnavailable(f"{msgtype}.{field}: unsupported field kind {desc!r}")
        (subkind, subarg), _count = arg
        subkind = int(subkind)
        if subkind == _NAME:
            sub = self[subarg]
            return (lambda v: [sub.to_ros(x) for x in v]), (lambda v: [sub.from_ros(x) for x in v])
        base = subarg[0]
        if base in _NUMERIC:
            code, dtype = _NUMERIC[base]
            if kind == _ARRAY:  # rosidl: numpy array of the exact dtype
                return (lambda v: np.asarray(v, dtype=dtype)), (lambda v: np.array(v, dtype=dtype))
            return (
                lambda v: array.array(code, np.ascontiguousarray(v, dtype=dtype).tobytes()),
                lambda v: np.array(v, dtype=dtype),
            )
        if base == "bool":
            return (lambda v: [bool(x) for x in v]), (lambda v: np.array(v, dtype=np.bool_))
        if base in _STRINGS:
            return (lambda v: [str(x) for x in v]), (lambda v: [str(x) for x in v])
        if base in _BYTES:  # rosidl: list of 1-byte bytes; rosbags: int8 array
            return (
                lambda v: [_byte_to_ros(x) for x in v],
                lambda v: np.frombuffer(b"".join(v), dtype=np.int8).copy(),
            )
        raise MessageTypeUnavailable(f"{msgtype}.{field}: unsupported element type {base!r}")

    @staticmethod
    def _base_pair(base: str, msgtype: str, field: str) -> _Pair:
        if base in _STRINGS:
            return str, str
        if base == "bool":
            return bool, bool
        if base in ("float32", "float64"):
            return float, float
        if base in _NUMERIC:  # integers and char
            return int, int
        if base in _BYTES:
            return _byte_to_ros, _byte_from_ros
        raise MessageTypeUnavailable(f"{msgtype}.{field}: unsupported type {base!r}")
