"""The node graph, named once: which nodes make up the system, in which order.

Both runtimes build from this list: the launch files (rclpy, the bench) and
``hubbeam sim`` (the embedded runtime). Order matters only to the embedded
runtime, where timers due at the same instant fire in this order.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

__all__ = ["GraphNode", "GRAPH", "graph_nodes", "component_class"]


@dataclass(frozen=True)
class GraphNode:
    name: str  # ROS node name = executable name = module name under hubbeam_ros.nodes
    cls: str  # component class in that module
    simulated_only: bool = False
    bench_only: bool = False

    @property
    def executable(self) -> str:
        return self.name

    @property
    def module(self) -> str:
        return f"hubbeam_ros.nodes.{self.name}"


GRAPH: tuple[GraphNode, ...] = (
    GraphNode("plant_sim", "PlantSim", simulated_only=True),
    GraphNode("daq", "DaqNode", bench_only=True),
    GraphNode("encoder_driver", "EncoderDriver"),
    GraphNode("strain_driver", "StrainDriver"),
    GraphNode("psd_driver", "PsdDriver"),
    GraphNode("coarse_controller", "CoarseControllerNode"),
    GraphNode("fine_controller", "FineControllerNode"),
    GraphNode("supervisor", "SupervisorNode"),
    GraphNode("amplifier_driver", "AmplifierDriver"),
    GraphNode("rig_tf_publisher", "RigTfPublisher"),
)


def graph_nodes(simulated: bool = True) -> list[GraphNode]:
    """The simulated graph (``plant_sim``, no ``daq``) or the bench graph (``daq``, no ``plant_sim``)."""
    return [n for n in GRAPH if (n.bench_only is not simulated) or not (n.simulated_only or n.bench_only)]


def component_class(node: GraphNode):
    return getattr(importlib.import_module(node.module), node.cls)
