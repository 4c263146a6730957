"""The bench graph under rclpy: DAQ, drivers, controllers, supervisor, amplifier, URDF + TF.

    ros2 launch hubbeam_ros bench.launch.py daq:=MODULE:FACTORY[,key=value...] [namespace:=hubbeam]
        [autostart:=false] [record:=false] [bag:=]

No plant stand-in: the ``daq`` node reads the rig through the DAQ named by
``daq`` once per sample (hubbeam_ros/nodes/_hardware.py for the seam), the
drivers publish its samples, and ``amplifier_driver`` writes the same DAQ's
DAC. Both use one hardware object, so the 1 kHz path runs in one process
(``rig_host``). Off the bench, the simulated DAQ runs the stand-in in real
time behind the same seam:
``daq:=hubbeam_ros.rig.sim_daq:make_sim_daq,seed=0,initial_angle=0.3``.

On the bench the supervisor waits for the ``point`` service unless
``autostart:=true``. robot_state_publisher publishes the URDF (generated from
config/rig.yaml) and the hub joint from the encoder's JointState;
rig_tf_publisher adds the beam deflection frames.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hubbeam_ros.launch_support import (bench_overrides, enclave_args, graph_nodes, overrides_file, record_command,
                                        robot_description, tools_env, truthy)
from hubbeam_ros.parameters import param_file


def _nodes(context):
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    ns = arg("namespace")
    sec = truthy(arg("enclaves"))
    nodes = graph_nodes(simulated=False)
    ovr = overrides_file(bench_overrides(arg("daq"), truthy(arg("autostart"))))
    files = [f for n in nodes for f in n.parameters] + [str(param_file("rig_host")), ovr]
    actions = [Node(package="hubbeam_ros", executable="rig_host", namespace=ns, output="screen",
                    ros_arguments=enclave_args("rig_host", sec),
                    arguments=["--nodes", ",".join(n.name for n in nodes)], parameters=files)]
    actions.append(Node(package="robot_state_publisher", executable="robot_state_publisher", namespace=ns,
                        ros_arguments=enclave_args("robot_state_publisher", sec),
                        parameters=[{"robot_description": robot_description()}],
                        remappings=[("joint_states", "encoder")], output="screen"))
    if truthy(arg("record")):
        actions.append(ExecuteProcess(cmd=record_command(ns, arg("bag")), output="screen",
                                      additional_env=tools_env(sec)))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="hubbeam"),
        DeclareLaunchArgument("daq", description="the DAQ: MODULE:FACTORY[,key=value...] (simulated: "
                              "hubbeam_ros.rig.sim_daq:make_sim_daq,seed=0,initial_angle=0.3)"),
        DeclareLaunchArgument("autostart", default_value="false",
                              description="start pointing at launch (default: wait for the point service)"),
        DeclareLaunchArgument("enclaves", default_value="false",
                              description="run every process under its SROS2 enclave (hubbeam security-policy; "
                                          "set ROS_SECURITY_KEYSTORE, ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce)"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("bag", default_value="", description="bag directory (default: a new timestamped one)"),
        OpaqueFunction(function=_nodes),
    ])
