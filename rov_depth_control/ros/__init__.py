"""
The ROS plumbing the nodes run on, apart from the nodes (``rov_depth_control.nodes``).

* :mod:`.real_time`, :mod:`.lockstep`, :mod:`.standard`: the drivers, one
  file each: a node wires its subscriptions, publishers and tick through one
  (``create_subscription``, ``create_publisher``, ``create_timer``), which
  holds the tick's loop: when it runs, its inputs taken, its output sent;
* :mod:`.driver`: what the drivers share (the start gate, ``Ready`` /
  ``Lacking``, the deadline record); :mod:`.loops`: the parts of the own
  loops (callback groups, housekeeping, arrival times, deadline report);
* :mod:`.lifecycle`: the process life cycle of every node executable;
* :mod:`.node_parameters`: a node's parameters declared, validated, changed;
* :mod:`.qos`: the graph's QoS profiles;
* :mod:`.messages`: the graph's stamped messages and the core's numbers;
* :mod:`.rclpy_private`: the few rclpy internals the loops and the recorder use;
* :mod:`.cpu_slice`, :mod:`.timing_log_param`: a loop's scheduler slice, the
  ``timing_log`` parameter of ``rov-depth bench``.

``sil``, ``bench`` and the tests import these, never a node's internals.
"""
