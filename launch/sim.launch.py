"""The simulated graph under rclpy: plant stand-in, drivers, controllers, supervisor, amplifier, URDF + TF.

    ros2 launch hubbeam_ros sim.launch.py [namespace:=hubbeam] [seed:=0] [initial_angle:=0.3]
        [plant:=MODULE:FACTORY] [layout:=rig|nodes|lockstep] [loop_latency:=0.0] [record:=false] [bag:=]

Process layouts (hubbeam_ros.launch_support.LAYOUTS):

* ``rig`` (default): the 1 kHz path (plant_sim, the three drivers, both
  stages, supervisor, amplifier_driver, rig_tf_publisher) in one process,
  ``rig_host``, as ros2_control runs read / update / write; every topic is
  still on DDS for the outside world; robot_state_publisher apart. The
  plant's physics runs in a process of its own (``plant_sim`` with
  ``physics: process``), as the rig runs beside the lab PC. Real time.
* ``nodes``: every node its own process, as ``ros2 run`` of each starts them.
  Real time; on a 2-core PC the loop cannot keep 1 kHz this way (the
  supervisor then says so and brings the rig to rest).
* ``lockstep``: every node its own process, ``plant_sim`` publishes ``/clock``
  and waits for each sample's command, the other nodes run on
  ``use_sim_time``: as fast as the graph allows, meant to repeat ``hubbeam sim``
  (bit for bit: test/test_ros_graph_real.py).

``loop_latency`` (s, default 0): the loop's latency designed in, for a
layout whose 1 kHz path crosses processes (``nodes``): the amplifier writes
the command of sample t_k at t_k + loop_latency and the coarse stage is
designed for it (:func:`hubbeam_ros.launch_support.loop_timing_overrides`).
0: commands written as they arrive, the coarse stage designed for its
configured ``loop_latency`` (the rig's own lag).

Every node reads its parameter file from share/hubbeam_ros/config/; the run's
settings (seed, initial angle, plant, layout) go to their nodes only, through
one generated parameter file.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hubbeam_ros.launch_support import (LAYOUTS, enclave_args, graph_nodes, loop_timing_overrides, merge_overrides,
                                        overrides_file, record_command, robot_description, sim_overrides, tools_env,
                                        truthy)
from hubbeam_ros.parameters import param_file


def _nodes(context):
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    ns = arg("namespace")
    sec = truthy(arg("enclaves"))
    layout = arg("layout")
    if layout not in LAYOUTS:
        raise RuntimeError(f"layout:={layout} is not one of {', '.join(LAYOUTS)}")
    lockstep = layout == "lockstep"
    # the rig layout runs the plant in a process of its own (as the rig runs beside the lab PC), so that the
    # physics does not cost the controllers' process; the others compute it in plant_sim's callbacks
    ovr = overrides_file(merge_overrides(
        sim_overrides(int(arg("seed")), float(arg("initial_angle")), arg("plant"), lockstep=lockstep,
                      start_delay=float(arg("start_delay")), physics=arg("physics") if layout == "rig" else "inline"),
        loop_timing_overrides(float(arg("loop_latency")))))
    nodes = graph_nodes(simulated=True)
    actions = []
    if layout == "rig":
        files = [f for n in nodes for f in n.parameters] + [str(param_file("rig_host")), ovr]
        actions.append(Node(package="hubbeam_ros", executable="rig_host", namespace=ns, output="screen",
                            ros_arguments=enclave_args("rig_host", sec),
                            arguments=["--nodes", ",".join(n.name for n in nodes)], parameters=files))
    else:
        for n in nodes:
            sim_time = [{"use_sim_time": True}] if lockstep and n.name != "plant_sim" else []
            actions.append(Node(package="hubbeam_ros", executable=n.executable, name=n.name, namespace=ns,
                                parameters=n.parameters + [ovr] + sim_time, output="screen",
                                ros_arguments=enclave_args(n.name, sec)))
    actions.append(Node(package="robot_state_publisher", executable="robot_state_publisher", namespace=ns,
                        ros_arguments=enclave_args("robot_state_publisher", sec),
                        parameters=[{"robot_description": robot_description(), "use_sim_time": lockstep}],
                        remappings=[("joint_states", "encoder")], output="screen"))
    if truthy(arg("record")):
        actions.append(ExecuteProcess(cmd=record_command(ns, arg("bag")), output="screen",
                                      additional_env=tools_env(sec)))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="hubbeam"),
        DeclareLaunchArgument("seed", default_value="0"),
        DeclareLaunchArgument("initial_angle", default_value="0.3"),
        DeclareLaunchArgument("plant", default_value="hubbeam_ros.rig.standin:make_standin"),
        DeclareLaunchArgument("layout", default_value="rig", description="rig | nodes | lockstep"),
        DeclareLaunchArgument("start_delay", default_value="3.0",
                              description="s the plant waits before its first sample (separate processes connect)"),
        DeclareLaunchArgument("physics", default_value="process",
                              description="rig layout: the plant in a process of its own (process) or in rig_host (inline)"),
        DeclareLaunchArgument("loop_latency", default_value="0.0",
                              description="s: the amplifier writes sample t_k's command at t_k + this, the coarse stage is designed for it"),
        DeclareLaunchArgument("enclaves", default_value="false",
                              description="run every process under its SROS2 enclave (hubbeam security-policy; "
                                          "set ROS_SECURITY_KEYSTORE, ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce)"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("bag", default_value="", description="bag directory (default: a new timestamped one)"),
        OpaqueFunction(function=_nodes),
    ])
