"""Wait until topics have their subscribers: ``python -m hubbeam_ros.runtime.graph_ready TOPIC:COUNT ...``.

``play.launch.py`` starts ``ros2 bag play`` only once this exits: every node it
launched has created its subscriptions (a node does so after its controller is
designed, which takes seconds on a busy 2-core PC) and the recorder has
subscribed, so that no sample of the bag is played to nobody. Exits 0 when
every ``TOPIC`` has at least ``COUNT`` subscriptions, 1 after ``--timeout``
seconds with what was missing.
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="graph_ready", description=__doc__.split("\n\n")[0])
    ap.add_argument("wants", nargs="+", metavar="TOPIC:COUNT")
    ap.add_argument("--timeout", type=float, default=120.0, help="s of wall time to wait (default 120)")
    a = ap.parse_args(argv)
    wants = {}
    for w in a.wants:
        topic, _, n = w.rpartition(":")
        if not topic or not n.isdigit():
            ap.error(f"{w!r}: want TOPIC:COUNT, e.g. /hubbeam/encoder:3")
        wants[topic] = int(n)
    import rclpy

    rclpy.init(args=None)
    node = rclpy.create_node("hubbeam_graph_ready")
    end = time.monotonic() + a.timeout
    try:
        while True:
            have = {t: node.count_subscribers(t) for t in wants}
            short = {t: f"{have[t]}/{n}" for t, n in wants.items() if have[t] < n}
            if not short:
                print("graph_ready: " + ", ".join(f"{t} {have[t]}" for t in wants), flush=True)
                return 0
            if time.monotonic() > end:
                print(f"graph_ready: after {a.timeout:.0f} s still waiting for subscribers: "
                      + ", ".join(f"{t} {s}" for t, s in short.items()), file=sys.stderr, flush=True)
                return 1
            time.sleep(0.2)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
