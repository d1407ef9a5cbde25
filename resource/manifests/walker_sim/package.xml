<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- Installed as share/walker_sim/package.xml by the walker_testbed setup.py so that
     ament/ros2 tools know the "walker_sim" package. It is built and installed by the
     walker_testbed package (the repository root), never on its own; the
     COLCON_IGNORE file next to this folder keeps colcon from picking it up. -->
<package format="3">
  <name>walker_sim</name>
  <version>0.1.0</version>
  <description>Passive dynamic walker simulator (compass gait on a ramp, Hunt-Crossley/LuGre or impact contact) and its ROS 2 node. Executable: sim. Part of the walker_testbed distribution.</description>
  <maintainer email="walker-testbed@example.com">Walker testbed maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>walker_testbed</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
