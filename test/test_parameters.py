"""Parameter typing as rcl types it (ROS-free): ParamSpec.check, parameter files, ``hubbeam sim --set``.

rcl (rcl_yaml_param_parser, rclpy's static typing) refuses an integer for a
double parameter, a double for an integer one and an integer element in a
double array; the embedded runtime and ``hubbeam sim --set`` refuse them the
same way, with the message rcl users know what to do with.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from hubbeam_ros import cli
from hubbeam_ros.nodes.graph import GRAPH, component_class
from hubbeam_ros.parameters import ParameterError, ParamSpec, check_params, config_dir, load_param_file, node_defaults

F = ParamSpec("gain", "float", "a double", low=0.0, high=10.0, unit="V")
I = ParamSpec("count", "int", "an integer", low=0, high=100)
A = ParamSpec("limits", "float_array", "a double array", low=0.0, high=5.0)
B = ParamSpec("flag", "bool", "a bool")


@pytest.mark.parametrize(
    ("spec", "value", "says"),
    [
        (F, 2, "parameter 'gain' of node 'n' is a double; write 2.0, not 2"),
        (F, np.int64(3), "parameter 'gain' of node 'n' is a double; write 3.0, not 3"),
        (F, True, "must be of type float"),
        (F, "2.0", "must be of type float"),
        (I, 2.0, "parameter 'count' of node 'n' is an integer; write 2, not 2.0"),
        (I, 2.5, "must be of type int"),
        (I, True, "must be of type int"),
        (A, [1.0, 2], "parameter 'limits' of node 'n' is a double array; write [1.0, 2.0], not [1.0, 2]"),
        (A, [True, 1.0], "must be of type float_array"),
        (B, 1, "must be of type bool"),
        (F, 11.0, "parameter 'gain' of node 'n' = 11.0 V is above its range [0.0, 10.0]"),
        (F, float("nan"), "must be finite"),
    ],
)
def test_check_refuses_what_rcl_refuses(spec, value, says):
    with pytest.raises(ParameterError) as e:
        spec.check(value, "n")
    assert says in str(e.value)


@pytest.mark.parametrize(("spec", "value", "typed"), [(F, 2.0, 2.0), (F, np.float64(1.5), 1.5), (I, 7, 7),
                                                      (A, [0.5, 4.0], [0.5, 4.0]), (A, [], []), (B, False, False)])
def test_check_accepts_the_right_types(spec, value, typed):
    out = spec.check(value, "n")
    assert out == typed and type(out) is type(typed)


def test_without_a_node_name_the_message_names_the_parameter_only():
    with pytest.raises(ParameterError, match=r"^parameter 'gain' is a double; write 2.0, not 2$"):
        F.check(2)


def test_check_params_names_the_node():
    with pytest.raises(ParameterError, match="parameter 'gain' of node 'toy' is a double; write 4.0, not 4"):
        check_params("toy", (F,), {"gain": 4})


def test_a_parameter_file_with_an_int_for_a_double_is_refused(tmp_path):
    f = tmp_path / "toy.yaml"
    f.write_text("/**/toy:\n  ros__parameters:\n    gain: 4\n")
    raw = load_param_file(f, "toy")
    assert raw == {"gain": 4}  # the file reads as written ...
    with pytest.raises(ParameterError, match="write 4.0, not 4"):  # ... and is refused when checked
        check_params("toy", (F,), raw, source=str(f))


def _node_files() -> dict[str, Path]:
    return {p.stem: p for p in sorted(config_dir().glob("*.yaml")) if p.stem != "rig"}


def _specs_by_node() -> dict[str, tuple[ParamSpec, ...]]:
    from hubbeam_ros.runtime.rig_host import HOST_PARAMS  # the rig_host process node's own parameters

    return {**{n.name: component_class(n).parameters for n in GRAPH}, "rig_host": tuple(HOST_PARAMS)}


def test_every_node_parameter_file_in_config_loads_with_strict_typing():
    """Every config/<node>.yaml but rig.yaml belongs to a node and passes the strict check."""
    by_name = _specs_by_node()
    files = _node_files()
    assert files, "config/ holds no node parameter file"
    for name, path in files.items():
        assert name in by_name, f"{path} names no node ({sorted(by_name)})"
        specs = by_name[name]
        values = node_defaults(name, specs)
        # independent of ParamSpec: the file's YAML types, as rcl reads them
        raw = yaml.safe_load(path.read_text())
        (body,) = [v["ros__parameters"] for k, v in raw.items() if str(k).endswith(name)]
        for spec in specs:
            want = {"float": float, "int": int, "str": str, "bool": bool, "float_array": list}[spec.type]
            assert type(body[spec.name]) is want, f"{path}: {spec.name} = {body[spec.name]!r} is not a {want.__name__}"
            assert values[spec.name] == body[spec.name]


def test_hubbeam_sim_set_refuses_an_int_for_a_double(tmp_path, capsys):
    rc = cli.main(["sim", "--duration", "0.01", "--out", str(tmp_path / "bag"),
                   "--set", "rig_tf_publisher.magnification=2"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "parameter 'magnification' of node 'rig_tf_publisher' is a double; write 2.0, not 2" in err
    assert "Traceback" not in err
