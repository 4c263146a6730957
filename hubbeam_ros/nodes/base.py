"""The node component: what every ROS node of this package is, without ROS.

A component declares its ports (the topics it publishes and subscribes, with
message type and QoS profile name), its parameters (with descriptors and
ranges) and an optional periodic timer. It holds no clock and no transport:
a runtime (the rclpy binding on the bench, the embedded runtime off it) owns
time and wiring and calls the component's callbacks. This is the Drake idea
at a smaller scale: the component is pure, the runtime owns time and wiring.

Messages passed in and out are instances of the rosbags typestore classes
(see :mod:`hubbeam_ros.nodes.messages`), whose field names are those of the
ROS message definitions; the rclpy binding converts them field by field.

Topic names in ports are *relative* (``encoder``, ``motor/cmd``); the runtime
puts them under the node namespace (default ``/hubbeam``). A name that starts
with ``/`` is absolute (``/diagnostics``, ``/tf``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from ..parameters import ParameterError, ParamSpec, check_params, node_defaults

__all__ = [
    "Port",
    "ServicePort",
    "ParamSpec",
    "Publish",
    "NodeComponent",
    "ParameterError",
    "rig_for",
    "SampleSync",
    "QOS_SENSOR",
    "QOS_RELIABLE",
    "QOS_LATCHED",
]

#: QoS profile names a port may ask for; each runtime maps them to its own.
QOS_SENSOR = "sensor"  # best effort, keep last 5, volatile (rclpy qos_profile_sensor_data)
QOS_RELIABLE = "reliable"  # reliable, keep last 10, volatile (rclpy default)
QOS_LATCHED = "latched"  # reliable, keep last 1, transient local (status, robot_description)


@dataclass(frozen=True)
class Port:
    """A topic a component publishes or subscribes.

    Parameters
    ----------
    topic : str
        Relative (``'encoder'``) or absolute (``'/diagnostics'``) topic name.
    msgtype : str
        ROS type name, ``'pkg/msg/Name'``.
    qos : str
        One of :data:`QOS_SENSOR`, :data:`QOS_RELIABLE`, :data:`QOS_LATCHED`.
    """

    topic: str
    msgtype: str
    qos: str = QOS_RELIABLE


@dataclass(frozen=True)
class ServicePort:
    """A service a component offers.

    ``srvtype`` is ``'pkg/srv/Name'``; requests and responses are the typestore
    classes ``'pkg/srv/Name_Request'`` and ``'pkg/srv/Name_Response'``.
    """

    name: str
    srvtype: str


class SampleSync:
    """Gather the messages of one sample from several topics; fire when all have arrived.

    Each sample is identified by its ``header.stamp``. ``offer(topic, stamp,
    value)`` returns the dict ``{topic: value}`` once every topic has
    delivered the same stamp, else None. A newer stamp on any topic drops an
    incomplete older sample (a lost best-effort message skips that sample
    rather than stalling the node).
    """

    def __init__(self, topics: Sequence[str]) -> None:
        self.topics = tuple(topics)
        self.stamp: int | None = None
        self.values: dict[str, Any] = {}
        self.dropped = 0

    def offer(self, topic: str, stamp: int, value: Any) -> dict[str, Any] | None:
        if self.stamp is None or stamp > self.stamp:
            if self.values:
                self.dropped += 1
            self.stamp, self.values = stamp, {}
        elif stamp < self.stamp:
            return None  # late message of an abandoned sample
        self.values[topic] = value
        if len(self.values) == len(self.topics):
            out, self.values = self.values, {}
            return out
        return None


def rig_for(params: Mapping[str, Any]):
    """The rig of a node: ``params['rig_file']`` or the package's ``config/rig.yaml`` (cached)."""
    from ..rig import load_rig

    path = params.get("rig_file", "") or None
    key = str(path)
    if key not in _RIGS:
        _RIGS[key] = load_rig(path)
    return _RIGS[key]


_RIGS: dict[str, Any] = {}

#: What a callback returns: ``(topic, message)`` pairs to publish, in order.
Publish = list[tuple[str, Any]]


class NodeComponent:
    """Base class of every node's component.

    Subclasses set the class attributes and implement the callbacks they need.

    Class attributes
    ----------------
    node_name : str
        Default ROS node name.
    publishes, subscribes : tuple of Port
    parameters : tuple of ParamSpec
    period_param : str or None
        Name of the parameter holding the timer period in seconds, if the
        component has a periodic timer.

    Callbacks (``now`` is the runtime clock in integer nanoseconds)
    ----------------------------------------------------------------
    ``on_message(topic, msg, now) -> Publish`` for each subscribed topic,
    ``on_timer(now) -> Publish`` at each timer tick,
    ``on_parameters(changed) -> None`` after validated run-time changes,
    ``on_service(name, request, now) -> response`` for each offered service.
    """

    node_name: str = ""
    publishes: tuple[Port, ...] = ()
    subscribes: tuple[Port, ...] = ()
    parameters: tuple[ParamSpec, ...] = ()
    services: tuple[ServicePort, ...] = ()
    period_param: str | None = None

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        """Start from the node's parameter file ``config/<node_name>.yaml``, then apply ``overrides``."""
        self.params: dict[str, Any] = node_defaults(self.node_name, self.parameters) if self.parameters else {}
        self.params.update(check_params(self.node_name, self.parameters, overrides or {}))
        self.validate(self.params)

    # -- parameters -------------------------------------------------------
    def spec(self, name: str) -> ParamSpec:
        for p in self.parameters:
            if p.name == name:
                return p
        raise ParameterError(f"node '{self.node_name}' has no parameter '{name}'")

    def validate(self, params: Mapping[str, Any]) -> None:
        """Cross-parameter checks; raise ParameterError. Override as needed."""

    def set_parameters(self, changes: Mapping[str, Any]) -> None:
        """Validate and apply run-time changes atomically (all or none)."""
        new = dict(self.params)
        for k, v in changes.items():
            s = self.spec(k)
            if s.read_only:
                raise ParameterError(f"parameter '{k}' is read-only; set it at start-up")
            new[k] = s.check(v)
        self.validate(new)
        changed = {k: new[k] for k in changes}
        self.params = new
        self.on_parameters(changed)

    @property
    def period(self) -> float | None:
        """Timer period in seconds, or None when the component has no timer."""
        return None if self.period_param is None else float(self.params[self.period_param])

    # -- callbacks ----------------------------------------------------------
    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        return []

    def on_timer(self, now: int) -> Publish:
        return []

    def on_parameters(self, changed: Mapping[str, Any]) -> None:
        pass

    def on_service(self, name: str, request: Any, now: int) -> Any:
        """Answer a service call; return the response (a typestore instance)."""
        raise NotImplementedError(f"node '{self.node_name}' offers no service '{name}'")

    def handlers(self) -> Mapping[str, Callable[[Any, int], Publish]]:
        """Map each subscribed topic to a callable ``(msg, now) -> Publish``."""
        return {p.topic: (lambda m, t, _p=p.topic: self.on_message(_p, m, t)) for p in self.subscribes}
