<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>spin_att_nodes</name>
  <version>0.1.0</version>
  <description>GPS attitude determination for a spinning sounding rocket: ROS-free core plus rclpy nodes.</description>
  <maintainer email="dev@example.com">spin_att developers</maintainer>
  <license>BSD-3-Clause</license>

  <!-- Every runtime dependency (tests/test_package_xml.py checks each import against this list).
       ROS packages and rosdep keys of rosdistro's rosdep/{base,python}.yaml; a "-pip" key where
       no system package exists. python3-mcap-pip, python3-ppigrf-pip and python3-backports-zstd-pip are not in rosdistro
       (no key for them exists yet): rosdep.yaml next to this file defines them. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>type_description_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>spin_att_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-backports-zstd-pip</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-llvmlite-pip</exec_depend>
  <exec_depend>python3-dask-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-ppigrf-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
