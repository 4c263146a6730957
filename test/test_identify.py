"""The identification experiment on the stand-in, through the whole graph, and what `hubbeam identify` finds.

The experiment (the supervisor's ``excite``, hubbeam_ros/control/experiment.py) runs on the embedded
runtime's graph (`hubbeam sim --excite`), on a stand-in whose PSD is tilted by a hidden angle
(`make_tilted_standin`: drawn per seed, 8 to 20 deg) and on the plain stand-in (no tilt). The
estimates come from the bag alone (hubbeam_ros/gap/identify.py reads the sensor, command and status
topics, never /plant/truth); they are checked against things the estimator never sees:

* the PSD tilt: the angle the stand-in drew (``draw_tilt``);
* the presliding stiffness: the hub's true angle in the bag's /plant/truth against the motor torque
  over the same probe windows (the compliance the hub really had under the probe), and, loosely, the
  stand-in's LuGre stiffness ``sigma0``, which a probe under the DAC's steps reads low (the bristles
  creep under the hub's ringing: see the README);
* an everyday pointing run: it rests on one count, and must say it cannot pin the tilt.
"""

from __future__ import annotations

import json
import math

import pytest

from hubbeam_ros.gap.identify import identify_bags
from hubbeam_ros.gap.recording import recording_from_bag
from hubbeam_ros.gap.truth import probe_compliance
from hubbeam_ros.rig import load_rig
from hubbeam_ros.rig.standin import TILT_RANGE_DEG, draw_friction, draw_tilt
from hubbeam_ros.runtime.sim import DRIVERS, run_sim
from hubbeam_ros.nodes.messages import trigger_request

EXCITE_AT = 12.0  # s: the spot is held by then (HOLD at about 10 s from these starts)
DURATION = 200.0  # s: the experiment takes about 160 s


def _experiment(tmp_path_factory, seed, angle, plant):
    out = tmp_path_factory.mktemp(f"excite{seed}") / "bag"
    res = run_sim(seed=seed, duration=DURATION, initial_angle=angle, plant=plant, out=out,
                  calls=[(EXCITE_AT, "supervisor", "excite", trigger_request())])
    return out, res.summary


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    out, summary = _experiment(tmp_path_factory, 3, 0.2, "hubbeam_ros.rig.standin:make_tilted_standin")
    return out, summary, identify_bags([out], load_rig())


@pytest.fixture(scope="module")
def level(tmp_path_factory):
    out, summary = _experiment(tmp_path_factory, 4, -0.25, None)
    return out, summary, identify_bags([out], load_rig())


def test_the_experiment_runs_to_its_end_on_the_psd_within_the_amplifier_and_the_spot_is_held_again(tilted):
    out, s, _ = tilted
    rig = load_rig()
    details = [e["detail"] for e in s["phase_timeline"]]
    print(json.dumps(s["phase_timeline"], indent=1), s["calls"])
    assert "success=True" in s["calls"][0]["answer"]
    assert any(d.startswith("excite: done") for d in details)
    assert not any("aborted" in d for d in details)
    assert s["final_phase"] == "hold" and s["hold_max_m"] < rig.fine_bound
    assert s["max_command_v"] <= rig.v_max
    rec = recording_from_bag(out)
    k0 = int(EXCITE_AT / rec.dt)
    assert rec.psd_valid[k0:].all()  # the spot never left the PSD during the experiment


def test_the_tilt_is_found_and_its_interval_holds_the_hidden_one(tilted):
    _, _, doc = tilted
    e = doc["psd_scale"]
    truth = math.degrees(draw_tilt(3))
    lo, hi = e["tilt_deg_95"]
    print(f"\ntilt {e['tilt_deg']:.2f} deg, 95 % [{lo:.2f}, {hi:.2f}], truth {truth:.2f}; "
          f"scale {e['scale']:.5f} +/- {e['sigma']:.5f}; {e['n_points']} rest points on {e['n_cells']} counts")
    assert TILT_RANGE_DEG[0] <= truth <= TILT_RANGE_DEG[1]
    assert e["pinned"] and e["tilt_found"]
    assert lo <= truth <= hi
    assert abs(e["tilt_deg"] - truth) < 1.0  # README: 10.04 deg found for 10.52 deg
    assert hi - lo < 2.5  # README: [9.23, 10.73] deg


def test_a_level_psd_is_not_called_tilted(level):
    _, s, doc = level
    e = doc["psd_scale"]
    print(f"\nscale {e['scale']:.5f}, 95 % {e['scale_95']}; {e['reason']}")
    assert any(d["detail"].startswith("excite: done") for d in s["phase_timeline"])
    assert e["pinned"] and not e["tilt_found"]
    assert e["scale_95"][0] <= 1.0 <= e["scale_95"][1] + 1e-12 or e["scale_95"][1] < 1.0
    assert e["smallest_tilt_deg"] < 8.0  # the experiment tells the smallest tilt of TILT_RANGE_DEG from none


@pytest.mark.parametrize("case", ["tilted", "level"])
def test_the_presliding_stiffness_from_the_probe_holds_the_hubs_true_compliance(case, request):
    bag, _, doc = request.getfixturevalue(case)
    rig = load_rig()
    seed = 3 if case == "tilted" else 4
    f = draw_friction(rig, seed)
    sigma0 = f["breakaway_ratio"] * rig.coulomb / f["presliding"]
    p = doc["presliding"][0]
    true_k = probe_compliance(bag, rig)
    lo, hi = p["k_p_95"]
    print(f"\n{case}: k_p {p['k_p']:.0f} +/- {p['sigma']:.0f}, 95 % [{lo:.0f}, {hi:.0f}]; the hub's true "
          f"compliance {true_k:.0f}; LuGre sigma0 {sigma0:.0f} (ratio {p['k_p'] / sigma0:.3f})")
    assert p["cycles"] == 3
    assert lo <= true_k <= hi
    assert abs(p["k_p"] / true_k - 1.0) < 0.05  # README: 0.967 and 0.980
    assert 0.88 < p["k_p"] / sigma0 < 0.98  # README: 0.927 and 0.934 of sigma0 on these two stand-ins


def test_psd_readings_dropped_as_a_real_recorder_drops_them_still_give_both_estimates(tilted):
    """``ros2 bag record`` takes the PSD best effort: on a 200 s real-ROS run of the experiment (README) it
    lost 1.8 % of the readings, in runs of 1 to 6. The same losses cut into the embedded run's bag must not
    end the rests or the probe: the tilt's and the stiffness's intervals still hold the truth."""
    import numpy as np

    from hubbeam_ros.gap.identify import presliding_from_probe, probe_windows, psd_scale_from_rest, rest_points
    from hubbeam_ros.runtime.bag import read_bag

    bag, _, _ = tilted
    rig = load_rig()
    rec = recording_from_bag(bag)
    rng = np.random.default_rng(11)
    starts = rng.choice(rec.n - 10, size=int(0.018 * rec.n / 2.2), replace=False)
    for k, m in zip(starts, rng.choice([1, 2, 2, 2, 3, 6], size=len(starts))):
        rec.psd_x[k : k + m] = np.nan
        rec.psd_valid[k : k + m] = False
    print(f"\n{(~rec.psd_valid).mean():.2%} of the PSD readings dropped")
    fit = psd_scale_from_rest(rest_points(rec, rig), rig)
    truth = math.degrees(draw_tilt(3))
    assert fit.pinned and fit.tilt_found and fit.tilt_deg_95[0] <= truth <= fit.tilt_deg_95[1], fit
    st = read_bag(bag, topics=("pointing/status",))["pointing/status"]
    w = probe_windows(st, rec.meta.get("t0_ns", 0), rec.dt, rec.n)
    p = presliding_from_probe(rec, rig, w, fit.scale, fit.sigma)
    print(f"tilt {fit.tilt_deg:.2f} deg {fit.tilt_deg_95} (truth {truth:.2f}); k_p {p.k_p} {p.k_p_95}")
    assert p.cycles == 3 and p.k_p_95[0] <= probe_compliance(bag, rig) <= p.k_p_95[1], p.reason


def test_an_everyday_pointing_run_says_it_cannot_pin_the_tilt(tmp_path):
    out = tmp_path / "run"
    run_sim(seed=3, duration=30.0, initial_angle=0.2, plant="hubbeam_ros.rig.standin:make_tilted_standin", out=out)
    doc = identify_bags([out], load_rig())
    e = doc["psd_scale"]
    print(f"\n{e['reason']}")
    assert not e["pinned"] and not e["tilt_found"]
    assert "identification experiment" in e["reason"]
    assert doc["presliding"][0]["k_p"] is None and "no probe" in doc["presliding"][0]["reason"]


def test_a_non_finite_reading_inside_a_rest_makes_no_rest_point_and_leaves_the_posterior_finite():
    """A synthetic bag, no simulation: the hub at rest 3 s on each of two counts, the PSD reading it at a
    scale of 1.01 through 1 LSB of noise; one encoder sample and one PSD sample (flagged valid after the
    fact, as a damaged bag might leave it) are NaN inside the rests. The encoder's must end the rest (a NaN
    encoder once became count -2**63); the PSD's is a dropped reading, left out of its window's mean (a real
    ros2-bag-record bag drops about 2 % of them); the scale's posterior must stay finite and hold 1.01."""
    import numpy as np

    from hubbeam_ros.gap.identify import psd_scale_from_rest, rest_points
    from hubbeam_ros.gap.recording import Recording

    rig = load_rig()
    q, dt = rig.encoder_resolution, 1e-3
    n = 6000
    t = np.arange(n) * dt
    theta = np.where(t < 3.0, 5.3 * q, 6.2 * q)  # inside counts 5 and 6, off their centres
    rng = np.random.default_rng(0)
    x = 1.01 * rig.D * theta + 40e-6 + rng.normal(0.0, rig.psd_lsb, n)
    enc = np.round(theta / q) * q
    enc[1500] = np.nan
    rec = Recording(t=t, voltage=np.zeros(n), encoder=enc, strain_a=np.zeros(n), strain_b=np.zeros(n),
                    psd_x=x.copy(), psd_valid=np.ones(n, dtype=bool), source="synthetic")
    rec.psd_x[3200] = np.nan
    rec.psd_valid[:] = True
    pts = rest_points(rec, rig)
    assert pts and {p.count for p in pts} == {5, 6}
    assert all(math.isfinite(p.x) and math.isfinite(p.sigma) for p in pts)
    W = int(round(1.0 / dt))  # about one period of the stuck beam's mode
    assert not any(p.k <= 1500 < p.k + 0.9 * W for p in pts), "a rest point spans the NaN encoder sample"
    assert any(p.k <= 3200 < p.k + W for p in pts), "a dropped PSD reading ended the rest"
    fit = psd_scale_from_rest(pts, rig)
    assert fit.scale is not None and math.isfinite(fit.scale)
    lo, hi = fit.scale_95
    assert lo <= 1.01 <= hi


def test_the_diagnosis_names_the_tilt_the_experiment_pins_and_not_a_level_one(tilted, level, tmp_path):
    """`hubbeam diagnose --experiment BAG`: two 10 s pointing runs of the tilted stand-in cannot see its
    tilt (the benchmark's three tilt cases are `none` from such bags); with the experiment's rests the
    verdict names `psd_tilt`, its 95 % interval holding the hidden tilt, and the saved model carries
    the scale. The level stand-in's experiment adds no tilt to the same bags."""
    from hubbeam_ros.gap import diagnose
    from hubbeam_ros.gap.model_file import load_model, save_model

    recs = []
    for k, angle in enumerate((0.3, -0.2)):
        out = tmp_path / f"point{k}"
        run_sim(seed=3, duration=10.0, initial_angle=angle, plant="hubbeam_ros.rig.standin:make_tilted_standin",
                out=out, node_overrides={d: {"seed": 10 + k} for d in DRIVERS})  # the same rig, its own noise
        recs.append(recording_from_bag(out))
    effects = ("psd_tilt", "hub_stiction", "coulomb_friction", "motor_gain")  # the stand-in sticks (LuGre)
    truth = draw_tilt(3)
    d = diagnose(recs[0], recs[1:], effects=effects, identification=tilted[2])
    v = d.doc["verdict"]
    print(f"\nwith the tilted experiment: {v['effect']} {v['params']} +/- {v['param_sigma']}; {v['reason']}")
    assert "psd_tilt" in v["effects"] and v["effects"][-1] == "psd_tilt"
    assert v["effect"] == "+".join(sorted(v["effects"])) or v["effects"] == ["psd_tilt"] and v["effect"] == "psd_tilt"
    assert abs(v["params"]["tilt"] - truth) <= 1.96 * v["param_sigma"]["tilt"]
    save_model(d, tmp_path / "model.yaml")
    assert load_model(tmp_path / "model.yaml").psd_scale == pytest.approx(1.0 / math.cos(v["params"]["tilt"]), rel=1e-9)
    d2 = diagnose(recs[0], recs[1:], effects=effects, identification=level[2])
    v2 = d2.doc["verdict"]
    print(f"with the level experiment: {v2['effect']}; {v2['reason']}")
    assert "psd_tilt" not in v2["effects"] and "tilt" not in v2["params"]
    assert d2.doc["identifiability"]["experiment"]["psd_tilt"]["tilt_found"] is False
    # the command line: the same bags, every candidate, the experiment's bag read by hubbeam identify
    from hubbeam_ros.cli import main

    js = tmp_path / "d.json"
    assert main(["diagnose", str(tmp_path / "point0"), "--validate", str(tmp_path / "point1"), "--experiment",
                 str(tilted[0]), "--json", str(js), "--quiet"]) == 0
    v3 = json.loads(js.read_text())["verdict"]
    assert "psd_tilt" in v3["effects"] and v3["params"]["tilt"] == pytest.approx(v["params"]["tilt"], rel=1e-12)
