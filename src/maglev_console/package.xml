<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maglev_console</name>
  <version>0.1.0</version>
  <description>The rig operator's console: a live web page for one rig (aiohttp, WebSocket, uPlot).</description>
  <maintainer email="maglev@example.com">maglev developers</maintainer>
  <license>Apache-2.0</license>
  <license>MIT</license>  <!-- static/vendor/uplot (uPlot 1.6.32, its LICENSE beside it) -->

  <exec_depend>rclpy</exec_depend>
  <exec_depend>maglev_msgs</exec_depend>
  <exec_depend>maglev_model</exec_depend>
  <exec_depend>maglev_ros</exec_depend>
  <exec_depend>maglev_bringup</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>
  <exec_depend>python3-psutil</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-selenium</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
