"""Real-time scheduling for the loops that keep a sample period (no ROS here).

Used by the rig host's loop thread and by the simulated rig's own process.
"""

from __future__ import annotations

import os

__all__ = ["set_realtime"]


def set_realtime(priority: int) -> str:
    """Put the calling thread under SCHED_FIFO at ``priority`` (Linux); say what it runs under.

    As ros2_control's controller_manager does for its update loop. Without the
    right (root, or ``rtprio`` in /etc/security/limits.conf: see the README's
    bench section) the thread keeps normal scheduling and the answer says why.
    """
    if priority <= 0:
        return "normal (realtime_priority 0)"
    if not hasattr(os, "sched_setscheduler"):
        return "normal (no SCHED_FIFO on this system)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return (f"normal: SCHED_FIFO priority {priority} refused ({exc.strerror}); give this user the rtprio "
                "right (README, bench section) or expect missed samples on a loaded PC")
    return f"fifo {priority}"
