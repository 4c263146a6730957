"""hubbeam_ros.realtime: the scheduling request and the machine's own jitter figures."""

from __future__ import annotations

import os

from hubbeam_ros.realtime import machine_jitter, set_realtime


def test_priority_zero_leaves_normal_scheduling_and_says_so():
    assert set_realtime(0).startswith("normal")


def test_the_jitter_probe_measures_on_its_own_thread_and_gives_sane_figures():
    before = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
    r = machine_jitter(0.2, 50)
    if before is not None:  # the caller's thread keeps its class, whatever the probe got
        assert os.sched_getscheduler(0) == before
    w, lost = r["wakeup_late_us"], r["lost"]
    # time.sleep never returns early: lateness is >= 0 (1 us of clock-read slack), ordered, finite
    assert -1.0 <= w["p50"] <= w["p99"] <= w["max"] < 1e6
    assert 0.0 <= lost["share"] <= 1.0 and lost["gaps_over_100us"] >= 0
    assert r["scheduling"].startswith(("fifo", "normal"))
