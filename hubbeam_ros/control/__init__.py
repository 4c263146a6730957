"""Layer 2, control: ROS-free stepwise controllers, each stepped from a test, a bag or a node.

- :mod:`~hubbeam_ros.control.coarse`: :class:`CoarseController`, encoder and mean-strain LQG
  with a shaped rest-to-rest reference and Coulomb feed-forward;
- :mod:`~hubbeam_ros.control.fine`: :class:`FineController`, the PSD-only fine stage
  (probe, micro-step slips, stuck-hub LQG hold on the presliding spring, free-hub LQG);
- :mod:`~hubbeam_ros.control.supervisor`: :class:`Supervisor`, phases and hand-over, the one
  source of the motor command;
- :mod:`~hubbeam_ros.control.closed_loop`: the same loop without messages
  (:func:`run_closed_loop`) and the run summary with the contract's keys (:func:`summarize`).

Submodules are imported on use (designs take a moment to build).
"""
