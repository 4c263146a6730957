"""The simulated graph under rclpy: plant stand-in, drivers, controllers, supervisor, URDF + TF.

    ros2 launch hubbeam_ros sim.launch.py [namespace:=hubbeam] [seed:=0]
        [initial_angle:=0.3] [plant:=MODULE:FACTORY] [record:=false] [bag:=bags/sim]

Every node reads its parameter file from share/hubbeam_ros/config/ and runs
with use_sim_time false (the stand-in runs in real time here; the embedded
runtime, `hubbeam sim`, runs the same graph faster than real time).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hubbeam_ros.launch_support import graph_nodes, record_command, robot_description


def _nodes(context):
    ns = LaunchConfiguration("namespace").perform(context)
    seed = int(LaunchConfiguration("seed").perform(context))
    overrides = {
        "plant_sim": {
            "seed": seed,
            "initial_angle": float(LaunchConfiguration("initial_angle").perform(context)),
            "plant": LaunchConfiguration("plant").perform(context),
        },
        "encoder_driver": {"seed": seed},
        "strain_driver": {"seed": seed},
        "psd_driver": {"seed": seed},
    }
    actions = [
        Node(package="hubbeam_ros", executable=n.executable, name=n.name, namespace=ns,
             parameters=n.parameters + [overrides.get(n.name, {})], output="screen")
        for n in graph_nodes(simulated=True)
    ]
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
        DeclareLaunchArgument("seed", default_value="0"),
        DeclareLaunchArgument("initial_angle", default_value="0.3"),
        DeclareLaunchArgument("plant", default_value="hubbeam_ros.rig.standin:make_standin"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("bag", default_value="bags/sim"),
        OpaqueFunction(function=_nodes),
    ])
