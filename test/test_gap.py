"""The sim-to-real diagnosis (layer 5): data layer, physics of the candidates, metric, verdicts.

Short recordings (8-12 s at 1 kHz) keep the suite fast; the full-size
benchmark is ``bench/gap_benchmark.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hubbeam_ros.cli import main
from hubbeam_ros.gap import diagnose, load_model, recording_from_bag, recording_from_outputs, save_model, write_bag
from hubbeam_ros.gap.benchmark import draw_case, excitation
from hubbeam_ros.gap.errors import NoExcitationError, TooShortError
from hubbeam_ros.gap.model import hub_beam_model, nominal_spec
from hubbeam_ros.gap.modes import modal_estimate
from hubbeam_ros.gap.predict import Segments, free_run
from hubbeam_ros.rig import HubBeamPlant, SpringStiction, load_rig, load_rig_dict, simulate, standin_from_settings, with_overrides
from hubbeam_ros.nodes import messages as M
from hubbeam_ros.runtime.bag import BagWriter
from hubbeam_ros.errors import TopicNotFoundError, TopicTypeError

RIG = load_rig()


def _pulses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = np.zeros(n)
    k, s = 300, 1.0
    while k < n - 1500:
        d = int(rng.uniform(80, 250))
        v[k : k + d] = s * rng.uniform(1.5, 3.5)
        s = -s
        k += d + int(rng.uniform(1800, 2600))
    return v


def _record(settings: dict, v: np.ndarray, seed: int, rig_over: dict | None = None, theta0: float = 0.0):
    rig_true = load_rig(with_overrides(load_rig_dict(), rig_over)) if rig_over else RIG
    out = simulate(standin_from_settings(rig_true, settings), v, RIG.dt, hub_angle=theta0)
    return recording_from_outputs(RIG, out, v, np.random.default_rng(seed), source=f"test-{seed}")


# -- data layer --------------------------------------------------------------------
def test_bag_round_trip_mcap_and_sqlite3(tmp_path):
    """A recording written as a bag reads back sample for sample (both storages); truth is not needed."""
    v = _pulses(4000)
    rec = _record({"friction": {"law": "nominal"}}, v, 1)
    for storage in ("mcap", "sqlite3"):
        p = write_bag(rec, tmp_path / storage, storage=storage)
        back = recording_from_bag(p)
        assert back.n == rec.n
        np.testing.assert_allclose(back.voltage, rec.voltage)
        np.testing.assert_allclose(back.encoder, rec.encoder)
        np.testing.assert_allclose(back.strain_a, rec.strain_a)
        assert (back.psd_valid == rec.psd_valid).all()
        np.testing.assert_allclose(back.psd_x[rec.psd_valid], rec.psd_x[rec.psd_valid])
        assert back.meta["storage"] == storage


def _bag_without(tmp_path, missing: str, n: int = 4000, wrong_type: bool = False):
    path = tmp_path / f"no_{missing.replace('/', '_')}"
    with BagWriter(path) as bag:
        topics = {"encoder": M.JOINT_STATE, "strain": M.STRAIN_GAUGES, "psd": M.PSD_SPOT, "motor/cmd": M.MOTOR_COMMAND}
        for rel, typ in topics.items():
            if rel == missing and not wrong_type:
                continue
            bag.add_topic(f"/hubbeam/{rel}", M.STRAIN_GAUGES if (rel == missing and wrong_type) else typ)
        for k in range(n):
            s = 1_000_000_000 + k * 1_000_000
            for rel in topics:
                if rel == missing:
                    if wrong_type:
                        bag.write(f"/hubbeam/{rel}", M.strain_gauges(s, 0.0, 0.0), s)
                    continue
                msg = {
                    "encoder": lambda: M.joint_state(s, 0.0),
                    "strain": lambda: M.strain_gauges(s, 0.0, 0.0),
                    "psd": lambda: M.psd_spot(s, float("nan"), float("nan"), False),
                    "motor/cmd": lambda: M.motor_command(s, 1.0 if k % 1000 < 100 else 0.0),
                }[rel]()
                bag.write(f"/hubbeam/{rel}", msg, s)
    return path


def test_missing_topic_is_named_and_exits_2(tmp_path, capsys):
    """A bag lacking /hubbeam/psd: typed error naming it; the CLI exits 2 without a traceback."""
    p = _bag_without(tmp_path, "psd")
    with pytest.raises(TopicNotFoundError, match="/hubbeam/psd"):
        recording_from_bag(p)
    assert main(["diagnose", str(p), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "/hubbeam/psd" in err and "Traceback" not in err


def test_wrong_type_too_short_and_no_excitation(tmp_path, capsys):
    p = _bag_without(tmp_path, "motor/cmd", wrong_type=True)
    with pytest.raises(TopicTypeError, match="expected hubbeam_msgs/msg/MotorCommand"):
        recording_from_bag(p)
    short = _bag_without(tmp_path / "s", "none", n=1500)
    with pytest.raises(TooShortError, match="too short"):
        recording_from_bag(short)
    assert main(["diagnose", str(short), "--quiet"]) == 2
    assert "too short" in capsys.readouterr().err
    rec = _record({"friction": {"law": "nominal"}}, np.zeros(5000), 2)
    with pytest.raises(NoExcitationError, match="no excitation"):
        rec.check()


# -- candidate physics -------------------------------------------------------------
def test_command_transforms():
    """Dead band, fractional delay (impulse-preserving) and gain act on the command array."""
    spec = nominal_spec(RIG)
    u = np.zeros(20)
    u[5:] = 2.0
    d = spec.with_(delay=2.5e-3).motor_voltage(u, 1e-3)
    # a step delayed by 2.5 samples: half of it in sample 7, all of it from sample 8
    np.testing.assert_allclose(d[:7], 0.0)
    assert d[7] == pytest.approx(1.0) and d[8] == pytest.approx(2.0)
    assert d.sum() == pytest.approx(u.sum() - 2.5 * 2.0)
    z = spec.with_(deadzone=0.5, gain=1.1).motor_voltage(np.array([0.3, -0.3, 1.0, -2.0]), 1e-3)
    np.testing.assert_allclose(z, [0.0, 0.0, 0.55, -1.65])


def test_stick_slip_prediction_follows_the_exact_hybrid_plant():
    """The batched stick-slip simulation (events at the sample grid) follows the rig's exact
    event-located SpringStiction plant: same stopping angle to a few percent of the slew, and
    the stuck beam rings at the clamped 1.0 Hz. Tolerance: one step of event timing."""
    J = hub_beam_model(RIG).J_total
    f = SpringStiction.from_rig(RIG, J, k_p=6000.0, breakaway=0.065)
    spec = nominal_spec(RIG).with_(friction=f)
    v = np.zeros(8000)
    v[200:400] = 3.0
    plant = HubBeamPlant(RIG, friction=f)
    exact = simulate(plant, v, RIG.dt, hub_angle=0.0)
    rec = recording_from_outputs(RIG, exact, v, None)
    y = free_run(spec, rec, np.zeros(10))
    slew = exact["hub_angle"].max()
    assert abs(y[-1, 0] - exact["hub_angle"][-1]) < 0.03 * slew
    modes = modal_estimate(0.5 * (y[4000:, 1] + y[4000:, 2]), RIG.dt)
    assert min(abs(m["hz"] - 1.0) for m in modes) < 0.03


def test_the_floor_twins_shifted_starts_share_one_run_as_separate_runs_would_give():
    """The floor's three twins start a fraction of a count apart and share one simulation, shifted
    (twin_recordings): against each twin simulated on its own from its shifted start (the plant stepped
    again), the encoder reads the same counts and the gauges and the PSD the same codes."""
    from hubbeam_ros.gap.floor import FLOOR_MODES, twin_recordings

    v = _pulses(3000, seed=2)
    x0 = np.zeros(10)
    x0[0] = 0.01
    rec = recording_from_outputs(RIG, {"hub_angle": np.zeros(3000), "strain_a": np.zeros(3000),
                                       "strain_b": np.zeros(3000), "spot_x": np.zeros(3000)}, v, None)
    shifts = [-0.4 * RIG.encoder_resolution, 0.0, 0.37 * RIG.encoder_resolution]
    shared = twin_recordings(rec, RIG, x0, shifts, [7, 8, 9])
    for sh, seed, tw in zip(shifts, [7, 8, 9], shared):
        plant = HubBeamPlant(RIG, model=hub_beam_model(RIG, FLOOR_MODES), geometry="exact")
        plant.reset(x0[0] + sh)
        out = simulate(plant, v, RIG.dt)
        theta = np.asarray(out["hub_angle"])
        assert np.ptp(theta) > 0.01  # the pulses moved the hub
        alone = twin_recordings(rec, RIG, np.r_[x0[0] + sh, x0[1:]], [0.0], [seed])[0]
        assert np.array_equal(tw.encoder, alone.encoder)
        # the same noise draws on outputs equal to rounding: a code may differ only at an A/D edge
        assert np.mean(tw.strain_a != alone.strain_a) < 1e-3 and np.mean(tw.psd_x != alone.psd_x) < 1e-3


def test_filters_of_several_rigs_in_one_pass_give_what_each_gives_alone():
    """kalman_estimates(specs=...): one recording's filters for a nominal, a heavier-tip and a
    stiffer-damped rig, stepped side by side, against each filter run on its own."""
    from hubbeam_ros.gap.estimator import kalman_estimates

    v = _pulses(4000, seed=5)
    rec = _record({"friction": {"law": "nominal"}}, v, 3, {"beam.point_mass": 0.034})
    nom = nominal_spec(RIG)
    specs = [nom, nom.with_(rig_overrides=(("beam.point_mass", 0.034),)),
             nom.with_(rig_overrides=(("beam.damping_ratio", (0.03, 0.04)),))]
    together = kalman_estimates([rec] * 3, RIG, specs=specs)
    for sp, est in zip(specs, together):
        alone = kalman_estimates([rec], RIG, spec=sp)[0]
        assert est.spec is sp
        assert np.allclose(est.x, alone.x, rtol=1e-9, atol=1e-12 * np.abs(alone.x).max())
        assert np.allclose(est.innovation_rms, alone.innovation_rms, rtol=1e-9)
    assert not np.allclose(together[0].x, together[1].x)  # the rigs' filters do differ
    with pytest.raises(ValueError, match="one of specs per recording"):
        kalman_estimates([rec], RIG, specs=specs)


def test_variants_anchored_by_different_filters_share_one_prediction_pass():
    """predict() with one estimate per spec gives what predicting each group from its own estimate gives."""
    from hubbeam_ros.gap.estimator import kalman_estimates
    from hubbeam_ros.gap.predict import make_segments, predict

    v = _pulses(4000, seed=5)
    rec = _record({"friction": {"law": "nominal"}}, v, 3, {"beam.point_mass": 0.034})
    nom = nominal_spec(RIG)
    heavy = nom.with_(rig_overrides=(("beam.point_mass", 0.034),))
    e_nom, e_heavy = kalman_estimates([rec] * 2, RIG, specs=[nom, heavy])
    seg = make_segments(rec.n, 2000)
    specs = [nom, heavy, heavy.with_(gain=1.1), nom.with_(delay=0.004)]
    mixed = predict(specs, rec, [e_nom, e_heavy, e_heavy, e_nom], seg)
    np.testing.assert_allclose(mixed[[0, 3]], predict([specs[0], specs[3]], rec, e_nom, seg), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(mixed[[1, 2]], predict([specs[1], specs[2]], rec, e_heavy, seg), rtol=1e-12, atol=1e-15)
    assert not np.allclose(mixed[1], predict([heavy], rec, e_nom, seg)[0])  # the anchors do matter
    with pytest.raises(ValueError, match="2 estimates for 4 specs"):
        predict(specs, rec, [e_nom, e_heavy], seg)


def test_modal_estimate_recovers_frequency_and_damping():
    """A 1.0 Hz, 1 % damped plus a 6.78 Hz, 1.5 % damped decay: both recovered within 1 % in
    frequency and 20 % in damping (4 s window, decimated to 100 Hz)."""
    t = np.arange(4000) * 1e-3
    y = 1e-5 * np.exp(-0.01 * 2 * np.pi * t) * np.cos(2 * np.pi * 1.0 * t) + 3e-6 * np.exp(-0.015 * 2 * np.pi * 6.78 * t) * np.sin(2 * np.pi * 6.78 * t)
    m = modal_estimate(y, 1e-3)
    assert [round(x["hz"], 2) for x in m] == [1.0, 6.78]
    assert m[0]["damping"] == pytest.approx(0.01, rel=0.2) and m[1]["damping"] == pytest.approx(0.015, rel=0.2)


# -- metric and verdicts -----------------------------------------------------------
def test_datasheet_rig_scores_at_the_floor_and_is_none():
    """The stand-in without hidden effect (5 modes, exact line of sight, sliding friction) sits at
    the floor (gap about 1: within 25 %), so the verdict is none."""
    v = _pulses(9000, 3)
    fit = _record({"friction": {"law": "nominal"}}, v, 4)
    val = _record({"friction": {"law": "nominal"}}, _pulses(9000, 5), 6)
    d = diagnose(fit, [val], effects=("motor_gain", "coulomb_friction", "strain_gain"))
    v = d.doc["verdict"]
    assert v["effect"] == "none" and v["effects"] == []
    assert 0.6 < v["gap_before"] < 1.25


@pytest.mark.parametrize(
    "label,rig_over,settings,effects,key,truth,tol",
    [
        ("motor_gain", None, {"effects": {"motor_gain": 1.15}}, ("motor_gain", "coulomb_friction", "viscous_friction", "actuator_deadzone"), "gain", 1.15, 0.02),
        ("strain_gain", None, {"effects": {"strain_gain": 0.93}}, ("strain_gain", "motor_gain", "modal_damping"), "strain_gain", 0.93, 0.02),
        ("tip_mass", {"beam.point_mass": 0.036}, {}, ("tip_mass", "modal_damping", "strain_gain"), "point_mass", 0.036, 0.003),
        ("hub_stiction", None, {"friction": {"law": "lugre", "breakaway_ratio": 1.3, "presliding": 1e-5}}, ("hub_stiction", "coulomb_friction", "motor_gain"), "breakaway_ratio", 1.3, 0.15),
    ],
)
def test_each_family_is_found_and_shrinks(label, rig_over, settings, effects, key, truth, tol):
    """One case per effect family (drive, sensor, beam, hub): the hidden effect ranks first on the
    withheld bag, its parameter comes back within tolerance, and the gap shrinks by more than 70 %."""
    st = {"friction": {"law": "nominal"}, **settings}
    fit = _record(st, _pulses(10000, 7), 8, rig_over)
    val = _record(st, _pulses(10000, 9), 10, rig_over)
    d = diagnose(fit, [val], effects=effects)
    v = d.doc["verdict"]
    assert v["effect"] == label, (d.doc["ranking"], d.doc["pairs"])
    assert v["effects"] == [label]  # no second effect where there is one: a pair must earn it on withheld data
    assert v["params"][key] == pytest.approx(truth, abs=tol)
    assert v["shrink"] > 0.7


def test_two_effects_at_once_are_named_together_refitted_jointly():
    """A 1.1 motor gain with a 0.2 V dead band (tried by a new user: `unexplained` before, the best two at
    12.7 with each value fitted alone): the pair, refitted jointly, is the verdict, both values come back
    and the withheld gap shrinks by more than 70 %."""
    st = {"friction": {"law": "nominal"}, "effects": {"motor_gain": 1.1, "deadzone": 0.2}}
    fit = _record(st, _pulses(10000, 21), 22)
    val = _record(st, _pulses(10000, 23), 24)
    d = diagnose(fit, [val], effects=("motor_gain", "actuator_deadzone", "coulomb_friction", "strain_gain"))
    v = d.doc["verdict"]
    assert v["effect"] == "actuator_deadzone+motor_gain", (d.doc["ranking"], d.doc["pairs"])
    assert sorted(v["effects"]) == ["actuator_deadzone", "motor_gain"]
    assert v["params"]["gain"] == pytest.approx(1.1, abs=0.03)
    assert v["params"]["deadzone"] == pytest.approx(0.2, abs=0.05)
    assert v["shrink"] > 0.7


def test_a_pair_with_a_two_parameter_effect_is_refitted_together_with_marginal_sigmas():
    """Modal damping (two ratios) under a motor gain: block coordinate descent, then all three values moved
    together (gap/diagnosis.local_fit). The pair is the verdict, the withheld gap comes near the floor, and
    each value has a sigma, from the joint Hessian and the spread over the bags, within 3 of which lies the
    hidden value (one draw: the 95 % rate is the benchmark's to count; here zeta_1 comes out 0.02554 for
    0.025, 2.1 sigma, the two-mode model's bias on a five-mode rig, the others within 0.1 sigma)."""
    z = [RIG.zeta[0] * 2.5, RIG.zeta[1] * 2.2]
    over = {"beam.damping_ratio": z}
    st = {"friction": {"law": "nominal"}, "effects": {"motor_gain": 1.12}}
    fit = _record(st, _pulses(10000, 31), 32, over)
    val = _record(st, _pulses(10000, 33), 34, over)
    d = diagnose(fit, [val], effects=("modal_damping", "motor_gain", "strain_gain", "coulomb_friction"))
    v = d.doc["verdict"]
    assert v["effect"] == "modal_damping+motor_gain", (d.doc["ranking"], d.doc["pairs"])
    truth = {"gain": 1.12, "zeta_1": z[0], "zeta_2": z[1]}
    for k, t in truth.items():
        s = v["param_sigma"][k]
        assert s is not None and s > 0, (k, v["param_sigma"])
        assert abs(v["params"][k] - t) <= 3.0 * s, (k, v["params"][k], t, s)
    assert v["sigma_from"] == "curvature and the spread over the bags"
    assert v["gap_after"] < 1.3 * v["floor"]  # 1.12 (floor 1.00); 1.72 with block coordinate descent alone


def test_json_report_and_model_file(tmp_path):
    """diagnose through the CLI on real bags: the contract's JSON keys, a Markdown report with PNGs,
    and a model file that loads back with the fitted parameter."""
    st = {"friction": {"law": "nominal"}, "effects": {"deadzone": 0.3}}
    fit = write_bag(_record(st, _pulses(9000, 11), 12), tmp_path / "fit")
    val = write_bag(_record(st, _pulses(9000, 13), 14), tmp_path / "val", storage="sqlite3")
    js, rep, mod = tmp_path / "d.json", tmp_path / "rep", tmp_path / "model.yaml"
    assert main(["diagnose", str(fit), "--validate", str(val), "--json", str(js), "--report", str(rep), "--save-model", str(mod), "--quiet"]) == 0
    doc = json.loads(js.read_text())
    for k in ("effect", "gap_before", "gap_after"):
        assert k in doc["verdict"]
    assert doc["verdict"]["effect"] == "actuator_deadzone"
    assert len(doc["ranking"]) == 10 and all({"effect", "gap_after", "params"} <= set(r) for r in doc["ranking"])
    assert [r["gap_after"] for r in doc["ranking"]] == sorted(r["gap_after"] for r in doc["ranking"])
    loc = doc["localization"]
    assert {"by_channel", "by_time_window", "by_mode_frequency"} <= set(loc)
    assert {"encoder", "strain_a", "strain_b", "psd"} == set(loc["by_channel"][0]["channels"])
    assert all(w["regime"] in ("hub slewing", "settling", "hub at rest") for w in loc["by_time_window"])
    assert (rep / "report.md").is_file() and (rep / "ranking.png").is_file() and (rep / "bag0_modes.png").is_file()
    tilt = doc["identifiability"]["psd_tilt"]  # this rig has no tilt: not found, and the reason says what pins it
    assert not tilt["tilt_found"] and tilt["reason"] and "PSD tilt from the hub's rests" in (rep / "report.md").read_text()
    spec = load_model(mod)
    assert spec.deadzone == pytest.approx(0.3, abs=0.05)


def test_benchmark_cases_are_reproducible_and_cover_the_vocabulary():
    from hubbeam_ros.gap.benchmark import CLASSES
    from hubbeam_ros.gap.candidates import VOCABULARY

    assert set(CLASSES) == set(VOCABULARY)
    assert draw_case("motor_gain", 3) == draw_case("motor_gain", 3)
    g = draw_case("motor_gain", 3)[1]["effects"]["motor_gain"]
    assert 0.8 <= g <= 0.92 or 1.08 <= g <= 1.2
    v, th0 = excitation("sweeps", 1)
    assert np.abs(v).max() < 0.02 and abs(th0) < 3e-4  # millivolt sweeps, spot starts on the PSD


def test_benchmark_labels_held_out_seeds_and_interval_coverage():
    """The default cycle holds every vocabulary entry, the two-effect labels and the independent
    generators (whose right verdict is their own); the held-out seeds are the ones fixed before they
    were first run (changing them would hide an overfit); coverage counts an interval only when the
    truth lies within 1.96 sigma, and keeps values without a sigma apart."""
    from hubbeam_ros.gap import benchmark as B

    labels = B.all_labels()
    assert set(B.CLASSES) <= set(labels) and set(B.PAIR_CLASSES) <= set(labels) and "ritz_plant" in labels
    assert B.expected_verdict("ritz_plant") == "unexplained" and B.expected_verdict("motor_gain") == "motor_gain"
    assert all("+".join(sorted(p.split("+"))) == p for p in B.PAIR_CLASSES)  # as the verdict names them
    assert B.HELD_OUT_SEED == 880_000 and B.HELD_OUT_SEED_2 == 990_000
    o, st, truth = B.draw_case("actuator_deadzone+motor_gain", 4)
    assert set(truth) == {"actuator_deadzone", "motor_gain"} and {"deadzone", "motor_gain"} <= set(st["effects"])
    with pytest.raises(SystemExit):  # the held-out seeds are fixed: not both
        main(["gap-benchmark", "--held-out", "--seed", "3"])
    rows = [
        {"correct": True, "truth": {"gain": 1.10}, "params": {"gain": 1.12}, "param_sigma": {"gain": 0.01}},  # 2.0 sigma: out
        {"correct": True, "truth": {"gain": 1.10}, "params": {"gain": 1.11}, "param_sigma": {"gain": 0.01}},  # in
        {"correct": True, "truth": {"m": {"gain": 0.9}}, "params": {"gain": 0.9}, "param_sigma": {"gain": None}},
        {"correct": False, "truth": {"gain": 1.10}, "params": {"gain": 2.0}, "param_sigma": {"gain": 0.01}},  # not counted
    ]
    assert B.coverage(rows) == {"gain": {"intervals": 2, "covered": 1, "no_sigma": 1, "rate": 0.5}}
    # a verdict's own 95 % interval, where it states one, is what is counted (not +- 1.96 sigma)
    rows = [
        {"correct": True, "truth": {"gain": 1.10}, "params": {"gain": 1.12}, "param_sigma": {"gain": 0.01},
         "param_interval_95": {"gain": [1.08, 1.16]}},  # 2.0 sigma, but inside its (Student) interval
        {"correct": True, "truth": {"gain": 1.10}, "params": {"gain": 1.105}, "param_sigma": {"gain": 0.001},
         "param_interval_95": {"gain": [1.103, 1.107]}},  # out
        {"correct": True, "truth": {"gain": 1.10}, "params": {"gain": 1.1}, "param_sigma": {"gain": None},
         "param_interval_95": {"gain": None}},
    ]
    assert B.coverage(rows) == {"gain": {"intervals": 2, "covered": 1, "no_sigma": 1, "rate": 0.5}}


def test_a_spread_over_three_bags_takes_students_quantile():
    """Three values (the fit bag's and two validation bags') give a spread with two degrees of freedom:
    its 95 % interval is 4.30 spreads wide either side (Student), not 1.96; a curvature sigma alone keeps
    1.96; both together take Welch-Satterthwaite's degrees of freedom, between the two."""
    from hubbeam_ros.gap.diagnosis import _intervals_95, _total_sigma

    cons = {"fit_bag": {"a": 1.0, "b": 2.0, "c": 3.0},
            "by_bag": [{"values": {"a": 1.1, "b": 2.0, "c": 3.3}}, {"values": {"a": 0.9, "b": 2.0, "c": 2.7}}]}
    curv, total, dof = _total_sigma(cons, {"a": None, "b": 0.05, "c": 0.3})
    assert total["a"] == pytest.approx(0.1) and dof["a"] == pytest.approx(2.0)
    assert total["b"] == pytest.approx(0.05) and dof["b"] == math.inf  # no spread: the curvature's
    assert 2.0 < dof["c"] < 1e3
    iv = _intervals_95({"a": 1.0, "b": 2.0, "c": 3.0}, total, dof)
    assert iv["a"] == pytest.approx([1.0 - 0.4303, 1.0 + 0.4303], abs=1e-4)  # t(0.975, 2) = 4.303
    assert iv["b"] == pytest.approx([2.0 - 0.098, 2.0 + 0.098], abs=1e-3)
    half_c = (iv["c"][1] - iv["c"][0]) / 2 / total["c"]
    assert 1.96 < half_c < 4.303
    assert _intervals_95({"d": 1.0}, {"d": None}, None) == {"d": None}
    # cut to the search box: a ratio of at least 1, an angle that is positive
    cut = _intervals_95({"a": 1.0, "b": 2.0}, total, dof, {"a": (0.8, 1.1), "b": (1.95, 3.0)})
    assert cut["a"] == pytest.approx([0.8, 1.1]) and cut["b"] == pytest.approx([1.95, 2.0 + 0.098], abs=1e-3)


def test_an_effect_outside_the_library_is_unexplained():
    """Stiffer beams (E + 30 %: every beam mode 14 % higher) are no effect of the vocabulary: the
    nominal gap is far above the floor and the closest candidates (tip mass, damping) close well
    under 60 % of it, so the verdict is unexplained and the gap is left as it was."""
    st = {"friction": {"law": "nominal"}}
    over = {"beam.youngs_modulus": RIG.E * 1.3}
    fit = _record(st, _pulses(10000, 15), 16, over)
    val = _record(st, _pulses(10000, 17), 18, over)
    d = diagnose(fit, [val], effects=("tip_mass", "modal_damping", "strain_gain", "motor_gain"))
    v = d.doc["verdict"]
    assert v["gap_before"] > 3.0
    assert v["effect"] == "unexplained", d.doc["ranking"]
    assert v["gap_after"] == v["gap_before"]


def test_an_explanation_over_another_beam_model_is_not_a_constant_of_the_rig():
    """The one-mode Rayleigh-Ritz plant of examples/ (written apart from this package's physics, no
    effect added), against a real 0.93 strain gain on the same excitations: refitted on the
    validation bag alone, the Ritz plant's strain gain (and the pair with a tip mass, when that earns
    its place) lands more than CONSISTENCY_MAX_Z sigmas from its fit-bag value (it is what each
    excitation needs, not a constant of the rig); the real one within it. On these 20 s bags the
    verdict is unexplained: strain_gain closes 57 %, and strain_gain+tip_mass, 2.59 floors, does not
    earn its second effect (needed 2.52). Before each candidate with another beam was scored from its
    own anchors, that pair left 2.49 floors, earned its place and was the verdict (FORM_GAP_MIN 2.5 let
    it stand)."""
    from examples.rayleigh_ritz_plant import make_plant

    from hubbeam_ros.gap.diagnosis import CONSISTENCY_MAX_Z

    def recs(make):
        out = []
        for kind, seed in (("pulses", 31), ("steps", 32)):
            v, th0 = excitation(kind, seed, 20.0)
            o = simulate(make(), v, RIG.dt, hub_angle=th0)
            out.append(recording_from_outputs(RIG, o, v, np.random.default_rng(seed), source=f"{kind}"))
        return out

    effects = ("strain_gain", "tip_mass", "motor_gain")
    ritz = recs(lambda: make_plant(load_rig_dict(), 0))
    d = diagnose(ritz[0], ritz[1:], effects=effects)
    assert d.doc["verdict"]["gap_before"] > 3.0
    cons = d.doc["consistency"]
    assert d.doc["verdict"]["effect"] == "unexplained", d.doc["verdict"]["reason"]
    assert "strain_gain" in cons, cons
    if d.doc["verdict"]["best_two"]["beats_best"]:  # a pair that earns its place is checked too
        assert "strain_gain+tip_mass" in cons, cons
    assert all(c["max_z"] > CONSISTENCY_MAX_Z for c in cons.values()), cons
    real = recs(lambda: standin_from_settings(RIG, {"friction": {"law": "nominal"}, "effects": {"strain_gain": 0.93}}))
    d = diagnose(real[0], real[1:], effects=effects)
    assert d.doc["verdict"]["effect"] == "strain_gain", d.doc["verdict"]["reason"]
    assert d.doc["consistency"]["strain_gain"]["max_z"] < CONSISTENCY_MAX_Z, d.doc["consistency"]
    assert d.doc["verdict"]["param_sigma"]["strain_gain"] >= d.doc["verdict"]["param_sigma_curvature"]["strain_gain"]
    lo, hi = d.doc["verdict"]["param_interval_95"]["strain_gain"]  # the stated 95 % interval holds the truth
    assert lo <= 0.93 <= hi and hi - lo >= 2 * 1.96 * d.doc["verdict"]["param_sigma"]["strain_gain"] * (1 - 1e-9)


def test_one_bag_is_split_into_fit_and_withheld_windows():
    """Without --validate, every third 2 s window is withheld: the shrink is measured there only."""
    st = {"friction": {"law": "nominal"}, "effects": {"motor_gain": 0.85}}
    rec = _record(st, _pulses(12500, 19), 20)
    d = diagnose(rec, (), effects=("motor_gain", "coulomb_friction"))
    p = d.preps[0]
    assert set(p.val_idx.tolist()) == {i for i in range(p.seg.S) if i % 3 == 2}
    assert not set(p.val_idx.tolist()) & set(p.fit_idx.tolist())
    assert d.doc["verdict"]["effect"] == "motor_gain"
    assert "withheld" in d.doc["verdict"]["measured_on"][0]
    with pytest.raises(TooShortError, match="withhold"):
        diagnose(rec.slice(0, 4500), ())


def test_saved_model_builds_a_plant(tmp_path):
    """The --save-model document feeds the rig layer directly: friction_from_spec and the plant's effects."""
    from hubbeam_ros.gap.model_file import model_document
    from hubbeam_ros.rig import friction_from_spec

    J = hub_beam_model(RIG).J_total
    spec = nominal_spec(RIG).with_(friction=SpringStiction.from_rig(RIG, J, k_p=5000.0, breakaway=0.07), psd_scale=1 / math.cos(0.1))
    doc = model_document(spec, {"effect": "hub_stiction", "params": {}, "param_sigma": {}})
    f = friction_from_spec(doc["friction"], RIG, J)
    assert isinstance(f, SpringStiction) and f.k_p == pytest.approx(5000.0) and f.c_p == pytest.approx(spec.friction.c_p)
    HubBeamPlant(RIG, friction=f, effects=doc["effects"])
    assert doc["effects"]["psd_tilt"] == pytest.approx(0.1)


def test_segment_robust_objective_is_not_pulled_by_one_bad_segment():
    from hubbeam_ros.gap.candidates import candidates
    from hubbeam_ros.gap.diagnosis import _segment_robust

    # two variants on four segments: A fits three segments well and one very badly, B is
    # mediocre everywhere; pooled mean square prefers B, the per-segment likelihood prefers A
    r = np.ones((2, 4, 50, 4))
    r[0, :3] *= 0.5
    r[0, 3] *= 6.0
    r[1] *= 2.0
    pooled = np.sqrt(np.mean(r**2, axis=(1, 2, 3)))
    robust = _segment_robust([r, None])
    assert pooled[0] > pooled[1] and robust[0] < robust[1]
    # a constant residual scale gives the pooled gap back
    assert _segment_robust([np.full((1, 3, 10, 4), 1.7)])[0] == pytest.approx(1.7)
    # only the sliding-friction levels are fitted on it
    robust_effects = {c.effect for c in candidates(nominal_spec(RIG)) if c.robust}
    assert robust_effects == {"coulomb_friction", "viscous_friction"}


def test_a_spread_of_nothing_without_a_curvature_is_no_sigma():
    """The interval's sigma: the curvature's and the spread of the bags' values in quadrature; a value no
    bag's refit moved (a rough objective, no Newton step taken: held-out case 880047 gave 1e-16) and no
    curvature is no sigma at all, not a zero one."""
    from hubbeam_ros.gap.diagnosis import _total_sigma

    cons = {"fit_bag": {"a": 0.9445, "b": 1.25, "c": 2.0},
            "by_bag": [{"values": {"a": 0.9445, "b": 1.25, "c": 2.2}}, {"values": {"a": 0.9445, "b": 1.25, "c": 1.8}}]}
    _, tot, _ = _total_sigma(cons, {"a": None, "b": 0.03, "c": None})
    assert tot["a"] is None
    assert tot["b"] == pytest.approx(0.03)
    assert tot["c"] == pytest.approx(0.2)  # the sample spread of 2.0, 2.2, 1.8


def test_a_heavier_tip_is_scored_from_its_own_anchors_and_its_true_model_sits_at_the_floor():
    """A 0.040 kg tip (the datasheet's 0.028 kg x 1.45; development benchmark case 37's draw) on the
    benchmark's steps: the hidden rig's own two-mode model, scored on the withheld bag, sits near the
    floor (the nominal filter's anchors left it at 5.09 floors on case 37's bag: the filter's states of
    the heavier tip are off by more than the modal basis map mends), and the diagnosis closes the gap."""
    from hubbeam_ros.gap.diagnosis import _score, prepare

    over = {"beam.point_mass": 0.0404}
    st = {"friction": {"law": "nominal"}}
    v_fit, th_fit = excitation("pulses", 37, 20.0)
    v_val, th_val = excitation("steps", 37, 20.0)
    fit = _record(st, v_fit, 41, over, th_fit)
    val = _record(st, v_val, 42, over, th_val)
    p = prepare(val, RIG, "validate")
    truth = nominal_spec(RIG).with_(rig_overrides=tuple(over.items()))
    g, _ = _score([nominal_spec(RIG), truth], [p], "val", RIG)
    print(f"\nwithheld steps bag: nominal {g[0]:.2f} floors, the hidden rig's model {g[1]:.2f}")
    assert g[0] > 3.0 and g[1] < 1.25
    d = diagnose(fit, [val], effects=("tip_mass", "modal_damping", "input_delay", "strain_gain"))
    v = d.doc["verdict"]
    print(f"verdict {v['effect']} {v['params']} gap {v['gap_before']:.2f} -> {v['gap_after']:.2f}")
    assert v["effect"] == "tip_mass" and v["params"]["point_mass"] == pytest.approx(0.0404, abs=0.002)
    assert v["gap_after"] < 1.3


def test_a_delay_under_a_heavier_tip_is_found_jointly_from_the_first_fits_anchors():
    """A 4.6 ms input delay under a 0.0362 kg tip (development benchmark case 31's draw), 20 s bags: the
    tip mass alone absorbs part of the delay's lag (it fits 0.0378 kg). The fit segments of the specs with
    a tip mass are anchored by the filter of the first tip-mass fit's rig (the nominal filter's states of
    the heavier tip are off), and the screen searches the tip mass about its single fit: the pair is
    found and earns its place. (Before: verdict tip_mass 0.0378 kg, 2.54 floors left; the best pair
    tip_mass + modal_damping, 2.70.)"""
    over = {"beam.point_mass": 0.0362}
    st = {"friction": {"law": "nominal"}, "effects": {"input_delay": 0.0046}}
    v_fit, th_fit = excitation("pulses", 31, 20.0)
    v_val, th_val = excitation("steps", 31, 20.0)
    fit = _record(st, v_fit, 41, over, th_fit)
    val = _record(st, v_val, 42, over, th_val)
    d = diagnose(fit, [val], effects=("tip_mass", "modal_damping", "input_delay", "strain_gain",
                                      "viscous_friction", "motor_gain"))
    v = d.doc["verdict"]
    print(f"\nverdict {v['effect']} {v['params']} gap {v['gap_before']:.2f} -> {v['gap_after']:.2f}; {v.get('best_two')}")
    assert v["effect"] == "input_delay+tip_mass" and v["effects"] == ["tip_mass", "input_delay"]
    assert v["params"]["point_mass"] == pytest.approx(0.0362, abs=0.001)
    assert v["params"]["delay"] == pytest.approx(0.0046, abs=0.0005)
    assert v["gap_after"] < 1.25 and v["gap_before"] > 5.0


def test_a_pair_earns_its_place_over_a_single_already_near_the_floor(tmp_path):
    """The development benchmark's case 14 (30 s bags: a 3.4 ms delay under a 0.033 kg tip): the tip mass
    alone leaves 1.17 floors on the withheld bags, within the floor's own uncertainty (1.25 floors), and
    the pair reaches 0.85, below the floor. A pair near the floor must gain at least that uncertainty
    (0.25 floors) as well as half of what the single leaves above the floor; it was barred outright."""
    from hubbeam_ros.gap.benchmark import make_case_bags

    case = make_case_bags("input_delay+tip_mass", 14, tmp_path)
    fit = recording_from_bag(case["bags"]["fit"]["path"])
    vals = [recording_from_bag(case["bags"][r]["path"]) for r in ("val1", "val2")]
    d = diagnose(fit, vals)
    v = d.doc["verdict"]
    single = d.doc["ranking"][0]
    print(f"\nbest single {single['effect']} {single['gap_after']:.2f}; verdict {v['effect']} {v['params']} "
          f"gap {v['gap_before']:.2f} -> {v['gap_after']:.2f}; {v.get('best_two')}")
    assert single["effect"] == "tip_mass" and single["gap_after"] < 1.25 * v["floor"]
    assert v["effect"] == "input_delay+tip_mass"
    assert v["gap_after"] <= single["gap_after"] - 0.25 * v["floor"] and v["gap_after"] < v["floor"]
    truth = case["truth"]
    assert v["params"]["point_mass"] == pytest.approx(truth["tip_mass"]["point_mass"], rel=0.05)
    assert v["params"]["delay"] == pytest.approx(truth["input_delay"]["delay"], abs=0.001)


def test_a_value_on_the_bound_of_its_search_range_is_recognised():
    """_on_bound: a tip mass at 2.5 x the datasheet's (the box's top) and a delay of 0 s (its floor) are on a
    bound; values inside the box, or names no candidate has, are not."""
    from hubbeam_ros.gap.candidates import candidates
    from hubbeam_ros.gap.diagnosis import _on_bound

    cands = candidates(nominal_spec(RIG))
    m_hi = 2.5 * RIG.m_d
    assert _on_bound(cands, {"point_mass": m_hi}) == [("point_mass", pytest.approx(m_hi), "upper")]
    assert _on_bound(cands, {"delay": 0.0, "gain": 1.1}) == [("delay", 0.0, "lower")]
    assert _on_bound(cands, {"point_mass": 0.999 * m_hi, "zeta_1": RIG.zeta[0], "no_such": 1.0}) == []
