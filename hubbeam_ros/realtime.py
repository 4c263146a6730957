"""Real-time scheduling and start-up hygiene for the loops that keep a sample period (no ROS here).

Used by the node processes, the rig host's loop thread and the simulated rig's own process.
"""

from __future__ import annotations

import os
import threading
import time

__all__ = ["set_realtime", "freeze_startup_objects", "machine_jitter"]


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


def freeze_startup_objects() -> None:
    """Move what start-up built into the collector's permanent generation (``gc.freeze``).

    A process with rclpy, numpy, scipy and the graph's designs holds about
    120 000 objects; one full collection of them took 71-75 ms on this
    project's 2-core machine (three runs), which, when it comes, stalls a
    1 kHz node for 70 samples. Frozen, they are never walked again; what the
    callbacks allocate (messages) dies young and is collected cheaply.
    """
    import gc

    gc.collect()
    gc.freeze()


def machine_jitter(seconds: float = 3.0, priority: int = 50) -> dict:
    """Timer wake-up lateness and lost time of this machine (``bench/machine_jitter.py`` prints it).

    Runs on a thread of its own, so that its scheduling class (SCHED_FIFO at
    ``priority`` where allowed) does not stay with the caller.
    """
    out: dict = {}
    th = threading.Thread(target=lambda: out.update(_jitter(seconds, priority)), name="machine_jitter")
    th.start()
    th.join()
    return out


def _jitter(seconds: float, priority: int) -> dict:
    import numpy as np

    sched = set_realtime(priority)
    n = int(seconds / 0.0006)
    late = np.empty(n)
    for i in range(n):
        t = time.monotonic_ns()
        time.sleep(0.0005)
        late[i] = time.monotonic_ns() - t - 500_000
    late *= 1e-3
    gaps = []
    t0 = last = time.monotonic_ns()
    end = t0 + int(seconds * 1e9)
    while last < end:
        now = time.monotonic_ns()
        if now - last > 100_000:
            gaps.append(now - last)
        last = now
    g = np.asarray(gaps, dtype=float) * 1e-3
    return {
        "scheduling": sched,
        "wakeup_late_us": {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                           "max": float(late.max())},
        "lost": {"gaps_over_100us": int(g.size), "longest_ms": float(g.max() * 1e-3) if g.size else 0.0,
                 "share": float(g.sum() * 1e-6 / seconds)},
        "seconds": seconds,
    }
