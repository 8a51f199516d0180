<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_bench</name>
  <version>0.1.0</version>
  <description>Benchmarks of the node graph, their harness, the soak and the fault cases (./maglev bench, soak, faults).</description>
  <maintainer email="maglev@example.com">maglev developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>maglev_bringup</exec_depend>
  <exec_depend>maglev_model</exec_depend>
  <exec_depend>maglev_msgs</exec_depend>
  <exec_depend>maglev_ros</exec_depend>
  <exec_depend>maglev_sim</exec_depend>
  <exec_depend>maglev_driver</exec_depend>
  <exec_depend>maglev_analysis</exec_depend>
  <exec_depend>maglev_console</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
