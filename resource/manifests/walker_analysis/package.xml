<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- Installed as share/walker_analysis/package.xml by the walker_testbed setup.py so that
     ament/ros2 tools know the "walker_analysis" package. It is built and installed by the
     walker_testbed package (the repository root), never on its own; the
     COLCON_IGNORE file next to this folder keeps colcon from picking it up. -->
<package format="3">
  <name>walker_analysis</name>
  <version>0.1.0</version>
  <description>Gait analysis and monitoring of walker trials. Executable: monitor. Part of the walker_testbed distribution.</description>
  <maintainer email="walker-testbed@example.com">Walker testbed maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>walker_testbed</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
