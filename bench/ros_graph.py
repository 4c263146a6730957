"""The graph on real ROS 2 (rclpy + Cyclone DDS), wall-clock real time: the acceptance runs of issue 7.

    python bench/ros_graph.py [--runs rig,bench,nodes,lockstep] [--duration 40] [--out bags/ros-bench]

Needs ROS sourced and the workspace built (`make ros-ws`, then the
environment `make ros-shell` prints). Each run is one `make ros-demo`
(hubbeam_ros.runtime.ros_demo): the launch in its own process group, an
observer node, the summary scored on the stand-in's true spot. It prints one
row per run and, for the lock-step run, the `hubbeam sim` summary of the same
seed and angle beside it.

Real time is measured here, so the figures depend on the machine's load:
run it on an otherwise idle machine (the script says how busy the machine
was before each run: the 1-minute load average).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

RUNS = {
    # name: (graph, layout, [(seed, initial_angle), ...])
    "rig": ("sim", "rig", [(0, 0.3), (1, -0.25), (2, 0.45)]),
    "bench": ("bench", "rig", [(0, 0.3), (1, -0.25), (2, 0.45)]),
    "nodes": ("sim", "nodes", [(0, 0.3)]),
    "lockstep": ("sim", "lockstep", [(0, 0.3)]),
}


def fmt(v, scale=1.0, unit=""):
    if v is None:
        return "-"
    if isinstance(v, (int, float)):
        return f"{v * scale:.3g}{unit}"
    return str(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", default="rig,bench,nodes,lockstep")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--lockstep-duration", type=float, default=12.0)
    ap.add_argument("--out", default="bags/ros-bench")
    a = ap.parse_args()
    try:
        import rclpy  # noqa: F401
        import hubbeam_msgs  # noqa: F401
    except ImportError as exc:
        print(f"bench/ros_graph.py: needs ROS 2 and the workspace sourced ({exc}); run it from `make ros-demo`'s "
              "environment (see `make ros-shell`)", file=sys.stderr)
        return 0
    rows = []
    for name in a.runs.split(","):
        graph, layout, cases = RUNS[name]
        for seed, angle in cases:
            dur = a.lockstep_duration if layout == "lockstep" else a.duration
            out = Path(a.out) / f"{name}_s{seed}_a{angle:+.2f}"
            load = os.getloadavg()[0]
            cmd = [sys.executable, "-m", "hubbeam_ros.runtime.ros_demo", "--graph", graph, "--layout", layout,
                   "--seed", str(seed), "--initial-angle", str(angle), "--duration", str(dur), "--out", str(out)]
            print(f"== {name}: seed {seed}, {angle:+.2f} rad, {dur:g} s (load {load:.1f}) ...", file=sys.stderr, flush=True)
            rc = subprocess.run(cmd).returncode
            try:
                s = json.loads((out / "summary.json").read_text())
            except FileNotFoundError:
                rows.append((name, seed, angle, load, None, rc))
                continue
            rows.append((name, seed, angle, load, s, rc))
            if layout == "lockstep":
                emb = out / "embedded.json"
                subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "sim", "--seed", str(seed), "--initial-angle",
                                str(angle), "--duration", str(s["duration_s"]), "--json", str(emb)],
                               stdout=subprocess.DEVNULL)
                if emb.exists():
                    rows.append(("hubbeam sim", seed, angle, None, json.loads(emb.read_text()), 0))
    print("\n| run | seed | angle | load | captured_at | in_spec_at | hold RMS / max | final | x real time | "
          "sample->amplifier p50 / p99 | truth lost | overruns | CPU (cores) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, seed, angle, load, s, rc in rows:
        if s is None:
            print(f"| {name} | {seed} | {angle:+.2f} | {fmt(load)} | run failed (exit {rc}) |")
            continue
        lat = s.get("latency_ms", {}).get("sample_to_amplifier", {})
        smp = s.get("samples", {})
        over = smp.get("rig_host_overruns") if smp.get("rig_host_overruns") is not None else smp.get("plant_overruns")
        print(f"| {name} | {seed} | {angle:+.2f} | {fmt(load)} | {fmt(s.get('captured_at'))} | {fmt(s.get('in_spec_at'))} | "
              f"{fmt(s.get('hold_rms_m'), 1e6)} / {fmt(s.get('hold_max_m'), 1e6)} um | {s.get('final_phase')} | "
              f"{fmt(s.get('realtime_ratio'))} | {fmt(lat.get('p50'))} / {fmt(lat.get('p99'))} ms | "
              f"{fmt(smp.get('truth_missing_at_observer'))} | {fmt(over)} | {fmt(s.get('cpu_total_cores'))} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
