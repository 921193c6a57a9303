<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dynarray_ros</name>
  <version>0.1.0</version>
  <description>
    Dynamic microphone arrays for ROS 2: on-board and fiducial-tracked wireless microphones combined at the
    signal level (GCC-PHAT on every pair) into 3D spatial likelihoods, fused over time and robot poses in a
    log-odds auditory evidence grid from which sound sources are extracted.
  </description>
  <maintainer email="dynarray-ros@example.org">dynarray_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every dependency is a rosdep key checked against ros/rosdistro for Jazzy on Ubuntu 24.04:
       test/lint/rosdep_keys.yaml says where each was found, test/lint/test_package_xml.py checks this
       list against the imports of dynarray_ros/, launch/ and test/, and the C files the build compiles.
       A C compiler is assumed, as for every ROS package with compiled code (Ubuntu: build-essential). -->
  <build_depend>python3-dev</build_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/dynarray.launch.py: `ros2 launch` (ros2launch) runs it; it can start rviz2 -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- demo and evaluate draw their figures at run time -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- sounddevice has no apt key, only this pip one; it loads the PortAudio library (libportaudio2),
       which rosdep installs through portaudio19-dev (the only PortAudio key that resolves on noble) -->
  <exec_depend>python3-sounddevice-pip</exec_depend>
  <exec_depend>portaudio19-dev</exec_depend>

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- test/core/test_array_schema.py validates the array files against config/array.schema.json -->
  <test_depend>python3-jsonschema</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
