"""ROS-free helpers for the launch files: the graph's nodes, their parameter files, recording."""

from __future__ import annotations

from dataclasses import dataclass

from .nodes.graph import graph_nodes as _graph
from .parameters import param_file

__all__ = ["LaunchNode", "graph_nodes", "record_command", "robot_description"]


@dataclass(frozen=True)
class LaunchNode:
    name: str
    executable: str
    parameters: list


def graph_nodes(simulated: bool = True) -> list[LaunchNode]:
    """Each node of the graph with its installed parameter file."""
    return [LaunchNode(n.name, n.executable, [str(param_file(n.name))]) for n in _graph(simulated)]


def record_command(namespace: str, bag: str) -> list[str]:
    """``ros2 bag record`` of the graph's topics (MCAP), under ``namespace``."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    topics = [f"{ns}/{t}" for t in ("encoder", "strain", "psd", "motor/cmd", "coarse/cmd", "fine/cmd",
                                     "plant/truth", "pointing/status")] + ["/diagnostics", "/tf", "/tf_static"]
    return ["ros2", "bag", "record", "-s", "mcap", "-o", bag, *topics]


def robot_description() -> str:
    from .rig import load_rig
    from .rig.urdf import urdf_from_rig

    return urdf_from_rig(load_rig())
