<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>walker_testbed</name>
  <version>0.1.0</version>
  <description>
    Software for a passive dynamic walker testbed: simulator (walker_sim), data
    acquisition (walker_daq) and gait analysis (walker_analysis). One Python
    distribution that also registers walker_sim, walker_daq and walker_analysis
    as ament packages so that `ros2 run walker_sim sim` works.
  </description>
  <maintainer email="walker-testbed@example.com">Walker testbed maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>std_srvs</depend>
  <depend>builtin_interfaces</depend>
  <depend>walker_msgs</depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags and numba are pip packages without a rosdep key: install them
       with `pip install -r requirements.txt` (tools/setup_env.sh does this). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
