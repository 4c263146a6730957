"""The fine stage (hubbeam_ros.control.fine): the physics each test checks is stated with it.

The closed-loop checks run the fine stage alone from hand-over states at
1 kHz through the datasheet's sensor chain (seeded PSD noise, encoder, DAC,
zero-order hold), against the plant stand-in (5 modes per beam, LuGre
stiction, exact line of sight) at the two ends of the datasheet's presliding
range and against the stand-in whose hub never sticks. They are scored on the
*true* spot (``plant.true_spot()``), as the specification is.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from hubbeam_ros.control import fine as fine_mod
from hubbeam_ros.control.fine import (
    MODES, PARAMS, FineController, FineControllerError, design_free, design_hold, slip_table, symmetric_spot_model,
)
from hubbeam_ros.parameters import node_defaults
from hubbeam_ros.rig.model import LinearModel
from hubbeam_ros.rig.params import load_rig_dict, with_overrides
from hubbeam_ros.rig import (
    Dac, Encoder, HubBeamModel, Psd, load_rig, make_no_stiction_standin, simulate, standin_from_settings,
)

RIG = load_rig()
P = fine_mod._params(None)

#: The datasheet's presliding extremes: (break-away ratio, presliding angle) of the softest and stiffest spring.
SOFT = {"breakaway_ratio": RIG.breakaway_ratio_range[0], "presliding": RIG.presliding_range[1]}
STIFF = {"breakaway_ratio": RIG.breakaway_ratio_range[1], "presliding": RIG.presliding_range[0]}


def k_of(fr: dict) -> float:
    return fr["breakaway_ratio"] * RIG.coulomb / fr["presliding"]


def run_fine(plant, ctrl: FineController, theta0: float, duration: float, seed: int = 7, kick: float = 0.0,
             lost: float = 0.0) -> dict:
    """Hand over at rest at ``theta0`` (optionally after a kick of ``kick`` V for 2 ms, 5 ms before).

    ``lost``: the fraction of PSD readings lost in transport (random samples, ``psd_lost``)."""
    lose = np.random.default_rng(np.random.SeedSequence([seed, 0x105])).random(int(round(duration / RIG.dt))) < lost
    plant.reset(theta0)
    for k in range(7):
        plant.advance(kick if k < 2 else 0.0, RIG.dt)
    psd = Psd.from_rig(RIG, np.random.default_rng(np.random.SeedSequence([seed, 3])))
    enc, dac = Encoder.from_rig(RIG), Dac.from_rig(RIG)
    ctrl.reset()
    ctrl.start(0.0, 0.0, float(enc.read(plant.outputs()["hub_angle"])))
    n = int(round(duration / RIG.dt))
    spot, cmd, modes = np.empty(n), np.empty(n), []
    for k in range(n):
        o = plant.outputs()
        x, _, ok = psd.read(o["spot_x"], o["spot_y"])
        u = dac(ctrl.step(k * RIG.dt, x, ok, float(enc.read(o["hub_angle"])), psd_lost=bool(lose[k])))
        ctrl.track(u)
        spot[k], cmd[k] = plant.true_spot(), u
        modes.append(ctrl.mode)
        plant.advance(u, RIG.dt)
    out = np.abs(spot - ctrl.target_x) > RIG.fine_bound
    bad = np.flatnonzero(out)
    in_spec_at = None if out[-1] else (float((bad[-1] + 1) * RIG.dt) if bad.size else 0.0)
    return {"spot": spot, "cmd": cmd, "modes": modes, "in_spec_at": in_spec_at, "status": ctrl.status()}


@pytest.fixture(scope="module")
def spring_ctrl() -> FineController:
    return FineController(RIG)


@pytest.fixture(scope="module")
def runs(spring_ctrl) -> dict:
    """Hand-over runs shared by several tests (the expensive part, done once)."""
    out = {}
    # 5 mm (soft) and 3 mm (stiff) off target at rest; the stiff one with its hub kicked just before
    # (12 s: the probe staircase, a quiet window and two levels, takes about 2.6 s)
    out["soft"] = run_fine(standin_from_settings(RIG, {"friction": SOFT}), spring_ctrl, 5e-3 / RIG.D, 12.0, seed=1)
    out["stiff"] = run_fine(standin_from_settings(RIG, {"friction": STIFF}), spring_ctrl, -3e-3 / RIG.D, 12.0, seed=2, kick=1.0)
    out["free"] = run_fine(make_no_stiction_standin(RIG, 0), spring_ctrl, 4e-3 / RIG.D, 8.0, seed=3)
    return out


# ---------------------------------------------------------------------------------
# parameters and design
# ---------------------------------------------------------------------------------
def test_every_parameter_has_its_value_in_the_node_file():
    vals = node_defaults("fine_controller", PARAMS, subset=True)
    assert set(vals) == {s.name for s in PARAMS}
    assert vals["design_model"] in ("spring", "nominal")
    with pytest.raises(FineControllerError, match="design_model"):
        FineController(RIG, {"design_model": "magic"})


def test_symmetric_reduction_is_exact_for_the_motor_input():
    # the modes that leave the hub still (beams bending oppositely) are not
    # driven by the motor: the reduced model's voltage-to-spot steps equal the full model's
    m = HubBeamModel(RIG, 2)
    lm = m.linear("spring", k_spring=RIG.presliding_stiffness)
    A, B, C = symmetric_spot_model(lm, RIG.dt)
    full = lm.dss(RIG.dt)
    x, xr = np.zeros(full.nstates), np.zeros(A.shape[0])
    for _ in range(2000):
        x = np.asarray(full.A) @ x + np.asarray(full.B)[:, 0]
        xr = A @ xr + B[:, 0]
        assert abs((np.asarray(full.C)[3] @ x) - (C[0] @ xr)) < 1e-12
    # and the static stuck gain is D (K_t/R) / k_p (beams straight at rest): 2.7e-4 m/V mid-range
    g0 = (C @ np.linalg.solve(np.eye(A.shape[0]) - A, B)).item()
    assert g0 == pytest.approx(RIG.D * RIG.motor_gain / RIG.presliding_stiffness, rel=1e-6)


@pytest.mark.parametrize("fr", [SOFT, None, STIFF], ids=["soft", "nominal", "stiff"])
def test_hold_lqg_closed_loop_is_stable_on_the_richer_plant(fr):
    # designed on the 2-mode spring model at the stiffness the probe would identify, the
    # LQG (with its roll-off) keeps every closed-loop pole inside the unit circle with the
    # stand-in's 5 modes per beam (the 19.6 and 38.6 Hz modes it does not model), and with
    # a stiffness off by a factor 1.5 either way (the probe's identification error is ~10 %).
    k = RIG.presliding_stiffness if fr is None else k_of(fr)
    d = design_hold(RIG, P, k)
    assert np.max(np.abs(d.regulator_poles)) < 1 and np.max(np.abs(d.estimator_poles)) < 1
    m5 = HubBeamModel(RIG, 5)
    for kk in (k / 1.5, k, 1.5 * k):
        z = d.closed_loop_poles(m5.linear("spring", k_spring=kk))
        assert np.max(np.abs(z)) < 1.0, (k, kk)


def test_free_lqg_closed_loop_is_stable_with_the_unmodelled_modes():
    # the slow free-hub LQG (nominal model, friction slope coulomb/tanh_velocity at rest)
    # with the 5-mode free hub: stable, also at half the friction slope (the tanh law
    # flattens as the hub speeds up)
    d = design_free(RIG, P)
    m5 = HubBeamModel(RIG, 5)
    slope = RIG.coulomb / RIG.tanh_velocity
    for s in (slope, 0.5 * slope):
        assert np.max(np.abs(d.closed_loop_poles(m5.linear("free", friction_slope=s)))) < 1.0
    # its slowest regulator pole is the integral action, near free_integral_hz (well under 1 Hz:
    # the line of sight's non-minimum-phase zeros at 1.37 Hz cap the bandwidth)
    hz = np.abs(np.log(d.regulator_poles.astype(complex))) / RIG.dt / (2 * math.pi)
    assert hz.min() == pytest.approx(P["free_integral_hz"], rel=0.2)


def _ritz_free_model(rig_dict: dict) -> LinearModel:
    """The linear model (friction slope coulomb/tanh_velocity at rest) of examples/rayleigh_ritz_plant.

    An independent plant: the hub plus ONE Rayleigh-Ritz mode per beam (static cantilever
    shape), so no 6.9 Hz hub-turning mode, its own line-of-sight gain per modal deflection,
    built here from that plug-in's own M, K, C matrices and its output equation.
    """
    from examples.rayleigh_ritz_plant import make_plant

    pl = make_plant(rig_dict, 0)
    C = pl.C.copy()
    C[0, 0] += pl.fc / pl.vt
    Mi = np.linalg.inv(pl.M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ pl.K, -Mi @ C]])
    B = np.vstack([np.zeros((2, 2)), Mi @ np.array([[pl.gain, 1.0], [0.0, 0.0]])])
    Cy = np.zeros((4, 4))
    Cy[0, 0] = 1.0
    Cy[1, 1] = Cy[2, 1] = pl.strain_per_q
    Cy[3, 0] = pl.D
    Cy[3, 1] = pl.psi_d + (pl.D - pl.r - pl.xd) * pl.dpsi_d
    return LinearModel(A, B, Cy, np.zeros((4, 2)), "free", 2)


def _free_plants() -> dict:
    rd = load_rig_dict()
    slope = lambda r: r.coulomb / r.tanh_velocity
    out = {"ritz": _ritz_free_model(rd), "5-mode": HubBeamModel(RIG, 5).linear("free", friction_slope=slope(RIG))}
    for key, f in (("beam.youngs_modulus", 1.1), ("beam.youngs_modulus", 0.9), ("beam.point_mass", 1.2), ("beam.point_mass", 0.8)):
        sec, name = key.split(".")
        r = load_rig(with_overrides(rd, {key: rd[sec][name] * f}))
        out[f"{name} x{f}"] = HubBeamModel(r, 5).linear("free", friction_slope=slope(r))
    return out


@pytest.mark.parametrize("name", ["ritz", "5-mode", "youngs_modulus x1.1", "youngs_modulus x0.9", "point_mass x1.2", "point_mass x0.8"])
def test_free_lqg_is_robust_to_the_plant_model(name):
    # Physical check: the free-hub LQG, designed on the nominal 2-mode model, must not lean on
    # modes it may not have. Around a one-mode Rayleigh-Ritz plant (no 6.9 Hz hub-turning mode,
    # line-of-sight gain a few % off), and the 5-mode stand-in with +/-10 % beam stiffness or
    # +/-20 % tip mass, the loop is stable, crosses unit gain once, slowly (below the line of
    # sight's non-minimum-phase zeros at 1.37 Hz), stays well below unit gain through the
    # 1.4-7 Hz beam band, and keeps a disk margin min|1 + L| >= 0.5 (gain margin >= 6 dB,
    # phase margin >= 29 deg). The old design (fast estimator) had |L| ~ 1.3 at 3.9 Hz, was
    # stable only through the 6.9 Hz mode's phase, oscillated at 3.8 Hz on the Ritz plant and
    # went unstable at +/-10 % stiffness.
    d = design_free(RIG, P)
    lm = _free_plants()[name]
    # closed loop: every controllable pole inside the unit circle (the stand-in's antisymmetric
    # 1 Hz beam mode is not driven by the motor and keeps its own 1 % damping: |z| = 0.99994)
    assert np.max(np.abs(d.closed_loop_poles(lm))) < 0.99999
    hz = np.logspace(-2, math.log10(50.0), 1500)
    L = d.loop_response(lm, hz)
    mag = np.abs(L)
    cross = hz[:-1][np.diff(np.sign(mag - 1.0)) != 0]
    assert len(cross) == 1 and 0.1 < cross[0] < 0.5, cross
    assert np.max(mag[(hz > 1.4) & (hz < 7.5)]) < 0.5
    assert np.min(np.abs(1.0 + L)) >= 0.5
    # phase margin at the crossover
    i = int(np.argmin(np.abs(mag - 1.0)))
    assert 180.0 - abs(math.degrees(cmath.phase(L[i]))) > 35.0


def test_hold_clamp_is_below_the_sliding_friction():
    # the hold command's torque stays below Coulomb, which is below the lowest break-away
    # torque (1.1 x Coulomb): holding cannot break a stuck hub loose
    c = FineController(RIG)
    assert c.hold_clamp * RIG.motor_gain < RIG.coulomb < RIG.breakaway_ratio_range[0] * RIG.coulomb


def test_slip_table_follows_the_coulomb_energy_law_and_the_stand_in():
    # a short pulse gives the hub an impulse I = (K_t/R) a w; it then slides against
    # Coulomb friction, so the slip ~ I^2 / (2 J coulomb): doubling the pulse quadruples the slip
    tab = slip_table(RIG, P)
    assert np.all(np.diff(tab.slips) > 0)
    for a in (1.0, 2.0):
        assert tab.slip(2 * a) / tab.slip(a) == pytest.approx(4.0, rel=0.15)
    # and it depends little on the uncharacterised friction at rest: the stand-in (LuGre) at both
    # ends of the presliding range slips within 25 % of the table for a 2 V pulse
    v = np.zeros(400)
    width = int(round(tab.width / RIG.dt))
    v[:width] = 2.0
    for fr in (SOFT, STIFF):
        out = simulate(standin_from_settings(RIG, {"friction": fr}), v, RIG.dt, hub_angle=0.0)
        assert out["hub_angle"][-1] == pytest.approx(tab.slip(2.0), rel=0.25)
    # a slip rings the stuck beam at 1 Hz by 15-25 um of spot per urad (CONTROL-NOTES: about 22)
    assert 15e-6 / 1e-6 < abs(tab.ring) < 25e-6 / 1e-6


def test_noise_shaping_makes_the_mean_command_exact_below_one_lsb():
    # a free hub integrates the command: one DAC LSB (4.9 mV) drives the spot at ~8 mm/s, so
    # the mean command must be right to far below an LSB; every output sits on a DAC level
    sh = fine_mod._Shaper(RIG.dac_lsb, RIG.v_max, True)
    u = 0.3 * RIG.dac_lsb
    q = np.array([sh(u) for _ in range(1000)])
    assert np.allclose(q / RIG.dac_lsb, np.round(q / RIG.dac_lsb))
    assert abs(q.mean() - u) < 0.01 * RIG.dac_lsb


# ---------------------------------------------------------------------------------
# behaviour from hand-over states
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["soft", "stiff", "free"])
def test_reaches_and_holds_the_spec_from_a_handover_mm_off(runs, case):
    # from a spot 3-5 mm off target: the true spot is within 50 um within 10 s of the
    # start of fine and stays there; over the last 2 s it is within 15 um (aim well below 50)
    r = runs[case]
    assert r["in_spec_at"] is not None and r["in_spec_at"] < 10.0, r["status"]
    tail = np.abs(r["spot"][-2000:])
    assert tail.max() < 15e-6, (case, tail.max())
    assert np.sqrt(np.mean(tail**2)) < 6e-6


@pytest.mark.parametrize("case", ["soft", "stiff"])
def test_hold_never_commands_beyond_its_clamp(runs, case):
    # in hold the command stays within the clamp (plus one DAC step of noise shaping), i.e.
    # below the Coulomb level: holding never breaks the hub loose
    r = runs[case]
    hold = np.array([m == "hold" for m in r["modes"]])
    assert hold.any()
    clamp = r["status"]["hold_clamp"]
    assert np.max(np.abs(r["cmd"][hold])) <= clamp + RIG.dac_lsb + 1e-12


@pytest.mark.parametrize("case, fr", [("soft", SOFT), ("stiff", STIFF)])
def test_probe_finds_a_stuck_hub_and_its_spring(runs, case, fr):
    # a stuck hub barely moves under the probe (static gain D (K_t/R)/k_p): it is classified
    # stuck, and the mean spot with the probe on and off identifies k_p within 30 %
    st = runs[case]["status"]
    assert st["stuck"] is True and st["mode"] == "hold"
    assert st["k_identified"] == pytest.approx(k_of(fr), rel=0.3)


def test_probe_sees_no_dead_band_where_there_is_none(runs):
    # on the dead-band-free rigs the staircase's own bias (the LuGre spring softens under load,
    # ~0.02 V) stays below the margin: nothing is compensated
    for case in ("soft", "stiff"):
        assert runs[case]["status"]["deadzone_identified"] == 0.0


@pytest.mark.parametrize("case, fr", [("soft", SOFT), ("stiff", STIFF)])
def test_probe_finds_an_amplifier_dead_band_and_the_stage_holds_through_it(case, fr):
    # issue 8: a 0.4 V amplifier dead band is wider than the hold's whole command range
    # (0.2 V), and left the fine stage hunting ~2 mm off. The probe staircase (levels 50 mV
    # apart) finds it from the levels that moved nothing, to within one level; compensated
    # (less deadzone_margin), the stage reaches 50 um and holds inside half of it (soft spring:
    # 19 um at most over the last 2 s, the hold's integral still closing a small dead band left)
    dz = 0.4
    r = run_fine(standin_from_settings(RIG, {"friction": fr, "effects": {"deadzone": dz}}), FineController(RIG),
                 4e-3 / RIG.D, 20.0, seed=4)
    st = r["status"]
    assert st["stuck"] is True and st["mode"] == "hold", st
    assert st["deadzone_identified"] + P["deadzone_margin"] == pytest.approx(dz, abs=P["probe_voltage"])
    assert r["in_spec_at"] is not None and r["in_spec_at"] < 16.0
    assert np.abs(r["spot"][-2000:]).max() < 25e-6


@pytest.mark.parametrize("case, fr, duration, by", [("nominal", {"breakaway_ratio": 1.35, "presliding": 9e-6}, 15.0, 10.0),
                                                     ("stiff", STIFF, 15.0, 10.0), ("soft", SOFT, 25.0, 22.0)])
def test_reaches_and_holds_on_the_elastic_plastic_spring_law(case, fr, duration, by):
    # the project's own presliding model as the plant (SpringStiction: linear up to break-away, then
    # Coulomb; at re-stick the spring stays loaded and springs back by coulomb / k_p: ~270 um of spot
    # on the soft spring, ~67 um on the nominal one). Small pulses do not break away and a slip ends
    # sprung back, so pairs may not shrink the error: the hold LQG takes over within its reach.
    # (Before the pair_shrink rule the nominal and soft springs hunted at 185 and 497 um.)
    from hubbeam_ros.rig.friction import SpringStiction
    from hubbeam_ros.rig.plant import HubBeamPlant

    m = HubBeamModel(RIG, 5)
    br = fr["breakaway_ratio"] * RIG.coulomb
    plant = HubBeamPlant(RIG, model=m, friction=SpringStiction.from_rig(RIG, m.J_total, k_p=br / fr["presliding"],
                                                                          breakaway=br), geometry="exact")
    r = run_fine(plant, FineController(RIG), 4e-3 / RIG.D, duration)
    assert r["in_spec_at"] is not None and r["in_spec_at"] < by, (case, r["status"])
    assert np.abs(r["spot"][-2000:]).max() < 25e-6


def test_probe_finds_a_free_hub(runs):
    # a free hub moves millimetres (encoder counts) under the same probe: classified free,
    # and the free-hub LQG holds it
    st = runs["free"]["status"]
    assert st["stuck"] is False and st["mode"] == "free"
    assert "probe" in runs["free"]["modes"][:10]


def test_start_is_bumpless(spring_ctrl):
    # the first command after hand-over equals the applied one (then ramps to the new law)
    for params in (None, {"design_model": "nominal"}):
        c = spring_ctrl if params is None else FineController(RIG, params)
        c.reset()
        c.start(0.0, 0.123, 0.0)
        u = c.step(0.0, 1e-3, True, 0.0)
        assert abs(u - 0.123) <= RIG.dac_lsb


def test_falls_back_when_the_spot_is_lost(spring_ctrl):
    c = spring_ctrl
    c.reset()
    c.start(0.0, 0.0, 0.0)
    t = 0.0
    for k in range(20):
        t = k * RIG.dt
        c.step(t, 1e-3, True, 0.0)
    assert c.mode == "probe"
    for k in range(20, 20 + int(P["lost_time"] / RIG.dt) + 5):
        u = c.step(k * RIG.dt, math.nan, False, 0.0)
    assert c.mode == "fallback" and c.status()["fallback"] is True and u == 0.0
    assert set(MODES) >= {"probe", "step", "hold", "free", "fallback"}


def test_nominal_design_is_the_free_hub_lqg_only():
    # design_model nominal: the designer with the nominal model uses the free-hub LQG
    # from hand-over on (no probe, no micro-steps); on the rig without stiction it holds the spec
    c = FineController(RIG, {"design_model": "nominal"})
    assert c.table is None
    r = run_fine(make_no_stiction_standin(RIG, 1), c, -2e-3 / RIG.D, 6.0, seed=4)
    assert set(r["modes"]) == {"free"}
    assert r["in_spec_at"] is not None and r["in_spec_at"] < 4.0


def test_psd_readings_lost_in_transport_are_no_measurement_and_the_spec_is_still_reached(spring_ctrl):
    """10 % of the PSD readings lost (the transport sweep loses about 8 %): the same hand-over as the soft
    case reaches 50 um and holds; the published figure it must meet is the spec itself."""
    r = run_fine(standin_from_settings(RIG, {"friction": SOFT}), spring_ctrl, 5e-3 / RIG.D, 11.0, seed=1, lost=0.10)
    assert r["in_spec_at"] is not None and r["in_spec_at"] < 10.0
    assert r["modes"][-1] == "hold"


def test_a_lost_reading_does_not_restart_the_fallbacks_recovery_clock():
    """Fall-back recovers after recover_time (0.5 s) of valid readings: a reading lost in transport does not
    break that run of readings, while an out-of-range one does."""
    def after(lost_kind: str) -> str:
        c = FineController(RIG)
        c.start(0.0, 0.0, 0.0)
        t, k = 0.0, 0
        for _ in range(100):  # 0.1 s out of range: the spot is lost -> fallback
            c.step(t, math.nan, False, 0.0)
            t += RIG.dt
        assert c.mode == "fallback"
        for k in range(600):  # 0.6 s in range, every 10th reading lost or out of range
            if k % 10 == 5:
                c.step(t, math.nan, lost_kind == "lost", 0.0, psd_lost=lost_kind == "lost")
            else:
                c.step(t, 1e-3, True, 0.0)
            t += RIG.dt
        return c.mode

    assert after("lost") != "fallback"
    assert after("out_of_range") == "fallback"


def test_after_warm_up_the_handover_identification_imports_nothing():
    """The hold design for the identified stiffness is computed in mid-run; its first call imported
    python-control and matplotlib (designs at start came from the cache): on the rig layout's real-time
    loop that was a half-second without samples, 3 s after every hand-over (three 40 s runs braked at
    6.0-6.2 s). After ``warm_up`` (which the real-time runtimes call before their loop) the
    identification imports no module. In a fresh interpreter, so that no other test has imported them."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from hubbeam_ros.control.fine import FineController\n"
        "from hubbeam_ros.rig import load_rig\n"
        "c = FineController(load_rig())\n"
        "c.warm_up()\n"
        "before = set(sys.modules)\n"
        "c.start(0.0, 0.0, 0.0)\n"
        "c._identify(c._g0_nominal * 0.8123)\n"
        "print(sorted(m for m in set(sys.modules) - before if '.' not in m))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
