"""hubbeam_ros: control and simulation of a flexible hub-beam pointing rig.

Layers (each imports only those below it):

1. :mod:`hubbeam_ros.rig`     - physics, ROS-free
2. :mod:`hubbeam_ros.control` - controllers and the supervisor, ROS-free
3. :mod:`hubbeam_ros.nodes`   - one module per ROS node: wiring only
4. :mod:`hubbeam_ros.runtime` - rclpy binding, embedded runtime, bags
5. :mod:`hubbeam_ros.gap`     - sim-to-real diagnosis and offline tools
6. :mod:`hubbeam_ros.cli`     - the ``hubbeam`` command
"""

__version__ = "0.1.0"
