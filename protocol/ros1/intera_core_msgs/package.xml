<?xml version="1.0"?>
<package format="2">
  <name>intera_core_msgs</name>
  <version>5.3.0</version>
  <description>Comment-free copies of the Intera 5.3 messages the bridge uses (field order and
  constants as in RethinkRobotics/intera_common 5.3.0; see docs/protocols/ros1.md).</description>
  <maintainer email="none@example.invalid">hrc-bridge</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
</package>
