"""Layer 3, nodes: one module per ROS node (wiring, not physics).

:mod:`~hubbeam_ros.nodes.base` is the component contract (ports, parameters,
services, callbacks); :mod:`~hubbeam_ros.nodes.graph` names the graph's
nodes once. Each node module holds its component class and ``main()``, the
``ros2 run hubbeam_ros <node>`` entry point.
"""
