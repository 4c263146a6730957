"""Friction laws and the sensor chain: limits, hysteresis, resolution and noise."""

import math

import numpy as np
import pytest

from hubbeam_ros.rig import (
    Dac, Encoder, LuGre, MaxwellSlip, NominalFriction, Psd, SpringStiction, StrainGauges,
    friction_from_spec, load_rig, spot_exact, spot_first_order,
)

RIG = load_rig()


def test_nominal_law_matches_datasheet():
    f = NominalFriction.from_rig(RIG)
    assert f.torque(0.0) == 0.0
    assert f.torque(-0.3) == pytest.approx(-f.torque(0.3))
    # at 1 rad/s the tanh is saturated: Coulomb + viscous
    assert f.torque(1.0) == pytest.approx(0.050 + 0.010, rel=1e-6)
    assert f.low_speed_slope == pytest.approx(0.050 / 0.05 + 0.010)


def test_spring_stiction_rejects_breakaway_below_coulomb():
    with pytest.raises(ValueError, match="break-away"):
        SpringStiction(k_p=1e4, breakaway=0.04, coulomb=0.05, viscous=0.01)


def _cycle(law, amp, n=4000, cycles=2):
    """Drive a law with a slow sinusoidal displacement; return (angle, torque)."""
    t = np.linspace(0, cycles, n)
    th = amp * np.sin(2 * np.pi * t)
    h = t[1] - t[0]
    v = np.gradient(th, h)
    tau = np.array([law.step(vi, h) for vi in v])
    return th, tau


@pytest.mark.parametrize("kind", ["lugre", "maxwell"])
def test_hysteretic_laws_presliding_stiffness_and_breakaway(kind):
    f = friction_from_spec({"law": kind, "presliding": 10e-6, "breakaway_ratio": 1.4}, RIG, 0.5447)
    tau_s = 1.4 * RIG.coulomb
    # tiny displacement: torque / angle tends to the presliding stiffness tau_s / 10 urad
    th, tau = _cycle(f, 0.3e-6, cycles=0.25, n=400)
    k_est = tau[-1] / th[-1]
    assert k_est == pytest.approx(tau_s / 10e-6, rel=0.3)
    # large, slow displacement (20 x presliding): slides; the torque never exceeds break-away much
    # (the presliding damping adds c_p * omega, about 4 % here)
    f.reset()
    th, tau = _cycle(f, 2e-4, cycles=1)
    assert np.max(np.abs(tau)) < 1.15 * tau_s
    assert np.max(np.abs(tau)) > 0.95 * RIG.coulomb


@pytest.mark.parametrize("kind", ["lugre", "maxwell"])
def test_hysteretic_laws_dissipate_energy_in_presliding(kind):
    # a closed presliding loop (amplitude below break-away) encloses positive area: hysteresis
    f = friction_from_spec({"law": kind, "presliding": 10e-6, "breakaway_ratio": 1.4}, RIG, 0.5447)
    th, tau = _cycle(f, 6e-6, cycles=2)
    half = len(th) // 2
    work = np.trapezoid(tau[half:], th[half:]) if hasattr(np, "trapezoid") else np.trapz(tau[half:], th[half:])
    assert work > 0


def test_encoder_resolution_is_15_arcsec():
    e = Encoder.from_rig(RIG)
    assert e.resolution == pytest.approx(math.radians(15 / 3600), rel=1e-12)
    th = np.linspace(-0.5, 0.5, 10001)
    assert np.max(np.abs(e.read(th) - th)) <= e.resolution / 2 + 1e-15


def test_strain_gauge_lsb_noise_and_saturation():
    g = StrainGauges.from_rig(RIG, np.random.default_rng(0))
    assert g.lsb == pytest.approx(0.0977e-6, rel=1e-3)
    r = g.read(np.full(200_000, 3.3e-6))
    # noise ~0.5 LSB RMS before quantisation; quantisation adds LSB^2/12: total sqrt(0.25 + 1/12) LSB
    assert np.std(r) / g.lsb == pytest.approx(math.sqrt(0.25 + 1 / 12), rel=0.05)
    assert np.mean(r) == pytest.approx(3.3e-6, abs=0.01 * g.lsb)
    assert np.max(g.read(np.full(10, 1e-3))) <= 200e-6


def test_psd_range_nan_and_resolution():
    p = Psd.from_rig(RIG, np.random.default_rng(0))
    assert p.lsb == pytest.approx(4.88e-6, rel=1e-3)
    x, y, ok = p.read(0.0101, 0.0)
    assert not ok and math.isnan(x) and math.isnan(y)
    x, y, ok = p.read(0.0069, 0.0069)  # hypot 9.76 mm: inside the 20 mm circle
    assert ok and abs(x - 0.0069) < 5 * p.lsb
    xs, _, _ = p.read(np.full(100_000, 1e-3), np.zeros(100_000))
    assert np.std(xs) / p.lsb == pytest.approx(math.sqrt(1 + 1 / 12), rel=0.05)


def test_dac_quantises_and_saturates():
    d = Dac.from_rig(RIG)
    assert d.lsb == pytest.approx(20 / 4096)
    assert d(12.0) <= 10.0 and d(-12.0) == -10.0
    assert abs(d(1.2345) - 1.2345) <= d.lsb / 2
    assert d(float("nan")) == 0.0


def test_exact_line_of_sight_agrees_with_first_order_for_small_angles():
    th, w, dw = 2e-4, 1e-4, -3e-5
    s1 = spot_first_order(RIG, th, w, dw)
    se = spot_exact(RIG, th, w, dw)
    # they differ at second order in the angles: |s| * angle, well under a PSD LSB here
    assert abs(se - s1) < 1e-7
    assert spot_exact(RIG, 0.0, 0.0, 0.0) == 0.0
    # a tilted PSD reads s / cos(alpha)
    assert spot_exact(RIG, th, w, dw, psd_tilt=0.05) == pytest.approx(se / math.cos(0.05))
