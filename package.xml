<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>neuro_mrac</name>
  <version>0.1.0</version>
  <description>
    Online neuro-adaptive model-reference controller (Mehrabian and Menhaj, 2008):
    an MLP identifier and an MLP controller learned online by momentum
    back-propagation, as a graph of ROS 2 nodes, with MCAP bag recording.
  </description>
  <maintainer email="neuro-mrac@example.com">neuro_mrac maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the optional C kernel of neuro_mrac/core/_mlp_kernel.c -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- plant_hw is a managed (lifecycle) node; every loop node publishes /diagnostics -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- plant_hw's built-in drivers (Modbus, serial line) -->
  <exec_depend>python3-pymodbus</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <!-- Also needed at run time, with no rosdep key: the pip package mcap (the bag writer
       and reader); setup.py's install_requires names it with the others, so
       `pip install .` brings it. Only for a sweep on a dask cluster: the
       pip package distributed (dask; the `cluster` extra, imported only then). -->

  <test_depend>python3-pytest</test_depend>
  <!-- The tests' independent bag readers, with no rosdep key: the pip packages
       mcap-ros2-support and rosbags (pip install '.[test]'). -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
