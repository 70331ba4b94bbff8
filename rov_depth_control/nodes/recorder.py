"""
Recorder node: writes the graph's topics into a rosbag2 (MCAP) bag, as received.

By default it records every topic of the graph (``topics.RECORDED_TOPICS``: the
analysed ones, /rov/thrust_applied and /rov/controller/status), as
``ros2 bag record`` of the whole graph would. Subscriptions are raw (serialized
CDR, never decoded here) and reliable (STREAM_QOS); the latched status is
subscribed transient local like its publisher, so the mode already in effect
when the recorder starts is recorded too. The bag layer
(:mod:`rov_depth_control.bag.writer`) stores each
message with its receive time as log time (the middleware's reception stamp,
or ROS time under ``use_sim_time``) and its header stamp as publish time,
flushing every ``flush_interval`` so a crash loses at most that much. The
scenario parameters given to the node (the params file every node of the graph
gets) go to metadata.yaml's ``custom_data`` as JSON: ``rov-depth analyze``
takes the Table 1 window from it.

The executor never waits on the subscriptions (their callback group refuses
them) nor on their QoS events: a timer takes every queued message, and polls
the events, every ``drain_period`` instead. rclpy's per-message dispatch (a
wait set rebuilt for every message) was most of the recorder's CPU at the
graph's rates; an event in the wait set costs the same, since the middleware
(Fast DDS) wakes it on every message too. The middleware keeps receiving and
acknowledging meanwhile, into queues of ``queue_depth`` (10000 by default: 20 s
at 500 Hz; a KEEP_LAST queue drops its oldest message, unreported, once full).
The subscriptions stay on this node: the graph shows the recorder subscribing.

Missed messages are counted two ways and written to metadata.yaml's
``custom_data`` (and logged) on close:

* gaps in the publisher's sequence numbers (``publication_sequence_number`` of
  the message info), counted while a topic has a single publisher (sequence
  numbers are per publisher and the info does not say which one); messages
  published before the recorder matched are not counted (volatile durability);
* the middleware's ``message_lost`` QoS event (polled).

A message the middleware lost is usually a sequence gap too, so a topic's
missed count is the larger of the two, not their sum.

Every loss is counted per topic in ``custom_data`` (``LOSSES_KEY``, see
:mod:`rov_depth_control.analysis.losses`): messages received from the
middleware, written to the bag, the sequence gaps, the middleware's lost
count, and for stamped topics the samples expected from the stamps' grid
against those written, with the gaps' times; the close's log line names them.

With ``if_exists:=next`` a ``bag_path`` that holds a bag already (a recorder
killed and restarted by a supervisor with the same parameters) gets a new bag
beside it, ``<bag_path>.1``, ``.2``, ...; the one before is never touched (a
killed recorder's is made readable by ``rov-depth bag-repair``).

The bag is finalized on SIGINT and SIGTERM (they end ``spin``; the node's
destruction in :func:`rov_depth_control.ros.lifecycle.run`'s ``finally``
closes the bag), after taking what is still queued. A signal that comes while
a drain takes and writes messages is handled when the drain ends
(:class:`.recorder_setup.HeldSignals`): raised between a take and its write,
it would lose the message taken.

The bag's filesystem is watched (:mod:`rov_depth_control.bag.writer`): once
only ``keep_free`` bytes beside the room to finalize the bag would be left,
the recorder stops taking messages, finalizes the bag (a complete bag of what
it holds) and exits with code 4, rather than meeting a full disk with half a
chunk written. The writer holds that room in the bag's files, so a disk that
another process fills up between two checks ends the same way; why it
stopped is in the bag too (``STOPPED_KEY``), since the log may be on that disk.
Exit codes: 0 recorded and finalized; 1 the bag could not be written or
finalized, or it holds no message at all; 2 bad parameters; 4 stopped for
lack of disk space, the bag finalized.
"""

from __future__ import annotations

from functools import partial
import json
import sys
from typing import Dict, List, Optional, Tuple

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.qos import qos_policy_name_from_kind

from .recorder_setup import (declare_parameters, HeldSignals, message_class_of, next_bag_path,
                             plain, PolledEvents, qos_profile_dict, subscription_qos)
from ..analysis.losses import loss_phrases, LOSSES_KEY, StampTally, topic_losses
from ..bag import BagWriteError, FULL_EXIT_CODE, STOPPED_KEY
from ..bag.reader import SCENARIO_KEY
from ..bag.writer import BagWriter
from ..core import params as core_params
from ..ros.lifecycle import run
from ..ros.loops import DrainedGroup
from ..ros.qos import STREAM_QOS
from ..ros.rclpy_private import parameter_overrides, RCLError, take_raw

# What asking the graph raises once the context is shut down (SIGINT/SIGTERM).
_GRAPH_ERRORS = (RCLError, InvalidHandle)
# rmw reports an unsupported sequence number as a huge value (or rclpy as None).
_SEQUENCE_UNSUPPORTED = 2 ** 63
CUSTOM_PREFIX = 'rov_depth_control.recorder.'
# At most this many messages per topic and drain: a flood on one topic cannot starve the
# others or the executor (a drain leaving a full queue is followed by another one).
_DRAIN_BATCH = STREAM_QOS.depth


class Recorder(Node):
    """Records topics of the graph into a rosbag2 bag directory (``bag_path``)."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        cfg = declare_parameters(self)
        classes = {name: message_class_of(msgtype) for name, msgtype in cfg.topics}
        self.types: Dict[str, str] = dict(cfg.topics)

        # A supervisor's restart (same parameters) must not lose the bag before it.
        bag_path = next_bag_path(cfg.bag_path) if cfg.if_exists == 'next' else cfg.bag_path
        self.bag = BagWriter(bag_path, flush_interval=cfg.flush_interval,
                             keep_free=cfg.keep_free)
        # The scenario as given to this node (not its defaults: a recorder on another
        # system must not claim one), for the analysis' Table 1 window.
        given = {name: plain(p.value)
                 for name, p in parameter_overrides(self).items()
                 if name in core_params.SPECS}
        if given:
            self.bag.set_custom_data(SCENARIO_KEY, json.dumps(given, sort_keys=True))
        self.driver = None  # lifecycle.run spins the executor: it runs the drain timer
        self.failed = False
        self._last_seq: Dict[str, Optional[int]] = dict.fromkeys(self.types)
        self.sequence_gaps: Dict[str, int] = dict.fromkeys(self.types, 0)
        self.lost_events: Dict[str, int] = dict.fromkeys(self.types, 0)
        self.received: Dict[str, int] = dict.fromkeys(self.types, 0)
        self.written: Dict[str, int] = dict.fromkeys(self.types, 0)
        self._tallies: Dict[str, StampTally] = {}
        self._signals = HeldSignals()
        group = DrainedGroup()
        # The callback would record too, were the subscription dispatched after all.
        # No event handlers: the executor would wait on them (see the module docstring).
        self._subs = {
            name: self.create_subscription(
                classes[name], name, partial(self._on_message, name),
                subscription_qos(name, cfg.latched, cfg.queue_depth), raw=True,
                callback_group=group,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            for name in self.types}
        self._events = {name: PolledEvents(sub) for name, sub in self._subs.items()}
        # Steady clock: under use_sim_time a paused simulation must not stop the draining.
        self._drain_timer = self.create_timer(cfg.drain_period, self.drain,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f'recording {len(self.types)} topics to {bag_path} '
                               f'(flush every {cfg.flush_interval:g} s)')

    # -- taking messages --

    def drain(self) -> int:
        """Record every message queued on the subscriptions; returns how many."""
        n = 0
        sim_now = None
        if self.get_clock().ros_time_is_active:
            sim_now = self.get_clock().now().nanoseconds  # one reading per drain
        # A signal now would be raised between a take and its write: held till the end.
        with self._signals.held():
            for topic, sub in self._subs.items():
                for data, info in take_raw(sub, _DRAIN_BATCH):
                    self._on_message(topic, data, info, sim_now)
                    n += 1
        self.poll_events()
        return n

    def poll_events(self) -> None:
        """Count and log the QoS events since the last poll (rclpy's default warnings)."""
        for topic, events in self._events.items():
            for kind, status in events.take():
                if kind == 'message_lost':
                    self._on_message_lost(topic, status)
                elif kind == 'incompatible_qos':
                    self._warn(f'{topic}: a publisher offers incompatible QoS; no messages '
                               'will be received from it. Last incompatible policy: '
                               f'{qos_policy_name_from_kind(status.last_policy_kind)}')
                else:
                    self._warn(f'{topic}: a publisher has an incompatible type; no messages '
                               'will be received from it')

    def _on_message(self, topic: str, data: bytes, info: dict,
                    sim_now: Optional[int] = None) -> None:
        clock = self.get_clock()
        # Log time = receive time: the middleware's (system clock), which the time a message
        # waits in the queue does not delay; under use_sim_time, ROS time when taken.
        # The send time is the middleware's too: kept where it is the same clock.
        if clock.ros_time_is_active:
            log_time = sim_now if sim_now is not None else clock.now().nanoseconds
            sent = None
        else:
            log_time = info.get('received_timestamp') or clock.now().nanoseconds
            sent = info.get('source_timestamp')
        if not self.bag.has_topic(topic):
            self._add_topic(topic)
        seq = info.get('publication_sequence_number')
        if seq is not None and seq >= _SEQUENCE_UNSUPPORTED:
            seq = None
        self._count_gap(topic, seq)
        self.received[topic] += 1
        try:
            stamp = self.bag.write(topic, data, log_time, sequence=seq, send_time_ns=sent)
        except BagWriteError:
            self.failed = True
            raise  # ends spin; main reports it in one line
        self.written[topic] += 1
        if stamp is not None:
            tally = self._tallies.get(topic)
            if tally is None:
                tally = self._tallies[topic] = StampTally()
            tally.add(stamp)

    def _count_gap(self, topic: str, seq: Optional[int]) -> None:
        last = self._last_seq[topic]
        self._last_seq[topic] = seq
        if seq is None or last is None or seq <= last + 1:
            return  # no numbers, the first message, in order, or a new publisher from 1
        # Numbers are per publisher and the info does not say which one: a jump is a loss
        # only while the topic has a single publisher (asked only on a jump: it is rare).
        try:
            if self._subs[topic].get_publisher_count() > 1:
                return
        except _GRAPH_ERRORS:  # the final drain after a signal: count it rather than hide it
            pass
        self.sequence_gaps[topic] += seq - last - 1
        self._warn(f'{topic}: {seq - last - 1} messages missed (sequence {last} -> {seq})',
                   throttle=True)

    def _on_message_lost(self, topic: str, info) -> None:
        self.lost_events[topic] += info.total_count_change
        self._warn(f'{topic}: middleware lost {info.total_count_change} messages', throttle=True)

    def _warn(self, text: str, throttle: bool = False) -> None:
        try:
            if throttle:
                self.get_logger().warning(text, throttle_duration_sec=1.0)
            else:
                self.get_logger().warning(text)
        except Exception:  # the final drain after a signal: the context is shut down
            print(f'[WARN] [recorder]: {text}', file=sys.stderr)

    def _add_topic(self, topic: str) -> None:
        # The first message: its publishers are discovered, so record their offered QoS
        # and type hash as rosbag2 does (unknown in the final drain after a signal: the
        # graph cannot be asked once the context is shut down; the type's hash is computed).
        try:
            endpoints = self.get_publishers_info_by_topic(topic)
        except _GRAPH_ERRORS:
            endpoints = []
        type_hash = next((str(e.topic_type_hash) for e in endpoints
                          if str(e.topic_type_hash) != 'INVALID'), None)
        self.bag.add_topic(topic, self.types[topic],
                           offered_qos_profiles=[qos_profile_dict(e.qos_profile)
                                                 for e in endpoints],
                           type_description_hash=type_hash)

    # -- closing --

    def missed_on(self, topic: str) -> int:
        """
        Messages of ``topic`` counted as missed so far.

        A message the middleware reports lost is a sequence gap as well (with a
        single publisher), so the larger count, not the sum.
        """
        return max(self.sequence_gaps[topic], self.lost_events[topic])

    @property
    def missed(self) -> int:
        """Messages counted as missed so far, over all topics."""
        return sum(self.missed_on(t) for t in self.types)

    def losses(self) -> Dict[str, dict]:
        """Return per topic what was received, written, missed, and the stamps' grid counts."""
        out = {}
        for topic in self.types:
            tally = self._tallies.get(topic)
            out[topic] = {'received': self.received[topic], 'written': self.written[topic],
                          'sequence_gaps': self.sequence_gaps[topic],
                          'middleware_lost': self.lost_events[topic],
                          'grid': tally.result() if tally is not None else None}
        return out

    def _discard_queued(self) -> None:
        """Take what is still queued, unwritten (the bag is full): received, not written."""
        for topic, sub in self._subs.items():
            for _data, info in take_raw(sub):
                seq = info.get('publication_sequence_number')
                self._count_gap(topic, None if seq is None or seq >= _SEQUENCE_UNSUPPORTED
                                else seq)
                self.received[topic] += 1
        self.poll_events()

    def _finalize(self) -> List[Tuple[str, str]]:
        """Close the bag; return what to log as (level, text)."""
        if self.bag.closed:
            return []
        out: List[Tuple[str, str]] = []
        try:
            if not self.failed:
                self.drain()  # what arrived since the last drain
            elif self.bag.full is not None:
                self._discard_queued()  # counted as lost, not silently left
        except BagWriteError:
            self.failed = True  # close() raises the same error and reports it
        except Exception as exc:  # the bag must be finalized whatever happened here
            self.failed = True
            out.append(('error', f'taking the last messages failed: {exc}'))
        losses = self.losses()
        self.bag.set_custom_data(LOSSES_KEY, json.dumps(losses, sort_keys=True))
        self.bag.set_custom_data(CUSTOM_PREFIX + 'missed_messages', str(self.missed))
        self.bag.set_custom_data(CUSTOM_PREFIX + 'sequence_gaps', json.dumps(self.sequence_gaps))
        self.bag.set_custom_data(CUSTOM_PREFIX + 'message_lost_events',
                                 json.dumps(self.lost_events))
        if self.bag.full is not None:
            # Why it stopped, in the bag: its log may be on the disk that filled up.
            self.bag.set_custom_data(STOPPED_KEY, json.dumps({
                'reason': str(self.bag.full), 'filled_up': self.bag.full.filled_up}))
        try:
            self.bag.close()
        except BagWriteError as exc:
            self.failed = True
            return out + [('error', f'{exc}; the bag was not finalized: run '
                                    f'`rov-depth bag-repair {self.bag.path}`')]
        counts = self.bag.counts
        out += [('info', f'closed {self.bag.path}: {self.bag.message_count} messages, '
                         f'{self.missed} missed')]
        if self.missed:
            detail = ', '.join(f'{t}: {self.missed_on(t)}' for t in self.types
                               if self.missed_on(t))
            out.append(('warning', f'missed messages per topic: {detail}'))
        phrases = loss_phrases(topic_losses({}, losses))
        phrases += loss_phrases({t: {'grid': e['grid']} for t, e in losses.items() if e['grid']})
        if phrases:
            out.append(('warning', 'losses: ' + '; '.join(phrases)))
        if self.bag.full is not None:
            span = self.bag.metadata()['duration']['nanoseconds'] / 1e9
            out.append(('error', f'{self.bag.full}; the bag is finalized with '
                                 f'{self.bag.message_count} messages over {span:.1f} s'))
        silent = [t for t in self.types if not counts.get(t)]
        if len(silent) == len(self.types):
            self.failed = True  # a run that recorded nothing must not look like a success
            out.append(('error', f'the bag {self.bag.path} holds no messages: no publisher '
                                 'on any recorded topic'))
        elif silent:
            out.append(('warning', f'no messages on {", ".join(silent)}'))
        return out

    def destroy_node(self) -> None:
        report = self._finalize()
        self._signals.restore()
        name = self.get_logger().name
        for events in self._events.values():
            events.destroy()  # before their subscriptions
        super().destroy_node()
        # Logged once the node is gone: after SIGINT/SIGTERM the context is shut down and
        # the node's logger would fail publishing to /rosout.
        logger = rclpy.logging.get_logger(name)
        for level, text in report:
            _report(logger, level, text)


def _report(logger, level: str, text: str) -> None:
    # One call site per severity: rclpy refuses a call site whose severity changes.
    try:
        if level == 'info':
            logger.info(text)
        elif level == 'warning':
            logger.warning(text)
        else:
            logger.error(text)
    except Exception:  # logging already shut down: the line must still reach the user
        print(f'[{level.upper()}] [recorder]: {text}', file=sys.stderr)


def main(args=None):
    # A bag that cannot be written ends the node with exit code 1 (also ``failed``);
    # one stopped before the disk was full and finalized, with FULL_EXIT_CODE.
    made: List[Recorder] = []

    def make() -> Recorder:
        made.append(Recorder())
        return made[-1]

    code = run(make, args, 'recorder', fatal=(BagWriteError,))
    if code == 1 and made and made[0].bag.full is not None and made[0].bag.closed \
            and made[0].bag.error is None:
        return FULL_EXIT_CODE
    return code


if __name__ == '__main__':
    raise SystemExit(main())
