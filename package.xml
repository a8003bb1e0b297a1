<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>particle_sim</name>
  <version>0.1.0</version>
  <description>Lagrangian tracer for inert particles in analytic rocket-chamber flows (solid rocket
    motor, bidirectional vortex engine), streamed as PointCloud2/MarkerArray and recorded to MCAP and
    Rerun.</description>
  <maintainer email="dev@particle-sim.invalid">particle_sim developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosidl_runtime_py</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>  <!-- /tf_static; the PyPI wheels have none: then no transform -->
  <!-- optional at run time: `ros2 launch particle_sim particle_sim.launch.py [rviz:=true]` -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>rviz2</exec_depend>
  <!-- Python libraries, by their rosdep keys (ros/rosdistro rosdep/python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>  <!-- pip: brings mcap, lz4, zstandard -->
  <!-- pip keys rosdistro does not define: rosdep/particle_sim.yaml defines them (README) -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rerun-sdk-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>  <!-- particle-sim sweep; brings dask -->
  <exec_depend>python3-pyarrow-pip</exec_depend>  <!-- the sweeps' Parquet output -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
