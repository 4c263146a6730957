"""Can this PC keep a 1 kHz loop at all? A small cyclictest, before blaming the graph.

    python bench/machine_jitter.py [--seconds 3] [--priority 50]

Two measurements of the machine itself, no ROS and no graph:

* **timer wake-up**: a thread sleeps 0.5 ms, again and again; how late it wakes
  (what the rig host's loop does every sample);
* **lost time**: a thread spins reading the monotonic clock; every gap between
  two reads longer than 100 us is time the thread did not get (another task,
  an interrupt, or the hypervisor holding the virtual CPU): the count, the
  longest, and their sum as a share of the run.

Both run under SCHED_FIFO at ``--priority`` when allowed (as the rig host's
loop does), else at normal priority (said in the output). On a lab PC with a
PREEMPT_RT or lowlatency kernel the wake-up p99 is tens of microseconds and
the lost time near zero; ``rt-tests``' ``cyclictest`` is the standard tool
for the same question. A loop whose sample is 1 ms cannot be kept on a
machine that loses whole milliseconds, whatever runs in it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hubbeam_ros.realtime import machine_jitter  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--priority", type=int, default=50, help="SCHED_FIFO priority (0: normal scheduling)")
    ap.add_argument("--json", help="also write the figures here")
    a = ap.parse_args(argv)
    r = machine_jitter(a.seconds, a.priority)
    w, lost = r["wakeup_late_us"], r["lost"]
    print(f"scheduling: {r['scheduling']}")
    print(f"0.5 ms sleep wakes late by p50 {w['p50']:.0f} us, p99 {w['p99']:.0f} us, max {w['max']:.0f} us")
    print(f"spinning {a.seconds:g} s: {lost['gaps_over_100us']} gaps over 100 us, the longest {lost['longest_ms']:.2f} ms, "
          f"{100 * lost['share']:.1f} % of the time lost")
    if a.json:
        Path(a.json).write_text(json.dumps(r, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
