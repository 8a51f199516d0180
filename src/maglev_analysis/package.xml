<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_analysis</name>
  <version>0.1.0</version>
  <description>Recorder node, bag analysis and plots, identification tools.</description>
  <maintainer email="maglev@example.com">maglev developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>maglev_model</exec_depend>
  <exec_depend>maglev_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>maglev_ros</exec_depend>
  <exec_depend>maglev_sim</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>maglev_estimator</exec_depend>
  <exec_depend>maglev_control</exec_depend>
  <!-- rosbags (bag reading and writing) is installed with pip: tools/requirements.in -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
