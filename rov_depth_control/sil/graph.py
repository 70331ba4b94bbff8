"""
The node graph as the orchestrator sees it (no ROS import).

Its nodes, who publishes what, and the order they are started and stopped in.
"""

from __future__ import annotations

from .. import topics

PACKAGE = 'rov_depth_control'
NODES = ('recorder', 'plant', 'estimator', 'controller', 'trajectory')
# Started before t = 0, in this order: the recorder first so that it misses nothing.
GRAPH_NODES = ('recorder', 'plant', 'estimator', 'controller')
# SIGINT order at the end; the recorder comes after all of these.
STOP_ORDER = ('trajectory', 'controller', 'estimator', 'plant')
# Who publishes what (the graph is up when these endpoints are visible).
PUBLISHES = {
    'plant': (*topics.SAMPLE_TOPICS, topics.DISTURBANCE, topics.PLANT_STATUS),
    'controller': (topics.THRUST,),
    'estimator': (topics.DISTURBANCE_ESTIMATE,),
    'trajectory': topics.REFERENCE_TOPICS + (topics.REFERENCE_START,),
}
# Real-time nodes that write a deadline record (the estimator: d_hat before the next tick).
LOOP_NODES = ('plant', 'controller', 'trajectory', 'estimator')
