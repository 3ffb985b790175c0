<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rumpl_ros</name>
  <version>0.1.0</version>
  <description>Live multi-camera 3D human pose lifting (RUMPL: ray-based universal multi-view pose lifter) for ROS 2.</description>
  <maintainer email="rumpl-ros@example.com">rumpl_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <!-- Keys checked against ros/rosdistro (jazzy/distribution.yaml, rosdep/python.yaml). -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Bag tools (rumpl eval / play / record): pip-only keys. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Optional, imported only when used:
       tf2_ros / tf2_msgs: extrinsics_source: tf;
       hri_msgs: format hri_skeleton2d (ROS4HRI);
       launch_ros / rviz2: launch/ files and rviz/rumpl.rviz.
       No rosdep key exists for these; install them with pip (requirements.txt) or from source:
       onnxruntime and onnx (the network on ONNX Runtime; without them it runs on TorchScript),
       mcap (the MCAP reader/writer), yolo_msgs (format yolo: build yolo_ros's interfaces). -->
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>hri_msgs</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rviz2</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
