"""Launch files, the graph list and the generated URDF (checked without ROS)."""

import ast
import pathlib
import xml.etree.ElementTree as ET

import pytest

from hubbeam_ros.launch_support import graph_nodes, record_command, robot_description
from hubbeam_ros.nodes.graph import GRAPH, component_class
from hubbeam_ros.rig import load_rig

ROOT = pathlib.Path(__file__).resolve().parents[1]


def entry_points():
    from test_packaging import console_scripts

    return set(console_scripts())


def test_every_graph_node_is_an_executable_with_a_parameter_file():
    eps = entry_points()
    for n in GRAPH:
        assert n.executable in eps, n.name
        cls = component_class(n)
        assert cls.node_name == n.name
        cls()  # constructs from its config/<node>.yaml alone
    assert [n.name for n in graph_nodes(simulated=False)] == [n.name for n in GRAPH if not n.simulated_only]
    for n in graph_nodes():
        assert pathlib.Path(n.parameters[0]).is_file()


@pytest.mark.parametrize("name", ["sim.launch.py", "bench.launch.py"])
def test_launch_files_parse_and_define_generate_launch_description(name):
    tree = ast.parse((ROOT / "launch" / name).read_text())
    funcs = {f.name for f in tree.body if isinstance(f, ast.FunctionDef)}
    assert "generate_launch_description" in funcs


def test_record_command_names_the_graph_topics_under_the_namespace():
    cmd = record_command("bench1/hubbeam", "bags/x")
    assert cmd[:7] == ["ros2", "bag", "record", "-s", "mcap", "-o", "bags/x"]
    assert "/bench1/hubbeam/motor/cmd" in cmd and "/diagnostics" in cmd


def test_urdf_is_generated_from_the_rig():
    rig = load_rig()
    root = ET.fromstring(robot_description())
    links = {l.get("name") for l in root.iter("link")}
    assert links == {"world", "hub", "beam_a", "beam_b", "laser", "psd"}
    joints = {j.get("name"): j for j in root.iter("joint")}
    assert joints["hub"].get("type") == "continuous"  # the joint the encoder's JointState names
    psd = joints["psd_mount"].find("origin").get("xyz").split()
    assert float(psd[0]) == pytest.approx(rig.D)
    laser = joints["laser_mount"].find("origin").get("xyz").split()
    assert float(laser[0]) == pytest.approx(rig.x_d)


def test_parameter_files_type_values_as_rclpy_will():
    """rclpy types a parameter by the file's YAML value: a float parameter written as `2` (an int)
    makes the node exit on the bench. Every float value in config/ must be a YAML float."""
    import yaml

    from hubbeam_ros.parameters import load_param_file, param_file

    for n in GRAPH:
        cls = component_class(n)
        raw = load_param_file(param_file(n.name), n.name)
        for spec in cls.parameters:
            v = raw[spec.name]
            if spec.type == "float":
                assert isinstance(v, float), f"{n.name}.{spec.name}: write {v!r} as a float (e.g. {float(v)!r})"
            elif spec.type == "int":
                assert isinstance(v, int) and not isinstance(v, bool), f"{n.name}.{spec.name}: {v!r} is not an int"
            elif spec.type == "float_array":
                assert all(isinstance(x, float) for x in v), f"{n.name}.{spec.name}: {v!r} needs float elements"
