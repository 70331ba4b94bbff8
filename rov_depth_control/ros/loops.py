"""
The parts of the nodes' own loops beside rclpy's executor, shared by the drivers.

Callback groups that keep the executor off a loop's entities, the executor's
turn in the loop's slack (:func:`housekeep`), a message's arrival time, the
scheduled time of an rclpy timer's tick, and the deadline record's report at
exit. The loops themselves are the drivers': :mod:`.real_time`,
:mod:`.lockstep`.
"""

from __future__ import annotations

from pathlib import Path
import time

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.callback_groups import CallbackGroup

from .. import deadlines
from ..core.schedule import NS


class DrainedGroup(CallbackGroup):
    """A callback group whose entities an executor never waits on nor runs."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class GatedGroup(DrainedGroup):
    """A callback group the executor waits on and runs only while ``is_open``."""

    is_open = True

    def can_execute(self, entity) -> bool:
        return self.is_open

    def beginning_execution(self, entity) -> bool:
        return self.is_open


def housekeep(executor, own: GatedGroup) -> None:
    """
    Run one ``spin_once`` of the executor for the rest of the node.

    The rest: timers, services, parameters, /clock; the loop's ``own`` callbacks
    are held back meanwhile.
    """
    own.is_open = False
    try:
        executor.spin_once(timeout_sec=0)
    finally:
        own.is_open = True


def received_ns(info: dict) -> int:
    """
    Return a message's arrival [ns, system clock]: the middleware's, or now if it has none.

    Every input handler of every driver gets it as its third argument:
    ``handler(t_ns, value, received_ns)``.
    """
    return info.get('received_timestamp') or time.time_ns()


def scheduled_ns(timer, period_ns: int, now: int) -> int:
    """Return when the rclpy timer's tick running at ``now`` was due: next call less a period."""
    until_next = timer.time_until_next_call()
    if until_next is not None and 0 <= until_next <= period_ns:
        return now + until_next - period_ns
    return now


def declare_loop_report(node) -> str:
    """Declare the loop's ``loop_report`` parameter; its value."""
    return node.declare_parameter('loop_report', '', ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="file to write the loop's deadline record to at exit, as JSON "
                    "('' = only the summary line in the log)")).value


def report_deadlines(node, rec: deadlines.LoopRecord, path: str) -> None:
    """
    Report a loop's deadline record at exit.

    As a log line (a warning beyond the budget), and as the JSON file if ``path``.
    """
    if rec.ticks == 0:
        return
    over = max(rec.largest_late_ns, max((n for _, n in rec.skips), default=0))
    log = node.get_logger()
    (log.warning if over > deadlines.BUDGET_S * NS else log.info)(f'deadlines: {rec.summary()}')
    if path:
        try:
            rec.write(Path(path), node.get_name())
        except OSError as exc:
            log.error(f"loop_report: cannot write '{path}': {exc.strerror}")
