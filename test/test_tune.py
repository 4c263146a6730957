"""``hubbeam tune``: scenarios, the search on both engines, and the parameter file it writes.

The figures a tuning reports must come back when the written file is loaded in
``hubbeam sim --params`` (the same graph, seeds and plant, run in this process
instead of a worker); the process pool and the Dask cluster must give the same
runs (the search is deterministic, the engine only schedules). Whether tuning
improves held-out scenarios is measured in the README (issue 9), not here: it
takes minutes.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hubbeam_ros.parameters import ParameterError, load_graph_params, write_graph_params
from hubbeam_ros.runtime.tune import Knob, Scenario, TuneError, TuneSetup, load_setup, run_cost, tune

KNOBS = (Knob("supervisor.handoff_samples", 100, 300, integer=True), Knob("coarse_controller.slew_time", 2.0, 4.0))


def _setup() -> TuneSetup:
    return TuneSetup(train=[Scenario("t0", 1, 0.2, 10.0)], held_out=[Scenario("h0", 11, -0.15, 10.0)],
                     knobs=KNOBS, budget=(1, 0))


def test_scenario_file_errors_say_what_and_where(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("train:\n  - {seed: 1, angle: 0.3}\n")
    with pytest.raises(TuneError, match=r"train\[0\] has unknown key\(s\) angle"):
        load_setup(f)
    f.write_text("train:\n  - {seed: 1}\nsearch:\n  coarse_controller.slew_time: {low: 5.0, high: 2.0}\n")
    with pytest.raises(TuneError, match="need low < high"):
        load_setup(f)
    f.write_text("duration: 8.0\ntrain:\n  - {seed: 1, initial_angle: 0.1}\nheld_out:\n  - {seed: 9}\n")
    s = load_setup(f)
    assert (s.train[0].seed, s.train[0].duration, s.held_out[0].initial_angle) == (1, 8.0, 0.3)
    with pytest.raises(TuneError, match="no scenarios"):
        load_setup(None)


def test_the_shipped_scenario_file_loads():
    from pathlib import Path

    s = load_setup(Path(__file__).resolve().parents[1] / "examples" / "tune_scenarios.yaml")
    assert len(s.train) == 3 and len(s.held_out) == 3 and len(s.knobs) == 7


def test_a_run_that_never_reaches_spec_costs_more_than_any_that_does():
    late = run_cost({"in_spec_at": 15.9, "hold_rms_m": 1.0, "hold_max_m": 1.0, "final_phase": "hold",
                     "max_command_v": 1.0}, 16.0, 8.0)
    never = run_cost({"in_spec_at": None, "hold_rms_m": 1e-6, "hold_max_m": 1e-6, "final_phase": "fine",
                      "max_command_v": 1.0}, 16.0, 8.0)
    over = run_cost({"in_spec_at": 5.0, "hold_rms_m": 1e-6, "hold_max_m": 1e-6, "final_phase": "hold",
                     "max_command_v": 9.0}, 16.0, 8.0)
    assert late["cost"] < never["cost"] < over["cost"]
    assert not over["feasible"]


def test_graph_parameter_files_round_trip_and_refuse_unknown_nodes(tmp_path):
    p = write_graph_params(tmp_path / "p.yaml", {"supervisor": {"handoff_samples": 120}, "coarse_controller": {"slew_time": 3.0}})
    got = load_graph_params(p, ["supervisor", "coarse_controller", "fine_controller"])
    assert got == {"supervisor": {"handoff_samples": 120}, "coarse_controller": {"slew_time": 3.0}}
    assert isinstance(got["coarse_controller"]["slew_time"], float)  # a ROS double stays a double (3.0, not 3)
    assert isinstance(got["supervisor"]["handoff_samples"], int)
    p.write_text("/**/supervisr:\n  ros__parameters: {handoff_samples: 1}\n")
    with pytest.raises(ParameterError, match="'/\\*\\*/supervisr' names no node"):
        load_graph_params(p, ["supervisor"])


def test_tune_figures_come_back_from_its_parameter_file_in_hubbeam_sim(tmp_path):
    doc = tune(_setup(), workers=2)
    assert doc["engine"].startswith("process pool")
    assert doc["train"]["after"]["cost"] <= doc["train"]["before"]["cost"]  # the start is a candidate
    params = write_graph_params(tmp_path / "tuned.yaml", doc["chosen"])
    sc = _setup().held_out[0]
    js = tmp_path / "sim.json"
    p = subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "sim", "--params", str(params), "--seed", str(sc.seed),
                        "--initial-angle", str(sc.initial_angle), "--duration", str(sc.duration), "--quiet",
                        "--out", str(tmp_path / "bag"), "--json", str(js)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    s = json.loads(js.read_text())
    run = doc["held_out"]["after_runs"][0]  # run by a worker process of the pool
    again = run_cost(s, sc.duration, doc["command_limit"])
    assert again == {k: run[k] for k in again}, (again, run)


def test_the_dask_local_cluster_runs_the_same_search():
    pytest.importorskip("distributed")
    a = tune(_setup(), workers=1)
    b = tune(_setup(), workers=2, cluster="local")
    assert b["engine"].startswith("Dask LocalCluster")
    assert [c["cost"] for c in b["candidates"]] == [c["cost"] for c in a["candidates"]]
    assert b["chosen"] == a["chosen"]
