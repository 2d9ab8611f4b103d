<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>watercraft</name>
  <version>0.1.0</version>
  <description>
    Onboard software of a small robotic boat and its shore station: pseudo spectra images,
    the horizon, the free water, obstacles by Otsu's threshold across scale-space, a fluxgate
    compass driver, differential thrust through stepper-turned rotary switches, a shore kill
    switch, a signed MAVLink 2 shore link and an operator console in a browser.
  </description>
  <maintainer email="watercraft@example.org">watercraft maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- rosbags, mcap and pymavlink (bag tools, replay, the simulation, the shore link) have
       no rosdep key: the README's "Running on the boat" installs them with pip, pinned as in
       requirements.txt. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
