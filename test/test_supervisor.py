"""The supervisor's state machine on synthetic readings (no plant: exact, fast).

Checked: autostart and point(); the hand-off's hysteresis (the spot well
inside the range, the hub at rest and the beams quiet for a number of
consecutive samples, and the coarse slew over); bumpless transfer (the
command is held over the transition sample and the fine stage is started from
it: no jump beyond one DAC step); the spot lost -> COARSE; FINE <-> HOLD on
the fine bound; faults (non-finite commands and readings, strain and travel
limits, sensor timeouts) with 0 V out, and reset; the command saturated and
on the DAC's levels; the identification experiment (excite): when it is
accepted, its probe on the holding command, its moves and bisections, its
end back at the original target, and its aborts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hubbeam_ros.control.supervisor import PARAMS, Phase, StageRequest, Supervisor
from hubbeam_ros.parameters import node_defaults
from hubbeam_ros.rig import load_rig


class Feed:
    """Steps a supervisor at 1 kHz with readings that default to a quiet rig, spot at x."""

    def __init__(self, sup: Supervisor, rig) -> None:
        self.sup, self.rig, self.k = sup, rig, 0
        self.requests: list[StageRequest] = []

    def __call__(self, n=1, *, x=0.0, valid=True, hub=0.0, sa=0.0, sb=0.0, coarse=0.3, fine=0.0, **kw):
        u = None
        for _ in range(n):
            t = self.k * self.rig.dt
            u = self.sup.step(t, psd_valid=valid, psd_x=(x if valid else None), hub_angle=hub, strain_a=sa,
                              strain_b=sb, coarse_cmd=coarse, fine_cmd=fine, **kw)
            self.requests += self.sup.take_requests()
            self.k += 1
        return u


def _to_fine(rig, params=None):
    sup = Supervisor(rig, params)
    f = Feed(sup, rig)
    f(1, valid=False)  # autostart
    f(sup.params["handoff_samples"], x=1e-3)
    assert sup.phase is Phase.FINE
    return sup, f


def test_parameter_file_and_phase_names():
    vals = node_defaults("supervisor", PARAMS, subset=True)
    assert set(vals) == {p.name for p in PARAMS}
    assert [p.value for p in Phase] == ["idle", "coarse", "fine", "hold", "brake", "fault", "excite"]
    assert str(Phase.HOLD) == "hold" and Phase.FINE == "fine"


def test_autostart_enters_coarse_and_requests_a_coarse_start(rig):
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    u = f(1, valid=False, hub=0.4)
    assert sup.phase is Phase.COARSE and sup.active == "coarse"
    assert u == 0.0  # the coarse stage drives from the next sample
    (rq,) = f.requests
    assert (rq.action, rq.stage) == ("start", "coarse")
    assert rq.hub_angle == 0.4 and rq.target_angle == pytest.approx(sup.target_x / rig.D)
    assert f(1, valid=False, coarse=0.5) == pytest.approx(0.5, abs=rig.dac_lsb)
    assert sup.transitions[0][1:3] == (Phase.IDLE, Phase.COARSE)


def test_without_autostart_idle_until_point(rig):
    sup = Supervisor(rig, {"autostart": False})
    f = Feed(sup, rig)
    assert f(10, valid=False) == 0.0 and sup.phase is Phase.IDLE
    ok, msg = sup.point(0.02)  # outside the PSD range
    assert not ok and "within" in msg
    ok, _ = sup.point(0.003)
    assert ok
    f(1, valid=False)
    assert sup.phase is Phase.COARSE and f.requests[-1].target_angle == pytest.approx(0.003 / rig.D)


def test_handoff_hysteresis_and_quiet_rig(rig):
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    n = sup.params["handoff_samples"]
    edge = rig.capture_radius - sup.params["handoff_margin"]
    f(1, valid=False)
    # in range but outside the hand-off circle: no hand-off however long
    f(3 * n, x=edge + 0.5e-3)
    assert sup.phase is Phase.COARSE
    # inside, but one sample short; then one invalid sample restarts the count
    f(n - 1, x=edge - 0.5e-3)
    assert sup.phase is Phase.COARSE
    f(1, valid=False)
    f(n - 1, x=1e-3)
    assert sup.phase is Phase.COARSE
    # the hub still moving (encoder ramps over 2x the allowed span): no hand-off
    span = sup.params["handoff_max_hub_motion"]
    f(1, valid=False)
    for k in range(n):
        f(1, x=1e-3, hub=k * 2 * span / n)
    assert sup.phase is Phase.COARSE
    # the beams ringing above the quiet level: no hand-off
    f(n, x=1e-3, sa=2 * sup.params["handoff_max_strain"])
    assert sup.phase is Phase.COARSE
    # the coarse slew not over: no hand-off; once over: hand-off after n samples
    f(2 * n, x=1e-3, coarse_done=False)
    assert sup.phase is Phase.COARSE
    f(n - 1, x=1e-3, coarse_done=True)
    assert sup.phase is Phase.COARSE
    f(1, x=1e-3, coarse_done=True)
    assert sup.phase is Phase.FINE and sup.active == "fine"
    assert sup.handover_at == pytest.approx((f.k - 1) * rig.dt)


def test_bumpless_transfer_to_a_fine_stage_that_starts_from_the_applied_command(rig):
    """Command continuity across the hand-over: at most one DAC step of jump.

    The coarse stage holds 0.3137 V when the hand-off fires. The transition
    sample repeats the last applied command; the fine start request carries
    it; a fine stage that starts from it (returns it) continues seamlessly.
    """
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    f(1, valid=False)
    n = sup.params["handoff_samples"]
    us = [f(1, x=1e-3, coarse=0.3137) for _ in range(n - 1)]
    # the last qualifying sample, without taking the requests: the pending fine start is visible
    t = f.k * rig.dt
    us.append(sup.step(t, psd_valid=True, psd_x=1e-3, hub_angle=0.0, strain_a=0.0, strain_b=0.0, coarse_cmd=0.3137, fine_cmd=0.0))
    f.k += 1
    assert sup.phase is Phase.FINE
    rq = sup.fine_start_request
    assert rq is not None and rq.stage == "fine" and rq.action == "start" and rq.t == t
    f.requests += sup.take_requests()
    assert sup.fine_start_request is None
    assert rq.u_applied == us[-2] == us[-1]  # held over the transition sample
    assert abs(us[-1] - 0.3137) <= rig.dac_lsb / 2  # on a DAC level
    nxt = [f(1, x=1e-3, coarse=0.9, fine=rq.u_applied) for _ in range(5)]  # the fine stage starts from it
    assert max(abs(np.diff([us[-1]] + nxt))) <= rig.dac_lsb
    starts = [r for r in f.requests if r.action == "start"]
    stops = [r for r in f.requests if r.action == "stop"]
    assert [r.stage for r in starts] == ["coarse", "fine"] and [r.stage for r in stops] == ["coarse"]


def test_spot_lost_falls_back_to_coarse(rig):
    sup, f = _to_fine(rig)
    m = sup.params["lost_samples"]
    f(m - 1, valid=False, hub=0.01)
    assert sup.phase is Phase.FINE  # hysteresis: a few missing readings are tolerated
    f(1, x=0.0)
    f(m - 1, valid=False, hub=0.01)
    assert sup.phase is Phase.FINE
    f(1, valid=False, hub=0.01)
    assert sup.phase is Phase.COARSE and sup.active == "coarse"
    rq = f.requests[-1]
    assert (rq.action, rq.stage, rq.hub_angle) == ("start", "coarse", 0.01)
    assert any(r.action == "stop" and r.stage == "fine" for r in f.requests)


def test_point_in_fine_or_hold_restarts_the_fine_stage_with_the_new_target(rig):
    sup, f = _to_fine(rig)
    u_before = f(1, x=1e-3, fine=0.2)
    n_req = len(f.requests)
    ok, _ = sup.point(2e-3)
    assert ok
    u = f(1, x=1e-3, fine=0.4)  # the restart sample (the next step) holds the command
    assert sup.phase is Phase.FINE and u == u_before
    assert f(1, x=1e-3, fine=0.4) == pytest.approx(0.4, abs=rig.dac_lsb)
    new = f.requests[n_req:]
    assert [(r.action, r.stage) for r in new] == [("start", "fine")]
    assert new[0].target_x == 2e-3 and new[0].u_applied == u_before
    # with the spot off the PSD, point() goes back to the coarse stage
    sup.point(-1e-3)
    f(1, valid=False)
    assert sup.phase is Phase.COARSE and f.requests[-1].target_angle == pytest.approx(-1e-3 / rig.D)


def test_fine_fallback_hands_back_to_coarse(rig):
    sup, f = _to_fine(rig)
    f(1, x=0.0, fine_fallback=True)
    assert sup.phase is Phase.COARSE


def test_fine_to_hold_and_back(rig):
    sup, f = _to_fine(rig)
    settle = sup.params["hold_settle_time"]
    inside = 0.5 * rig.fine_bound
    f(int(round(settle / rig.dt)), x=inside)  # the first inside sample starts the clock
    assert sup.phase is Phase.FINE
    f(1, x=inside)
    assert sup.phase is Phase.HOLD and sup.status()["in_spec"]
    # the fine stage keeps driving in HOLD: no stage requests at FINE <-> HOLD
    n_req = len(f.requests)
    assert f(1, x=inside, fine=0.25) == pytest.approx(0.25, abs=rig.dac_lsb)
    out = 2 * rig.fine_bound
    f(sup.params["hold_exit_samples"] - 1, x=out)
    assert sup.phase is Phase.HOLD and not sup.status()["in_spec"]
    f(1, x=out)
    assert sup.phase is Phase.FINE
    assert len(f.requests) == n_req


def test_a_non_finite_reading_is_no_reading_and_the_silence_rules_decide(rig):
    """One policy per input (issue 8): a NaN encoder or gauge reading is a lost reading. One of them is
    ridden through; the encoder NaN for longer than sensor_timeout is a silent encoder (FAULT, 0 V);
    the gauges NaN that long brake the hub (BRAKE)."""
    n = int(round(Supervisor(rig).params["sensor_timeout"] / rig.dt)) + 2
    for bad, phase, word in (({"hub": float("nan")}, Phase.FAULT, "encoder"), ({"sa": float("inf")}, Phase.BRAKE, "strain")):
        sup = Supervisor(rig)
        f = Feed(sup, rig)
        f(5, valid=False)
        f(1, valid=False, coarse=0.5, **bad)
        assert sup.phase is Phase.COARSE  # one reading: ridden through
        f(n, valid=False, coarse=0.5, **bad)
        assert sup.phase is phase and word in sup.transitions[-1][3]
        assert sup.nonfinite["encoder" if "hub" in bad else "strain"] == n + 1


def test_strain_beyond_its_limit_brakes_the_hub_to_rest_instead_of_letting_it_coast(rig):
    """A knock that bends the beams beyond fault_strain: the hub is braked on the encoder (it used to be a
    fault at 0 V, the hub coasting away)."""
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    f(5, valid=False)
    f(1, valid=False, coarse=0.5, sb=1.9e-4)
    assert sup.phase is Phase.BRAKE and "beyond the limit" in sup.transitions[-1][3]
    assert sup.strain_limit_brakes == 1


@pytest.mark.parametrize("bad", [
    {"coarse": float("nan")},
    {"hub": 0.9},
])
def test_faults_give_zero_volts_until_reset(rig, bad):
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    f(5, valid=False)
    assert f(1, valid=False, coarse=0.5) != 0.0
    u = f(1, valid=False, **{**{"coarse": 0.5}, **bad})
    assert sup.phase is Phase.FAULT and u == 0.0
    assert sup.status()["fault_reason"]
    assert f(10, valid=False, coarse=0.5) == 0.0
    assert not sup.point(0.0)[0]
    ok, _ = sup.reset_fault()
    assert ok and sup.phase is Phase.IDLE
    assert not sup.reset_fault()[0]
    assert f(3, valid=False, coarse=0.5) == 0.0  # IDLE: no autostart after a reset


def test_fault_on_non_finite_fine_command_and_sensor_timeout(rig):
    sup, f = _to_fine(rig)
    assert f(1, x=0.0, fine=float("nan")) == 0.0 and sup.phase is Phase.FAULT
    sup2 = Supervisor(rig)
    f2 = Feed(sup2, rig)
    f2(3, valid=False)
    limit = sup2.params["sensor_timeout"]
    n = int(round(limit / rig.dt))
    f2(n, valid=False, hub=None)  # encoder silent, exactly the timeout
    assert sup2.phase is Phase.COARSE
    f2(1, valid=False, hub=None)
    assert sup2.phase is Phase.FAULT and "encoder" in sup2.status()["fault_reason"]


def test_stop_and_command_limits(rig):
    sup = Supervisor(rig)
    f = Feed(sup, rig)
    f(1, valid=False)
    u = f(1, valid=False, coarse=25.0)
    assert rig.v_max - rig.dac_lsb - 1e-12 <= u <= rig.v_max  # saturated: the DAC's top level
    u = f(1, valid=False, coarse=-0.123456)
    assert abs(u / rig.dac_lsb - round(u / rig.dac_lsb)) < 1e-9  # on a DAC level
    ok, _ = sup.stop()
    assert ok
    assert f(1, valid=False, coarse=0.5) == 0.0 and sup.phase is Phase.IDLE
    st = sup.status()
    assert {"phase", "detail", "time_in_phase", "in_spec"} <= set(st) and st["phase"] == "idle"
    assert all(len(tr) == 4 for tr in sup.transitions)


def test_on_request_callback(rig):
    got = []
    sup = Supervisor(rig, on_request=got.append)
    Feed(sup, rig)(1, valid=False)
    assert got and got[0].stage == "coarse" and math.isfinite(got[0].t)


def test_a_loop_that_cannot_keep_its_rate_brakes_the_hub_to_rest_then_faults():
    """Fewer than 70 % of the samples (here one in three) -> BRAKE: the command opposes the hub rate
    measured by the encoder, never exceeds brake_max_voltage, and once the hub is at rest -> FAULT, 0 V."""
    from hubbeam_ros.control.supervisor import Phase, Supervisor
    from hubbeam_ros.rig import load_rig

    rig = load_rig()
    sup = Supervisor(rig, {"autostart": True})
    t, theta, omega = 0.0, 0.0, 0.3  # the hub turning at 0.3 rad/s
    cmds = []
    for k in range(6000):
        dt = 1e-3 if k < 1000 else 3e-3  # the loop falls to 333 Hz after 1 s
        t += dt
        u = sup.step(t, psd_valid=False, psd_x=None, hub_angle=theta, strain_a=0.0, strain_b=0.0,
                     coarse_cmd=1.0, fine_cmd=0.0)
        cmds.append((sup.phase, u))
        if sup.phase is Phase.BRAKE:  # a crude hub: the brake's torque decelerates it
            omega += dt * 0.2 * (u - 0.8 * omega) / 0.545
        theta += omega * dt
        if sup.phase is Phase.FAULT:
            break
    phases = [p for p, _ in cmds]
    assert phases[999] is Phase.COARSE and Phase.BRAKE in phases
    braking = [u for p, u in cmds if p is Phase.BRAKE]
    assert braking[0] < -0.3 and max(abs(u) for u in braking) <= 3.0 + 1e-9  # opposes +0.3 rad/s, bounded
    assert sup.phase is Phase.FAULT and cmds[-1][1] == 0.0 and abs(omega) < 0.002
    assert "rest" in sup.status()["fault_reason"]


def test_a_lost_first_encoder_reading_defers_the_coarse_start_instead_of_starting_from_nan():
    """The transport sweep found it: the first released sample had its encoder reading lost, and the
    coarse start request carried hub_angle NaN. The start waits for a sample with the hub angle."""
    from hubbeam_ros.control.supervisor import Phase, Supervisor
    from hubbeam_ros.rig import load_rig

    sup = Supervisor(load_rig(), {"autostart": True})
    sup.step(0.001, psd_valid=False, psd_x=None, hub_angle=None, strain_a=0.0, strain_b=0.0, coarse_cmd=0.0, fine_cmd=0.0)
    assert sup.phase is Phase.IDLE and sup.take_requests() == []
    sup.step(0.002, psd_valid=False, psd_x=None, hub_angle=0.3, strain_a=0.0, strain_b=0.0, coarse_cmd=0.0, fine_cmd=0.0)
    (rq,) = sup.take_requests()
    assert sup.phase is Phase.COARSE and rq.action == "start" and rq.hub_angle == 0.3


def test_every_input_late_together_is_a_slow_loop_to_brake_not_a_silent_sensor_to_fault():
    """At 40 Hz every sample is 25 ms after the last, beyond sensor_timeout (20 ms): the loop is slow,
    so the supervisor brakes (encoder rate feedback) instead of faulting to a coasting 0 V; the encoder
    silent while the others keep the rate is still a fault (the gauges silent: a brake, tests below)."""
    from hubbeam_ros.control.supervisor import Phase, Supervisor
    from hubbeam_ros.rig import load_rig

    rig = load_rig()
    sup = Supervisor(rig, {"autostart": True})
    t, theta = 0.0, 0.0
    for k in range(40):  # 1 s at 40 Hz, the hub turning at 0.1 rad/s
        t += 0.025
        theta += 0.1 * 0.025
        u = sup.step(t, psd_valid=False, psd_x=None, hub_angle=theta, strain_a=0.0, strain_b=0.0,
                     coarse_cmd=1.0, fine_cmd=0.0)
    assert sup.phase is Phase.BRAKE and u < 0.0
    sup2 = Supervisor(rig, {"autostart": True})
    for k in range(1, 200):  # 1 kHz, but the encoder falls silent after 50 ms
        sup2.step(k * 1e-3, psd_valid=False, psd_x=None, hub_angle=0.0 if k < 50 else None,
                  strain_a=0.0, strain_b=0.0, coarse_cmd=0.0, fine_cmd=0.0)
    assert sup2.phase is Phase.FAULT and "encoder" in sup2.status()["fault_reason"]


def test_a_psd_reading_in_range_without_a_position_is_a_lost_reading_as_for_the_fine_stage(rig):
    # one policy per input (issue 8): the fine stage treats such a sample as a dropout; so does the
    # supervisor: counted, ridden through, and only lost_samples in a row leave fine pointing
    sup, f = _to_fine(rig)
    settle = sup.params["hold_settle_time"]
    inside = 0.5 * rig.fine_bound
    f(int(round(settle / rig.dt)) + 1, x=inside)
    assert sup.phase is Phase.HOLD
    u = f(1, x=float("nan"), fine=0.1)  # in_range true, x NaN
    assert sup.phase is Phase.HOLD and u == pytest.approx(0.1, abs=rig.dac_lsb)
    assert sup.psd_invalid == 1 and not sup.status()["fault_reason"]
    m = sup.params["lost_samples"]
    f(m, x=float("nan"), hub=0.002)
    assert sup.phase is Phase.COARSE  # sustained: the spot is lost, back to coarse, not a fault
    assert sup.psd_invalid == 1 + m


def _slow_then(sup, rig, *, slow_from, slow_until, steps, theta0=0.0, omega0=0.3):
    """Step ``sup`` with a crude hub; the loop runs at 333 Hz between the two times, else 1 kHz."""
    t, theta, omega = 0.0, theta0, omega0
    log = []
    for _ in range(steps):
        dt = 3e-3 if slow_from <= t < slow_until else 1e-3
        t += dt
        u = sup.step(t, psd_valid=False, psd_x=None, hub_angle=theta, strain_a=0.0, strain_b=0.0,
                     coarse_cmd=0.0, fine_cmd=0.0)
        log.append((t, sup.phase, u))
        if sup.phase is Phase.BRAKE:
            omega += dt * 0.2 * (u - 0.8 * omega) / 0.545
        theta += omega * dt
        if sup.phase is Phase.FAULT:
            break
    return log, omega


def test_after_a_brake_the_pointing_resumes_by_itself_once_the_loop_keeps_its_rate_again(rig):
    sup = Supervisor(rig, {"autostart": True})
    log, omega = _slow_then(sup, rig, slow_from=1.0, slow_until=2.0, steps=9000)
    phases = [p for _, p, _ in log]
    i_brake = phases.index(Phase.BRAKE)
    i_back = next(i for i in range(i_brake, len(phases)) if phases[i] is Phase.COARSE)
    t_back = log[i_back][0]
    assert t_back >= 2.0 + sup.params["loop_window"] - 1e-9  # not before a whole healthy window
    assert sup.recoveries == 1 and Phase.FAULT not in phases and abs(omega) < 0.002
    starts = [r for r in sup.take_requests() if r.action == "start" and r.stage == "coarse"]
    assert starts and starts[-1].t == pytest.approx(t_back)  # a coarse slew from rest, as point() starts one
    assert "pointing again" in [tr[3] for tr in sup.transitions][-1]


def test_recoveries_are_bounded_and_a_loop_that_stays_slow_still_ends_in_fault(rig):
    sup = Supervisor(rig, {"autostart": True, "loop_recoveries": 0})
    log, _ = _slow_then(sup, rig, slow_from=1.0, slow_until=2.0, steps=9000)
    assert log[-1][1] is Phase.FAULT and log[-1][2] == 0.0 and sup.recoveries == 0  # 0: every brake faults
    sup = Supervisor(rig, {"autostart": True, "loop_recover_timeout": 2.0})
    log, _ = _slow_then(sup, rig, slow_from=1.0, slow_until=1e9, steps=9000)
    t_fault = log[-1][0]
    i_rest = max(i for i, (_, p, _) in enumerate(log) if p is Phase.BRAKE)
    assert log[-1][1] is Phase.FAULT and "rest" in sup.status()["fault_reason"]
    braking = [t for t, p, _ in log if p is Phase.BRAKE]
    assert t_fault - braking[0] >= 2.0  # it waited the timeout at rest before latching
    assert i_rest == len(log) - 2
    ok, _ = sup.reset_fault()
    assert ok and sup.recoveries == 0


# -- one policy per input when it falls silent (issue 8) ---------------------------------------
def _silent_run(sup, *, strain_silent=(1e9, 1e9), psd_silent=(1e9, 1e9), steps=6000, omega0=0.3):
    """A crude hub turning at omega0 under COARSE (the stages' commands 0 V); the gauges and/or the PSD
    give no reading (None) between their two times."""
    t, theta, omega = 0.0, 0.0, omega0
    log = []
    for _ in range(steps):
        t += 1e-3
        s = None if strain_silent[0] <= t < strain_silent[1] else 0.0
        pv = None if psd_silent[0] <= t < psd_silent[1] else False
        u = sup.step(t, psd_valid=pv, psd_x=None, hub_angle=theta, strain_a=s, strain_b=s, coarse_cmd=0.0,
                     fine_cmd=0.0)
        log.append((t, sup.phase, u))
        if sup.phase is Phase.BRAKE:
            omega += 1e-3 * 0.2 * (u - 0.8 * omega) / 0.545
        theta += omega * 1e-3
        if sup.phase is Phase.FAULT:
            break
    return log, omega


def test_a_silent_psd_in_coarse_is_no_fault_the_capture_just_waits(rig):
    """The coarse stage does not use the PSD: the PSD silent for 1 s (fifty times sensor_timeout) in COARSE
    leaves the phase alone (it used to latch a fault at 0 V with the hub slewing)."""
    sup = Supervisor(rig, {"autostart": True})
    log, _ = _silent_run(sup, psd_silent=(0.5, 1.5), steps=2000)
    assert all(p is Phase.COARSE for t, p, _ in log if t > 0.01), sup.status()["fault_reason"]


def test_a_silent_psd_in_fine_is_a_lost_spot_back_to_coarse(rig):
    sup, f = _to_fine(rig)
    n = sup.params["lost_samples"]
    f(n + int(round(sup.params["sensor_timeout"] / rig.dt)) + 2, x=0.0, valid=None)  # no PSD reading at all
    assert sup.phase is Phase.COARSE and "lost" in sup.transitions[-1][3]


def test_silent_strain_gauges_brake_the_hub_to_rest_on_the_encoder_then_coarse_once_they_are_back(rig):
    sup = Supervisor(rig, {"autostart": True})
    log, omega = _silent_run(sup, strain_silent=(0.5, 2.0), steps=6000)
    phases = [p for _, p, _ in log]
    i_brake = phases.index(Phase.BRAKE)
    assert log[i_brake][0] == pytest.approx(0.5 + sup.params["sensor_timeout"], abs=2e-3)
    assert "strain" in sup.transitions[1][3] and sup.strain_brakes == 1
    assert Phase.FAULT not in phases and phases[-1] is Phase.COARSE and abs(omega) < 0.002
    assert "strain gauges are back" in sup.transitions[-1][3]


def test_strain_gauges_that_stay_silent_end_in_fault_at_rest(rig):
    sup = Supervisor(rig, {"autostart": True, "loop_recover_timeout": 1.0})
    log, omega = _silent_run(sup, strain_silent=(0.5, 1e9), steps=9000)
    assert log[-1][1] is Phase.FAULT and log[-1][2] == 0.0 and abs(omega) < 0.002
    assert "strain gauges fell silent" in sup.status()["fault_reason"]


def test_a_driving_stage_that_falls_silent_is_replaced_not_held(rig):
    """A killed or hung stage: its last command was held, for ever (a fine stage killed in mid-pulse
    would have kept up to 8 V on the motor). Silent for sensor_timeout while it drives: the fine stage
    hands back to COARSE; the coarse stage is braked out."""
    n = int(round(Supervisor(rig).params["sensor_timeout"] / rig.dt)) + 2
    sup, f = _to_fine(rig)
    f(n, x=0.0, fine=None)
    assert sup.phase is Phase.COARSE and "no fine command" in sup.transitions[-1][3]
    assert sup.stage_silent_events == 1
    sup2 = Supervisor(rig)
    f2 = Feed(sup2, rig)
    f2(5, valid=False)
    f2(n, valid=False, coarse=None)
    assert sup2.phase is Phase.BRAKE and "no coarse command" in sup2.transitions[-1][3]


# -- the identification experiment (excite) --------------------------------------------------------------


def _to_hold(rig, params=None):
    sup, f = _to_fine(rig, params)
    f(int(round(sup.params["hold_settle_time"] / rig.dt)) + 1, x=0.0)
    assert sup.phase is Phase.HOLD
    return sup, f


def test_excite_is_refused_without_pointing_and_armed_until_hold(rig):
    sup = Supervisor(rig, {"autostart": False})
    f = Feed(sup, rig)
    f(1)
    ok, why = sup.excite()
    assert not ok and "point() first" in why
    sup, f = _to_fine(rig)
    ok, why = sup.excite()
    assert ok and "once the spot is held" in why and sup.status()["excite"] == "armed"
    f(int(round(sup.params["hold_settle_time"] / rig.dt)) + 2, x=0.0)
    assert sup.phase is Phase.EXCITE and sup.active is None  # the probe: the fine stage stopped
    assert f.requests[-1].action == "stop" and f.requests[-1].stage == "fine"


def test_excite_refuses_a_cluster_off_the_handoff_circle(rig):
    sup, f = _to_hold(rig, {"excite_clusters": [0.0, 0.0079]})
    ok, why = sup.excite()
    assert not ok and "outside the hand-off circle" in why


def test_the_probe_unloads_the_holding_command_sends_a_slow_sine_then_the_moves_bisect_a_count_boundary(rig):
    sup, f = _to_hold(rig, {"excite_clusters": [0.0], "excite_bisections": 2})
    hold_v = 0.0147  # what the fine stage holds with (3 DAC steps)
    f(1, x=0.0, fine=hold_v)
    assert sup.excite()[0]
    f(1, x=0.0, fine=hold_v)  # EXCITE entered: the held command over the transition sample
    p = sup.params
    # the holding command ramped to 0 V (the fine stage's proposals are ignored) ...
    n_un = int(round(p["excite_unload_time"] / rig.dt))
    us = np.array([f(1, x=0.0, fine=0.9) for _ in range(n_un - 1)])
    expect = hold_v * (1.0 - np.arange(1, n_un) * rig.dt / p["excite_unload_time"])
    assert np.max(np.abs(us - expect)) <= rig.dac_lsb and abs(us[-1]) <= rig.dac_lsb
    f(1, x=0.0)
    assert "excite: probe" in sup.transitions[-1][3]
    # ... then the slow sine about 0 V
    amp, period = p["excite_probe_voltage"], p["excite_probe_period"]
    n = int(round(p["excite_probe_cycles"] * period / rig.dt))
    us = np.array([f(1, x=0.0, fine=0.9) for _ in range(n - 1)])
    t = (np.arange(1, n) * rig.dt)
    expect = np.array([float(sup._dac(amp * math.sin(2 * math.pi * tt / period))) for tt in t])
    assert np.max(np.abs(us - expect)) <= rig.dac_lsb + 1e-12
    assert np.max(np.abs(us)) == pytest.approx(amp, abs=rig.dac_lsb)
    f(1, x=0.0)
    # the first move: the fine stage restarted towards the cluster's lower end
    half = p["excite_cluster_half"]
    assert sup.phase is Phase.EXCITE and sup.active == "fine" and sup.target_x == pytest.approx(-half)
    assert f.requests[-1].action == "start" and f.requests[-1].target_x == pytest.approx(-half)
    q = rig.encoder_resolution
    settle = int(round(p["excite_settle_time"] / rig.dt)) + 1

    def rest(x, hub):
        f(settle, x=x, hub=hub)

    rest(-half, -q)  # held at -0.45 mm on count -1
    assert sup.target_x == pytest.approx(+half)
    rest(+half, 0.0)  # and at +0.45 mm on count 0: the boundary lies between
    assert sup.target_x == pytest.approx(0.0)  # the first bisection: the middle
    rest(0.0, -q)  # count -1 at 0.0: the boundary is above
    assert sup.target_x == pytest.approx(0.5 * half)
    rest(0.5 * half, 0.0)
    # the experiment ends back at the original target, with the fine stage driving (no restart)
    assert sup.target_x == pytest.approx(0.0)
    n_req = len(f.requests)
    rest(0.0, 0.0)
    assert sup.phase is Phase.FINE and "excite: done" in sup.transitions[-1][3]
    assert len(f.requests) == n_req and sup.experiments_done == 1


def test_a_probe_that_moves_the_spot_past_the_guard_ends_and_hands_back_to_the_fine_stage(rig):
    sup, f = _to_hold(rig)
    assert sup.excite()[0]
    f(2, x=0.0)
    assert sup.phase is Phase.EXCITE
    f(1, x=2 * sup.params["excite_guard"])  # the hub slipped
    assert sup.phase is Phase.FINE and sup.target_x == 0.0
    assert "the hub slipped" in sup.experiments_aborted[-1]
    assert f.requests[-1].action == "start" and f.requests[-1].stage == "fine"


def test_point_during_the_experiment_ends_it_and_the_spot_lost_goes_back_to_coarse(rig):
    sup, f = _to_hold(rig, {"excite_probe_cycles": 0})
    assert sup.excite()[0]
    f(2, x=0.0)
    assert sup.phase is Phase.EXCITE and sup.target_x != 0.0
    assert sup.point(1e-3)[0]
    f(1, x=0.0)
    assert sup.phase is Phase.FINE and sup.target_x == 1e-3 and "point() from the operator" in sup.experiments_aborted[-1]
    sup, f = _to_hold(rig, {"excite_probe_cycles": 0})
    assert sup.excite()[0]
    f(2, x=0.0)
    f(sup.params["lost_samples"], valid=False)
    assert sup.phase is Phase.COARSE and sup.target_x == 0.0
