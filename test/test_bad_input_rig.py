"""Bad rig configurations (issue 8): every value typed and range-checked, the key named,
every problem reported at once, nothing applied; the CLI exits 2 with the message."""

from __future__ import annotations

import copy
import os
import subprocess
import sys

import pytest
import yaml

from hubbeam_ros.errors import HubbeamError, RigConfigError
from hubbeam_ros.rig import load_rig, load_rig_dict, with_overrides
from hubbeam_ros.rig.params import Rig, rig_problems

BASE = load_rig_dict()


def _one(key: str, value):
    return with_overrides(BASE, {key: value})


# (key, bad value, a phrase the message must hold about what is allowed)
BAD = [
    ("beam.point_mass", -0.0271, "> 0"),
    ("beam.point_mass", 0.0, "> 0"),
    ("beam.length", 0.0, "> 0"),
    ("beam.thickness", 0.2, "less than beam.height"),
    ("beam.point_mass_position", 1.2, "x_d <= beam.length"),
    ("beam.gauge_position", 1.0, "x_g < beam.length"),
    ("beam.gauge_position", -0.01, "0 <= x_g"),
    ("beam.damping_ratio", [0.0, 0.015], "(0, 1)"),
    ("beam.damping_ratio", [0.01, 1.0], "(0, 1)"),
    ("beam.damping_ratio", [0.01], "at least two"),
    ("beam.damping_ratio_higher", 1.5, "(0, 1)"),
    ("hub.inertia", -1.0, "> 0"),
    ("motor.voltage_limit", 0.0, "> 0"),
    ("motor.resistance", float("nan"), "finite"),
    ("motor.dac_bits", 12.5, "whole number"),
    ("motor.dac_bits", 0, "1 to 32"),
    ("friction.coulomb", -0.05, "> 0"),
    ("friction.viscous", -0.01, ">= 0"),
    ("friction.tanh_velocity", 0.0, "> 0"),
    ("friction.breakaway_ratio_range", [1.6, 1.1], "lo < hi"),
    ("friction.breakaway_ratio_range", [0.5, 1.6], "1 <= lo"),
    ("friction.presliding_range", [3e-6], "lo < hi"),
    ("friction.breakaway_ratio", 2.0, "inside friction.breakaway_ratio_range"),
    ("friction.presliding", 1e-3, "inside friction.presliding_range"),
    ("friction.presliding_damping_ratio", 0.0, "(0, 1)"),
    ("sensors.strain_noise_lsb", -0.5, ">= 0"),
    ("sensors.psd_noise_lsb", -1.0, ">= 0"),
    ("sensors.psd_range_radius", 0.02, "at most sensors.psd_full_scale"),
    ("sensors.psd_distance", 0.5, "beyond the laser"),
    ("sensors.encoder_counts_per_rev", 86400.0, "whole number"),
    ("specification.fine_bound", 0.02, "below specification.coarse_capture_radius"),
    ("specification.coarse_capture_radius", 0.05, "at most sensors.psd_range_radius"),
    ("standin.friction_law", "coulomb", "lugre"),
    ("standin.substep", 0.01, "one sample period"),
    # types: a string names the key (YAML 1.1 reads 34.1e9 as text), a boolean is no number
    ("beam.youngs_modulus", "34.1e9", "3.41e+10"),
    ("friction.coulomb", "lots", "write a number"),
    ("hub.inertia", True, "boolean"),
    ("beam.damping_ratio", 0.01, "a list"),
]


@pytest.mark.parametrize("key,value,allowed", BAD, ids=[f"{k}={v!r}" for k, v, _ in BAD])
def test_each_bad_value_is_refused_with_its_key(key, value, allowed):
    d = _one(key, value)
    before = copy.deepcopy(d)
    with pytest.raises(RigConfigError) as err:
        Rig.from_dict(d)
    msg = str(err.value)
    line = next((ln for ln in msg.splitlines() if ln.strip().startswith(key)), None)
    assert line is not None, msg
    assert allowed in line, line
    assert "nothing applied" in msg.splitlines()[0]
    assert len(err.value.problems) == 1, msg  # the base file is fine: only this key is reported
    assert d == before or key == "motor.resistance"  # the input is not touched (NaN != NaN)
    assert isinstance(err.value, HubbeamError) and isinstance(err.value, ValueError)


def test_the_shipped_rig_has_no_problem():
    assert rig_problems(BASE) == []


def test_every_problem_is_reported_at_once():
    d = with_overrides(BASE, {"beam.point_mass": -1.0, "friction.viscous": "x", "friction.presliding_range": [3e-5, 3e-6],
                              "sensors.psd_bits": 12.0})
    with pytest.raises(RigConfigError) as err:
        load_rig(d)
    keys = [p[0] for p in err.value.problems]
    assert keys == ["beam.point_mass", "friction.viscous", "friction.presliding_range", "sensors.psd_bits"]
    assert "4 bad values" in str(err.value)


def test_missing_key_and_typo_are_named():
    d = copy.deepcopy(BASE)
    d["beam"]["point_mas"] = d["beam"].pop("point_mass")
    with pytest.raises(RigConfigError) as err:
        load_rig(d)
    msg = str(err.value)
    assert "beam.point_mass = (missing)" in msg
    assert "beam.point_mas" in msg and "did you mean 'beam.point_mass'" in msg


def test_integers_where_a_float_is_meant_are_accepted_as_floats():
    """A physical quantity written 4 (not 4.0) is 4.0 V/ohm/...; counts stay integers."""
    r = load_rig(with_overrides(BASE, {"motor.resistance": 4, "beam.length": 1}))
    assert r.R == 4.0 and isinstance(r.R, float) and r.L == 1.0
    assert isinstance(r.dac_bits, int)


def test_point_mass_at_the_tip_is_allowed():
    assert load_rig(with_overrides(BASE, {"beam.point_mass_position": 1.0})).x_d == 1.0


def _cli(args, env_extra=None):
    env = dict(os.environ, **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", *args], capture_output=True, text=True, env=env,
                          timeout=120)


def test_cli_model_exits_2_naming_file_and_key(tmp_path):
    d = copy.deepcopy(BASE)
    d["beam"]["point_mass"] = -0.0271
    d["friction"]["coulomb"] = "0.05 N m"
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(d))
    r = _cli(["model", "--rig", str(p)])
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""  # no modes printed for a negative mass
    assert str(p) in r.stderr
    assert "beam.point_mass = -0.0271" in r.stderr and "friction.coulomb = '0.05 N m'" in r.stderr


def test_cli_sim_exits_2_on_a_bad_rig_file(tmp_path):
    d = copy.deepcopy(BASE)
    d["sensors"]["psd_noise_lsb"] = -1.0
    p = tmp_path / "rig.yaml"
    p.write_text(yaml.safe_dump(d))
    r = _cli(["sim", "--duration", "0.1", "--out", str(tmp_path / "bag"), "--quiet"], {"HUBBEAM_RIG": str(p)})
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "sensors.psd_noise_lsb = -1.0" in r.stderr
    assert not (tmp_path / "bag").exists()  # nothing started


def test_cli_model_on_invalid_yaml_exits_2(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text("beam: [1, 2\n")
    r = _cli(["model", "--rig", str(p)])
    assert r.returncode == 2 and "not valid YAML" in r.stderr and str(p) in r.stderr
