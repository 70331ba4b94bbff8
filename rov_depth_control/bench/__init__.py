"""
Benchmark of the node graph (``rov-depth bench``): loop timing, latency, CPU, rates.

Not a test: it measures, on this machine, in one run, each figure beside a
baseline taken in the same run, never concurrently with the graph:

* **Timer periods** of the plant (``plant_rate``) and of the controller
  (``control_rate``): the time between consecutive timer callbacks, read in the
  callback (``get_clock().now()``, the value the node itself stamps with).
  Baseline: a bare rclpy node with one timer at the same rate, alone (the
  ``timer`` program of :mod:`.baselines`). A tick is *late* when its period
  exceeds :data:`.stats.LATE_FACTOR` times the nominal one.
* **Loop latency**: from a plant sample's stamp to the arrival at the plant of
  the thrust the controller computed from that sample. It has three parts:
  the sample's trip to the controller, the wait there for the next control tick
  (the controller is timer-driven at ``control_rate`` and takes the latest
  sample, core/schedule.py), and the thrust's trip back. Baseline: a bare
  two-hop round trip of the same message types (PointStamped out,
  WrenchStamped back through an echo process) at ``control_rate``, with the
  graph's QoS (reliable publishers, best-effort subscriptions).
* **d_hat age** at the controller when it uses it (tick time - d_hat stamp).
* **CPU** per process: utime + stime of ``/proc/<pid>/stat`` over the
  measured window, as % of one core; **rates** per topic from the recorder's bag.

Where the graph's numbers come from: the plant and the controller write a
binary timing log when their ``timing_log`` parameter names a file (off by
default; rows and kinds in :mod:`rov_depth_control.timing_log`); the nodes only
record times, every difference is computed here. The graph is started as
``rov-depth sil`` starts it (:class:`rov_depth_control.sil.case.CaseRun`: recorder,
plant, estimator, controller, then the trajectory; a private ``ROS_DOMAIN_ID``,
localhost-only discovery), and the window measured is the experiment's:
``duration`` seconds from the first reference sample.

The graph runs once per executor of the plant and the controller
(``--executors``, their ``executor`` parameter): ``own_loop`` (their own
loops: drained inputs, CDR bytes; :mod:`rov_depth_control.ros.real_time`),
``events`` (rclpy's EventsExecutor: an rclpy timer, typed subscription
callbacks, message objects published) and ``single`` (the same on a
SingleThreadedExecutor). Each run has its figures, and each against the
first run's: the plant's p99 period and the loop latency's p99 as ratios,
and whether both are within 10 % (:data:`.report.STANDARD_PATH_MARGIN`);
CPU per message the plant and the controller take or send.

``--sched-fifo plant,controller`` (an experiment, root or CAP_SYS_NICE) puts
every thread of those nodes on SCHED_FIFO once the graph is up: what the
figures become when CPU contention is taken out of their way.

Modules: :mod:`.runner` (the run: validation, baselines, graph, bench.json),
:mod:`.baselines` (the baseline programs, ``python -m rov_depth_control.bench``),
:mod:`.stats` (periods, latencies, loop latency, rates), :mod:`.meters`
(machine, /proc CPU), :mod:`.report` (verdict, bench.md).
"""

from __future__ import annotations

from .runner import (BenchError, DEFAULT_DURATION, DEFAULT_ESTIMATOR, DEFAULT_EXECUTORS, prepare,
                     run_bench)

__all__ = ['DEFAULT_DURATION', 'DEFAULT_ESTIMATOR', 'DEFAULT_EXECUTORS', 'BenchError', 'prepare',
           'run_bench']
