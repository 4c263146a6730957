"""The coarse stage: its rest-to-rest reference, its robustness, and slews on the stand-in.

Physics checked (tolerances and their reasons next to each assertion):

* the shaped reference moves the design model from rest to rest: the beams'
  modal state is zero at the end, and the stand-in's unmodelled modes are
  barely excited by it;
* the LQG loop is stable on the 5-mode symmetric model (the ~20 and ~39 Hz
  modes the design lacks) with the hub free, free with the nominal law's
  low-speed slope, and stuck on presliding springs across the datasheet's
  range (encoder blind: the hub moves less than a count), and on rigs whose
  beam stiffness or tip mass differ from the nominal;
* from +/-0.5 rad and from small angles, on the stand-in (hysteretic stiction
  drawn per seed) and on the stand-in that never sticks, the true spot enters
  the PSD range (10 mm) within 6 s and stays; the strain stays far below the
  gauges' 200 microstrain; the command within the amplifier's limit; the beams
  are quiet after the slew;
* bumpless: while another stage drives, the estimator explains a stuck hub's
  applied command as a counter-torque, so a start continues from it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hubbeam_ros.control.closed_loop import ZeroFine, run_closed_loop
from hubbeam_ros.control.coarse import PARAMS, CoarseController, closed_loop_poles, design, symmetric_model
from hubbeam_ros.parameters import ParameterError, node_defaults
from hubbeam_ros.rig import HubBeamModel, load_rig, load_rig_dict, make_no_stiction_standin, make_standin, with_overrides, zoh

# the coarse stage alone: the supervisor never hands over (handoff_samples at its maximum)
COARSE_ONLY = {"handoff_samples": 100000}


@pytest.fixture(scope="module")
def model5(rig):
    """The stand-in's beam model (5 modes per beam), built once."""
    return HubBeamModel(rig, 5)


def _coarse_run(rig, coarse, plant, seed, theta0, duration=5.0):
    return run_closed_loop(plant, rig, seed=seed, duration=duration, initial_angle=theta0,
                           fine_factory=ZeroFine, supervisor_params=COARSE_ONLY, coarse=coarse)


def test_parameter_file_sets_every_declared_parameter():
    vals = node_defaults("coarse_controller", PARAMS, subset=True)
    assert set(vals) == {p.name for p in PARAMS}
    with pytest.raises(ParameterError):
        CoarseController(load_rig(), {"slew_time": -1.0})


def test_reference_is_rest_to_rest_on_the_design_model(coarse):
    d = coarse.d
    n = d.n
    xN = d.x_unit[-1]
    # hub moved by exactly one unit, everything else at rest: relative error from the
    # least-squares solve only (1e-9 of the move)
    assert abs(xN[0] - 1.0) < 1e-9
    assert np.max(np.abs(xN[1:])) < 1e-9
    # the command starts and ends at zero (piecewise linear between zero end knots)
    assert abs(d.u_unit[0]) < 0.05 * np.max(np.abs(d.u_unit)) and abs(d.u_unit[-1]) < 0.05 * np.max(np.abs(d.u_unit))
    # the beams do flex during the slew (it is not a trivially slow move): the mean
    # strain peaks at a few microstrain per radian of slew
    strain = d.x_unit @ d.C[1]
    assert 5e-6 < np.max(np.abs(strain)) < 2e-4


def test_reference_barely_excites_the_unmodelled_modes(rig, coarse, model5):
    """Open loop, the 5-mode model driven by the 2-mode reference ends almost at rest.

    The residual mean-strain amplitude after a 0.5 rad slew is bounded by 0.2
    microstrain (two gauge LSB): the reference is smooth (its spectrum falls
    fast above the slew's bandwidth), so the 19.6/38.6 Hz modes get almost no
    energy; what is left is the small mismatch of the coupled 1.43/6.9 Hz modes.
    """
    d = coarse.d
    A, B, C, _ = symmetric_model(rig, 5, "free", model=model5)
    Ad, Bd = zoh(A, B, rig.dt)
    x = np.zeros(A.shape[0])
    u = 0.5 * np.concatenate([d.u_unit, np.zeros(1000)])
    strain = np.empty(len(u))
    for k, uk in enumerate(u):
        strain[k] = C[1] @ x
        x = Ad @ x + Bd[:, 0] * uk
    after = strain[d.N + 100 :]
    assert np.max(np.abs(after)) < 0.2e-6
    assert np.max(np.abs(strain)) > 20 * np.max(np.abs(after))


def _presliding_springs(rig, n=6):
    k_lo = rig.breakaway_ratio_range[0] * rig.coulomb / rig.presliding_range[1]
    k_hi = rig.breakaway_ratio_range[1] * rig.coulomb / rig.presliding_range[0]
    return np.geomspace(k_lo, k_hi, n)


def _max_real(s):
    return float(np.max(s.real))


def test_stable_on_the_five_mode_model_free_and_stuck(rig, coarse, model5):
    """Every closed-loop pole in the open left half plane, with some damping to spare.

    Free hub: the loop must also keep the 19.6/38.6/63 Hz modes (not in the
    design) damped: their closed-loop damping ratio stays above 0.005 (their
    structural damping is 0.02). Stuck hub: the encoder sees nothing (the
    hub moves less than one count on its spring), the loop acts through the
    gauges only; every pole stays stable but one at s = 0: the integral action
    sees no output (whatever torque it builds, the spring takes it, unseen), so
    its command may drift, as on the rig until the hub breaks away.
    """
    d = coarse.d
    for kw in ({}, {"friction_slope": rig.coulomb / rig.tanh_velocity}):
        s = closed_loop_poles(d, 5, "free", plant_model=model5, **kw)
        assert _max_real(s) < 0.0
        hz = np.abs(s.imag) / (2 * math.pi)
        zeta = -s.real / np.abs(s)
        high = hz > 15.0
        assert np.min(zeta[high]) > 0.005
    for k in _presliding_springs(rig):
        s = closed_loop_poles(d, 5, "spring", k_spring=k, encoder_sees=False, plant_model=model5)
        zero = np.abs(s) < 1e-6
        assert zero.sum() == 1 and abs(s[zero][0].real) < 1e-9
        assert _max_real(s[~zero]) < 0.0, f"unstable with the hub stuck on k = {k:.0f} N m/rad"


@pytest.mark.parametrize("override", [
    {"beam.youngs_modulus": 0.9}, {"beam.youngs_modulus": 1.1}, {"beam.point_mass": 0.8}, {"beam.point_mass": 1.2},
])
def test_stable_when_the_beams_differ_from_the_design(rig, coarse, override):
    """Robustness: +/-10 % beam stiffness (modes +/-5 %) or +/-20 % tip mass, hub free or stuck."""
    base = load_rig_dict()
    (key, factor), = override.items()
    sec, name = key.split(".")
    other = load_rig(with_overrides(base, {key: float(base[sec][name]) * factor}))
    d = coarse.d
    m = HubBeamModel(other, 5)
    assert _max_real(closed_loop_poles(d, 5, "free", plant_rig=other, plant_model=m)) < 0.0
    for k in _presliding_springs(rig, 4):
        s = closed_loop_poles(d, 5, "spring", k_spring=k, encoder_sees=False, plant_rig=other, plant_model=m)
        assert _max_real(s[np.abs(s) > 1e-6]) < 0.0


def _check_slew(rig, res, theta0):
    t, s = res.t, res.true_spot
    inside = np.abs(s) <= rig.psd_radius
    assert inside[-1], "the spot must end inside the PSD range"
    out = np.flatnonzero(~inside)
    stays = t[out[-1] + 1] if out.size else 0.0
    # requirement: in the PSD range within 6 s and staying (the slew takes slew_time = 3 s)
    assert stays < 6.0
    # strain: far below the gauges' full scale (200 microstrain); commands within the amplifier
    strain = np.maximum(np.abs(res.strain_a), np.abs(res.strain_b))
    assert strain.max() < 100e-6
    assert np.abs(res.voltage).max() < 0.5 * rig.v_max
    return t, s, strain


@pytest.mark.parametrize("seed,theta0", [(3, 0.5), (11, -0.5), (5, 0.004)])
def test_slew_on_the_stiction_standin(rig, coarse, seed, theta0):
    res = _coarse_run(rig, coarse, make_standin(rig, seed), seed, theta0)
    t, s, strain = _check_slew(rig, res, theta0)
    late = t >= coarse.params["slew_time"] + 1.0
    # after the slew: the spot within a few encoder counts' worth of the target
    # (one count = 0.74 mm of spot; 2 mm allows the hub stuck a count off plus the
    # 1 Hz ringing the gauges cannot resolve, ~0.5 mm per gauge LSB)
    assert np.max(np.abs(s[late])) < 2.0e-3
    # the beams quiet: strain within a few gauge LSB (0.1 microstrain each)
    assert strain[late].max() < 1.0e-6


@pytest.mark.parametrize("seed,theta0", [(2, -0.3)])
def test_slew_on_the_standin_that_never_sticks(rig, coarse, seed, theta0):
    res = _coarse_run(rig, coarse, make_no_stiction_standin(rig, seed), seed, theta0)
    t, s, strain = _check_slew(rig, res, theta0)
    late = t >= coarse.params["slew_time"] + 1.0
    # a hub held only by the loop on a quantised encoder hunts by about one count
    # (0.74 mm of spot) and kicks the higher modes: a 4 mm bound, 2.5x under the range
    assert np.max(np.abs(s[late])) < 4.0e-3
    assert strain[late].max() < 3.0e-6


def test_tracking_keeps_the_estimator_consistent_for_a_bumpless_start(rig):
    """A stuck hub under a constant applied command: the disturbance estimate balances it.

    Another stage applies 0.2 V (0.04 N m, below the break-away torque, so
    the hub stays stuck) for 1.5 s while the coarse controller only steps and
    tracks. Its disturbance estimate converges to -K_t/R * 0.2 V, so starting a
    (zero-length) slew then gives a first command within 0.02 V of the applied one.
    """
    c = CoarseController(rig)
    plant = make_standin(rig, 4)
    plant.reset(0.0)
    from hubbeam_ros.rig import Encoder, StrainGauges

    enc = Encoder.from_rig(rig)
    gauges = StrainGauges.from_rig(rig, np.random.default_rng(0))
    u_other = 0.2
    assert rig.motor_gain * u_other < rig.breakaway_ratio_range[0] * rig.coulomb
    n = int(1.5 / rig.dt)
    for k in range(n):
        o = plant.outputs()
        sa, sb = gauges.read((o["strain_a"], o["strain_b"])).tolist()
        assert c.step(k * rig.dt, enc.read(o["hub_angle"]), sa, sb) == 0.0  # not started: 0 V
        c.track(u_other)
        plant.advance(u_other, rig.dt)
    assert plant.is_stuck()
    assert c.estimate()["disturbance_torque"] == pytest.approx(-rig.motor_gain * u_other, rel=0.1)
    t = n * rig.dt
    o = plant.outputs()
    th = enc.read(o["hub_angle"])
    c.start(t, th, target_angle=th)
    sa, sb = gauges.read((o["strain_a"], o["strain_b"])).tolist()
    u0 = c.step(t, th, sa, sb)
    assert abs(u0 - u_other) < 0.02
    assert c.status()["active"] and not c.status()["slew_done"]


def test_non_finite_reading_gives_nan_while_active(rig, coarse):
    c = CoarseController(rig)
    c.step(0.0, 0.1, 0.0, 0.0)
    c.start(0.0, 0.1, 0.0)
    assert math.isnan(c.step(0.001, float("nan"), 0.0, 0.0))
    c.stop()
    assert c.step(0.002, float("nan"), 0.0, 0.0) == 0.0
