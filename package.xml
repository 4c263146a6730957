<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hubbeam_ros</name>
  <version>0.1.0</version>
  <description>
    Control, simulation and sim-to-real diagnosis of a flexible hub-beam
    pointing rig: sensor drivers, plant stand-in, coarse and fine (LQG)
    controllers and a supervisor as rclpy nodes, plus the `hubbeam` tool that
    runs the same nodes off the bench on a simulated clock.
  </description>
  <maintainer email="hubbeam@example.org">hubbeam_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the nodes and launch files import or start. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2bag</exec_depend>
  <exec_depend>rosbag2_storage_mcap</exec_depend>
  <!-- The frozen interface package, built from msg_defs/ in the same workspace. -->
  <exec_depend>hubbeam_msgs</exec_depend>

  <!-- Python libraries Ubuntu 24.04 packages (apt). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <!-- python3-threadpoolctl (an Ubuntu package) has no rosdep key: the apt line of the README
       installs it; hubbeam_ros/blas.py runs without it, multi-threaded, with a warning. -->
  <!-- Pip-only libraries: these rosdep keys exist in rosdistro's
       rosdep/python.yaml (pip installers). `mcap` (the Python MCAP library)
       has no rosdep key; it comes from the venv (requirements-ros.txt), see
       README "On the bench". -->
  <!-- numba (hubbeam_ros/gap/kernels.py, the diagnosis only) also comes from the venv: Ubuntu 24.04's
       python3-numba predates Python 3.12 support; the PyPI wheel keeps apt's numpy. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python-control-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
