"""A recorded bag drives the controllers on ROS time: ``ros2 bag play --clock`` and ``use_sim_time``.

    ros2 launch hubbeam_ros play.launch.py bag:=BAG [nodes:=coarse_controller,fine_controller,supervisor]
        [rate:=1.0] [clock:=messages|HZ] [namespace:=hubbeam] [params_file:=FILE] [record:=false] [out:=BAGDIR] [delay:=2.0]

``ros2 bag play BAG --clock-topics-all --rate RATE`` publishes the bag's sensor readings (the topics the
``nodes`` subscribe to and none of them publishes: hubbeam_ros.launch_support.play_topics) and
``/clock`` from the bag's time, stepped to each message's stamp before it goes out (``clock:=1000``:
``--clock 1000`` instead, a /clock timer, which ran ahead of the first messages: see
launch_support.play_command); the readings go out reliably (launch_support.reliable_qos_file); every node runs with ``use_sim_time: true``, so its clock, its timers
(watchdogs, status, diagnostics) and its stamps follow the bag's time at the bag's rate. The nodes
read their files in share/hubbeam_ros/config/, then ``params_file`` (a ``hubbeam tune --params``
file), so a tuned set is tried on recorded data. ``record:=true`` records the played readings and
what the nodes publish to ``out`` (header stamps: the bag's time; log times: the wall clock). The launch ends when
the bag has played. Open loop, like ``hubbeam replay``: the recorded rig does not answer the new
commands (``hubbeam resim`` re-simulates closed loop).

At ``rate:=1.0`` the three nodes, each its own process, do not keep up with a 1 kHz bag on a 2-core
PC (coarse/cmd answered 3 095 of 4 933 samples here; the supervisor then brakes, as it should on a
slow loop: its watchdogs count bag time). ``rate:=0.1`` answered 4 997 of 5 000 in the test
(test/test_bag_play_real.py); 0.2 did in a quiet run only.
"""

import sys

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, ExecuteProcess, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from hubbeam_ros.launch_support import (PLAY_NODES, node_outputs, play_command, play_subscribers, play_topics, record_command,
                                        reliable_qos_file, truthy)
from hubbeam_ros.parameters import param_file


def _actions(context):
    arg = lambda name: LaunchConfiguration(name).perform(context)  # noqa: E731
    ns = arg("namespace")
    bag = arg("bag")
    if not bag:
        raise RuntimeError("bag:=BAG is required (a hubbeam sim or ros2 bag record bag directory)")
    nodes = [n.strip() for n in arg("nodes").split(",") if n.strip()]
    topics = play_topics(nodes, ns)
    extra = [arg("params_file")] if arg("params_file") else []
    actions = [Node(package="hubbeam_ros", executable=n, name=n, namespace=ns, output="screen",
                    parameters=[str(param_file(n))] + extra + [{"use_sim_time": True}]) for n in nodes]
    qos = reliable_qos_file(topics)  # played reliably: the recorder loses none of the bag's samples
    record = truthy(arg("record"))
    if record:  # the played inputs and the nodes' outputs
        # not --use-sim-time: the recorder would subscribe only once /clock runs, which with
        # --clock-topics-all is the first played message, and miss what the nodes publish first; the
        # messages' header stamps are the bag's time, the records' log times the wall clock
        actions.append(ExecuteProcess(cmd=record_command(ns, arg("out"), topics=topics + node_outputs(nodes, ns),
                                                         qos_file=qos), output="screen", name="ros2_bag_record"))
    # the bag plays once every node has subscribed: a node designs its controller before it subscribes,
    # seconds on a busy PC, and a sample played before that would reach no one. (The recorder subscribes
    # to a topic once it sees a publisher: the player's are up during its --delay, which is what the
    # delay is for.)
    wants = [f"{t}:{n}" for t, n in play_subscribers(nodes, ns).items()]
    ready = ExecuteProcess(cmd=[sys.executable, "-m", "hubbeam_ros.runtime.graph_ready", *wants], output="screen",
                           name="graph_ready")
    play = ExecuteProcess(cmd=play_command(bag, topics, rate=float(arg("rate")), clock=arg("clock"), delay=float(arg("delay")),
                                        qos_file=qos),
                          output="screen", name="ros2_bag_play")
    actions.append(ready)

    def after_ready(event, context):
        if event.returncode != 0:
            return [EmitEvent(event=Shutdown(reason="the nodes did not come up (graph_ready)"))]
        return [play]

    actions.append(RegisterEventHandler(OnProcessExit(target_action=ready, on_exit=after_ready)))
    actions.append(RegisterEventHandler(OnProcessExit(target_action=play, on_exit=[
        EmitEvent(event=Shutdown(reason="the bag has played"))])))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("bag", default_value="", description="the bag to play (required)"),
        DeclareLaunchArgument("namespace", default_value="hubbeam"),
        DeclareLaunchArgument("nodes", default_value=",".join(PLAY_NODES),
                              description="comma-separated nodes to run on the bag (default: both stages and the supervisor)"),
        DeclareLaunchArgument("rate", default_value="1.0", description="playback rate (ros2 bag play --rate)"),
        DeclareLaunchArgument("clock", default_value="messages",
                              description="/clock: 'messages' (--clock-topics-all, at each message) or a rate in Hz (--clock HZ)"),
        DeclareLaunchArgument("delay", default_value="2.0",
                              description="s between the nodes having subscribed and the first sample (discovery)"),
        DeclareLaunchArgument("params_file", default_value="", description="a parameter file on top of config/ (hubbeam tune --params)"),
        DeclareLaunchArgument("record", default_value="false"),
        DeclareLaunchArgument("out", default_value="", description="with record:=true: the new bag (default a timestamped one)"),
        OpaqueFunction(function=_actions),
    ])
