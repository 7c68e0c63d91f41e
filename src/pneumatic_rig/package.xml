<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneumatic_rig</name>
  <version>0.1.0</version>
  <description>ROS 2 nodes (plant_simulator, valve_driver, controller, reference) emulating pneumatic servo positioning rigs, with the pneumatic-rig command line, rosbag recorder, metrics, plots and a pytest harness.</description>
  <maintainer email="pneumatic-rig@example.com">Pneumatic rig emulator team</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>std_srvs</depend>
  <depend>pneumatic_rig_model</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosdep installs rosbags with pip (its key python3-rosbags-pip); the versions the tests
       run with are pinned in requirements.txt (README, "With ROS 2"). -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
