<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>face_retarget</name>
  <version>0.1.0</version>
  <description>
    Retargets human facial expressions (ARKit blendshapes) to a humanoid robot face by
    gradient descent through a learned surrogate of the face (commands to blendshapes).
  </description>
  <maintainer email="face-retarget@example.org">face_retarget developers</maintainer>
  <license>MIT</license>

  <!-- Every ROS package imported by face_retarget/ and launch/ (test_package_xml checks). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- launch/face_retarget.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- not in rosdep's keys: installed with pip from requirements.txt -->
  <!-- torch==2.13.0, rosbags==0.11.9 -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
