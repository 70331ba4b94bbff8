<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rov_depth_control</name>
  <version>0.1.0</version>
  <description>Depth control of a ROV by feedback linearization with online neural disturbance estimators: a software-in-the-loop stack (plant, trajectory, controller, estimator, recorder nodes).</description>
  <maintainer email="maintainers@rov-depth-control.invalid">rov_depth_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rov-depth compare: progress bar; Dask only with a scheduler address -->
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <!-- The live node (nodes/live.py) serves with the Foxglove SDK, which comes from PyPI only
       (foxglove-sdk in requirements.txt; no rosdep key); websockets is its client's
       (live/client.py: the bench's live run, the tests). -->
  <exec_depend>python3-websockets</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
