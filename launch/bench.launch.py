"""The bench graph under rclpy: DAQ-fed drivers, controllers, supervisor, TF and the URDF.

    ros2 launch hubbeam_ros bench.launch.py daq:=MODULE:FACTORY [namespace:=hubbeam]
        [autostart:=false] [record:=false] [bag:=bags/bench]

No plant stand-in: the drivers read the rig through the DAQ source named by
``daq`` (see hubbeam_ros/nodes/_sensor_driver.py for the seam), and the
amplifier takes /<namespace>/motor/cmd. On the bench the supervisor waits
for the ``point`` service unless ``autostart:=true``. robot_state_publisher publishes the
URDF (generated from config/rig.yaml) and the hub joint from the encoder's
JointState; rig_tf_publisher adds the beam deflection frames.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hubbeam_ros.launch_support import graph_nodes, record_command, robot_description


def _nodes(context):
    ns = LaunchConfiguration("namespace").perform(context)
    daq = LaunchConfiguration("daq").perform(context)
    autostart = LaunchConfiguration("autostart").perform(context).strip().lower() in ("true", "1", "yes")
    actions = []
    for n in graph_nodes(simulated=False):
        extra = {"source": daq} if n.name.endswith("_driver") else {}
        if n.name == "supervisor":
            extra = {"autostart": autostart}
        actions.append(Node(package="hubbeam_ros", executable=n.executable, name=n.name, namespace=ns,
                            parameters=n.parameters + [extra], output="screen"))
    actions.append(Node(package="robot_state_publisher", executable="robot_state_publisher", namespace=ns,
                        parameters=[{"robot_description": robot_description()}],
                        remappings=[("joint_states", "encoder")], output="screen"))
    actions.append(ExecuteProcess(
        cmd=record_command(ns, LaunchConfiguration("bag").perform(context)),
        condition=IfCondition(LaunchConfiguration("record")), output="screen"))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="hubbeam"),
        DeclareLaunchArgument("daq", description="DAQ source MODULE:FACTORY for the drivers"),
        DeclareLaunchArgument("autostart", default_value="false",
                              description="start pointing at launch (default: wait for the point service)"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("bag", default_value="bags/bench"),
        OpaqueFunction(function=_nodes),
    ])
