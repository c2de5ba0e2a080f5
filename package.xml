<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>seeme_ros</name>
  <version>0.1.0</version>
  <description>
    Live estimation of a headset wearer's full 3D body (SMPL) from what the headset sees: the interactee's body and the
    scene point cloud, with the SEE-ME method (WACV 2025: motion VAE + conditional latent diffusion).
  </description>
  <maintainer email="seeme-ros@users.noreply.github.com">seeme_ros developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <depend>rclpy</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>tf2_msgs</depend>
  <depend>seeme_msgs</depend>

  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>tf2_ros_py</exec_depend>  <!-- TF lookups on a full install; without it seeme_ros.live.tf -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <!-- Not in rosdep: torch==2.13.0, roma, smplx, chumpy-fixed, diffusers, safetensors, open3d, rosbags, mcap, tensorboard.
       Install them with pip from requirements.txt (see README, "Building on a full ROS 2 install"). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
