<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>skobj_ros</name>
  <version>0.1.0</version>
  <description>
    Online assembly action recognition from 2D skeletons plus object centers: PoseConv3D heatmaps
    with one extra channel per object class, classified by a SlowOnly-R50 3D CNN on the CPU.
  </description>
  <maintainer email="skobj-ros@example.com">skobj_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- The optional sparse stem kernel (skobj_ros/_stem.c) is built with the Python headers;
       without a C compiler the build skips it and inference uses the dense stem. -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <!-- Not in rosdep's base set: install with pip (see README, "On a ROS 2 install"). -->
  <exec_depend>python3-torch-pip</exec_depend>
  <exec_depend>python3-safetensors-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
