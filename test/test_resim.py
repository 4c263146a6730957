"""``hubbeam resim``: a bag's run re-simulated closed loop on a model (hubbeam_ros/runtime/resim.py).

The reference is a run recorded by ``hubbeam sim`` on the nominal model's plant (the plug-in
``hubbeam_ros.gap.model_file:nominal_plant``): re-simulated on the nominal model with the same
parameters, the run must come back sample for sample; with another parameter, the plant must answer
the new commands (the spot goes where the new target says).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from hubbeam_ros.rig import load_rig
from hubbeam_ros.rig.friction import SpringStiction
from hubbeam_ros.runtime.bag import read_bag
from hubbeam_ros.runtime.resim import resim
from hubbeam_ros.runtime.sim import run_sim

RIG = load_rig()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("resim") / "rec"
    run_sim(seed=0, duration=12.0, initial_angle=0.25, plant="hubbeam_ros.gap.model_file:nominal_plant", out=out)
    return out


def test_unchanged_parameters_on_the_recorded_model_repeat_the_run(recorded, tmp_path):
    doc = resim(recorded, out=tmp_path / "re", structure="fitted")
    assert doc["start"]["initial_angle"] == 0.25 and doc["start"]["angle_from"] == "plant/truth"
    assert doc["start"]["duration"] == pytest.approx(12.0)
    assert doc["trace_compared_samples"] > 9000 and doc["trace_rms_difference_m"] == 0.0
    assert doc["resimulated"] == doc["recorded"]


def test_a_changed_parameter_acts_on_a_plant_that_answers(recorded, tmp_path):
    # a new target, 0.1 mm (the supervisor sends it with its start requests): the re-simulated spot
    # holds there, the recorded one at 0
    doc = resim(recorded, out=tmp_path / "re", sets={"supervisor": {"target_x": 1e-4}})
    psd = read_bag(tmp_path / "re", topics=["psd"])["psd"]
    t, x, ok = psd.t, psd["x"], psd["in_range"]
    tail = x[(t > t[-1] - 2.0) & ok]
    assert abs(float(np.mean(tail)) - 1e-4) < 5e-6
    assert doc["trace_rms_difference_m"] > 5e-5  # the traces part


def test_the_diagnosed_model_file_becomes_the_plant(tmp_path):
    from hubbeam_ros.gap.model_file import model_plant

    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump({
        "format": "hubbeam-model/1", "effect": "hub_stiction", "rig_overrides": {},
        "friction": {"law": "spring", "k_p": 5000.0, "breakaway": 0.06, "coulomb": 0.05, "viscous": 0.01, "damping": 3.0},
        "effects": {"motor_gain": 1.1, "deadzone": 0.0, "input_delay": 0.0, "strain_gain": 1.0, "psd_tilt": 0.0},
        "n_modes": 2}))
    p = model_plant(f)
    assert isinstance(p.friction, SpringStiction) and p.friction.k_p == 5000.0 and p.friction.breakaway == 0.06
    assert p.effects["motor_gain"] == 1.1 and p.model.n_modes == 2 and p.geometry == "first_order"
    # the same effect on the datasheet's rig converged (resim's default): the floor's modes, exact geometry
    from hubbeam_ros.gap.floor import FLOOR_MODES

    c = model_plant(f, structure="converged")
    assert c.model.n_modes == FLOOR_MODES and c.geometry == "exact"
    assert c.friction.k_p == 5000.0 and c.effects["motor_gain"] == 1.1
    with pytest.raises(ValueError, match="converged"):
        model_plant(f, structure="5 modes")


def test_resim_errors_name_what_is_wrong_and_exit_2(recorded, tmp_path):
    for args, says in ((["/no/such/bag"], "does not exist"),
                       ([str(recorded), "--model", str(tmp_path / "none.yaml")], "no such file")):
        r = subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "resim", *args, "--out", str(tmp_path / "o"),
                            "--quiet"], capture_output=True, text=True)
        assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_the_sensor_noise_is_estimated_from_the_bag(recorded, tmp_path):
    """The gauges' and the PSD's noise read off the readings (second differences): the datasheet's 0.5 and
    1.0 LSB from a datasheet bag, within 5 %; 1.5 and 3.0 LSB from a bag whose drivers had those."""
    from hubbeam_ros.rig.params import load_rig_dict, with_overrides
    from hubbeam_ros.runtime.resim import bag_noise

    est = bag_noise(read_bag(recorded, topics=["strain", "psd"]), RIG)
    assert est["strain_noise_lsb"] == pytest.approx(0.5, rel=0.05)
    assert est["psd_noise_lsb"] == pytest.approx(1.0, rel=0.05)
    rig_file = tmp_path / "noisy.yaml"
    rig_file.write_text(yaml.safe_dump(with_overrides(load_rig_dict(), {"sensors.strain_noise_lsb": 1.5,
                                                                         "sensors.psd_noise_lsb": 3.0})))
    noisy = tmp_path / "noisy"
    run_sim(seed=3, duration=12.0, initial_angle=0.25, out=noisy,
            node_overrides={"strain_driver": {"rig_file": str(rig_file)}, "psd_driver": {"rig_file": str(rig_file)}})
    est = bag_noise(read_bag(noisy, topics=["strain", "psd"]), RIG)
    assert est["strain_noise_lsb"] == pytest.approx(1.5, rel=0.05)
    assert est["psd_noise_lsb"] == pytest.approx(3.0, rel=0.05)
    doc = resim(noisy, out=tmp_path / "re", structure="fitted")
    assert doc["sensor_noise_lsb"]["used"] == {k: round(est[k], 4) for k in est}


def test_an_operators_point_and_stop_calls_are_found_in_the_bag_and_made_again(tmp_path):
    """A run begun by an operator (autostart off): point(0) at 0.5 s, point(+1 mm) at 9 s, stop at 13 s.
    resim finds the three calls in the supervisor's stage requests (not in the bag as calls: a bench bag
    has no record of service calls) and the re-simulated run is the recorded one, sample for sample."""
    from hubbeam_ros.nodes import messages as M

    rec = tmp_path / "op"
    calls = [(0.5, "supervisor", "point", M.point_request(0.0)), (9.0, "supervisor", "point", M.point_request(1e-3)),
             (13.0, "supervisor", "stop", M.trigger_request())]
    run_sim(seed=0, duration=14.0, initial_angle=0.25, plant="hubbeam_ros.gap.model_file:nominal_plant", out=rec,
            node_overrides={"supervisor": {"autostart": False}}, calls=calls)
    doc = resim(rec, out=tmp_path / "re", structure="fitted")
    found = doc["operator_calls"]
    assert [(c["service"], c["target_x"]) for c in found] == [("point", 0.0), ("point", 1e-3), ("stop", None)]
    assert [c["t"] for c in found] == pytest.approx([0.5, 9.0, 13.0], abs=1e-3)
    assert doc["start"]["start"].startswith("point(0)")
    assert doc["trace_compared_samples"] > 9000 and doc["trace_rms_difference_m"] == 0.0


def test_noise_draws_give_the_spread_of_each_score_on_the_model(recorded, tmp_path):
    """``--noise-draws 2``: two more re-simulations with the sensor drivers seeded 1 and 2. The bag's own
    run is the nominal model's with seed 0, so the draws are that same rig read with other noise: each
    must reach the bound and stay in it to the end, their readings must differ (the seeds act), and the
    summary must count the draws below the recorded run from their values."""
    doc = resim(recorded, sets=None, out=tmp_path / "re", noise_draws=2, workers=2, structure="fitted")
    nd = doc["noise_draws"]
    print("\n", {k: nd[k]["values"] for k in ("in_spec_at", "hold_rms_m")}, doc["recorded"])
    assert nd["n"] == 2 and nd["seeds"] == [1, 2]
    for k in ("in_spec_at", "hold_rms_m", "hold_max_m"):
        vals = nd[k]["values"]
        assert all(v is not None for v in vals) and nd[k]["never"] == 0
        assert nd[k]["below_recorded"] == sum(v < doc["recorded"][k] for v in vals)
    rms = nd["hold_rms_m"]["values"] + [doc["recorded"]["hold_rms_m"]]
    assert len(set(rms)) == 3  # three noise draws, three different holds
    r = subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "resim", str(recorded), "--out", str(tmp_path / "cli"),
                        "--noise-draws", "-1"], capture_output=True, text=True)
    assert r.returncode == 2 and "--noise-draws must be >= 0" in r.stderr
