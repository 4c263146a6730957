"""The rig's I/O nodes: plant_sim in real time and in lock-step, the amplifier driver, the simulated DAQ.

What is checked is what the bench needs of them (issue: "plant_sim advances in
whole periods at a constant cost and survives clock steps"; "the amplifier
driver ... enforces the voltage limit, and drops to 0 V when the last command
is older than its deadline"; "in real time it never waits"), each against an
independent reference: the plant advanced by hand, the rig's limit, wall time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hubbeam_ros.nodes import messages as M
from hubbeam_ros.nodes.amplifier_driver import AmplifierDriver
from hubbeam_ros.nodes.plant_sim import PlantSim
from hubbeam_ros.rig import load_rig
from hubbeam_ros.rig.sim_daq import SimDaq
from hubbeam_ros.rig.standin import make_standin

MS = 1_000_000
STANDIN = "hubbeam_ros.rig.standin:make_standin"


def truth_of(out):
    (msg,) = [m for t, m in out if t == "plant/truth"]
    return M.plant_truth_values(msg)


def test_a_late_command_switches_the_voltage_at_its_arrival_not_at_the_tick():
    node = PlantSim({"plant": STANDIN, "seed": 2, "initial_angle": 0.0})
    ref = make_standin(load_rig().to_dict(), 2)
    ref.reset(0.0)
    node.on_timer(1 * MS)
    # the command arrives 0.4 ms into the period: 0 V for 0.4 ms, then 5 V for 0.6 ms
    node.on_message("amplifier/applied", M.motor_command(1 * MS, 5.0), 1 * MS + 400_000)
    tr = truth_of(node.on_timer(2 * MS))
    ref.advance(0.0, 0.4e-3)
    ref.advance(5.0, 0.6e-3)
    assert tr.stamp_ns == 2 * MS
    assert tr.hub_rate == pytest.approx(ref.hub_rate, rel=1e-12)
    # and it differs from applying it over the whole period (the old tick-quantised behaviour)
    whole = make_standin(load_rig().to_dict(), 2)
    whole.reset(0.0)
    whole.advance(5.0, 1e-3)
    assert abs(tr.hub_rate - whole.hub_rate) > 0.3 * abs(whole.hub_rate)


def test_jittery_late_and_backward_ticks_advance_whole_periods_with_a_monotonic_stamp():
    node = PlantSim({"plant": STANDIN, "seed": 0, "initial_angle": 0.1})
    rng = np.random.default_rng(0)
    stamps = []
    base = 1 * MS
    node.on_timer(base)
    for k in range(1, 301):
        if k == 100:
            base += 3 * MS  # the timer stalls: three periods missed
        if k == 200:
            base -= 50 * MS  # the wall clock steps back (NTP)
        now = base + k * MS + int(rng.uniform(-0.3, 0.3) * MS)  # timer jitter, not accumulating (as rcl timers)
        stamps.append(truth_of(node.on_timer(now)).stamp_ns)
    d = np.diff(stamps)
    assert np.all(d > 0) and np.all(d % MS == 0)  # whole periods, never backwards
    assert node.overruns == 3 and node.clock_jumps == 1
    # constant cost: the plant's step-matrix cache holds a handful of segment lengths, not one per tick
    assert len(node.plant._cache) <= 12


def test_lockstep_waits_for_each_samples_command_and_publishes_the_clock():
    node = PlantSim({"plant": STANDIN, "seed": 0, "lockstep": True, "lockstep_timeout": 0.05})
    out = node.on_timer(0)
    assert [t for t, _ in out] == ["/clock", "plant/truth"] and truth_of(out).stamp_ns == 1 * MS
    assert node.on_timer(10 * MS) == []  # no command yet: it waits (wall time, under the timeout)
    out = node.on_message("amplifier/applied", M.motor_command(1 * MS, 1.0), 11 * MS)
    assert truth_of(out).stamp_ns == 2 * MS and M.time_ns(out[0][1].clock) == 2 * MS
    # a stale command (stamp of another sample) does not advance the clock
    assert node.on_message("amplifier/applied", M.motor_command(1 * MS, 1.0), 12 * MS) == []
    out = node.on_timer(70 * MS)  # no command for 59 ms > 50 ms: go on with the held voltage
    assert truth_of(out).stamp_ns == 3 * MS and node.lockstep_timeouts == 1


def test_amplifier_limits_refuses_non_finite_and_drops_to_zero_after_the_deadline():
    rig = load_rig()
    amp = AmplifierDriver({"command_deadline": 0.02})
    applied = lambda out: [M.motor_command_values(m).voltage for t, m in out if t == "amplifier/applied"]  # noqa: E731
    assert applied(amp.on_message("motor/cmd", M.motor_command(MS, 25.0), MS)) == [rig.v_max]
    assert applied(amp.on_message("motor/cmd", M.motor_command(2 * MS, math.nan), 2 * MS)) == [0.0]
    assert applied(amp.on_message("motor/cmd", M.motor_command(3 * MS, -3.0), 3 * MS)) == [-3.0]
    assert applied(amp.on_timer(20 * MS)) == []  # 17 ms old: within the deadline
    assert applied(amp.on_timer(24 * MS)) == [0.0] and amp.deadline_trips == 1  # 21 ms old: 0 V
    assert applied(amp.on_timer(30 * MS)) == []  # once
    assert applied(amp.on_message("motor/cmd", M.motor_command(31 * MS, 1.0), 31 * MS)) == [1.0]
    assert amp.limited == 1 and amp.refused == 1


class FakeClock:
    def __init__(self):
        self.t = 0

    def __call__(self):
        return self.t


def test_sim_daq_moves_on_without_the_software_and_counts_the_missed_samples():
    rig = load_rig()
    clk = FakeClock()
    daq = SimDaq(rig, make_standin(rig.to_dict(), 0), seed=0, initial_angle=0.0, clock=clk)
    ref = make_standin(rig.to_dict(), 0)
    ref.reset(0.0)
    s = daq.read(7 * MS)
    assert s["counter"] == 0 and s["stamp_ns"] == 7 * MS
    clk.t = 200_000
    daq.write(4.0)  # written 0.2 ms into period 0
    clk.t = 5 * MS + 100  # the next read comes 5 periods later
    s = daq.read(0)
    assert s["counter"] == 5 and daq.missed == 4 and s["stamp_ns"] == 12 * MS
    ref.advance(0.0, 0.2e-3)
    ref.advance(4.0, 0.8e-3)
    for _ in range(4):
        ref.advance(4.0, 1e-3)
    assert s["truth"]["hub_rate"] == pytest.approx(ref.hub_rate, rel=1e-12)
    assert daq.read(0)["counter"] == 5  # a second read within the period: the same sample


def test_amplifier_playout_writes_each_command_at_its_sample_plus_the_latency_whatever_the_arrival_jitter():
    """Issue 7, time designed in: over DDS hops each command arrives 0.5-4.5 ms after its sample, in
    order; with ``playout_latency`` 5 ms every command is written at the first watchdog tick at or after
    stamp + 5 ms, so each acts for exactly one period (a 2 ms pulse stays 2 ms), ticks late by up to
    0.2 ms (timer jitter) included. Reference: the stamps themselves."""
    amp = AmplifierDriver({"playout_latency": 0.005, "watchdog_period": 0.001})
    rng = np.random.default_rng(3)
    arrivals = []
    t_arr = 0
    for k in range(1, 201):
        t_arr = max(t_arr + 1, k * MS + int(rng.uniform(0.5, 4.5) * MS))  # reliable: in order
        arrivals.append((t_arr, k * MS, 0.01 * k))
    ticks = [k * MS + int(rng.uniform(0.0, 0.2) * MS) for k in range(0, 212)]
    events = sorted([(t, 0, s, v) for t, s, v in arrivals] + [(t, 1, 0, 0.0) for t in ticks])
    written = []
    for t, kind, stamp, v in events:
        out = amp.on_message("motor/cmd", M.motor_command(stamp, v), t) if kind == 0 else amp.on_timer(t)
        written += [(t, M.motor_command_values(m)) for topic, m in out if topic == "amplifier/applied"]
    assert amp.late == 0 and amp.superseded == 0
    assert [c.voltage for _, c in written] == [0.01 * k for k in range(1, 201)]  # every command, once, in order
    delays = np.array([t - c.stamp_ns for t, c in written]) / MS
    assert delays.min() >= 5.0 and delays.max() <= 5.2  # the latency, plus at most one tick's jitter
    # a command that comes after its instant is written at once and counted
    out = amp.on_message("motor/cmd", M.motor_command(300 * MS, 7.0), 306 * MS)
    assert [M.motor_command_values(m).voltage for t, m in out if t == "amplifier/applied"] == [7.0] and amp.late == 1


def test_amplifier_playout_needs_a_watchdog_tick_every_sample():
    from hubbeam_ros.parameters import ParameterError

    with pytest.raises(ParameterError, match="watchdog_period"):
        AmplifierDriver({"playout_latency": 0.005, "watchdog_period": 0.005})


def test_supervisor_sends_a_start_request_again_when_the_stage_never_acted_on_it():
    """A start request lost on its way (a transport-model seed lost the very first coarse start, and the
    graph sat in 'coarse' with the hub at rest until the 20 s hand-off fault): the stage's own commands
    still say 'idle' after request_resend, so the same request goes again; once the stage says 'slew',
    no more."""
    from hubbeam_ros.nodes.supervisor import SupervisorNode

    sup = SupervisorNode({"autostart": True, "request_resend": 0.02})
    requests = []

    def sample(k, coarse_mode):
        st = k * MS
        out = []
        for topic, m in (("encoder", M.joint_state(st, 0.3)), ("strain", M.strain_gauges(st, 0.0, 0.0)),
                         ("psd", M.psd_spot(st, math.nan, math.nan, False)),
                         ("coarse/cmd", M.stage_command(st, 0.0, "coarse", coarse_mode)),
                         ("fine/cmd", M.stage_command(st, 0.0, "fine", "idle"))):
            out += sup.on_message(topic, m, st + 100_000)
        requests.extend((k, M.stage_request_values(m)) for t, m in out if t == "pointing/stage_request")

    for k in range(1, 60):
        sample(k, "idle")  # the request never arrived: the coarse stage stays idle
    starts = [(k, r.stage, r.action) for k, r in requests]
    assert starts[0][1:] == ("coarse", "start")
    assert len(starts) == 3 and all(s[1:] == ("coarse", "start") for s in starts)  # first, +20 ms, +40 ms
    assert starts[1][0] - starts[0][0] == 20 and sup.requests_resent == 2
    assert len({r.stamp_ns for _, r in requests}) == 1  # the same request: the slew's time base is kept
    for k in range(60, 120):
        sample(k, "slew")  # acted on
    assert len(requests) == 3
