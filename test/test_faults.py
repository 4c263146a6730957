"""Fault injection (issue 8): the specs, and each fault's stated action on the whole graph.

Each run is the embedded graph (``run_sim``, seed 0, from 0.3 rad: in 50 um
and in ``hold`` from about 8.6 s) with one fault at 12 s; what is asserted
is the action the supervisor's per-input policy states
(``hubbeam_ros/control/supervisor.py``), the spot's figures where the
pointing is meant to recover, and ``max_command_v`` within the amplifier's
limit. The ``--fault`` parsing errors name the spec and the forms.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from hubbeam_ros.rig import load_rig
from hubbeam_ros.runtime.faults import FaultPlan, FaultSpecError, parse_fault
from hubbeam_ros.runtime.sim import run_sim

RIG = load_rig()


@pytest.mark.parametrize("spec, word", [
    ("bogus:1", "unknown kind"),
    ("drop:psd", "drop:TOPIC:P"),
    ("drop:psd:1.5", "[0, 1]"),
    ("nan:psd:3:2", "T0 < T1"),
    ("block:encoder:1:2", "only the PSD"),
    ("kick:x:0.1", "T must be a number"),
])
def test_bad_specs_say_what_is_wrong(spec, word):
    with pytest.raises(FaultSpecError) as e:
        parse_fault(spec)
    assert spec in str(e.value) and word in str(e.value)


def test_hubbeam_sim_refuses_a_bad_fault_with_exit_2_and_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "sim", "--duration", "0.01", "--quiet",
                        "--out", str(tmp_path / "b"), "--fault", "kill:no_such_node:1"], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "no node 'no_such_node'" in r.stderr and "supervisor" in r.stderr


def test_the_plan_changes_publications_as_stated():
    from hubbeam_ros.nodes import messages as M

    plan = FaultPlan(["nan:s:1:2", "block:psd:1:2", "stale:e:1:2", "drop:d:0.5"], seed=3)
    st = M.strain_gauges(0, 1e-6, 2e-6)
    assert plan.on_publish("s", st, 500_000_000) is st  # before T0: as published
    out = plan.on_publish("s", st, 1_500_000_000)
    assert math.isnan(out.strain_a) and math.isnan(out.strain_b) and M.stamp_ns(out) == 0
    psd = plan.on_publish("psd", M.psd_spot(0, 1e-3, 0.0, True), 1_000_000_000)
    assert psd.in_range is False and math.isnan(psd.x)
    assert plan.on_publish("e", M.joint_state(0, 0.1), 1_999_000_000) is None
    kept = sum(plan.on_publish("d", st, 0) is not None for _ in range(2000))
    assert 900 < kept < 1100  # P = 0.5
    assert plan.summary()[3]["events"] == 2000 - kept


def _run(spec: str, duration: float = 30.0) -> dict:
    return run_sim(seed=0, duration=duration, initial_angle=0.3, faults=[spec]).summary


def _phases(s: dict) -> list[str]:
    return [e["phase"] for e in s["phase_timeline"]]


@pytest.fixture(scope="module")
def runs() -> dict:
    specs = ["kick:12:0.2", "nan:strain:12:12.05", "stale:encoder:12:12.5", "block:psd:12:13",
             "kill:fine_controller:12", "kill:coarse_controller:1"]
    return {s: _run(s) for s in specs}


def test_a_knock_that_bends_the_beams_past_their_limit_is_braked_recaptured_and_held(runs):
    """The issue's knock, 0.2 N m s in hold: it used to latch a fault at 0 V with the hub coasting
    metres away. Now: brake to rest on the encoder, coarse re-capture, fine, hold, no operator."""
    s = runs["kick:12:0.2"]
    assert _phases(s)[3:] == ["brake", "coarse", "fine", "hold"]
    assert "beyond the limit" in s["phase_timeline"][3]["detail"]
    assert s["final_phase"] == "hold" and s["in_spec_at"] is not None and s["in_spec_at"] < 25.0
    assert s["hold_max_m"] <= RIG.fine_bound and s["max_command_v"] <= RIG.v_max


def test_a_nan_burst_of_the_gauges_brakes_and_the_pointing_resumes(runs):
    s = runs["nan:strain:12:12.05"]
    assert _phases(s)[3:] == ["brake", "coarse", "fine", "hold"]
    assert s["final_phase"] == "hold" and s["in_spec_at"] is not None and s["hold_max_m"] <= RIG.fine_bound


def test_a_stale_encoder_is_a_fault_at_zero_volts(runs):
    """Braking needs the encoder: without it the stated action is FAULT, 0 V (latched)."""
    s = runs["stale:encoder:12:12.5"]
    assert _phases(s)[-1] == "fault" and "encoder" in s["phase_timeline"][-1]["detail"]
    assert s["phase_timeline"][-1]["t"] == pytest.approx(12.0 + 0.021, abs=0.003)


def test_a_blocked_psd_is_a_lost_spot_and_is_recaptured(runs):
    # lost spot -> coarse re-capture -> fine; then fine and hold only (the fine stage may leave a
    # first hold while it settles), never a brake or a fault, holding at the end
    s = runs["block:psd:12:13"]
    ph = _phases(s)
    assert ph[3:6] == ["coarse", "fine", "hold"] and set(ph[6:]) <= {"fine", "hold"} and s["final_phase"] == "hold"
    assert s["hold_max_m"] <= RIG.fine_bound


def test_a_killed_fine_controller_hands_back_to_the_coarse_stage_which_holds(runs):
    """Its last command is no longer held for ever: the coarse stage takes over within sensor_timeout,
    and the supervisor does not hand over to the silent fine stage again."""
    s = runs["kill:fine_controller:12"]
    assert _phases(s)[3:] == ["coarse"]
    assert s["phase_timeline"][3]["t"] == pytest.approx(12.022, abs=0.003)
    assert s["max_command_v"] <= RIG.v_max


def test_a_killed_coarse_controller_is_braked_out_then_faults_at_rest(runs):
    s = runs["kill:coarse_controller:1"]
    assert _phases(s)[1:] == ["brake", "fault"]
    assert "coarse stage fell silent" in s["phase_timeline"][-1]["detail"]


def test_imperfect_standin_draws_each_set_within_its_stated_range():
    """bench/robust_sweep.py's plant: seed % 10 picks the set (alone, then in pairs); magnitudes inside
    the ranges issue 8 states (dead band up to 0.5 V, delay up to 12 ms, motor gain +/-35 %, beams
    differing by up to 10 %); the beam's stiffness reaches the stand-in's model, the rest its effects."""
    from hubbeam_ros.rig.standin import IMPERFECTION_SETS, IMPERFECTIONS, draw_imperfections, make_imperfect_standin

    n = len(IMPERFECTION_SETS)
    seen = set()
    for seed in range(6 * n):
        eff = draw_imperfections(seed)
        assert tuple(eff) == IMPERFECTION_SETS[seed % n]
        for k, v in eff.items():
            lo, hi = IMPERFECTIONS[k]
            assert lo <= v <= hi
        seen.add(tuple(eff))
    assert n == 10 and len(seen) == n
    assert IMPERFECTIONS["deadzone"][1] == 0.5 and IMPERFECTIONS["input_delay"][1] == 0.012
    assert IMPERFECTIONS["beam_b_stiffness"] == (0.9, 1.1) and IMPERFECTIONS["motor_gain"] == (0.65, 1.35)
    p = make_imperfect_standin(RIG.to_dict(), 6)  # dead band + beam B
    assert p.effects["deadzone"] == draw_imperfections(6)["deadzone"]
    assert p.model.beam_b_stiffness == draw_imperfections(6)["beam_b_stiffness"] != 1.0


def test_an_intruder_on_motor_cmd_is_refused_and_the_hold_is_unchanged():
    """A second publisher on motor/cmd sends +5 V at every sample for 1 s in hold: the amplifier refuses
    all of it and names it, the stages do not take it for the applied command, and the run is the
    run without the intruder to the last bit of its figures."""
    base = _run("nan:psd:100:101", duration=20.0)  # a fault that never fires: the same runtime path
    s = _run("intruder:12:13", duration=20.0)
    assert s["motor_cmd_refused"] == {"count": 1000, "publishers": ["intruder"]}
    assert s["max_command_v"] == base["max_command_v"] < 5.0
    for k in ("in_spec_at", "hold_rms_m", "hold_max_m", "final_phase"):
        assert s[k] == base[k], k
