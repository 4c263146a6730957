"""Layer 4, runtime: how nodes run, and bags.

- :mod:`~hubbeam_ros.runtime.rclpy_binding`: the bench (rclpy is imported only there);
- :mod:`~hubbeam_ros.runtime.embedded`: one process, simulated clock, deterministic;
- :mod:`~hubbeam_ros.runtime.sim`: ``hubbeam sim``; :mod:`~hubbeam_ros.runtime.replay`: bag replay;
- :mod:`~hubbeam_ros.nodes.messages`: the typestore and one converter per message;
- :mod:`~hubbeam_ros.runtime.bag` (with :mod:`~hubbeam_ros.runtime.cdr` and
  :mod:`~hubbeam_ros.runtime.mcap`): rosbag2 MCAP and sqlite3 bags;
- :mod:`~hubbeam_ros.errors`: the typed errors a user can catch.
"""
