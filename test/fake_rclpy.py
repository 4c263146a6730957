"""A signature-faithful stand-in for rclpy 7.1.3 (ROS 2 Jazzy), for tests without ROS.

Built at import time from ``../shared/rclpy-jazzy/api.json`` (the recorded
public call signatures of rclpy's Python layer):

* every module, class, function, method and property listed there exists
  here, with exactly the recorded parameters. Each call is bound against an
  :class:`inspect.Signature` made from api.json and raises ``TypeError`` for
  an argument the real one does not take (a misspelt keyword, a positional
  where rclpy wants a keyword, ``oneshot=`` that only Rolling has). Names that
  api.json does not list do not exist (``AttributeError``).
* each call made by the code under test is recorded in :attr:`FakeRclpy.calls`
  (calls the fake makes internally are checked but not recorded).
* only what the binding needs *behaves*, in the ``_*`` behaviour classes
  below, following rclpy's own source (jazzy branch): node naming and
  ``--ros-args`` (``-r __ns:=``, ``-r __node:=``, ``-r from:=to``, ``-p``,
  ``--params-file``), statically typed parameters with descriptors, ranges,
  read-only and on-set callbacks (the TimeSource's ``use_sim_time`` callback
  included), publishers that record, subscriptions / timers / services the
  test drives, the ROS clock with ``use_sim_time``, and an executor whose
  ``spin()`` runs the test's script. Every other listed call raises
  ``NotImplementedError`` after its signature check, so the binding cannot
  lean on something the fake does not model without the test saying so.

Message modules (``rcl_interfaces.msg``, ``std_msgs.msg``, ``std_srvs.srv``,
...) are generated from a rosbags typestore by :meth:`FakeRclpy.add_types`
and behave as ``rosidl_generator_py`` classes with field checks on
(``ROS_PYTHON_CHECK_FIELDS=1``): ``__slots__``, keyword-only constructors,
numeric sequences stored as ``array.array``, fixed numeric arrays as numpy,
``bool``/``string``/``byte``/message sequences as lists, and setters that
assert the Python type (a numpy array is not a sequence, ``numpy.float32`` is
not a float). Services are ``pkg.srv.Name`` with ``.Request``/``.Response``.

Nothing is put in ``sys.modules`` until :meth:`FakeRclpy.install` (the
``fake_rclpy`` fixture of ``conftest_rclpy.py`` does it with monkeypatch).
"""

from __future__ import annotations

import array
import builtins
import enum
import inspect
import json
import math
import re
import sys
import types
from collections import UserList, UserString
from collections.abc import Sequence, Set
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

#: Where the recorded signatures live (``../shared`` from the project root).
API_PATH = Path(__file__).resolve().parents[1].parent / "shared" / "rclpy-jazzy" / "api.json"

_KINDS = {
    "positional_only": inspect.Parameter.POSITIONAL_ONLY,
    "positional_or_keyword": inspect.Parameter.POSITIONAL_OR_KEYWORD,
    "var_positional": inspect.Parameter.VAR_POSITIONAL,
    "keyword_only": inspect.Parameter.KEYWORD_ONLY,
    "var_keyword": inspect.Parameter.VAR_KEYWORD,
}


class ApiDefault:
    """A default value api.json records as source text (``qos_profile_services_default``)."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _default(text: str) -> Any:
    try:
        return eval(text, {"__builtins__": {}}, {})  # literals only: None, True, 0, 'x'
    except Exception:
        return ApiDefault(text)


def api_signature(params: list[dict[str, Any]]) -> inspect.Signature:
    """The :class:`inspect.Signature` of one api.json entry."""
    return inspect.Signature(
        [
            inspect.Parameter(
                p["name"],
                _KINDS[p["kind"]],
                default=_default(p["default"]) if "default" in p else inspect.Parameter.empty,
            )
            for p in params
        ]
    )


@dataclass
class Call:
    """One recorded call: ``name`` is ``'rclpy.node.Node.create_publisher'``;
    ``arguments`` are the bound arguments (without ``self``/``cls``)."""

    name: str
    arguments: dict[str, Any]


class NotModelled(NotImplementedError):
    """The call is valid rclpy but the fake gives it no behaviour."""


class UnknownROSArgsError(RuntimeError):
    """What rcl raises for a ROS argument it does not know."""


class SpinWouldBlock(RuntimeError):
    """``spin()`` was called with nothing left to drive it: real rclpy would block forever."""


_STATE: FakeRclpy | None = None


def _state() -> FakeRclpy:
    if _STATE is None:
        raise RuntimeError("fake rclpy is not installed (use the fake_rclpy fixture)")
    return _STATE


def _user(fn: Callable[..., Any], *args: Any) -> Any:
    """Call code under test from inside the fake, recording what it calls."""
    st = _state()
    depth, st._depth = st._depth, 0
    try:
        return fn(*args)
    finally:
        st._depth = depth


def _wrap(qualname: str, sig: inspect.Signature, impl: Callable[..., Any] | None) -> Callable:
    def checked(*args: Any, **kwargs: Any) -> Any:
        try:
            bound = sig.bind(*args, **kwargs)
        except TypeError as exc:
            raise TypeError(f"{qualname}{sig}: {exc} (not a call rclpy 7.1.3 accepts)") from None
        st = _STATE
        if st is not None and st._depth == 0:
            st.calls.append(
                Call(qualname, {k: v for k, v in bound.arguments.items() if k not in ("self", "cls")})
            )
        if impl is None:
            raise NotModelled(
                f"{qualname} is valid rclpy but the fake does not model it; "
                "give it a behaviour in test/fake_rclpy.py"
            )
        if st is None:
            return impl(*args, **kwargs)
        st._depth += 1
        try:
            return impl(*args, **kwargs)
        finally:
            st._depth -= 1

    checked.__name__ = qualname.rsplit(".", 1)[-1]
    checked.__qualname__ = qualname
    checked.__signature__ = sig  # type: ignore[attr-defined]
    return checked


# -- behaviour registry ---------------------------------------------------------

_BEHAVIOURS: dict[str, type] = {}
_FUNCTIONS: dict[str, Callable[..., Any]] = {}

#: Names real rclpy has that api.json does not list (nested classes), checked
#: in rclpy's source: ``rclpy/parameter.py`` defines ``Parameter.Type``.
_EXTRA_NAMES = {"rclpy.parameter.Parameter": {"Type"}}

#: Names ``rclpy/__init__.py`` imports from its submodules (7.1.3 source).
_REEXPORTS = {
    "rclpy": {
        "ok": "rclpy.utilities.ok",
        "try_shutdown": "rclpy.utilities.try_shutdown",
        "get_default_context": "rclpy.utilities.get_default_context",
        "get_rmw_implementation_identifier": "rclpy.utilities.get_rmw_implementation_identifier",
        "Parameter": "rclpy.parameter.Parameter",
        "Future": "rclpy.task.Future",
        "install_signal_handlers": "rclpy.signals.install_signal_handlers",
        "uninstall_signal_handlers": "rclpy.signals.uninstall_signal_handlers",
        "SignalHandlerOptions": "rclpy.signals.SignalHandlerOptions",
    }
}

#: rmw's numeric values of the QoS policy enums (rmw/types.h).
_ENUM_VALUES = {
    "rclpy.qos.LivelinessPolicy": {
        "SYSTEM_DEFAULT": 0, "AUTOMATIC": 1, "MANUAL_BY_TOPIC": 3, "UNKNOWN": 4, "BEST_AVAILABLE": 5,
    },
}


def behaves(qualname: str) -> Callable[[type], type]:
    def register(cls: type) -> type:
        _BEHAVIOURS[qualname] = cls
        return cls

    return register


def implements(qualname: str) -> Callable[[Callable], Callable]:
    def register(fn: Callable) -> Callable:
        _FUNCTIONS[qualname] = fn
        return fn

    return register


def _api(qualname: str) -> Any:
    """A generated fake object by qualified name (``'rclpy.qos.QoSProfile'``)."""
    mod, _, name = qualname.rpartition(".")
    while mod not in FAKE.modules:
        mod, _, outer = mod.rpartition(".")
        name = f"{outer}.{name}"
    obj: Any = FAKE.modules[mod]
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _msg(msgtype: str) -> type:
    try:
        return _MESSAGES[msgtype]
    except KeyError:
        raise RuntimeError(f"fake message type {msgtype} not generated (FakeRclpy.add_types)") from None


# -- ROS arguments ----------------------------------------------------------------

_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass
class _RosArgs:
    node_name: str | None = None
    namespace: str | None = None
    remaps: list[tuple[str | None, str, str]] = field(default_factory=list)  # (node, from, to)
    params: list[tuple[str | None, dict[str, Any]]] = field(default_factory=list)  # (node key, values)
    non_ros: list[str] = field(default_factory=list)

    @classmethod
    def parse(cls, argv: list[str]) -> _RosArgs:
        out = cls()
        in_ros = False
        it = iter(argv)
        for arg in it:
            if arg == "--ros-args":
                in_ros = True
            elif not in_ros:
                out.non_ros.append(arg)
            elif arg == "--":
                in_ros = False
            elif arg in ("-r", "--remap"):
                out._remap(cls._next(it, arg))
            elif arg in ("-p", "--param"):
                rule = cls._next(it, arg)
                name, sep, value = rule.partition(":=")
                if not sep or not name:
                    raise UnknownROSArgsError(f"Couldn't parse parameter override rule: '{rule}'")
                out.params.append(("/**", {name: yaml.safe_load(value)}))
            elif arg == "--params-file":
                out._params_file(cls._next(it, arg))
            elif arg in ("--log-level", "-e", "--enclave", "--log-config-file"):
                cls._next(it, arg)
            elif arg in (
                "--enable-rosout-logs", "--disable-rosout-logs", "--enable-stdout-logs",
                "--disable-stdout-logs", "--enable-external-lib-logs", "--disable-external-lib-logs",
            ):
                pass
            else:
                raise UnknownROSArgsError(f"Found unknown ROS arguments: ['{arg}']")
        return out

    @staticmethod
    def _next(it: Any, flag: str) -> str:
        try:
            return next(it)
        except StopIteration:
            raise UnknownROSArgsError(f"Couldn't parse trailing {flag} flag. No rule found.") from None

    def _remap(self, rule: str) -> None:
        lhs, sep, rhs = rule.partition(":=")
        if not sep or not lhs or not rhs:
            raise UnknownROSArgsError(f"Couldn't parse remap rule: '{rule}'")
        node, colon, src = lhs.rpartition(":")
        target = node if colon else None
        if src == "__ns":
            if not rhs.startswith("/"):
                raise UnknownROSArgsError(f"namespace remap must be absolute: '{rule}'")
            self.namespace = rhs
        elif src in ("__node", "__name"):
            self.node_name = rhs
        else:
            self.remaps.append((target, src, rhs))

    def _params_file(self, path: str) -> None:
        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}

        def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
            flat: dict[str, Any] = {}
            for k, v in d.items():
                key = f"{prefix}{k}"
                if isinstance(v, dict):
                    flat.update(flatten(v, key + "."))
                else:
                    flat[key] = v
            return flat

        def walk(d: dict[str, Any], node_key: str) -> None:
            for k, v in d.items():
                if k == "ros__parameters":
                    self.params.append((node_key or "/", flatten(v or {})))
                elif isinstance(v, dict):
                    k = str(k)
                    walk(v, k if k.startswith("/") else f"{node_key}/{k}")
                else:
                    raise UnknownROSArgsError(f"{path}: '{k}' is neither a node key nor ros__parameters")

        walk(doc, "")

    def overrides_for(self, fq_name: str) -> dict[str, Any]:
        """Parameter overrides for the node ``fq_name``, in command-line order."""
        values: dict[str, Any] = {}
        for key, params in self.params:
            pattern = re.escape(key).replace(r"\*\*", ".*").replace(r"\*", "[^/]*")
            if key == "/**" or re.fullmatch(pattern, fq_name):
                values.update(params)
        return values


# -- behaviours: rclpy ------------------------------------------------------------


@implements("rclpy.init")
def _init(*, args=None, context=None, domain_id=None, signal_handler_options=None):
    st = _state()
    if context is not None:
        raise NotModelled("fake rclpy models the default context only")
    if st.context_ok:
        raise RuntimeError("Context.init() must only be called once")
    argv = list(sys.argv if args is None else args)
    st.global_args = _RosArgs.parse(argv)
    st.context_ok = True
    st.init_count += 1


@implements("rclpy.shutdown")
def _shutdown(*, context=None, uninstall_handlers=None):
    st = _state()
    if not st.context_ok:
        raise RuntimeError("rcl_shutdown already called on the given context")
    st.context_ok = False


@implements("rclpy.utilities.shutdown")
def _utilities_shutdown(*, context=None):
    _shutdown()


@implements("rclpy.utilities.try_shutdown")
def _try_shutdown(*, context=None):
    st = _state()
    st.context_ok = False


@implements("rclpy.utilities.ok")
def _ok(*, context=None):
    if context not in (None, _DEFAULT_CONTEXT):
        raise NotModelled("fake rclpy models the default context only")
    return _state().context_ok


class _Context:
    """The default context (rclpy.context.Context is not in api.json: opaque here)."""

    def __repr__(self):
        return "<fake default context>"


_DEFAULT_CONTEXT = _Context()


@implements("rclpy.spin")
def _spin(node, executor=None):
    executor = _api("rclpy.executors.SingleThreadedExecutor")() if executor is None else executor
    try:
        executor.add_node(node)
        executor.spin()
    finally:
        executor.remove_node(node)


class _Logger:
    """``RcutilsLogger`` (rclpy/impl/rcutils_logger.py; not in api.json)."""

    def __init__(self, name: str) -> None:
        self.name = name

    def _log(self, level: str, message: Any) -> bool:
        _state().logs.append((self.name, level, str(message)))
        return True

    def debug(self, message, **kwargs):
        return self._log("debug", message)

    def info(self, message, **kwargs):
        return self._log("info", message)

    def warning(self, message, **kwargs):
        return self._log("warning", message)

    def warn(self, message, **kwargs):
        return self._log("warning", message)

    def error(self, message, **kwargs):
        return self._log("error", message)

    def fatal(self, message, **kwargs):
        return self._log("fatal", message)


def _check_type_support(cls: Any) -> None:
    """rclpy.type_support.check_for_type_support."""
    if getattr(type(cls), "_TYPE_SUPPORT", None) is None:
        raise AttributeError(
            f"type object {cls!r} has no attribute '_TYPE_SUPPORT' This might be a ROS 1 "
            "message type but it should be a ROS 2 message type."
        )


def _check_msg_type(msg_type: Any) -> None:
    """rclpy.type_support.check_is_valid_msg_type."""
    _check_type_support(msg_type)
    if getattr(type(msg_type), "_CREATE_ROS_MESSAGE", None) is None:
        raise RuntimeError(
            f"The message type provided is not valid ({msg_type}), this might be a service or action"
        )


def _check_srv_type(srv_type: Any) -> None:
    """rclpy.type_support.check_is_valid_srv_type."""
    _check_type_support(srv_type)
    if getattr(srv_type, "Request", None) is None or getattr(srv_type, "Response", None) is None:
        raise RuntimeError(
            f"The service type provided is not valid ({srv_type}), this might be a message or action"
        )


def _qos(qos_or_depth: Any) -> Any:
    """Node._validate_qos_or_depth_parameter."""
    QoSProfile = _api("rclpy.qos.QoSProfile")
    if isinstance(qos_or_depth, QoSProfile):
        return qos_or_depth
    if isinstance(qos_or_depth, int):
        if qos_or_depth < 0:
            raise ValueError("history depth must be greater than or equal to zero")
        return QoSProfile(depth=qos_or_depth)
    raise TypeError(f"Expected QoSProfile or int, but received {type(qos_or_depth)!r}")


def _validate_full_name(name: str, exception: str) -> None:
    """Absolute, '/'-separated tokens of [A-Za-z_][A-Za-z0-9_]* (rcl's name rules, simplified)."""
    tokens = name[1:].split("/")
    if not name.startswith("/") or (name != "/" and not all(_TOKEN.match(t) for t in tokens)):
        raise _api(f"rclpy.exceptions.{exception}")(name, "invalid name", 0)


@behaves("rclpy.node.Node")
class _Node:
    PARAM_REL_TOL = 1e-6

    def __init__(
        self,
        node_name,
        *,
        context=None,
        cli_args=None,
        namespace=None,
        use_global_arguments=True,
        enable_rosout=True,
        start_parameter_services=True,
        parameter_overrides=None,
        allow_undeclared_parameters=False,
        automatically_declare_parameters_from_overrides=False,
        enable_logger_service=False,
    ):
        st = _state()
        if context is not None:
            raise NotModelled("fake rclpy models the default context only")
        if not st.context_ok:
            raise _api("rclpy.exceptions.NotInitializedException")("cannot create node")
        if automatically_declare_parameters_from_overrides:
            raise NotModelled("automatically_declare_parameters_from_overrides")
        rosargs = [st.global_args] if use_global_arguments else []
        if cli_args:
            rosargs.append(_RosArgs.parse(["--ros-args", *cli_args]))
        name, ns = node_name, namespace or ""
        for a in rosargs:
            name = a.node_name or name
            ns = a.namespace or ns
        if not _TOKEN.match(name):
            raise _api("rclpy.exceptions.InvalidNodeNameException")(name, "invalid node name", 0)
        ns = "/" + ns.strip("/") if ns.strip("/") else "/"
        if ns != "/":
            _validate_full_name(ns, "InvalidNamespaceException")
        self._fake_name, self._fake_namespace = name, ns
        self._fake_remaps = [(s, t) for a in rosargs for (n, s, t) in a.remaps if n in (None, name)]
        overrides: dict[str, Any] = {}
        for a in rosargs:
            overrides.update(a.overrides_for(self.get_fully_qualified_name()))
        for p in parameter_overrides or ():
            overrides[p.name] = p.value
        self._fake_overrides = overrides
        self._fake_allow_undeclared = allow_undeclared_parameters
        self._fake_parameters: dict[str, Any] = {}
        self._fake_descriptors: dict[str, Any] = {}
        self._fake_on_set: list[Callable] = []
        self._fake_publishers: list[Any] = []
        self._fake_subscriptions: list[Any] = []
        self._fake_services: list[Any] = []
        self._fake_timers: list[Any] = []
        self._fake_executor = None
        self.fake_destroyed = False
        self._fake_logger = _Logger(self.get_fully_qualified_name().lstrip("/").replace("/", "."))
        self._fake_clock = _api("rclpy.clock.ROSClock")._fake_new()
        # TimeSource.attach_node (rclpy/time_source.py)
        use_sim_time = self.declare_parameter("use_sim_time", False)
        self._fake_clock._fake_ros_time_active = bool(use_sim_time.value)
        self.add_on_set_parameters_callback(self._fake_time_source_callback)
        st.nodes.append(self)

    def _fake_time_source_callback(self, parameter_list):
        SetParametersResult = _msg("rcl_interfaces/msg/SetParametersResult")
        for p in parameter_list:
            if p.name == "use_sim_time":
                if not isinstance(p.value, bool):
                    return SetParametersResult(
                        successful=False, reason="use_sim_time parameter set to something besides a bool"
                    )
                self._fake_clock._fake_ros_time_active = p.value
        return SetParametersResult(successful=True)

    # names and clock
    def get_name(self):
        return self._fake_name

    def get_namespace(self):
        return self._fake_namespace

    def get_fully_qualified_name(self):
        ns = self._fake_namespace
        return f"/{self._fake_name}" if ns == "/" else f"{ns}/{self._fake_name}"

    def get_clock(self):
        return self._fake_clock

    def get_logger(self):
        return self._fake_logger

    def resolve_topic_name(self, topic, *, only_expand=False):
        return self._fake_resolve(topic, only_expand, "InvalidTopicNameException")

    def resolve_service_name(self, service, *, only_expand=False):
        return self._fake_resolve(service, only_expand, "InvalidServiceNameException")

    def _fake_resolve(self, name, only_expand, what):
        def expand(n):
            if n.startswith("~"):
                n = self.get_fully_qualified_name() + n[1:]
            elif not n.startswith("/"):
                n = ("" if self._fake_namespace == "/" else self._fake_namespace) + "/" + n
            return n

        full = expand(name)
        _validate_full_name(full, what)
        if not only_expand:
            for src, dst in self._fake_remaps:
                if expand(src) == full:
                    full = expand(dst)
                    break
        return full

    @property
    def context(self):
        return _DEFAULT_CONTEXT

    @property
    def executor(self):
        return self._fake_executor

    @executor.setter
    def executor(self, new_executor):
        self._fake_executor = new_executor

    @property
    def publishers(self):
        yield from self._fake_publishers

    @property
    def subscriptions(self):
        yield from self._fake_subscriptions

    @property
    def services(self):
        yield from self._fake_services

    @property
    def timers(self):
        yield from self._fake_timers

    # parameters (rclpy/node.py: declare_parameters, _set_parameters_atomically_common,
    # _apply_descriptor, _apply_integer_range, _apply_floating_point_range)
    def declare_parameter(self, name, value=None, descriptor=None, ignore_override=False):
        Parameter = _api("rclpy.parameter.Parameter")
        ParameterDescriptor = _msg("rcl_interfaces/msg/ParameterDescriptor")
        if value is None and descriptor is None:
            descriptor = ParameterDescriptor(dynamic_typing=True)
        descriptor = ParameterDescriptor() if descriptor is None else descriptor
        if not isinstance(descriptor, ParameterDescriptor):
            raise TypeError(f"Third element {descriptor} in parameters list is not a ParameterDescriptor.")
        if not _TOKEN.match(name.replace(".", "_")):
            raise _api("rclpy.exceptions.InvalidParameterException")(name)
        if isinstance(value, Parameter.Type):
            if value == Parameter.Type.NOT_SET:
                raise ValueError(f"Cannot declare parameter {{{name}}} as statically typed of type NOT_SET")
            descriptor.type = value.value
            value = None
        elif not descriptor.dynamic_typing:
            descriptor.type = Parameter.Type.from_parameter_value(value).value
            if descriptor.type == Parameter.Type.NOT_SET.value:
                raise ValueError(
                    "Cannot declare a statically typed parameter with default value of type PARAMETER_NOT_SET"
                )
        if not ignore_override and name in self._fake_overrides:
            value = self._fake_overrides[name]
        if name in self._fake_parameters:
            raise _api("rclpy.exceptions.ParameterAlreadyDeclaredException")([name])
        param = Parameter(name, value=value)
        result = self._fake_set_atomically([param], {name: descriptor})
        if not result.successful:
            if result.reason.startswith("Wrong parameter type"):
                raise _api("rclpy.exceptions.InvalidParameterTypeException")(
                    param, Parameter.Type(descriptor.type).name
                )
            raise _api("rclpy.exceptions.InvalidParameterValueException")(name, param.value, result.reason)
        return self._fake_parameters[name]

    def has_parameter(self, name):
        return name in self._fake_parameters

    def get_parameter(self, name):
        if name in self._fake_parameters:
            return self._fake_parameters[name]
        raise _api("rclpy.exceptions.ParameterNotDeclaredException")(name)

    def get_parameters(self, names):
        return [self.get_parameter(n) for n in names]

    def describe_parameter(self, name):
        if name in self._fake_descriptors:
            return self._fake_descriptors[name]
        raise _api("rclpy.exceptions.ParameterNotDeclaredException")(name)

    def describe_parameters(self, names):
        return [self.describe_parameter(n) for n in names]

    def add_on_set_parameters_callback(self, callback):
        self._fake_on_set.insert(0, callback)

    def remove_on_set_parameters_callback(self, callback):
        self._fake_on_set.remove(callback)

    def set_parameters(self, parameter_list):
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def set_parameters_atomically(self, parameter_list):
        undeclared = [p.name for p in parameter_list if p.name not in self._fake_parameters]
        if undeclared and not self._fake_allow_undeclared:
            raise _api("rclpy.exceptions.ParameterNotDeclaredException")(undeclared)
        return self._fake_set_atomically(list(parameter_list), None)

    def _fake_set_atomically(self, parameter_list, descriptors):
        SetParametersResult = _msg("rcl_interfaces/msg/SetParametersResult")
        table = self._fake_descriptors if descriptors is None else descriptors
        for p in parameter_list:
            if p.name in table:
                result = self._fake_apply_descriptor(p, table[p.name], descriptors is None)
                if not result.successful:
                    return result
        for callback in list(self._fake_on_set):
            result = _user(callback, list(parameter_list))
            if not isinstance(result, SetParametersResult):
                raise TypeError(
                    "an on-set-parameters callback must return rcl_interfaces.msg."
                    f"SetParametersResult, got {result!r}"
                )
            if not result.successful:
                return result
        for p in parameter_list:
            if descriptors is not None:
                self._fake_descriptors[p.name] = descriptors[p.name]
            elif p.name not in self._fake_descriptors:
                self._fake_descriptors[p.name] = _msg("rcl_interfaces/msg/ParameterDescriptor")(
                    dynamic_typing=True
                )
            self._fake_parameters[p.name] = p
        return SetParametersResult(successful=True)

    def _fake_apply_descriptor(self, p, descriptor, check_read_only):
        Parameter = _api("rclpy.parameter.Parameter")
        SetParametersResult = _msg("rcl_interfaces/msg/SetParametersResult")
        descriptor.name = p.name
        if check_read_only and descriptor.read_only:
            return SetParametersResult(
                successful=False, reason=f"Trying to set a read-only parameter: {p.name}."
            )
        if descriptor.dynamic_typing:
            descriptor.type = p.type_.value
        elif p.type_ != Parameter.Type.NOT_SET and p.type_.value != descriptor.type:
            return SetParametersResult(
                successful=False,
                reason=f"Wrong parameter type, expected '{Parameter.Type(descriptor.type)}' got '{p.type_}'",
            )
        if p.type_ == Parameter.Type.INTEGER and descriptor.integer_range:
            r = descriptor.integer_range[0]
            lo, hi = min(r.from_value, r.to_value), max(r.from_value, r.to_value)
            if p.value in (lo, hi):
                return SetParametersResult(successful=True)
            if not lo < p.value < hi:
                return SetParametersResult(
                    successful=False,
                    reason=f"Parameter {p.name} out of range. Min: {lo}, Max: {hi}, value: {p.value}",
                )
            if r.step != 0 and (p.value - lo) % r.step != 0:
                return SetParametersResult(
                    successful=False, reason=f"The parameter value for {p.name} is not a valid step."
                )
        if p.type_ == Parameter.Type.DOUBLE and descriptor.floating_point_range:
            r = descriptor.floating_point_range[0]
            lo, hi = min(r.from_value, r.to_value), max(r.from_value, r.to_value)
            tol = 1e-6  # Node.PARAM_REL_TOL
            if math.isclose(p.value, lo, rel_tol=tol) or math.isclose(p.value, hi, rel_tol=tol):
                return SetParametersResult(successful=True)
            if not lo < p.value < hi:
                return SetParametersResult(
                    successful=False,
                    reason=f"Parameter {p.name} out of range Min: {lo}, Max: {hi}, value: {p.value}",
                )
            if r.step != 0.0:
                n = round((p.value - lo) / r.step)
                if not math.isclose(lo + n * r.step, p.value, rel_tol=tol):
                    return SetParametersResult(
                        successful=False,
                        reason=f"The parameter value for {p.name} is not close enough to a valid step.",
                    )
        return SetParametersResult(successful=True)

    # entities (rclpy/node.py create_*)
    def create_publisher(
        self, msg_type, topic, qos_profile, *, callback_group=None, event_callbacks=None,
        qos_overriding_options=None, publisher_class=None,
    ):
        if publisher_class is not None:
            raise NotModelled("publisher_class")
        qos = _qos(qos_profile)
        resolved = self.resolve_topic_name(topic)
        _check_msg_type(msg_type)
        pub = _api("rclpy.publisher.Publisher")(None, msg_type, topic, qos, event_callbacks, callback_group)
        pub._fake_resolved = resolved
        self._fake_publishers.append(pub)
        return pub

    def create_subscription(
        self, msg_type, topic, callback, qos_profile, *, callback_group=None, event_callbacks=None,
        qos_overriding_options=None, raw=False,
    ):
        qos = _qos(qos_profile)
        resolved = self.resolve_topic_name(topic)
        _check_msg_type(msg_type)
        sub = _api("rclpy.subscription.Subscription")(
            None, msg_type, topic, callback, callback_group, qos, raw, event_callbacks
        )
        sub._fake_resolved = resolved
        self._fake_subscriptions.append(sub)
        return sub

    def create_service(self, srv_type, srv_name, callback, *, qos_profile=None, callback_group=None):
        qos = _api("rclpy.qos.qos_profile_services_default") if qos_profile is None else qos_profile
        _check_srv_type(srv_type)
        resolved = self.resolve_service_name(srv_name)
        srv = _api("rclpy.service.Service")(None, srv_type, srv_name, callback, callback_group, qos)
        srv._fake_resolved = resolved
        self._fake_services.append(srv)
        return srv

    def create_timer(self, timer_period_sec, callback, callback_group=None, clock=None, autostart=True):
        period_ns = int(float(timer_period_sec) * 1_000_000_000)
        if period_ns < 0:
            raise ValueError("timer period must not be negative")
        clock = self._fake_clock if clock is None else clock
        timer = _api("rclpy.timer.Timer")(callback, callback_group, period_ns, clock, autostart=autostart)
        self._fake_timers.append(timer)
        return timer

    def destroy_node(self):
        self.fake_destroyed = True
        for t in self._fake_timers:
            t._fake_canceled = True

    # test helpers
    def fake_publisher(self, resolved_topic):
        return _only(self._fake_publishers, resolved_topic, "publisher")

    def fake_subscription(self, resolved_topic):
        return _only(self._fake_subscriptions, resolved_topic, "subscription")

    def fake_service(self, resolved_name):
        return _only(self._fake_services, resolved_name, "service")

    @property
    def fake_timers(self):
        return list(self._fake_timers)


def _only(entities, name, what):
    found = [e for e in entities if e._fake_resolved == name]
    if len(found) != 1:
        raise LookupError(f"{len(found)} {what}s on {name}; have {[e._fake_resolved for e in entities]}")
    return found[0]


@behaves("rclpy.publisher.Publisher")
class _Publisher:
    def __init__(self, publisher_impl, msg_type, topic, qos_profile, event_callbacks, callback_group):
        self.msg_type = msg_type
        self.qos_profile = qos_profile
        self.fake_published: list[Any] = []

    def publish(self, msg):
        if not _state().context_ok:  # rcl: the publisher's context is shut down
            raise RuntimeError("Failed to publish: publisher's context is invalid")
        if isinstance(msg, self.msg_type):
            self.fake_published.append(msg)
        elif isinstance(msg, bytes):
            raise NotModelled("publishing serialized bytes")
        else:
            raise TypeError(f"Expected {self.msg_type}, got {type(msg)}")

    @property
    def topic_name(self):
        return self._fake_resolved


@behaves("rclpy.subscription.Subscription")
class _Subscription:
    def __init__(self, subscription_impl, msg_type, topic, callback, callback_group, qos_profile, raw,
                 event_callbacks):
        self.msg_type = msg_type
        self.qos_profile = qos_profile
        self.raw = raw
        self.callback = callback

    @property
    def callback(self):
        return self._fake_callback

    @callback.setter
    def callback(self, value):
        # Subscription.callback setter (rclpy/subscription.py)
        self._fake_callback = value
        for n, with_info in ((1, False), (2, True)):
            try:
                inspect.signature(value).bind(*(object(),) * n)
            except TypeError:
                continue
            self._fake_with_info = with_info
            return
        raise RuntimeError(
            "Subscription.__init__(): callback should be either be callable with one argument"
            "(to get only the message) or two (to get message and message info)"
        )

    @property
    def topic_name(self):
        return self._fake_resolved

    def fake_deliver(self, msg):
        """Hand ``msg`` to the callback as the executor would after a take."""
        if not isinstance(msg, self.msg_type):
            raise TypeError(f"subscription on {self._fake_resolved} takes {self.msg_type}, got {type(msg)}")
        if self._fake_with_info:
            return _user(self.callback, msg, {"source_timestamp": 0, "received_timestamp": 0})
        return _user(self.callback, msg)


@behaves("rclpy.service.Service")
class _Service:
    def __init__(self, service_impl, srv_type, srv_name, callback, callback_group, qos_profile):
        self.srv_type = srv_type
        self.callback = callback
        self.qos_profile = qos_profile

    @property
    def service_name(self):
        return self._fake_resolved

    def fake_call(self, request):
        """What the executor does with a request: callback(request, Response()), then send."""
        if not isinstance(request, self.srv_type.Request):
            raise TypeError(f"service {self._fake_resolved} takes {self.srv_type.Request}, got {type(request)}")
        response = _user(self.callback, request, self.srv_type.Response())
        if not isinstance(response, self.srv_type.Response):
            raise TypeError(f"Expected {self.srv_type.Response}, got {type(response)}")  # send_response
        return response


@behaves("rclpy.timer.Timer")
class _Timer:
    def __init__(self, callback, callback_group, timer_period_ns, clock, *, context=None, autostart=True):
        self._fake_canceled = not autostart
        self.timer_period_ns = timer_period_ns
        self.callback = callback
        self._fake_clock = clock

    @property
    def timer_period_ns(self):
        return self._fake_period_ns

    @timer_period_ns.setter
    def timer_period_ns(self, value):
        self._fake_period_ns = int(value)

    @property
    def clock(self):
        return self._fake_clock

    def cancel(self):
        self._fake_canceled = True

    def is_canceled(self):
        return self._fake_canceled

    def reset(self):
        self._fake_canceled = False

    def fake_fire(self):
        """Run the callback as the executor does when the timer is due (no arguments on Jazzy)."""
        if self._fake_canceled:
            raise RuntimeError("timer is canceled")
        return _user(self.callback)


@behaves("rclpy.clock.Clock")
class _Clock:
    @classmethod
    def _fake_new(cls):
        self = object.__new__(cls)
        self._fake_ros_time_active = False
        return self

    def now(self):
        st = _state()
        ns = st.sim_time_ns if self._fake_ros_time_active else st.wall_time_ns
        return _api("rclpy.time.Time")(nanoseconds=ns)



@behaves("rclpy.clock.ROSClock")
class _ROSClock:
    @property
    def ros_time_is_active(self):
        return self._fake_ros_time_active


@behaves("rclpy.time.Time")
class _Time:
    def __init__(self, *, seconds=0, nanoseconds=0, clock_type=None):
        total = int(seconds * 1e9) + int(nanoseconds)
        if total < 0:
            raise ValueError("Negative times are not allowed")
        if total >= 2**63:
            raise OverflowError("Total nanoseconds value is too large to store in C time point.")
        self._fake_ns = total

    @property
    def nanoseconds(self):
        return self._fake_ns

    def seconds_nanoseconds(self):
        return divmod(self._fake_ns, 1_000_000_000)

    def to_msg(self):
        sec, nanosec = self.seconds_nanoseconds()
        return _msg("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


@behaves("rclpy.executors.Executor")
class _Executor:
    def __init__(self, *, context=None):
        if context is not None:
            raise NotModelled("fake rclpy models the default context only")
        self._fake_nodes: list[Any] = []
        self.fake_is_shutdown = False
        _state().executors.append(self)

    def add_node(self, node):
        if node in self._fake_nodes:
            return False
        self._fake_nodes.append(node)
        node.executor = self
        return True

    def remove_node(self, node):
        if node in self._fake_nodes:
            self._fake_nodes.remove(node)

    def get_nodes(self):
        return list(self._fake_nodes)

    def spin(self):
        """Run the test's script once, then end as rclpy would.

        After the script: a shut-down context raises ExternalShutdownException
        (the executor was waiting when the context went down); a shut-down
        executor returns; otherwise real rclpy would block forever, so the
        fake raises :class:`SpinWouldBlock`.
        """
        st = _state()
        if not st.context_ok or self.fake_is_shutdown:
            return
        script, st.script = st.script, None
        if script is not None:
            _user(script, st)
        if not st.context_ok:
            raise _api("rclpy.executors.ExternalShutdownException")()
        if self.fake_is_shutdown:
            return
        raise SpinWouldBlock(
            "spin() would block forever: the script ended without shutting down "
            "(call fake.shutdown_externally() or raise KeyboardInterrupt)"
        )

    def shutdown(self, timeout_sec=None):
        self.fake_is_shutdown = True
        self._fake_nodes = []
        return True

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc_val, exc_tb):
        self.shutdown()


@behaves("rclpy.parameter.Parameter")
class _Parameter:
    class Type(enum.Enum):
        """Parameter.Type (rclpy/parameter.py), values of rcl_interfaces/msg/ParameterType."""

        NOT_SET = 0
        BOOL = 1
        INTEGER = 2
        DOUBLE = 3
        STRING = 4
        BYTE_ARRAY = 5
        BOOL_ARRAY = 6
        INTEGER_ARRAY = 7
        DOUBLE_ARRAY = 8
        STRING_ARRAY = 9

        @classmethod
        def from_parameter_value(cls, value):
            T = cls
            if value is None:
                return T.NOT_SET
            if isinstance(value, bool):
                return T.BOOL
            if isinstance(value, int):
                return T.INTEGER
            if isinstance(value, float):
                return T.DOUBLE
            if isinstance(value, str):
                return T.STRING
            if isinstance(value, (list, tuple, array.array)):
                for kind, t in ((bytes, T.BYTE_ARRAY), (bool, T.BOOL_ARRAY), (int, T.INTEGER_ARRAY),
                                (float, T.DOUBLE_ARRAY), (str, T.STRING_ARRAY)):
                    if all(isinstance(v, kind) for v in value):
                        return t
                raise TypeError(f"The given value is not a list of one of the allowed types '{value}'.")
            raise TypeError(f"The given value is not one of the allowed types '{value}'.")

        def check(self, value):
            T = type(self)
            if self == T.NOT_SET:
                return value is None
            try:
                t = T.from_parameter_value(value)
            except TypeError:
                return False
            return t == self or (
                isinstance(value, (list, tuple, array.array)) and len(value) == 0
                and self.name.endswith("ARRAY")
            )

    def __init__(self, name, type_=None, value=None):
        T = type(self).Type
        if type_ is None:
            type_ = T.from_parameter_value(value)
        if not isinstance(type_, T):
            raise TypeError(f"type must be an instance of '{T!r}'")
        if not type_.check(value):
            raise ValueError(f"Type '{type_}' and value '{value}' do not agree")
        self._type_, self._name, self._value = type_, name, value

    @property
    def name(self):
        return self._name

    @property
    def type_(self):
        return self._type_

    @property
    def value(self):
        return self._value


@behaves("rclpy.qos.QoSProfile")
class _QoSProfile:
    _FAKE_FIELDS = (
        "history", "depth", "reliability", "durability", "lifespan", "deadline", "liveliness",
        "liveliness_lease_duration", "avoid_ros_namespace_conventions",
    )

    def __init__(self, **kwargs):
        bad = [k for k in kwargs if k not in self._FAKE_FIELDS]
        assert not bad, f"Invalid arguments passed to constructor: {kwargs.keys()!r}"
        H = _api("rclpy.qos.HistoryPolicy")
        if "history" not in kwargs:
            if "depth" not in kwargs:
                raise _api("rclpy.qos.InvalidQoSProfileException")("History and/or depth settings are required.")
            kwargs["history"] = H.KEEP_LAST
        self.history = kwargs["history"]
        if self.history == H.KEEP_LAST and "depth" not in kwargs:
            raise _api("rclpy.qos.InvalidQoSProfileException")("History set to KEEP_LAST without a depth setting.")
        # rmw qos_profile_default: keep last 10, reliable, volatile
        self.depth = kwargs.get("depth", 10)
        self.reliability = kwargs.get("reliability", _api("rclpy.qos.ReliabilityPolicy").RELIABLE)
        self.durability = kwargs.get("durability", _api("rclpy.qos.DurabilityPolicy").VOLATILE)
        self.liveliness = kwargs.get("liveliness", _api("rclpy.qos.LivelinessPolicy").SYSTEM_DEFAULT)
        self.avoid_ros_namespace_conventions = kwargs.get("avoid_ros_namespace_conventions", False)

    def __eq__(self, other):
        return isinstance(other, type(self)) and all(
            getattr(self, "_fake_" + f, None) == getattr(other, "_fake_" + f, None) for f in self._FAKE_FIELDS
        )

    def __repr__(self):
        return "QoSProfile(" + ", ".join(
            f"{f}={getattr(self, '_fake_' + f)!r}" for f in self._FAKE_FIELDS if hasattr(self, "_fake_" + f)
        ) + ")"

    def _fake_policy(name, enum_name):  # noqa: N805 - property factory used in the class body
        def get(self):
            return getattr(self, "_fake_" + name)

        def set_(self, value):
            setattr(self, "_fake_" + name, _api(f"rclpy.qos.{enum_name}")(value) if enum_name else value)

        return property(get, set_)

    history = _fake_policy("history", "HistoryPolicy")
    depth = _fake_policy("depth", None)
    reliability = _fake_policy("reliability", "ReliabilityPolicy")
    durability = _fake_policy("durability", "DurabilityPolicy")
    liveliness = _fake_policy("liveliness", "LivelinessPolicy")
    avoid_ros_namespace_conventions = _fake_policy("avoid_ros_namespace_conventions", None)
    del _fake_policy


def _qos_constants() -> dict[str, Any]:
    """rclpy.qos's predefined profiles (built while no test is installed: checked, not recorded)."""
    q = _api("rclpy.qos")
    P, H, R, D = q.QoSProfile, q.HistoryPolicy, q.ReliabilityPolicy, q.DurabilityPolicy
    return {
        "QoSHistoryPolicy": H,
        "QoSReliabilityPolicy": R,
        "QoSDurabilityPolicy": D,
        "QoSLivelinessPolicy": q.LivelinessPolicy,
        # rmw/qos_profiles.h
        "qos_profile_default": P(history=H.KEEP_LAST, depth=10, reliability=R.RELIABLE, durability=D.VOLATILE),
        "qos_profile_system_default": P(history=H.SYSTEM_DEFAULT, reliability=R.SYSTEM_DEFAULT,
                                        durability=D.SYSTEM_DEFAULT, depth=0),
        "qos_profile_sensor_data": P(history=H.KEEP_LAST, depth=5, reliability=R.BEST_EFFORT,
                                     durability=D.VOLATILE),
        "qos_profile_services_default": P(history=H.KEEP_LAST, depth=10, reliability=R.RELIABLE,
                                          durability=D.VOLATILE),
        "qos_profile_parameters": P(history=H.KEEP_LAST, depth=1000, reliability=R.RELIABLE,
                                    durability=D.VOLATILE),
        "qos_profile_parameter_events": P(history=H.KEEP_LAST, depth=1000, reliability=R.RELIABLE,
                                          durability=D.VOLATILE),
    }


_EXCEPTION_MESSAGES: dict[str, Callable[..., str]] = {
    "NotInitializedException": lambda message=None: (
        f"rclpy.init() has not been called. msg:{message}" if message else "rclpy.init() has not been called."
    ),
    "ParameterException": lambda error_msg, parameters: f"{error_msg}: {parameters}",
    "ParameterNotDeclaredException": lambda parameters: (
        f"Invalid access to undeclared parameter(s): {parameters}"
    ),
    "ParameterAlreadyDeclaredException": lambda parameters: f"Parameter(s) already declared: {parameters}",
    "InvalidParameterException": lambda parameter_name: f"Invalid parameter name: {parameter_name}",
    "InvalidParameterTypeException": lambda desired_parameter, expected_type: (
        f"Trying to set parameter '{desired_parameter.name}' to '{desired_parameter.value}' of type "
        f"'{desired_parameter.type_.name}', expecting type '{expected_type}': {desired_parameter.name}"
    ),
    "InvalidParameterValueException": lambda parameter, value, reason: (
        f"Invalid parameter value ({value}) for parameter. Reason: {reason}: {parameter}"
    ),
    "ParameterImmutableException": lambda parameter_name: (
        f"Attempted to modify read-only parameter: {parameter_name}"
    ),
}


# -- building the fake modules from api.json ------------------------------------


def _resolve_base(name: str, modname: str, api_classes: dict[str, dict[str, Any]], built: dict[str, type]):
    """(ready, base or None) for a base named in api.json."""
    same = f"{modname}.{name}"
    if same in api_classes:
        return (same in built), built.get(same)
    matches = [q for q in api_classes if q.rsplit(".", 1)[1] == name]
    if len(matches) == 1:
        return (matches[0] in built), built.get(matches[0])
    if name in ("Enum", "IntEnum"):
        return True, getattr(enum, name)
    obj = getattr(builtins, name, None)
    if isinstance(obj, type):
        return True, obj
    return True, None  # a base outside api.json (Waitable, Protocol, ...): not modelled


def _check_behaviour(qual: str, beh: type, entry: dict[str, Any]) -> None:
    """A behaviour class may define only what api.json lists (plus fake_*/_* helpers),
    and its methods take exactly the recorded parameters."""
    methods = entry.get("methods", {})
    extra = _EXTRA_NAMES.get(qual, set()) | set(entry.get("attributes", ()))
    for name, value in vars(beh).items():
        if name.startswith("_") or name.startswith("fake_") or name in extra:
            continue
        if name not in methods:
            raise AssertionError(f"fake {qual}.{name} is not in api.json")
    for name, entry in methods.items():
        impl = vars(beh).get(name)
        if impl is None:
            continue
        fn = impl.fget if isinstance(impl, property) and not _setter(entry) else impl
        fn = impl.fset if isinstance(impl, property) and _setter(entry) else fn
        fn = getattr(fn, "__func__", fn)
        _same_parameters(f"{qual}.{name}", fn, entry["params"])


def _same_parameters(qual: str, fn: Callable[..., Any], params: list[dict[str, Any]]) -> None:
    got = [(p.name, p.kind) for p in inspect.signature(fn).parameters.values()]
    want = [(p["name"], _KINDS[p["kind"]]) for p in params]
    if got != want:
        raise AssertionError(f"fake {qual}{got} does not match api.json {want}")


def _setter(entry: dict[str, Any]) -> bool:
    return any(d.endswith(".setter") for d in entry.get("decorators", ()))


def _impl_of(name: str, beh: type | None, bases: tuple[type, ...]) -> Any:
    if beh is not None and name in vars(beh):
        return vars(beh)[name]
    for b in bases:
        impls = getattr(b, "_fake_impls", {})
        if name in impls:
            return impls[name]
    return None


def _build_class(qual: str, entry: dict[str, Any], bases: tuple[type, ...]) -> type:
    modname, name = qual.rsplit(".", 1)
    methods = entry.get("methods", {})
    beh = _BEHAVIOURS.get(qual)
    if beh is not None:
        _check_behaviour(qual, beh, entry)

    if any(issubclass(b, enum.Enum) for b in bases):
        base = next(b for b in bases if issubclass(b, enum.Enum))
        values = _ENUM_VALUES.get(qual, {})
        members = [(a, values.get(a, i)) for i, a in enumerate(entry.get("attributes", ()))]
        cls = base(name, members, module=modname)  # a member-less enum stays subclassable
        for mname, mentry in methods.items():
            sig = api_signature(mentry["params"])
            wrapped: Any = _wrap(f"{qual}.{mname}", sig, None)
            decos = mentry.get("decorators", ())
            if "classmethod" in decos:
                wrapped = classmethod(wrapped)
            elif "property" in decos:
                wrapped = property(wrapped)
            setattr(cls, mname, wrapped)
        return cls

    is_exc = any(issubclass(b, BaseException) for b in bases)
    ns: dict[str, Any] = {"__module__": modname, "__qualname__": name}
    impls: dict[str, Any] = {}  # behaviour per api name, inherited by subclasses' api entries
    for mname, mentry in methods.items():
        sig = api_signature(mentry["params"])
        decos = mentry.get("decorators", ())
        raw = _impl_of(mname, beh, bases)
        impls[mname] = raw
        if mname == "__init__" and raw is None and is_exc:
            message = _EXCEPTION_MESSAGES.get(name)

            def raw(self, *args, _message=message, **kwargs):
                if _message is None:
                    Exception.__init__(self, *args, *kwargs.values())
                else:
                    Exception.__init__(self, _message(*args, **kwargs))

        if "property" in decos or _setter(mentry):
            prop = raw if isinstance(raw, property) else None
            fget = prop.fget if prop else None
            if "property" in decos:
                getter = _wrap(f"{qual}.{mname}", sig, fget)
                ns[mname] = property(getter, prop.fset if prop else None)
            else:
                setter = _wrap(f"{qual}.{mname}", sig, prop.fset if prop else None)
                ns[mname] = property(fget, setter)
        elif "classmethod" in decos:
            fn = raw.__func__ if isinstance(raw, classmethod) else raw
            ns[mname] = classmethod(_wrap(f"{qual}.{mname}", sig, fn))
        elif "staticmethod" in decos:
            fn = raw.__func__ if isinstance(raw, staticmethod) else raw
            ns[mname] = staticmethod(_wrap(f"{qual}.{mname}", sig, fn))
        else:
            ns[mname] = _wrap(f"{qual}.{mname}", sig, raw)
    ns["_fake_impls"] = impls
    for attr in entry.get("attributes", ()):
        if not attr.startswith("_"):
            ns.setdefault(attr, getattr(beh, attr, None) if beh is not None else None)
    all_bases = ((beh,) if beh is not None else ()) + bases
    if not all_bases:
        all_bases = (object,)
    return type(name, all_bases, ns)


@dataclass
class _Fake:
    modules: dict[str, types.ModuleType]
    api: dict[str, Any]


def _build(api: dict[str, Any]) -> _Fake:
    modules: dict[str, types.ModuleType] = {}

    def module(name: str) -> types.ModuleType:
        if name not in modules:
            m = types.ModuleType(name, f"fake {name} (rclpy 7.1.3 signatures from api.json)")
            m.__file__ = f"<fake {name}>"
            modules[name] = m
            parent, _, child = name.rpartition(".")
            if parent:
                p = module(parent)
                p.__path__ = []  # type: ignore[attr-defined]
                setattr(p, child, m)
        return modules[name]

    api_classes = {
        f"{mod}.{cls}": centry for mod, mentry in api["modules"].items() for cls, centry in mentry["classes"].items()
    }
    for modname, mentry in api["modules"].items():
        m = module(modname)
        for fname, fentry in mentry["functions"].items():
            qual = f"{modname}.{fname}"
            setattr(m, fname, _wrap(qual, api_signature(fentry["params"]), _FUNCTIONS.get(qual)))

    built: dict[str, type] = {}
    pending = dict(api_classes)
    while pending:
        progress = False
        for qual, entry in list(pending.items()):
            modname = qual.rsplit(".", 1)[0]
            resolved = [_resolve_base(b, modname, api_classes, built) for b in entry.get("bases", ())]
            if not all(ready for ready, _ in resolved):
                continue
            bases = tuple(dict.fromkeys(b for _, b in resolved if b is not None and b is not object))
            built[qual] = cls = _build_class(qual, entry, bases)
            setattr(modules[modname], qual.rsplit(".", 1)[1], cls)
            del pending[qual]
            progress = True
        if not progress:
            raise AssertionError(f"fake rclpy: cannot order class bases of {sorted(pending)}")

    for qual in _FUNCTIONS:
        mod, _, fname = qual.rpartition(".")
        if mod not in api["modules"] or fname not in api["modules"][mod]["functions"]:
            raise AssertionError(f"fake rclpy implements {qual}, which api.json does not list")
        _same_parameters(qual, _FUNCTIONS[qual], api["modules"][mod]["functions"][fname]["params"])
    fake = _Fake(modules, api)
    return fake


def _finish(fake: _Fake) -> None:
    """Constants and re-exports (need the classes in place)."""
    provided = {"rclpy.qos": _qos_constants()}
    for modname, mentry in fake.api["modules"].items():
        m = fake.modules[modname]
        for const in mentry.get("constants", ()):
            value = provided.get(modname, {}).get(const, ApiDefault(f"{modname}.{const} (not modelled)"))
            setattr(m, const, value)
    for modname, names in _REEXPORTS.items():
        for name, target in names.items():
            setattr(fake.modules[modname], name, _api(target))


# -- fake rosidl message classes --------------------------------------------------

_MESSAGES: dict[str, type] = {}
_MESSAGE_DEFS: dict[str, Any] = {}
_MSG_MODULES: dict[str, types.ModuleType] = {}
_TS = object()  # a non-None type support handle

_INT_RANGES = {
    "int8": (-(2**7), 2**7), "uint8": (0, 2**8), "char": (0, 2**8), "int16": (-(2**15), 2**15),
    "uint16": (0, 2**16), "int32": (-(2**31), 2**31), "uint32": (0, 2**32), "int64": (-(2**63), 2**63),
    "uint64": (0, 2**64),
}
_FLOAT_MAX = {"float32": 3.4028234663852886e38, "float64": 1.7976931348623157e308}
_ARRAY_CODES = {
    "int8": ("b", np.int8), "uint8": ("B", np.uint8), "char": ("B", np.uint8), "int16": ("h", np.int16),
    "uint16": ("H", np.uint16), "int32": ("i", np.int32), "uint32": ("I", np.uint32), "int64": ("q", np.int64),
    "uint64": ("Q", np.uint64), "float32": ("f", np.float32), "float64": ("d", np.float64),
}


def _snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


class _Field:
    """One field of a fake rosidl class: default, constructor and setter rules."""

    def __init__(self, msgtype: str, name: str, desc: Any) -> None:
        self.msgtype, self.name = msgtype, name
        kind, arg = int(desc[0]), desc[1]
        self.kind = kind  # 1 base, 2 name, 3 array, 4 sequence
        if kind in (3, 4):
            (subkind, subarg), self.count = arg
            self.elem_is_msg = int(subkind) == 2
            self.elem = subarg if self.elem_is_msg else subarg[0]
        else:
            self.count = 0
            self.elem_is_msg = kind == 2
            self.elem = arg if kind == 2 else arg[0]
        self.special = not self.elem_is_msg and self.elem in _ARRAY_CODES and kind in (3, 4)

    def _fail(self, what: str) -> None:
        raise AssertionError(f"The '{self.name}' field must be {what}")

    def _scalar_ok(self, v: Any) -> bool:
        e = self.elem
        if self.elem_is_msg:
            return isinstance(v, _MESSAGES[e])
        if e == "bool":
            return isinstance(v, bool)
        if e in ("string", "wstring"):
            return isinstance(v, str)
        if e in ("byte", "octet"):
            return isinstance(v, (bytes, bytearray)) and len(v) == 1
        if e in _INT_RANGES:
            lo, hi = _INT_RANGES[e]
            return isinstance(v, int) and lo <= v < hi
        if e in _FLOAT_MAX:
            return isinstance(v, float) and (math.isinf(v) or math.isnan(v) or abs(v) <= _FLOAT_MAX[e])
        raise AssertionError(f"fake rosidl: unsupported type {e}")

    def _scalar_default(self) -> Any:
        e = self.elem
        if self.elem_is_msg:
            return _MESSAGES[e]()
        if e == "bool":
            return False
        if e in ("string", "wstring"):
            return ""
        if e in ("byte", "octet"):
            return bytes([0])
        return 0.0 if e in _FLOAT_MAX else 0

    def initial(self, kwargs: dict[str, Any]) -> Any:
        """What rosidl's ``__init__`` assigns (then through the setter)."""
        n = self.name
        if self.kind in (1, 2):
            return kwargs[n] if n in kwargs else self._scalar_default()
        if self.special:
            code, dtype = _ARRAY_CODES[self.elem]
            if self.kind == 3:
                if n not in kwargs:
                    return np.zeros(self.count, dtype=dtype)
                value = np.array(kwargs[n], dtype=dtype)
                assert value.shape == (self.count,)
                return value
            return array.array(code, kwargs.get(n, []))
        if self.kind == 3:
            return kwargs[n] if n in kwargs else [self._scalar_default() for _ in range(self.count)]
        return kwargs.get(n, [])

    def check(self, value: Any) -> Any:
        """rosidl setter with check_fields: validate, return what is stored."""
        if self.kind in (1, 2):
            if not self._scalar_ok(value):
                self._fail(f"of type '{self.elem}' (got {type(value).__name__} {value!r})")
            return value
        if self.special:
            code, dtype = _ARRAY_CODES[self.elem]
            if self.kind == 3 and isinstance(value, np.ndarray):
                assert value.dtype == dtype, f"The '{self.name}' numpy.ndarray() must have the dtype of '{dtype}'"
                assert value.size == self.count, f"The '{self.name}' numpy.ndarray() must have a size of {self.count}"
                return value
            if self.kind == 4 and isinstance(value, array.array):
                assert value.typecode == code, f"The '{self.name}' array.array() must have the type code of '{code}'"
                assert not self.count or len(value) <= self.count
                return value
        if not (
            isinstance(value, (Sequence, Set, UserList))
            and not isinstance(value, (str, UserString))
        ):
            self._fail(f"a set or sequence (got {type(value).__name__})")
        if self.kind == 3 and len(value) != self.count:
            self._fail(f"a sequence with length {self.count}")
        if self.kind == 4 and self.count and len(value) > self.count:
            self._fail(f"a sequence with length <= {self.count}")
        if not all(self._scalar_ok(v) for v in value):
            self._fail(f"a set or sequence and each value of type '{self.elem}'")
        if self.special:
            code, dtype = _ARRAY_CODES[self.elem]
            return np.array(value, dtype=dtype) if self.kind == 3 else array.array(code, value)
        return value

    def rosidl_type(self) -> str:
        base = self.elem.replace("/msg/", "/")
        if self.kind == 3:
            return f"{base}[{self.count}]"
        if self.kind == 4:
            return f"sequence<{base}{', ' + str(self.count) if self.count else ''}>"
        return base


def _make_message(msgtype: str, consts: list[Any], fielddefs: list[Any]) -> type:
    pkg, kind, name = msgtype.split("/")
    if len(fielddefs) == 1 and fielddefs[0][0] == "structure_needs_at_least_one_member":
        fielddefs = []
    fields = [_Field(msgtype, fname, desc) for fname, desc in fielddefs]
    names = tuple(f.name for f in fields)
    meta = type(
        f"Metaclass_{name}",
        (type,),
        {
            "_CREATE_ROS_MESSAGE": _TS, "_CONVERT_FROM_PY": _TS, "_CONVERT_TO_PY": _TS,
            "_DESTROY_ROS_MESSAGE": _TS, "_TYPE_SUPPORT": _TS,
            "__import_type_support__": classmethod(lambda cls: None),
        },
    )

    def __init__(self, **kwargs):
        self._check_fields = kwargs.pop("check_fields", True)
        bad = sorted(k for k in kwargs if k not in names)
        assert not bad, "Invalid arguments passed to constructor: %s" % ", ".join(bad)
        for f in fields:
            setattr(self, f.name, f.initial(kwargs))

    def __eq__(self, other):
        if not isinstance(other, self.__class__):
            return False
        for f in fields:
            a, b = getattr(self, f.name), getattr(other, f.name)
            if f.special and f.kind == 3:
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    def __repr__(self):
        return f"{pkg}.{kind}.{name}(" + ", ".join(f"{n}={getattr(self, n)!r}" for n in names) + ")"

    ns: dict[str, Any] = {
        "__slots__": tuple("_" + n for n in names) + ("_check_fields",),
        "__module__": f"{pkg}.{kind}._{_snake(name)}",
        "__qualname__": name,
        "__init__": __init__,
        "__eq__": __eq__,
        "__repr__": __repr__,
        "__hash__": None,
        "_fields_and_field_types": {f.name: f.rosidl_type() for f in fields},
        "SLOT_TYPES": tuple(f.rosidl_type() for f in fields),
        "get_fields_and_field_types": classmethod(lambda cls: dict(cls._fields_and_field_types)),
    }
    for f in fields:
        ns[f.name] = property(
            (lambda self, _n="_" + f.name: getattr(self, _n)),
            (lambda self, value, _f=f: setattr(self, "_" + _f.name, _f.check(value))),
        )
    for const in consts:
        ns[const[0]] = const[2]
    return meta(name, (), ns)


def _make_service(pkg: str, name: str, request: type, response: type) -> type:
    meta = type(
        f"Metaclass_{name}", (type,), {"_TYPE_SUPPORT": _TS, "__import_type_support__": classmethod(lambda c: None)}
    )

    def __init__(self):
        raise NotImplementedError("Service classes can not be instantiated")

    return meta(
        name, (), {"__module__": f"{pkg}.srv._{_snake(name)}", "__qualname__": name,
                   "Request": request, "Response": response, "__init__": __init__}
    )


def _msg_module(name: str) -> types.ModuleType:
    if name not in _MSG_MODULES:
        m = types.ModuleType(name, f"fake {name} (generated from a rosbags typestore)")
        m.__file__ = f"<fake {name}>"
        _MSG_MODULES[name] = m
        parent, _, child = name.rpartition(".")
        if parent:
            p = _msg_module(parent)
            p.__path__ = []  # type: ignore[attr-defined]
            setattr(p, child, m)
    return _MSG_MODULES[name]


def add_message_types(typestore: Any) -> None:
    """Generate fake rosidl classes for every type of ``typestore`` (cached by definition)."""
    defs = typestore.fielddefs
    new = [t for t in defs if _MESSAGE_DEFS.get(t) != repr(defs[t])]
    for msgtype in new:  # classes first, so that nested lookups resolve at call time
        consts, fielddefs = defs[msgtype]
        _MESSAGES[msgtype] = _make_message(msgtype, consts, fielddefs)
        _MESSAGE_DEFS[msgtype] = repr(defs[msgtype])
    for msgtype in new:
        pkg, kind, name = msgtype.split("/")
        module = _msg_module(f"{pkg}.{kind}")
        base, _, role = name.rpartition("_")
        if kind == "srv" and role in ("Request", "Response"):
            req, res = _MESSAGES.get(f"{pkg}/srv/{base}_Request"), _MESSAGES.get(f"{pkg}/srv/{base}_Response")
            if req is not None and res is not None:
                setattr(module, base, _make_service(pkg, base, req, res))
            continue  # rosidl's pkg.srv exports the service class, not Name_Request
        setattr(module, name, _MESSAGES[msgtype])


# -- the per-test object ------------------------------------------------------------


class FakeRclpy:
    """State of one test's fake ROS world, and the handles a test drives it with.

    Attributes
    ----------
    calls : list of Call
        Every rclpy call the code under test made, in order, bound to the api.json signature.
    nodes, executors : list
        Created so far.
    logs : list of (logger, level, message)
    script : callable or None
        ``script(fake)`` runs inside ``Executor.spin()``; it drives the node
        (``timer.fake_fire()``, ``sub.fake_deliver(msg)``, ``srv.fake_call(req)``,
        ``node.set_parameters(...)``) and ends the spin with
        :meth:`shutdown_externally` or by raising ``KeyboardInterrupt``.
    wall_time_ns, sim_time_ns : int
        What the node clock reads without / with ``use_sim_time``.
    """

    def __init__(self) -> None:
        self.calls: list[Call] = []
        self._depth = 0
        self.context_ok = False
        self.init_count = 0
        self.global_args = _RosArgs()
        self.nodes: list[Any] = []
        self.executors: list[Any] = []
        self.logs: list[tuple[str, str, str]] = []
        self.script: Callable[[FakeRclpy], None] | None = None
        self.wall_time_ns = 1_700_000_000_000_000_000
        self.sim_time_ns = 0

    @property
    def node(self) -> Any:
        """The last node created."""
        return self.nodes[-1]

    def calls_to(self, name: str) -> list[Call]:
        return [c for c in self.calls if c.name == name]

    def shutdown_externally(self) -> None:
        """What SIGINT/SIGTERM do under rclpy's signal handlers: shut the context down."""
        self.context_ok = False

    @staticmethod
    def add_types(typestore: Any) -> None:
        add_message_types(typestore)

    @staticmethod
    def message_class(msgtype: str) -> type:
        return _msg(msgtype)

    def install(self, monkeypatch: Any) -> FakeRclpy:
        """Put the fake rclpy and message modules into ``sys.modules`` (undone by monkeypatch)."""
        for name, m in {**FAKE.modules, **_MSG_MODULES}.items():
            monkeypatch.setitem(sys.modules, name, m)
        monkeypatch.setattr(sys.modules[__name__], "_STATE", self)
        return self


FAKE: _Fake | None = None
if API_PATH.is_file():
    FAKE = _build(json.loads(API_PATH.read_text(encoding="utf-8")))
    _finish(FAKE)
