<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneumatic_rig_model</name>
  <version>0.1.0</version>
  <description>ROS-free physics and control core of the pneumatic servo rig emulator: valves, chambers, piston, friction, sensors, PID, duty-cycle laws, PWM and references.</description>
  <maintainer email="pneumatic-rig@example.com">Pneumatic rig emulator team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- numba is not packaged by rosdep everywhere: `pip install numba==0.68.1` (see README). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
