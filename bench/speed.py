"""Benchmark: the speed targets of issue 9, side by side in one run (ratios, not timed tests).

Prints one table:

- the whole graph (``hubbeam sim``: embedded runtime, every topic recorded): rig s per CPU s;
- the ROS-free closed-loop runner (``run_closed_loop``, the same stages and supervisor logic);
- ``hubbeam replay`` of one node (``fine_controller``, the heaviest) over a 60 s bag;
- ``hubbeam sim`` start-up: wall time from a fresh interpreter to the first sample (imports,
  parameter files, controller designs), median of 3;
- the plant (the stand-in: 5 modes, LuGre, exact line of sight): CPU per step at a fixed 1 ms
  step and at 1 ms +- 0.2 ms (a real timer's jitter), and their ratio.

Run: ``python bench/speed.py [--duration S]`` (default 20 s of rig time per ratio), or ``make bench``.
The targets (issue 9): graph >= 25 x, runner >= 50 x, replay >= 100 x, start-up <= 1 s,
jittered plant step / fixed step ~ 1.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGETS = {"graph": 25.0, "runner": 50.0, "replay": 100.0, "startup": 1.0, "plant": 1.5}


def graph_ratio(duration: float, out: Path) -> tuple[float, float]:
    from hubbeam_ros.runtime.sim import run_sim

    res = run_sim(seed=0, duration=duration, out=out, overwrite=True)
    return duration / res.cpu_s, res.cpu_s


def runner_ratio(duration: float) -> tuple[float, float]:
    from hubbeam_ros.control.closed_loop import run_closed_loop
    from hubbeam_ros.rig import load_rig, load_rig_dict, make_standin

    rig = load_rig()
    plant = make_standin(load_rig_dict(), 0)
    c0 = time.process_time()
    run_closed_loop(plant, rig, seed=0, duration=duration, initial_angle=0.3, record=False)
    cpu = time.process_time() - c0
    return duration / cpu, cpu


def replay_ratio(bag: Path, seconds: float) -> tuple[float, float]:
    from hubbeam_ros.runtime.replay import replay

    c0 = time.process_time()
    replay(bag, "fine_controller")
    cpu = time.process_time() - c0
    return seconds / cpu, cpu


_STARTUP = r"""
import time
t0 = time.perf_counter()
from hubbeam_ros.runtime.sim import run_sim
run_sim(seed=0, duration=0.001)
print(time.perf_counter() - t0)
"""


def startup_s() -> list[float]:
    out = []
    for _ in range(3):
        w0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-c", _STARTUP], capture_output=True, text=True, check=True)
        out.append(time.perf_counter() - w0)  # interpreter start included, as a user's command pays it
        float(p.stdout.strip())
    return out


def plant_step_us(n: int = 20000) -> tuple[float, float]:
    from hubbeam_ros.rig import load_rig_dict, make_standin

    rng = np.random.default_rng(1)
    v = 0.5 * np.sin(np.arange(n) * 2e-3)
    costs = []
    for dts in (np.full(n, 1e-3), 1e-3 + rng.uniform(-2e-4, 2e-4, n)):
        plant = make_standin(load_rig_dict(), 0)
        plant.reset(0.3)
        for k in range(200):  # warm the caches of the fixed step
            plant.advance(v[k], 1e-3)
        c0 = time.process_time()
        for k in range(n):
            plant.advance(v[k], dts[k])
            plant.outputs()
        costs.append((time.process_time() - c0) / n * 1e6)
    return costs[0], costs[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="rig seconds per ratio (default 20)")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        g, gcpu = graph_ratio(a.duration, Path(tmp) / "graph")
        rows.append(("whole graph, every topic recorded", f"{g:.1f} x real time", f">= {TARGETS['graph']:.0f} x",
                     g >= TARGETS["graph"], f"{a.duration:.0f} s in {gcpu:.1f} s CPU"))
        r, rcpu = runner_ratio(a.duration)
        rows.append(("ROS-free closed-loop runner", f"{r:.1f} x real time", f">= {TARGETS['runner']:.0f} x",
                     r >= TARGETS["runner"], f"{a.duration:.0f} s in {rcpu:.1f} s CPU"))
        from hubbeam_ros.runtime.sim import run_sim

        bag = Path(tmp) / "bag60"
        run_sim(seed=0, duration=60.0, out=bag)
        p, pcpu = replay_ratio(bag, 60.0)
        rows.append(("hubbeam replay fine_controller, 60 s bag", f"{p:.1f} x real time", f">= {TARGETS['replay']:.0f} x",
                     p >= TARGETS["replay"], f"60 s in {pcpu:.2f} s CPU"))
    st = startup_s()
    m = statistics.median(st)
    rows.append(("hubbeam sim start-up to the first sample", f"{m:.2f} s", f"<= {TARGETS['startup']:.0f} s",
                 m <= TARGETS["startup"], "runs " + ", ".join(f"{x:.2f}" for x in st) + " s (fresh interpreter)"))
    fixed, jit = plant_step_us()
    rows.append(("plant step, 1 ms +- 0.2 ms vs fixed 1 ms", f"{jit / fixed:.2f} x", f"<= {TARGETS['plant']} x",
                 jit / fixed <= TARGETS["plant"], f"{fixed:.1f} vs {jit:.1f} us per step"))
    print("| measure | measured | target | met | detail |")
    print("| --- | --- | --- | --- | --- |")
    for name, val, tgt, ok, det in rows:
        print(f"| {name} | {val} | {tgt} | {'yes' if ok else 'no'} | {det} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
