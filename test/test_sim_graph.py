"""The whole graph on the embedded runtime (``hubbeam sim``), bag replay, the plug-in seam."""

import json
import math

import numpy as np
import pytest

from hubbeam_ros.cli import main as cli
from hubbeam_ros.rig import load_rig, load_rig_dict
from hubbeam_ros.runtime.bag import read_bag
from hubbeam_ros.runtime.replay import replay
from hubbeam_ros.runtime.sim import run_sim

RIG = load_rig()


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """One seeded 16 s run from 0.3 rad, recorded (the demo's case, shortened)."""
    d = tmp_path_factory.mktemp("sim")
    res = run_sim(seed=1, duration=16.0, initial_angle=0.3, out=d / "bag")
    return res, d / "bag"


def test_graph_captures_and_reaches_the_fine_spec(sim_run):
    res, _ = sim_run
    s = res.summary
    # contract keys; the spot enters the 20 mm range during the slew and the true spot then
    # stays within 50 um (datasheet fine specification) to the end of the run
    for key in ("captured_at", "in_spec_at", "hold_rms_m", "hold_max_m", "final_phase"):
        assert key in s
    assert s["captured_at"] is not None and s["captured_at"] < 6.0
    assert s["in_spec_at"] is not None and s["in_spec_at"] < 14.0
    assert s["hold_max_m"] <= RIG.fine_bound
    assert s["final_phase"] == "hold"
    phases = [e["phase"] for e in s["phase_timeline"]]
    assert phases[:2] == ["coarse", "fine"]


def test_bag_holds_every_topic_and_the_supervisor_is_the_only_commander(sim_run):
    res, bag = sim_run
    data = read_bag(bag, topics=["encoder", "strain", "psd", "motor/cmd", "plant/truth", "pointing/status",
                                 "coarse/cmd", "fine/cmd", "/diagnostics", "/tf"])
    n = len(data["plant/truth"])
    assert n == 16000
    for t in ("encoder", "strain", "psd", "motor/cmd", "coarse/cmd", "fine/cmd"):
        assert len(data[t]) == n, t
    # commands on DAC levels within the amplifier limit
    v = data["motor/cmd"]["voltage"]
    assert np.max(np.abs(v)) <= RIG.v_max
    np.testing.assert_allclose(v / RIG.dac_lsb, np.round(v / RIG.dac_lsb), atol=1e-9)
    assert data.available["/hubbeam/motor/cmd"] == "hubbeam_msgs/msg/MotorCommand"
    assert len(data["/diagnostics"]) >= 15  # 1 Hz


def test_replay_reproduces_recorded_commands_and_shows_a_retune(sim_run):
    _, bag = sim_run
    same = replay(bag, "fine_controller")
    out = same.outputs["/hubbeam/fine/cmd"]
    assert out["compared"] == 16000 and out["voltage_max_diff"] == 0.0  # deterministic, bit for bit
    other = replay(bag, "fine_controller", {"hold_rolloff_hz": 6.0})
    assert other.outputs["/hubbeam/fine/cmd"]["voltage_rms_diff"] > 0.0


def test_sim_cli_writes_contract_json(tmp_path):
    js = tmp_path / "s.json"
    rc = cli(["sim", "--duration", "1.0", "--seed", "3", "--out", str(tmp_path / "b"), "--json", str(js), "--quiet"])
    assert rc == 0
    doc = json.loads(js.read_text())
    assert set(doc) >= {"captured_at", "in_spec_at", "hold_rms_m", "hold_max_m", "final_phase"}
    assert doc["final_phase"] == "coarse"  # 1 s is mid-slew from the default start


def test_sim_refuses_to_overwrite_a_bag_and_names_the_fix(tmp_path, capsys):
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "notes.txt").write_text("keep me")
    rc = cli(["sim", "--duration", "0.1", "--out", str(tmp_path / "b"), "--quiet"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "b" in err and (tmp_path / "b" / "notes.txt").read_text() == "keep me"


def test_plugin_plant_drives_the_same_graph(tmp_path, monkeypatch):
    """Any module following the plant contract runs the graph (here an independent Rayleigh-Ritz model)."""
    import pathlib
    import sys

    monkeypatch.syspath_prepend(str(pathlib.Path(__file__).resolve().parents[1]))
    res = run_sim(seed=2, duration=16.0, initial_angle=-0.2, plant="examples.rayleigh_ritz_plant:make_plant")
    s = res.summary
    assert s["plant"] == "examples.rayleigh_ritz_plant:make_plant"
    # a plant with one mode per beam and no stiction: the probe finds a free hub and the
    # free-hub LQG (robust to the missing 6.9 Hz mode) brings its spot within 50 um
    assert s["captured_at"] is not None and s["captured_at"] < 4.0
    assert s["in_spec_at"] is not None and s["in_spec_at"] < 12.0
    assert s["hold_max_m"] <= RIG.fine_bound


def test_rig_yaml_numbers_are_numbers():
    """YAML 1.1 reads 34.1e9 as a string; every rig number must load as a number for plug-ins."""
    def walk(d, path=""):
        for k, v in d.items():
            p = f"{path}.{k}" if path else k
            if isinstance(v, dict):
                yield from walk(v, p)
            else:
                yield p, v

    for p, v in walk(load_rig_dict()):
        if p in ("standin.friction_law", "standin.geometry"):
            continue
        vals = v if isinstance(v, list) else [v]
        assert all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in vals), (p, v)
