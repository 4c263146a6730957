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
``--params-file``, or the node stops with exit code 1 and says so in one
line (the parameter, the file or ``-p`` that set it, what to write);
:class:`~hubbeam_ros.parameters.ParamSpec` types ``hubbeam sim`` the same
way. A parameter a ``--params-file`` or ``-p`` sets for the node that it
does not declare is ignored by rcl; the node warns about it.
Run-time changes (``ros2 param set``) are checked in the on-set-parameters
callback (:meth:`NodeComponent.check_parameters`, no side effect; a refused
change answers ``successful=False`` with the component's reason) and
applied in Jazzy's post-set-parameters callback
(:meth:`NodeComponent.apply_parameters`), once rclpy has accepted the whole
set, so a set that rclpy refuses for another reason never half-applies.
Parameters the component does not own (``use_sim_time``,
``qos_overrides.*``) pass through untouched.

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
0 after a clean stop (Ctrl-C, SIGTERM, at any point of the start-up or the
run: see :func:`run_component`), 1 when a parameter value or a parameter
file is rejected at start-up, 2 when rclpy, rosbags (a package built with
the apt ``colcon``, see :data:`VENV_HINT`) or a message package is not
importable; each start-up failure is one line on stderr,
``<node>: error: ...``. A component's own exception (a bug) propagates,
after the node is destroyed and the context shut down.
"""

from __future__ import annotations

import array
import importlib
import math
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

import numpy as np

from hubbeam_ros.nodes.base import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR, NodeComponent, Publish
from hubbeam_ros.parameters import ParameterError, ParamSpec, load_param_file, node_defaults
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

    Start-up failures (a ``--params-file`` that is missing or not YAML, an
    override of the wrong type or out of range, rclpy, rosbags or a message
    package missing) print one line, ``<node>: error: <what> ...; <what to
    do>``, on stderr and return non-zero, without a traceback.

    A stop by SIGINT (Ctrl-C) or SIGTERM returns 0 at whatever point it
    arrives. rclpy's signal handlers shut the context down from a thread of
    their own (``signal_handler.cpp``: the deferred signal thread triggers
    the guard conditions, then ``rcl_shutdown``s every context), so the main
    thread may be anywhere when the context goes: creating a publisher
    (``RCLError: Failed to create publisher: rcl node's context is
    invalid``), or between ``Executor.spin``'s ``context.ok()`` check and
    the next ``_rclpy.WaitSet(...)``, which then raises ``RCLError: failed
    to initialize wait set: the given context is not valid`` (``spin()``
    turns only a shutdown seen *after* the wait into
    ``ExternalShutdownException``). Any exception raised once the context
    is no longer valid is therefore that stop, not a failure. Python's own
    SIGINT handler is replaced by one that only notes the signal
    (:class:`_StopSignals`), so no KeyboardInterrupt can break the start-up
    or the clean-up (``ros2 launch`` forwards a second SIGINT after the
    terminal's), and after a signal both are ignored until the process has
    exited; a signal before the context exists stops the start-up at the
    next step.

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
        0 after a clean stop, 1 when a start-up parameter or parameter file
        is rejected, 2 when rclpy, rosbags, a message package or the message
        definitions are missing.
    """
    name = component_cls.node_name
    argv = list(sys.argv if args is None else args)
    stop = _StopSignals()
    stop.install()
    initialized = False  # rclpy.init done: the default context exists
    node = None
    executor = None
    try:
        try:
            import rclpy
            from rclpy.exceptions import ParameterException
            from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
            from rclpy.node import Node
            from rclpy.utilities import ok
        except ImportError as exc:
            return _startup_error(name, f"{RCLPY_MISSING} ({exc})", 2)

        problem = check_params_files(name, argv)
        if problem:
            return _startup_error(name, problem, 1)

        if typestore is None:
            from hubbeam_ros.nodes.messages import typestore as default_typestore

            try:
                typestore = default_typestore()
            except ImportError as exc:
                return _startup_error(name, missing_module_message(exc), 2)
            except InterfaceError as exc:
                return _startup_error(name, str(exc), 2)
        if stop.signalled:
            return 0

        try:
            rclpy.init(args=argv)
        except Exception as exc:  # RCLError: rcl refused the arguments
            return _startup_error(name, f"rcl refused the command line: {_rcl_text(exc)}; "
                                  "check the --ros-args part (-p NAME:=VALUE, --params-file FILE)", 1)
        # From here a signal shuts the context down (rclpy's handlers, chained to ours);
        # one that came during rclpy.init, before they were installed, is seen by stop.signalled.
        initialized = True
        if stop.signalled:
            return 0
        node = Node(name, namespace=namespace)
        try:
            specs = component_cls.parameters
            defaults = node_defaults(name, specs) if specs else {}
            values = declare_parameters(node, specs, defaults)
            component = factory(values) if factory is not None else component_cls(values)
        except ParameterException as exc:
            return _startup_error(name, override_message(name, specs, argv, exc), 1, node)
        except ParameterError as exc:
            return _startup_error(name, f"start-up parameters rejected: {exc}", 1, node)
        for warning in unknown_overrides(name, specs, argv):
            node.get_logger().warning(warning)
        try:
            binding = ComponentBinding(node, component, MessageConverters(typestore))
        except MessageTypeUnavailable as exc:
            return _startup_error(name, str(exc), 2, node)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        if stop.signalled or not ok():
            return 0
        node.get_logger().info(
            f"running {type(binding.component).__name__} as {node.get_fully_qualified_name()}"
        )
        from ..realtime import freeze_startup_objects

        binding.component.warm_up()
        freeze_startup_objects()
        executor.spin()
        return 0
    except Exception as exc:
        if initialized and (isinstance(exc, ExternalShutdownException) or not ok()):
            return 0  # the context went down under us: that is the stop, not a failure
        raise
    except KeyboardInterrupt:
        return 0
    finally:
        _quietly(executor.shutdown if executor is not None else None)
        _quietly(node.destroy_node if node is not None else None)
        from ..nodes._hardware import close_all

        _quietly(close_all)  # the DAQ, the DAC, a plant's own process: 0 V and closed
        if initialized:
            _quietly(rclpy.try_shutdown)
        stop.restore()


class _StopSignals:
    """SIGINT and SIGTERM noted, not raised, while a node starts and runs.

    Installed before ``rclpy.init``, whose handlers (which shut the context
    down) then chain to it. Nothing is raised in the main thread, so a
    signal cannot interrupt the clean-up nor turn a second Ctrl-C into a
    traceback; ``signalled`` says one came. :meth:`restore` puts the
    previous handlers back unless a signal came (the process is then about
    to exit; a late one must stay harmless).
    """

    def __init__(self) -> None:
        self.signalled: int | None = None
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        import signal
        import threading

        if threading.current_thread() is not threading.main_thread():
            return  # signal handlers belong to the main thread (a test may run us elsewhere)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signalled is None:
            self.signalled = signum

    def restore(self) -> None:
        """Previous handlers back; after a signal, SIGINT and SIGTERM ignored instead.

        The process is then about to exit, and Python's finalisation resets
        every signal that has a Python handler to SIG_DFL (``_PySignal_Fini``),
        so the second SIGINT ``ros2 launch`` sends would kill the exiting node
        (exit code -2, "process has died"); an ignored signal stays ignored.
        """
        import signal

        for sig, handler in self._previous.items():
            signal.signal(sig, handler if self.signalled is None else signal.SIG_IGN)
        self._previous = {}


def _quietly(step: Callable[[], Any] | None) -> None:
    """One clean-up step; after a stop rclpy may refuse it (context already down)."""
    if step is None:
        return
    try:
        step()
    except Exception:  # noqa: BLE001 - the process is stopping; nothing to report
        pass


def _startup_error(node_name: str, text: str, code: int, node: Any = None) -> int:
    """Say why the node cannot start, in one line: on the node's logger once the node
    exists (launch and /rosout show it), else on stderr as ``<node>: error: ...``."""
    line = " ".join(str(text).split())
    if node is not None:
        node.get_logger().error(line)
    else:
        print(f"{node_name}: error: {line}", file=sys.stderr, flush=True)
    return code


def _rcl_text(exc: BaseException) -> str:
    """rcl's error text without the ``, at /path/file.c:123`` source locations."""
    text = re.sub(r",? at [^,]*?\.(?:c|cpp|h|hpp):\d+", "", str(exc))
    return " ".join(text.split())


#: What to do when the Python running a node lacks one of the venv's packages.
VENV_HINT = (
    "the package was probably built with the apt `colcon` (its executables then run "
    "/usr/bin/python3); rebuild it with the venv's Python: activate .venv-ros, then "
    "`python3 -m colcon build --symlink-install --base-paths src/hubbeam_ros "
    "src/hubbeam_ros/msg_defs` (README, 'On the bench' > 'Build')"
)


def missing_module_message(exc: ImportError) -> str:
    """One line for a Python package the node needs and this Python lacks (rosbags, ...)."""
    module = (getattr(exc, "name", None) or str(exc)).split(".")[0]
    return f"this Python ({sys.executable}) has no '{module}' module, which the node needs; {VENV_HINT}"


def _ros_arguments(argv: Sequence[str]) -> list[str]:
    """The tokens of every ``--ros-args ... [--]`` section of a command line."""
    out: list[str] = []
    inside = False
    for tok in argv:
        if tok == "--ros-args":
            inside = True
        elif tok == "--" and inside:
            inside = False
        elif inside:
            out.append(tok)
    return out


def params_files(argv: Sequence[str]) -> list[str]:
    """The ``--params-file FILE`` arguments of a command line, in order."""
    ros = _ros_arguments(argv)
    return [ros[i + 1] for i, tok in enumerate(ros[:-1]) if tok == "--params-file"]


def _param_assignments(argv: Sequence[str], node_name: str) -> list[tuple[str, str]]:
    """``(name, text)`` of each ``-p [node:]name:=value`` that applies to ``node_name``."""
    ros = _ros_arguments(argv)
    out = []
    for i, tok in enumerate(ros[:-1]):
        if tok in ("-p", "--param") and ":=" in ros[i + 1]:
            lhs, _, text = ros[i + 1].partition(":=")
            node, sep, pname = lhs.rpartition(":")
            if sep and node.rsplit("/", 1)[-1] != node_name:
                continue
            out.append((pname, text))
    return out


def check_params_files(node_name: str, argv: Sequence[str]) -> str | None:
    """Why a ``--params-file`` of the command line cannot be used (before rcl reads it), or None.

    Each file must exist, be readable, be YAML and hold a mapping of node
    names; an entry that matches this node must have ``ros__parameters``.
    """
    for path in params_files(argv):
        p = Path(path)
        if not p.is_file():
            return (f"--params-file {path}: no such file; give the path of a ROS 2 parameter file "
                    f"(the installed one is share/hubbeam_ros/config/{node_name}.yaml)")
        try:
            load_param_file(p, node_name)
        except ParameterError as exc:
            return f"--params-file {path}: {exc}; fix the file (ROS 2 format: '/**/{node_name}: ros__parameters: ...')"
    return None


def _override(node_name: str, argv: Sequence[str], pname: str) -> tuple[Any, str] | None:
    """The last ``(value, where)`` the command line gives ``pname`` (rcl: later wins)."""
    import yaml

    found = None
    ros = _ros_arguments(argv)
    for i, tok in enumerate(ros[:-1]):
        arg = ros[i + 1]
        if tok == "--params-file":
            try:
                vals = load_param_file(arg, node_name)
            except ParameterError:
                continue
            if pname in vals:
                found = (vals[pname], f"in --params-file {arg}")
        elif tok in ("-p", "--param") and ":=" in arg:
            for n, text in _param_assignments(["--ros-args", tok, arg], node_name):
                if n == pname:
                    try:
                        value = yaml.safe_load(text)
                    except yaml.YAMLError:
                        value = text
                    found = (value, f"given as -p {arg}")
    return found


def override_message(node_name: str, specs: Sequence[ParamSpec], argv: Sequence[str], exc: Exception) -> str:
    """One line for an override rclpy refused when declaring (wrong type, out of range)."""
    by = {s.name: s for s in specs}
    text = str(exc)
    pname = text.rsplit(": ", 1)[-1].strip()
    spec = by.get(pname)
    if spec is None:
        return f"start-up parameters rejected: {text}; check --params-file / -p"
    src = _override(node_name, argv, pname)
    if src is not None:
        value, where = src
        try:
            spec.check(value, node_name)
        except ParameterError as own:
            return f"{own} ({where}); correct it and start the node again"
        return f"parameter '{pname}' of node '{node_name}' refused by rclpy: {text} ({where})"
    return f"parameter '{pname}' of node '{node_name}' refused by rclpy: {text}; check --params-file / -p"


def unknown_overrides(node_name: str, specs: Sequence[ParamSpec], argv: Sequence[str]) -> list[str]:
    """Warnings for parameters the command line sets for this node that it does not declare
    (rcl ignores them silently: usually a misspelt name)."""
    known = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    out = []
    for path in params_files(argv):
        try:
            vals = load_param_file(path, node_name)
        except ParameterError:
            continue
        for k in sorted(vals):
            if k not in known and not k.startswith("qos_overrides"):
                out.append(f"--params-file {path} sets '{k}', which node '{node_name}' does not declare "
                           f"(ignored); its parameters: {', '.join(sorted(s.name for s in specs)) or 'none'}")
    for k, text in _param_assignments(argv, node_name):
        if k not in known and not k.startswith("qos_overrides"):
            out.append(f"-p {k}:={text}: node '{node_name}' declares no parameter '{k}' (ignored)")
    return out


class ComponentBinding:
    """Wire a constructed component onto an rclpy node.

    Creates a publisher per ``publishes`` port, a subscription per
    ``subscribes`` port, a timer at ``component.period`` on the node clock
    (if the component has one), a service per ``services`` port, and the
    on-set-parameters callback (validation) and the post-set-parameters
    callback (the change, once rclpy has accepted it). Used by :func:`run_component`; usable on its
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

        sim_time = bool(node.get_parameter("use_sim_time").value)
        for port in component.publishes:
            conv = converters[port.msgtype]
            pub = node.create_publisher(conv.ros_type, port.topic, qos_profile(port.qos, sim_time=sim_time))
            self.publishers[port.topic] = (pub, conv)

        handlers = component.handlers()
        # rclpy's executor takes ready subscriptions in creation order: commands and requests
        # (reliable) first, so that a stage request of sample k is handled before a reading of k + 1
        # that is ready at the same moment (the order the embedded runtime delivers them in)
        ordered = sorted(component.subscribes, key=lambda p: p.qos == QOS_SENSOR)
        for port in ordered:
            conv = converters[port.msgtype]
            callback = self._subscription_callback(handlers[port.topic], conv)
            self.subscriptions[port.topic] = node.create_subscription(
                conv.ros_type, port.topic, callback, qos_profile(port.qos, sim_time=sim_time)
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
        node.add_post_set_parameters_callback(self.on_parameters_set)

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

    def _own_changes(self, parameters: Sequence[Any]) -> dict[str, Any]:
        own = {p.name for p in self.component.parameters}
        return {p.name: _python_value(p.value) for p in parameters if p.name in own}

    def on_set_parameters(self, parameters: Sequence[Any]) -> Any:
        """rclpy on-set-parameters callback: validate through the component, change nothing.

        rclpy may still refuse the set after this returns (another on-set
        callback, or, with ``set_parameters``, each parameter on its own):
        the change is applied only in :meth:`on_parameters_set`.
        """
        from rcl_interfaces.msg import SetParametersResult

        changes = self._own_changes(parameters)
        if changes:
            try:
                self.component.check_parameters(changes)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def on_parameters_set(self, parameters: Sequence[Any]) -> None:
        """rclpy post-set-parameters callback: rclpy has stored the set; apply it.

        Checked again against the component's current state (the same check
        :meth:`on_set_parameters` passed), then applied, and the timer
        period follows ``period_param``.
        """
        changes = self._own_changes(parameters)
        if not changes:
            return
        period = self.component.period
        try:
            self.component.apply_parameters(self.component.check_parameters(changes))
        except ParameterError as exc:  # cannot be refused any more: say so loudly
            self.node.get_logger().error(
                f"parameters {', '.join(sorted(changes))} were accepted but could not be applied: {exc}; "
                "set them again"
            )
            return
        if self.timer is not None and self.component.period != period:
            self.timer.timer_period_ns = int(round(self.component.period * 1e9))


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


#: History of sensor and reliable endpoints under ``use_sim_time``: every sample of a played bag is kept.
SIM_TIME_SENSOR_DEPTH = 1000


def qos_profile(name: str, sim_time: bool = False) -> Any:
    """Map a port's QoS name to an rclpy QoSProfile.

    ``'sensor'`` is ``qos_profile_sensor_data`` (best effort, keep last 5,
    volatile); ``'reliable'`` is reliable, keep last 10, volatile;
    ``'latched'`` is reliable, keep last 1, transient local. Under
    ``use_sim_time`` (``sim_time``: a played bag, the lock-step graph) the
    sensor and reliable profiles keep the last :data:`SIM_TIME_SENSOR_DEPTH`
    messages: the node is to answer every sample, and ``ros2 bag play`` sent
    the first ones in a burst here (21 messages in one instant of /clock), which
    a depth of 5 or 10 would thin out. (The supervisor still started 26-29 ms
    late with this depth and a ``--clock`` timer; the fix there was the clock:
    see launch_support.play_command.)
    """
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSProfile,
        ReliabilityPolicy,
        qos_profile_sensor_data,
    )

    if name == QOS_SENSOR:
        if sim_time:
            return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=SIM_TIME_SENSOR_DEPTH,
                              reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
        return qos_profile_sensor_data
    if name == QOS_RELIABLE:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=SIM_TIME_SENSOR_DEPTH if sim_time else 10,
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
