"""The real-time driver's own loop (ros/real_time.py): its periodic timing contract."""

from __future__ import annotations

import time

from node_harness import graph
import numpy as np
import rclpy

from rov_depth_control.ros.real_time import RealTime

PERIOD = 5_000_000  # [ns], the controller's 200 Hz


def test_periodic_loop_keeps_its_grid_never_early_and_skips_missed_ticks():
    ticks = []
    with graph() as g:
        node = rclpy.create_node('loop_test', context=g.context)

        def on_tick(scheduled_ns):
            ticks.append((scheduled_ns, time.time_ns()))
            if len(ticks) == 20:
                time.sleep(2.5 * PERIOD / 1e9)  # a slow tick: the next one is missed
            if len(ticks) == 40:
                g.context.try_shutdown()  # ends spin()
        driver = RealTime(node)
        driver.create_timer(PERIOD, on_tick)
        g.executor.add_node(node)
        driver.spin(g.executor)
        g.executor.remove_node(node)
        node.destroy_node()
    scheduled = np.array([s for s, _ in ticks])
    actual = np.array([a for _, a in ticks])
    assert len(ticks) == 40
    # Every tick is on the grid of the first, and runs at or after its time.
    assert np.all((scheduled - scheduled[0]) % PERIOD == 0)
    assert np.all(actual >= scheduled)
    # Never repeated: a late tick is not made up by a burst of calls; the slow
    # 20th tick (12.5 ms) skips at least one whole period.
    steps = np.diff(scheduled) // PERIOD
    assert steps.min() >= 1 and steps[19] >= 2
