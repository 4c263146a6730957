"""The ROS-free closed loop and the one scoring of a run.

Checked: :func:`summarize` on arrays whose answers are known; a full slew on
the stand-in through coarse stage, supervisor and fine stage (the spot in
the PSD range within 6 s, one hand-over, no command step at it larger than a
few DAC levels); determinism per seed; a contract-only plug-in plant; the spot
knocked off the PSD in FINE -> the coarse stage recaptures it; point() to a
new target in mid-slew retargets the slew.
"""

from __future__ import annotations

import numpy as np
import pytest

from hubbeam_ros.control import fine as fine_mod
from hubbeam_ros.control.closed_loop import ZeroFine, default_fine_factory, run_closed_loop, summarize
from hubbeam_ros.control.coarse import CoarseController
from hubbeam_ros.rig import load_rig, make_no_stiction_standin, make_standin


# -- summarize -------------------------------------------------------------------------
def test_summarize_known_answers(rig):
    dt = rig.dt
    t = np.arange(int(12.0 / dt)) * dt
    # 1 m away, linear approach reaching 0 at 4 s, then 100 um until 6 s, then 20 um to the end
    s = np.where(t < 4.0, 1.0 - t / 4.0, np.where(t < 6.0, 100e-6, 20e-6))
    phases = ["coarse"] * len(t)
    phases[-1] = "hold"
    out = summarize(t, s, phases, rig)
    # first |s| <= 10 mm: 1 - t/4 <= 0.01 -> t >= 3.96 s (to one sample)
    assert out["captured_at"] == pytest.approx(3.96, abs=1.5 * dt)
    assert out["in_spec_at"] == pytest.approx(6.0, abs=dt)
    # last hold_window (5 s) entirely at 20 um
    assert out["hold_rms_m"] == pytest.approx(20e-6) and out["hold_max_m"] == pytest.approx(20e-6)
    assert out["final_phase"] == "hold"
    assert set(out) >= {"captured_at", "in_spec_at", "hold_rms_m", "hold_max_m", "final_phase"}


def test_summarize_never_in_spec_and_empty(rig):
    t = np.arange(1000) * rig.dt
    out = summarize(t, np.full(1000, 0.02), ["coarse"] * 1000, rig)
    assert out["captured_at"] is None and out["in_spec_at"] is None
    assert out["hold_max_m"] == pytest.approx(0.02)
    # out of spec at the very end only: in_spec_at is None (it must hold to the end)
    s = np.zeros(1000)
    s[-1] = 1e-3
    assert summarize(t, s, ["fine"] * 1000, rig)["in_spec_at"] is None
    # in spec from the start
    assert summarize(t, np.zeros(1000), ["fine"] * 1000, rig)["in_spec_at"] == 0.0
    empty = summarize([], [], [], rig)
    assert empty["final_phase"] == "idle" and empty["captured_at"] is None and empty["hold_rms_m"] is None
    with pytest.raises(ValueError):
        summarize(t, np.zeros(10), [], rig)


# -- full loop ----------------------------------------------------------------------------
def test_full_slew_with_the_fine_stage_and_a_bumpless_handover(rig, coarse):
    factory = default_fine_factory()
    res = run_closed_loop(make_standin(rig, 1), rig, seed=1, duration=8.0, initial_angle=0.5, coarse=coarse)
    assert res.summary["captured_at"] is not None and res.summary["captured_at"] < 6.0
    ho = res.stats["handover_at"]
    assert ho is not None and ho < 6.0
    k = int(round(ho / rig.dt))
    # bumpless: the transition sample holds the command, and the fine stage starts from the
    # applied command and ramps it to its own over handover_ramp: per sample no more than
    # that ramp's slope plus two DAC levels (its noise shaping), never a jump
    assert res.voltage[k] == res.voltage[k - 1]
    ramp = fine_mod._params(None)["handover_ramp"]
    slope = abs(res.voltage[k]) * rig.dt / ramp
    assert np.max(np.abs(np.diff(res.voltage[k : k + 20]))) <= slope + 2 * rig.dac_lsb + 1e-12
    assert res.stats["command_at_handover"] == res.voltage[k]
    # the true spot at the hand-over: well inside the PSD range (coarse: ~ one encoder count)
    assert abs(res.stats["spot_at_handover"]) < 2e-3
    assert res.phase[-1] in ("fine", "hold")
    assert np.max(np.abs(res.voltage)) <= rig.v_max
    assert factory is not ZeroFine and res.stats["fine_stage"] == "FineController"  # never a placeholder
    # the fine stage then pulls the spot in: after 8 s within 1 mm (it takes
    # over at a few tenths of a mm and its micro-steps only go inward)
    assert abs(res.true_spot[-1]) < 1e-3


def test_same_seed_same_run_other_seed_other_noise(rig, coarse):
    def run(seed):
        return run_closed_loop(make_no_stiction_standin(rig, 0), rig, seed=seed, duration=1.0, initial_angle=0.05,
                               fine_factory=ZeroFine, coarse=coarse)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.voltage, b.voltage) and np.array_equal(a.strain_a_meas, b.strain_a_meas)
    assert not np.array_equal(a.strain_a_meas, c.strain_a_meas)


class ContractPlant:
    """A plug-in plant with only the contract's three methods (no true_spot)."""

    def __init__(self, rig):
        self._p = make_no_stiction_standin(rig, 0)

    def reset(self, hub_angle):
        self._p.reset(hub_angle)

    def advance(self, voltage, dt):
        self._p.advance(voltage, dt)

    def outputs(self):
        return self._p.outputs()


def test_contract_only_plant_and_record_false(rig, coarse):
    res = run_closed_loop(ContractPlant(rig), rig, seed=0, duration=4.0, initial_angle=0.1, fine_factory=ZeroFine,
                          coarse=coarse, record=False)
    assert res.voltage is None and len(res.phase) == len(res.t) == len(res.true_spot)
    assert res.summary["captured_at"] is not None and res.summary["captured_at"] < 4.0


class KickedPlant:
    """The stand-in, with the hub kicked to a speed at one instant (a knock on the rig)."""

    def __init__(self, rig, seed, t_kick, rate):
        self.p = make_standin(rig, seed)
        self.t_kick, self.rate, self.t = t_kick, rate, 0.0

    def reset(self, hub_angle):
        self.p.reset(hub_angle)
        self.t = 0.0

    def advance(self, voltage, dt):
        if self.t <= self.t_kick < self.t + dt:
            self.p.x[self.p.nd] += self.rate
        self.p.advance(voltage, dt)
        self.t += dt

    def outputs(self):
        return self.p.outputs()

    def true_spot(self):
        return self.p.true_spot()


def test_spot_knocked_off_the_psd_in_fine_is_recaptured_by_coarse(rig, coarse):
    """A 0.05 rad/s knock in FINE slides the hub ~14 mrad (the spot ~140 mm off the PSD).

    The supervisor goes back to COARSE after lost_samples; the coarse stage,
    whose estimator tracked the applied commands all along, re-slews from where
    the hub stopped and the spot is back inside the range about slew_time later.
    """
    plant = KickedPlant(rig, 2, t_kick=4.5, rate=0.05)
    res = run_closed_loop(plant, rig, seed=2, duration=10.0, initial_angle=0.2, fine_factory=ZeroFine, coarse=coarse)
    names = [(a.value, b.value) for _, a, b, _ in res.transitions]
    assert names[:2] == [("idle", "coarse"), ("coarse", "fine")]
    assert ("fine", "coarse") in names
    t_lost = next(t for t, a, b, _ in res.transitions if (a.value, b.value) == ("fine", "coarse"))
    assert 4.5 < t_lost < 5.0
    assert np.max(np.abs(res.true_spot[(res.t > 4.5) & (res.t < 5.5)])) > 0.05  # it really left the PSD
    late = res.t > t_lost + coarse.params["slew_time"] + 0.5
    assert np.all(np.abs(res.true_spot[late]) < 2e-3)
    assert res.phase[-1] == "fine"  # handed over again


def test_point_during_the_slew_retargets_it(rig, coarse):
    """point(4 mm) in mid-slew: the slew ends at the new target, no restart from rest."""
    target = 4e-3
    res = run_closed_loop(make_standin(rig, 3), rig, seed=3, duration=6.0, initial_angle=-0.1, fine_factory=ZeroFine,
                          coarse=coarse, commands=[(1.5, "point", target)])
    assert [r for *_, r in res.transitions][:2] == ["autostart", "point(0.004)"]
    # the reference moves by 0.4 mrad only: no braking transient (strain as for a plain slew)
    assert np.max(np.abs(res.strain_a)) < 30e-6
    late = res.t > coarse.params["slew_time"] + 0.5
    # the hub goes to target/D: the spot within ~2 encoder counts (1.5 mm) of the new target
    assert np.all(np.abs(res.true_spot[late] - target) < 1.5e-3)
    assert res.phase[-1] == "fine" and res.stats["handover_at"] < 4.0


# -- the loop's latency designed in (issue 7) -------------------------------------------
def _delayed_run(rig, delay_samples, loop_latency, seed=1, angle=-0.25, duration=10.0):
    r = run_closed_loop(make_standin(rig.to_dict(), seed), rig, seed=seed, duration=duration, initial_angle=angle,
                        input_delay=delay_samples, coarse_params={"loop_latency": loop_latency}, record=False)
    return r


def test_a_6_ms_loop_latency_breaks_the_coarse_stage_designed_without_it_and_not_the_one_designed_for_it(rig):
    """Over DDS hops the command of sample k acts ~6 ms later and motor/cmd comes back as late.

    Designed for no latency, the coarse stage's command chain is built on that late echo: the slew ends
    in a hunting hub that never gets quiet enough to hand over (the graph's runs through the transport
    model faulted so: 3 of 4 seeds at 1.5 ms per hop). Designed for the latency (a predictor over the
    commands not yet acting), it hands over as without latency (3.2 s) and the fine stage reaches 50 um.
    """
    bad = _delayed_run(rig, 6, 0.0)
    assert bad.stats["handover_at"] is None and bad.summary["in_spec_at"] is None
    good = _delayed_run(rig, 6, 0.006)
    assert good.stats["handover_at"] == pytest.approx(3.2, abs=0.1)
    assert good.summary["in_spec_at"] is not None and good.summary["in_spec_at"] < 9.0


@pytest.mark.parametrize("delay_samples", [4, 8])
def test_the_6_ms_design_holds_with_the_latency_off_by_2_ms_either_way(rig, delay_samples):
    """Tested with more and with less than designed for: a playout keeps it constant, but its setting may be off."""
    r = _delayed_run(rig, delay_samples, 0.006)
    assert r.stats["handover_at"] == pytest.approx(3.2, abs=0.1)
    assert r.summary["in_spec_at"] is not None and r.summary["in_spec_at"] < 9.0
