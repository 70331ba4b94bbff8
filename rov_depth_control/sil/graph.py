"""
The node graph as the orchestrator sees it (no ROS import), from :mod:`rov_depth_control.graph`.

Its nodes, who publishes what, and the order they are started and stopped in.
"""

from __future__ import annotations

from .. import graph

PACKAGE = 'rov_depth_control'
# Started in this order (graph.NODES'): the recorder first so that it misses nothing.
NODES = tuple(graph.NODES)
# Started before t = 0, in this order; the trajectory's first reference is t = 0.
GRAPH_NODES = tuple(n for n in NODES if n != 'trajectory')
# SIGINT order at the end; the recorder comes after all of these.
STOP_ORDER = ('trajectory', 'controller', 'estimator', 'plant')
# Who publishes what in both modes (the graph is up when these endpoints are visible).
PUBLISHES = {n: tuple(t for t in graph.publications(n, graph.REAL_TIME)
                      if t in graph.publications(n, graph.LOCKSTEP))
             for n in NODES if graph.publications(n)}
# Real-time nodes that write a deadline record (the estimator: d_hat before the next tick).
LOOP_NODES = ('plant', 'controller', 'trajectory', 'estimator')
