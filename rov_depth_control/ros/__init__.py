"""
The ROS plumbing the nodes run on, apart from the nodes (``rov_depth_control.nodes``).

* :mod:`.drivers`: when a node's tick runs (real time, lockstep), the one
  object a node talks to about its loop;
* :mod:`.loops`: the nodes' own loops beside rclpy's executor, and the
  standard path's timer loop;
* :mod:`.lifecycle`: the process life cycle of every node executable;
* :mod:`.node_parameters`: a node's parameters declared, validated, changed;
* :mod:`.qos`: the graph's QoS profiles;
* :mod:`.messages`: the graph's stamped messages and the core's numbers;
* :mod:`.rclpy_private`: the few rclpy internals the loops and the recorder use;
* :mod:`.cpu_slice`, :mod:`.timing_log_param`: a loop's scheduler slice, the
  ``timing_log`` parameter of ``rov-depth bench``.

``sil``, ``bench`` and the tests import these, never a node's internals.
"""
