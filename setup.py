"""Build script of the ament_python package hubbeam_ros.

The same file serves `colcon build` on the bench (ament_python build type,
see package.xml) and `pip install -e .` off it (see Makefile). Dependencies
live in requirements*.txt and package.xml, not in install_requires, so that
neither pip nor colcon pulls a second numpy/scipy over the ones from apt.
"""

from glob import glob
import os
import runpy

from setuptools import find_packages, setup

PACKAGE = "hubbeam_ros"
HERE = os.path.dirname(os.path.abspath(__file__))

#: One executable per ROS node, `ros2 run hubbeam_ros <name>`: the nodes of the
#: graph, named once in hubbeam_ros/nodes/graph.py (a plain module, read as a file).
NODES = tuple(n.name for n in runpy.run_path(os.path.join(HERE, PACKAGE, "nodes", "graph.py"))["GRAPH"])


def files(pattern):
    """Sorted files matching ``pattern``, relative to this directory."""
    return sorted(p for p in glob(pattern, root_dir=HERE) if os.path.isfile(os.path.join(HERE, p)))


def share(*parts):
    return os.path.join("share", PACKAGE, *parts)


setup(
    name=PACKAGE,
    version="0.1.0",
    description="Control, simulation and sim-to-real diagnosis of a flexible hub-beam pointing rig",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        (share(), ["package.xml"]),
        (share("config"), files("config/*.yaml")),
        (share("config/sros2"), files("config/sros2/*.xml")),
        (share("launch"), files("launch/*.py")),
        (share("urdf"), files("urdf/*")),
        # The interface definitions, read by the rosbags typestore when the
        # package runs from an install space (hubbeam_msgs may be absent).
        (share("msg_defs", "msg"), files("msg_defs/msg/*.msg")),
        (share("msg_defs", "srv"), files("msg_defs/srv/*.srv")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    entry_points={
        "console_scripts": ["hubbeam = hubbeam_ros.cli:main",
                            # the graph's 1 kHz path in one process (hubbeam_ros/runtime/rig_host.py)
                            "rig_host = hubbeam_ros.runtime.rig_host:main"]
        + [f"{name} = hubbeam_ros.nodes.{name}:main" for name in NODES],
    },
)
