"""
Experiments on the node graph as separate processes: start, watch, stop, record, report.

What ``rov-depth sil`` (and ``scripts/rov_depth_sil``) runs. For each estimator
case, on a private ``ROS_DOMAIN_ID`` held for the whole case:

1. the recorder, then the plant, the estimator and the controller are started as
   separate processes, the same executables ``ros2 run rov_depth_control <name>``
   runs (:func:`.executables.find_executable`);
2. an observer node in this process (:class:`.probe.GraphProbe`) waits, with a deadline,
   until every node's endpoints are in the graph, depth samples flow and (real
   time) the recorder's bag holds some;
3. the trajectory node is started: its start is t = 0 of the experiment;
4. the run lasts ``duration`` seconds of the reference (real time), or, in
   lockstep, until the plant has published its last sample;
5. the nodes are stopped with SIGINT in :data:`.graph.STOP_ORDER`, the recorder last so
   that it records until the end; SIGTERM, then SIGKILL, if one does not exit.

A child that dies, or a graph that does not come up or stops progressing, ends
the run with one line (:class:`SilError`) naming the node and its last log line;
every child is stopped on every path out (exceptions, Ctrl-C, SIGTERM), and a
child outlives a killed orchestrator by no more than its own shutdown: it is
started with a parent-death signal.

Nothing here imports a node module: the nodes are only ever separate processes.
rclpy is imported lazily, so bad input fails fast and without ROS.

The modules, in the order a run uses them:

- :mod:`.graph`: the nodes, who publishes what, start and stop order;
- :mod:`.errors`: :class:`SilError`, :class:`UnavailableError`;
- :mod:`.executables`: where the node executables are;
- :mod:`.config`: :class:`SilConfig`, :func:`prepare`, the nodes' parameters;
- :mod:`.processes`: :class:`Child`, the generic :class:`Supervisor`;
- :mod:`.dds`: the Fast DDS profile and the children's environment;
- :mod:`.probe`: the observer node (:class:`GraphProbe`, :class:`TopicWatch`);
- :mod:`.case`: one experiment (:class:`CaseRun`), the recorder's special needs;
- :mod:`.bags`: reading the bags being and having been recorded;
- :mod:`.checks`: grids, sequence numbers, deadlines, lockstep stalls, warnings;
- :mod:`.progress`: the progress line;
- :mod:`.run`: all cases, then Table 1 (:func:`run_sil`, :func:`finish`).

The package exports what a caller of a run needs (``rov-depth sil``,
``rov-depth bench``): :func:`prepare`, :func:`run_sil`, :class:`SilConfig`,
:class:`SilError`, :class:`UnavailableError`; every other name is imported
from its module.
"""

from .config import prepare, SilConfig
from .errors import SilError, UnavailableError
from .run import run_sil

__all__ = ['SilConfig', 'SilError', 'UnavailableError', 'prepare', 'run_sil']
