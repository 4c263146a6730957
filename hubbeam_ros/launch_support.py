"""ROS-free helpers for the launch files: the graph's nodes, their parameter files, recording."""

from __future__ import annotations

from dataclasses import dataclass

from .nodes.graph import graph_nodes as _graph
from .parameters import param_file

__all__ = ["LaunchNode", "graph_nodes", "record_command", "robot_description", "overrides_file", "LAYOUTS",
           "sim_overrides", "bench_overrides", "loop_timing_overrides", "merge_overrides", "truthy", "PLAY_NODES",
           "play_topics", "play_command", "node_outputs", "play_subscribers",
           "reliable_qos_file"]

#: The nodes ``play.launch.py`` runs on a played bag by default: the controllers and the supervisor,
#: fed the bag's sensor readings (what the lab tunes offline).
PLAY_NODES = ("coarse_controller", "fine_controller", "supervisor")

#: Process layouts of the launch files:
#: ``rig``: the 1 kHz path in one rclpy process (``rig_host``), the default;
#: ``nodes``: every node its own process, as ``ros2 run`` of each starts them;
#: ``lockstep`` (simulation only): every node its own process, ``plant_sim`` the clock.
LAYOUTS = ("rig", "nodes", "lockstep")


def truthy(text: str) -> bool:
    return str(text).strip().lower() in ("true", "1", "yes", "on")


def overrides_file(overrides: dict, directory: str | None = None) -> str:
    """Write per-node parameter overrides as one ROS 2 parameter file; return its path.

    ``{node: {param: value}}`` becomes ``/**/node: {ros__parameters: {...}}``,
    so each override reaches only its node, also when several nodes share a
    process (a launch ``parameters=[{...}]`` dict would reach them all).
    """
    import tempfile

    import yaml

    doc = {f"/**/{node}": {"ros__parameters": dict(vals)} for node, vals in overrides.items() if vals}
    fd, path = tempfile.mkstemp(prefix="hubbeam_overrides_", suffix=".yaml", dir=directory)
    with open(fd, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=True)
    return path


def sim_overrides(seed: int, initial_angle: float, plant: str, lockstep: bool = False,
                  start_delay: float = 0.0, physics: str = "inline") -> dict:
    """The per-node overrides of a simulated run (the same as ``hubbeam sim``'s, plus the layout's)."""
    o: dict = {
        "plant_sim": {"seed": int(seed), "initial_angle": float(initial_angle), "plant": plant,
                      "lockstep": bool(lockstep), "start_delay": float(start_delay), "physics": physics},
        "encoder_driver": {"seed": int(seed)},
        "strain_driver": {"seed": int(seed)},
        "psd_driver": {"seed": int(seed)},
    }
    if lockstep:  # the stages take each sample's applied command before the next sample, whatever the arrival order
        o["coarse_controller"] = {"wait_for_applied": True}
        o["fine_controller"] = {"wait_for_applied": True}
    return o


def loop_timing_overrides(loop_latency: float) -> dict:
    """The loop's latency designed in, from one number: the amplifier's playout and the coarse stage's design.

    For a graph whose 1 kHz path crosses processes over DDS: the amplifier
    writes the command of sample t_k at t_k + ``loop_latency`` (its watchdog
    then ticks every sample) and the coarse stage is designed for it. 0: each
    command written as it arrives (the ``rig`` layout, one process, and
    ``hubbeam sim`` without a transport model), the coarse stage designed for
    its configured ``loop_latency`` (config/coarse_controller.yaml: the rig's
    own amplifier and motor lag).
    """
    if not (0.0 <= loop_latency <= 0.05):
        raise ValueError(f"loop_latency {loop_latency!r} s must lie in [0, 0.05]")
    if loop_latency == 0:
        return {}
    return {"amplifier_driver": {"playout_latency": float(loop_latency), "watchdog_period": 0.001},
            "coarse_controller": {"loop_latency": float(loop_latency)}}


def enclave_args(process: str, enclaves: bool) -> list[str]:
    """``--ros-args`` of ``process`` under SROS2 (``enclaves:=true``): its enclave (hubbeam_ros/security.py)."""
    from .security import enclave

    return ["--enclave", enclave(process)] if enclaves else []


def tools_env(enclaves: bool) -> dict[str, str]:
    """Environment of a ROS tool the launch starts (``ros2 bag record``) under SROS2: the tools' enclave."""
    from .security import enclave

    return {"ROS_SECURITY_ENCLAVE_OVERRIDE": enclave("tools")} if enclaves else {}


def merge_overrides(*parts: dict) -> dict:
    """Per-node override dicts merged, later ones winning per parameter."""
    out: dict = {}
    for part in parts:
        for node, vals in part.items():
            out.setdefault(node, {}).update(vals)
    return out


def bench_overrides(daq: str, autostart: bool) -> dict:
    """The bench graph: drivers take the daq node's samples, the amplifier writes the same DAQ."""
    o: dict = {"daq": {"source": daq}, "amplifier_driver": {"sink": daq}, "supervisor": {"autostart": bool(autostart)}}
    for d in ("encoder_driver", "strain_driver", "psd_driver"):
        o[d] = {"source": "daq"}
    return o


@dataclass(frozen=True)
class LaunchNode:
    name: str
    executable: str
    parameters: list


def graph_nodes(simulated: bool = True) -> list[LaunchNode]:
    """Each node of the graph with its installed parameter file."""
    return [LaunchNode(n.name, n.executable, [str(param_file(n.name))]) for n in _graph(simulated)]


def record_command(namespace: str, bag: str = "", *, stem: str = "bags/rosbag2", now: float | None = None,
                   topics: "list[str] | None" = None, qos_file: str = "") -> list[str]:
    """``ros2 bag record`` of the graph's topics (MCAP), under ``namespace``.

    ``topics``: absolute names to record instead of the graph's; ``qos_file``: a
    QoS override file (:func:`reliable_qos_file`).

    ``bag`` names the bag directory; it must not exist yet (rosbag2 would
    refuse it once the graph runs; this fails before anything starts). When
    ``bag`` is empty each recording gets its own new directory,
    ``<stem>_YYYY_MM_DD-HH_MM_SS`` (rosbag2's own naming; local time
    ``now``, default the current time), with ``-2``, ``-3``, ... appended if
    that one exists, so a second ``record:=true`` launch never collides with
    the first.
    """
    import os
    import time

    bag = (bag or "").strip()
    if bag:
        if os.path.exists(bag):
            raise FileExistsError(
                f"bag directory {bag} exists; name a new one (bag:=DIR), or leave bag unset "
                "for a new timestamped directory"
            )
        out = bag
    else:
        base = f"{stem}_{time.strftime('%Y_%m_%d-%H_%M_%S', time.localtime(now))}"
        out, k = base, 1
        while os.path.exists(out):
            k += 1
            out = f"{base}-{k}"
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if topics is None:
        topics = [f"{ns}/{t}" for t in ("encoder", "strain", "psd", "motor/cmd", "coarse/cmd", "fine/cmd",
                                         "plant/truth", "pointing/status", "amplifier/applied", "daq/sample")] + ["/diagnostics", "/tf", "/tf_static"]
    return ["ros2", "bag", "record", "-s", "mcap", "-o", out,
            *(["--qos-profile-overrides-path", qos_file] if qos_file else []), *topics]


def robot_description() -> str:
    from .rig import load_rig
    from .rig.urdf import urdf_from_rig

    return urdf_from_rig(load_rig())


def _ports(nodes: "list[str] | tuple[str, ...]", namespace: str, kind: str) -> list[str]:
    """The absolute topics of ``nodes``' ``kind`` ports ('subscribes' or 'publishes'), one per port."""
    from .nodes.graph import GRAPH, component_class

    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    by = {n.name: n for n in GRAPH}
    unknown = [n for n in nodes if n not in by]
    if unknown:
        raise ValueError(f"nodes:={','.join(nodes)}: {', '.join(unknown)} is not a node of the graph "
                         f"({', '.join(by)})")
    return [p.topic if p.topic.startswith("/") else f"{ns}/{p.topic}"
            for n in nodes for p in getattr(component_class(by[n]), kind)]


def play_topics(nodes: "list[str] | tuple[str, ...]", namespace: str = "hubbeam") -> list[str]:
    """The topics a bag must play into ``nodes``: what they subscribe to and none of them publishes.

    Absolute names in ``namespace``. The recorded outputs of these nodes are
    not played (the running nodes make them anew), so nothing is published twice.
    """
    return sorted(set(_ports(nodes, namespace, "subscribes")) - set(_ports(nodes, namespace, "publishes")))


def play_subscribers(nodes: "list[str] | tuple[str, ...]", namespace: str = "hubbeam") -> dict[str, int]:
    """How many subscriptions each played topic gets from ``nodes``: what to wait for before playing."""
    subs = _ports(nodes, namespace, "subscribes")
    return {t: subs.count(t) for t in play_topics(nodes, namespace)}


def node_outputs(nodes: "list[str] | tuple[str, ...]", namespace: str = "hubbeam") -> list[str]:
    """The topics ``nodes`` publish (absolute names in ``namespace``)."""
    return sorted(set(_ports(nodes, namespace, "publishes")))


#: History depth of :func:`reliable_qos_file`: 2 s of a 1 kHz topic.
RELIABLE_DEPTH = 2000


def reliable_qos_file(topics: "list[str]", directory: str | None = None) -> str:
    """A rosbag2 QoS override file: ``topics`` reliable, keep last :data:`RELIABLE_DEPTH`; returns its path.

    The sensor topics are best effort (a live loop wants the newest sample, not
    a resent one). ``ros2 bag play`` and ``ros2 bag record`` given this file
    (``--qos-profile-overrides-path``) lose no sample of a played bag: best
    effort lost some 20-400 of 30 000 per topic here, mostly in the first
    0.6 s, where ``hubbeam diagnose`` then starts late.
    """
    import tempfile

    import yaml

    doc = {t: {"history": "keep_last", "depth": RELIABLE_DEPTH, "reliability": "reliable", "durability": "volatile"}
           for t in topics}
    fd, path = tempfile.mkstemp(prefix="hubbeam_qos_", suffix=".yaml", dir=directory)
    with open(fd, "w") as f:
        yaml.safe_dump(doc, f, sort_keys=True)
    return path


def play_command(bag: str, topics: "list[str]", *, rate: float = 1.0, clock: str = "messages",
                 delay: float = 0.0, qos_file: str = "") -> list[str]:
    """``ros2 bag play BAG`` of ``topics`` at ``rate`` with ``/clock`` (the nodes run on ``use_sim_time``).

    ``clock``: ``'messages'`` (``--clock-topics-all``: /clock steps to each message's
    time just before it is published) or a rate in Hz (``--clock HZ``: /clock on its own
    timer). With a timer the supervisor started 26-29 ms of bag time late here (the
    player sent the first messages late, in a burst, with /clock already ahead, past the
    supervisor's 20 ms sensor timeout); with ``messages`` it started on the first
    sample in most runs, 11 ms late in one.
    """
    if not (rate > 0):
        raise ValueError(f"rate:={rate} must be > 0 (1.0 plays the bag in real time)")
    if clock == "messages":
        clk = ["--clock-topics-all"]
    else:
        try:
            hz = float(clock)
        except ValueError:
            raise ValueError(f"clock:={clock!r} must be 'messages' or a rate in Hz") from None
        if not hz > 0:
            raise ValueError(f"clock:={clock!r} must be 'messages' or a positive rate in Hz")
        clk = ["--clock", f"{hz:g}"]
    cmd = ["ros2", "bag", "play", bag, *clk, "--rate", f"{rate:g}", "--topics", *topics]
    if qos_file:
        cmd += ["--qos-profile-overrides-path", qos_file]
    if delay > 0:
        cmd += ["--delay", f"{delay:g}"]
    return cmd
