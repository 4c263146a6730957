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
    "Joined",
    "AgeStats",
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


@dataclass(frozen=True)
class Joined:
    """One sample released by :class:`SampleSync`.

    ``values`` has every topic; those in ``missing`` did not arrive in time and
    hold their last value (the previous sample's), so the consumer can ride
    through a lost message and count it.
    """

    stamp: int
    values: dict
    missing: tuple = ()


class SampleSync:
    """Join the readings of one sample from several topics, by acquisition stamp.

    A sample is one acquisition instant: every reading of it carries the same
    ``header.stamp`` whichever process publishes it. Messages are matched by
    their sample index ``round(stamp / period)`` (a tolerance of half a period),
    so small stamp differences (a driver's own clock rounding) still join.

    Release rules, oldest sample first and never out of order:

    * a sample is released as soon as every topic has delivered it;
    * an incomplete sample is released *with its missing topics holding their
      last value* (``Joined.missing`` names them) as soon as a later sample is
      complete, or once a message ``deadline`` samples newer has arrived: a
      lost or late best-effort message costs one sample of held value, not a
      stalled loop;
    * a sample whose missing topic has never been seen is dropped (counted);
    * a message of a sample already released (or dropped) is late: counted,
      ignored.

    Why not message_filters' ApproximateTimeSynchronizer: the components are
    ROS-free (they run in the embedded runtime and in tests), a sample has an
    exact identity here (one acquisition stamp), and ApproximateTime has no
    notion of releasing an incomplete set at a deadline: it would drop the
    sample, where the loop must ride through with the held value.

    Counters: ``complete``, ``filled`` (per topic: samples released with it
    held), ``dropped`` (samples never released), ``late`` (messages ignored).
    """

    def __init__(self, topics: Sequence[str], period_ns: int = 1_000_000, deadline: int = 2) -> None:
        if period_ns <= 0 or deadline < 1:
            raise ValueError("SampleSync needs period_ns > 0 and deadline >= 1")
        self.topics = tuple(topics)
        self.period_ns = int(period_ns)
        self._half = self.period_ns // 2
        self._n = len(self.topics)
        self.deadline = int(deadline)
        self._pending: dict[int, tuple[int, dict[str, Any]]] = {}
        self._last: dict[str, Any] = {}
        self._released: int | None = None
        self._newest: int | None = None
        self.complete = 0
        self.filled: dict[str, int] = {t: 0 for t in self.topics}
        self.dropped = 0
        self.late = 0

    @property
    def held(self) -> int:
        """Samples released with at least one topic held (sum over topics may count one twice)."""
        return sum(self.filled.values())

    def offer(self, topic: str, stamp: int, value: Any) -> list[Joined]:
        """Add one reading; return the samples this completes or gives up on, oldest first."""
        k = (int(stamp) + self._half) // self.period_ns
        if self._released is not None and k <= self._released:
            self.late += 1
            return []
        pending = self._pending
        entry = pending.get(k)
        if entry is None:
            entry = pending[k] = (int(stamp), {})
        vals = entry[1]
        vals[topic] = value
        if self._newest is None or k > self._newest:
            self._newest = k
        if len(pending) == 1:  # the usual case: one sample in flight, nothing older waiting
            if len(vals) < self._n:
                return []
            del pending[k]
            self._released = k
            self._last.update(vals)
            self.complete += 1
            return [Joined(entry[0], vals, ())]
        return self._release()

    def _expired(self) -> bool:
        return self._newest - min(self._pending) >= self.deadline

    def _release(self) -> list[Joined]:
        out: list[Joined] = []
        n = len(self.topics)
        while self._pending:
            j = min(self._pending)
            stamp, vals = self._pending[j]
            if len(vals) < n:
                later_complete = any(len(v) == n for i, (_, v) in self._pending.items() if i > j)
                if not later_complete and self._newest - j < self.deadline:
                    break
            del self._pending[j]
            self._released = j
            missing = tuple(t for t in self.topics if t not in vals)
            if any(t not in self._last for t in missing):
                self.dropped += 1
                self._last.update(vals)
                continue
            self._last.update(vals)
            if missing:
                for t in missing:
                    self.filled[t] += 1
            else:
                self.complete += 1
            out.append(Joined(stamp, {t: self._last[t] for t in self.topics}, missing))
        return out


class AgeStats:
    """Ages of arriving messages (receive time minus the sample stamp), for the health reports.

    ``add(age_ns)`` per message; ``summary()`` gives p50/p99/max in ms over
    the last ``window`` messages. An age is a latency only when the stamps
    and the receiving clock are the same clock (one machine, one time base).
    """

    def __init__(self, window: int = 5000) -> None:
        from collections import deque

        self._ages: Any = deque(maxlen=window)
        self.count = 0

    def add(self, age_ns: int) -> None:
        self._ages.append(age_ns)
        self.count += 1

    def summary(self, prefix: str) -> dict[str, str]:
        if not self._ages:
            return {}
        import numpy as np

        a = np.asarray(self._ages, dtype=float) * 1e-6
        return {f"{prefix}_p50_ms": f"{np.percentile(a, 50):.3f}", f"{prefix}_p99_ms": f"{np.percentile(a, 99):.3f}",
                f"{prefix}_max_ms": f"{a.max():.3f}"}


def rig_for(params: Mapping[str, Any]):
    """The rig of a node: ``params['rig_file']`` or the package's ``config/rig.yaml`` (cached)."""
    from ..rig import load_rig

    path = params.get("rig_file", "") or None
    key = str(path)
    if key not in _RIGS:
        _RIGS[key] = load_rig(path)
    return _RIGS[key]


_RIGS: dict[str, Any] = {}

#: The publisher a runtime names for a message replayed from a recording (``hubbeam replay``)
REPLAYED = "<bag>"
#: The contract's only publisher of ``motor/cmd`` (shared/contract/INTERFACES.md), and a replayed
#: recording of its commands. The stages track only these; the amplifier applies only its
#: ``motor_publishers`` (config/amplifier_driver.yaml) and replayed commands.
MOTOR_CMD_SOURCES = frozenset({"supervisor", REPLAYED})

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
    #: subscribed topics for which the component is told who published each message
    #: (:meth:`on_message_from`), where the runtime knows it (the embedded runtime always)
    publisher_aware: tuple[str, ...] = ()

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
        """Validate and apply run-time changes atomically (all or none):
        :meth:`check_parameters`, then :meth:`apply_parameters`."""
        self.apply_parameters(self.check_parameters(changes))

    def check_parameters(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """Validate run-time changes without applying anything; return them typed.

        Raises ParameterError for an unknown or read-only parameter, a wrong
        type, a value out of range, or a combination :meth:`validate` refuses.
        The rclpy binding calls this in the on-set-parameters callback.
        """
        new = dict(self.params)
        for k, v in changes.items():
            s = self.spec(k)
            if s.read_only:
                raise ParameterError(f"parameter '{k}' of node '{self.node_name}' is read-only; set it at start-up")
            new[k] = s.check(v, self.node_name)
        self.validate(new)
        return {k: new[k] for k in changes}

    def apply_parameters(self, checked: Mapping[str, Any]) -> None:
        """Apply changes that :meth:`check_parameters` returned (no further checks),
        then call :meth:`on_parameters`. The rclpy binding calls this in the
        post-set-parameters callback, once rclpy has accepted the whole set."""
        self.params = {**self.params, **checked}
        self.on_parameters(dict(checked))

    @property
    def period(self) -> float | None:
        """Timer period in seconds, or None when the component has no timer."""
        return None if self.period_param is None else float(self.params[self.period_param])

    # -- callbacks ----------------------------------------------------------
    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        return []

    def on_timer(self, now: int) -> Publish:
        return []

    def on_message_from(self, topic: str, msg: Any, now: int, publisher: str) -> Publish:
        """A message on a :attr:`publisher_aware` topic, with the publishing node's name."""
        return self.on_message(topic, msg, now)

    def on_parameters(self, changed: Mapping[str, Any]) -> None:
        pass

    def warm_up(self) -> None:
        """Called once before a real-time runtime starts its loop (rclpy nodes, ``rig_host``).

        Import and compute now what a callback would otherwise do for the first
        time in mid-run (a lazily imported library took half a second on the
        1 kHz loop). The embedded runtime, on simulated time, does not call it.
        """

    def on_service(self, name: str, request: Any, now: int) -> Any:
        """Answer a service call; return the response (a typestore instance)."""
        raise NotImplementedError(f"node '{self.node_name}' offers no service '{name}'")

    def handlers(self) -> Mapping[str, Callable[[Any, int], Publish]]:
        """Map each subscribed topic to a callable ``(msg, now) -> Publish``."""
        return {p.topic: (lambda m, t, _p=p.topic: self.on_message(_p, m, t)) for p in self.subscribes}
