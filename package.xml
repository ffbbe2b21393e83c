<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hermite_vla_ros</name>
  <version>0.1.0</version>
  <description>ROS 2 deployment stack for chunked Vision-Language-Action policies with Hermite trajectory priors: policy node, Ruckig seam-blending chunk executor, arm drivers, MCAP recording and seam analysis.</description>
  <maintainer email="maintainers@hermite-vla-ros.dev">hermite_vla_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-msgpack</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Available from PyPI only (see requirements.txt): torch, ruckig, pin, example-robot-data,
       mujoco, mcap, mcap-ros2-support, rosbags, rerun-sdk, franky-control, franky-sim, safetensors -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
