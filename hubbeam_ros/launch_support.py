"""ROS-free helpers for the launch files: the graph's nodes, their parameter files, recording."""

from __future__ import annotations

from dataclasses import dataclass

from .nodes.graph import graph_nodes as _graph
from .parameters import param_file

__all__ = ["LaunchNode", "graph_nodes", "record_command", "robot_description", "overrides_file", "LAYOUTS",
           "sim_overrides", "bench_overrides", "loop_timing_overrides", "merge_overrides", "truthy"]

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


def record_command(namespace: str, bag: str = "", *, stem: str = "bags/rosbag2", now: float | None = None) -> list[str]:
    """``ros2 bag record`` of the graph's topics (MCAP), under ``namespace``.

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
    topics = [f"{ns}/{t}" for t in ("encoder", "strain", "psd", "motor/cmd", "coarse/cmd", "fine/cmd",
                                     "plant/truth", "pointing/status", "amplifier/applied", "daq/sample")] + ["/diagnostics", "/tf", "/tf_static"]
    return ["ros2", "bag", "record", "-s", "mcap", "-o", out, *topics]


def robot_description() -> str:
    from .rig import load_rig
    from .rig.urdf import urdf_from_rig

    return urdf_from_rig(load_rig())
