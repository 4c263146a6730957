"""Benchmark: simulation speed of the plant models, as a ratio to real time.

Prints, for 60 s of rig time at 1 kHz under a pulse-rich command, the CPU
time and the real-time ratio (rig seconds per CPU second) for the nominal
model, the stick-slip spring model, and the stand-in (5 modes, LuGre, exact
line of sight). Run: ``make bench`` or ``python bench/sim_speed.py``.
"""

from __future__ import annotations

import time

import numpy as np

from hubbeam_ros.rig import HubBeamModel, HubBeamPlant, friction_from_spec, load_rig, load_rig_dict, make_standin, simulate


def command(n: int, dt: float) -> np.ndarray:
    t = np.arange(n) * dt
    v = 0.8 * np.sign(np.sin(2 * np.pi * t / 7.0)) * (np.sin(2 * np.pi * t / 7.0) ** 2 > 0.5)
    v[(t % 10) < 0.005] += 4.0  # short pulses: break-away, stick, ringing
    return v


def main() -> None:
    rig = load_rig()
    T = 60.0
    n = int(T / rig.dt)
    v = command(n, rig.dt)
    m2 = HubBeamModel(rig, 2)
    cases = {
        "nominal (2 modes, sliding law)": HubBeamPlant(rig, model=m2),
        "stick-slip spring (2 modes, exact events)": HubBeamPlant(rig, model=m2, friction=friction_from_spec({"law": "spring"}, rig, m2.J_total)),
        "stand-in (5 modes, LuGre, exact LOS)": make_standin(load_rig_dict(), 0),
    }
    print(f"{'model':45s} {'CPU s for 60 s':>15s} {'x real time':>12s}  events")
    for name, plant in cases.items():
        simulate(plant, v[:100], rig.dt, hub_angle=0.0)  # warm caches
        t0 = time.process_time()
        simulate(plant, v, rig.dt, hub_angle=0.0)
        cpu = time.process_time() - t0
        print(f"{name:45s} {cpu:15.3f} {T / cpu:12.1f}  {getattr(plant, 'events', 0)}")


if __name__ == "__main__":
    main()
