"""The recorder node: in-process on a private graph, and as the `recorder` executable."""

import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import domain_coordinator
from mcap.records import Message
from node_harness import graph
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from rov_depth_control import topics
from rov_depth_control.analysis.losses import (loss_phrases, LOSSES_KEY, recorder_losses,
                                               topic_losses)
from rov_depth_control.bag import read_info, read_series
from rov_depth_control.bag.reader import read_scenario, read_statuses, SCENARIO_KEY
from rov_depth_control.bag.repair import scan_mcap, ScanResult
from rov_depth_control.core.params import load_scenario
from rov_depth_control.nodes.recorder import CUSTOM_PREFIX, Recorder
from rov_depth_control.ros.messages import make_msg, msg_type, ns_to_stamp
from rov_depth_control.ros.qos import STREAM_QOS
from rov_depth_control.sil.bags import bag_sequences
from rov_depth_control.sil.dds import loopback_environment
from rov_depth_control.sil.graph import PUBLISHES

NS = 1_000_000_000
RECORDER = str(Path(sys.executable).parent / 'recorder')


class Talker(Node):
    """Publishes known values on the graph's topics, as the real nodes would (STREAM_QOS)."""

    def __init__(self, qos=STREAM_QOS, **kwargs):
        super().__init__('talker', **kwargs)
        self.pubs = {t: self.create_publisher(msg_type(t), t, qos)
                     for t in topics.TOPICS}

    def matched(self, subscriptions: int = 1) -> bool:
        return all(p.get_subscription_count() >= subscriptions for p in self.pubs.values())

    def publish_all(self, n: int, t0_ns: int) -> None:
        for k in range(n):
            for i, (topic, pub) in enumerate(self.pubs.items()):
                pub.publish(make_msg(topic, stamp(t0_ns, k, i), value(k, i)))

    def all_acked(self, timeout: float = 10.0) -> bool:
        """Every message published so far is in the (reliable) subscribers' queues."""
        return all(p.wait_for_all_acked(Duration(seconds=timeout)) for p in self.pubs.values())

    def publish_at_graph_rates(self, seconds: float) -> dict:
        """
        Publish as the running graph does for ``seconds``.

        The plant's topics go at ``plant_rate``, the others at ``control_rate`` (the
        default scenario's). Return the stamps published per topic.
        """
        values = load_scenario()
        plant = [t for t in PUBLISHES['plant'] if t in self.pubs]
        streams = [(1.0 / values['plant_rate'], plant),
                   (1.0 / values['control_rate'], [t for t in self.pubs if t not in plant])]
        stamps = {t: [] for t in self.pubs}
        ticks = [0] * len(streams)
        start = time.monotonic()
        while True:
            due = [start + k * period for k, (period, _) in zip(ticks, streams)]
            i = min(range(len(streams)), key=due.__getitem__)
            if due[i] - start >= seconds:
                return stamps
            delay = due[i] - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # the cadence of a node's timer, not a wait for a condition
            elif delay < -0.05:  # starved: skip ticks like a timer does rather than burst
                ticks[i] = int((time.monotonic() - start) / streams[i][0]) + 1
                continue
            t_ns = time.time_ns()
            for topic in streams[i][1]:
                self.pubs[topic].publish(make_msg(topic, t_ns, float(ticks[i])))
                stamps[topic].append(t_ns)
            ticks[i] += 1


def stamp(t0_ns, k, i):
    return t0_ns + k * 2_000_000 + i


def value(k, i):
    return 0.25 * k - i


def check_bag(bag_dir, n, t0_ns):
    """Assert the bag holds exactly n messages per topic with the published stamps and values."""
    info = read_info(bag_dir)
    assert info.counts == {t: n for t in topics.TOPICS}
    assert info.types == {t: typ for t, (typ, _) in topics.TOPICS.items()}
    series = read_series(bag_dir)
    assert list(series) == list(topics.TOPICS)
    for i, topic in enumerate(topics.TOPICS):
        np.testing.assert_array_equal(series[topic].stamp_ns,
                                      [stamp(t0_ns, k, i) for k in range(n)])
        np.testing.assert_array_equal(series[topic].value, [value(k, i) for k in range(n)])
    return info, series


def test_records_exactly_what_was_published(tmp_path):
    n, t0 = 60, 42 * NS
    bag_dir = tmp_path / 'bag'
    with graph() as g:
        rec = g.add(Recorder, bag_path=str(bag_dir), flush_interval=0.1)
        talker = g.add(Talker)
        assert g.spin_until(talker.matched, timeout=15), 'recorder did not match the publishers'
        before = time.time_ns()
        talker.publish_all(n, t0)
        assert g.spin_until(lambda: rec.bag.counts == {t: n for t in topics.TOPICS}, timeout=15), \
            rec.bag.counts
        after = time.time_ns()
        g.remove(rec)  # destroying the node finalizes the bag
    info, series = check_bag(bag_dir, n, t0)
    # log time = receive time on the recorder's clock (system time here)
    for s in series.values():
        assert before <= s.recv_ns.min() and s.recv_ns.max() <= after
    assert info.custom_data[CUSTOM_PREFIX + 'missed_messages'] == '0'
    # Every topic it subscribed (by default all of the graph's) is counted.
    assert json.loads(info.custom_data[CUSTOM_PREFIX + 'sequence_gaps']) == \
        dict.fromkeys(topics.RECORDED_TOPICS, 0)
    assert SCENARIO_KEY not in info.custom_data  # given none: it claims none
    # Every topic's counts: received, written, none missed, the whole grid of stamps.
    losses = json.loads(info.custom_data[LOSSES_KEY])
    assert set(losses) == set(topics.RECORDED_TOPICS)
    for topic in topics.TOPICS:
        e = losses[topic]
        assert (e['received'], e['written'], e['sequence_gaps'], e['middleware_lost']) == \
            (n, n, 0, 0)
        assert (e['grid']['expected'], e['grid']['missing'], e['grid']['period_s']) == \
            (n, 0, 0.002)


def test_records_the_whole_graph_by_default_the_latched_status_too(tmp_path):
    from std_msgs.msg import String
    from rov_depth_control.ros.qos import STATUS_QOS
    from rclpy.qos import DurabilityPolicy
    n, t0 = 5, 9 * NS
    bag_dir = tmp_path / 'bag'
    with graph() as g:
        talker = g.add(Talker)
        applied = talker.create_publisher(msg_type(topics.THRUST_APPLIED),
                                          topics.THRUST_APPLIED, STREAM_QOS)
        # The statuses are latched: published before the recorder exists.
        status = talker.create_publisher(String, topics.CONTROLLER_STATUS, STATUS_QOS)
        status.publish(String(data='safe: no reference'))
        plant_status = talker.create_publisher(String, topics.PLANT_STATUS, STATUS_QOS)
        plant_status.publish(String(data=topics.PLANT_STATUS_HOLDING))
        start = talker.create_publisher(msg_type(topics.REFERENCE_START),
                                        topics.REFERENCE_START, STATUS_QOS)
        start.publish(make_msg(topics.REFERENCE_START, t0, 0.0))
        rec = g.add(Recorder, bag_path=str(bag_dir), duration=12.5, seed=3)
        assert list(rec.types) == list(topics.RECORDED_TOPICS)
        assert rec._subs[topics.CONTROLLER_STATUS].qos_profile.durability == \
            DurabilityPolicy.TRANSIENT_LOCAL
        assert rec._subs[topics.THRUST_APPLIED].qos_profile.durability == \
            DurabilityPolicy.VOLATILE
        # 20 s of the 500 Hz stream before a starved recorder's queue drops its oldest.
        from rov_depth_control.nodes.recorder_setup import RECORD_QUEUE_DEPTH
        assert rec._subs[topics.DEPTH].qos_profile.depth == RECORD_QUEUE_DEPTH == 10000
        assert g.spin_until(lambda: rec.bag.counts.get(topics.CONTROLLER_STATUS) == 1, 15), \
            'the latched status was not recorded'
        assert g.spin_until(lambda: talker.matched() and applied.get_subscription_count(), 15)
        talker.publish_all(n, t0)
        for k in range(n):
            applied.publish(make_msg(topics.THRUST_APPLIED, t0 + k, 0.5 * k))
        status.publish(String(data='ok'))
        want = dict({t: n for t in topics.GRAPH_TOPICS},
                    **{topics.CONTROLLER_STATUS: 2, topics.PLANT_STATUS: 1,
                       topics.REFERENCE_START: 1})
        assert g.spin_until(lambda: rec.bag.counts == want, 15), rec.bag.counts
        g.remove(rec)
    info = read_info(bag_dir)
    assert info.counts == want
    assert info.types == topics.RECORDED_TOPICS
    assert json.loads(info.custom_data[SCENARIO_KEY]) == {'duration': 12.5, 'seed': 3}
    assert read_scenario(info) == {'duration': 12.5, 'seed': 3}
    assert [text for _, text in read_statuses(bag_dir)] == ['safe: no reference', 'ok']
    assert [text for _, text in read_statuses(bag_dir, topics.PLANT_STATUS)] == \
        [topics.PLANT_STATUS_HOLDING]
    applied_series = read_series(bag_dir, topics.GRAPH_TOPICS)[topics.THRUST_APPLIED]
    np.testing.assert_array_equal(applied_series.value, 0.5 * np.arange(n))
    assert list(read_series(bag_dir)) == list(topics.TOPICS)  # the analysed ones


def test_log_time_is_ros_time_under_use_sim_time(tmp_path):
    from rosgraph_msgs.msg import Clock
    from rov_depth_control.ros.qos import CLOCK_QOS
    n, sim_ns = 5, 1000 * NS + 250
    bag_dir = tmp_path / 'bag'
    with graph() as g:
        rec = g.add(Recorder, bag_path=str(bag_dir), use_sim_time=True)
        talker = g.add(Talker)
        clock_pub = talker.create_publisher(Clock, '/clock', CLOCK_QOS)
        clock_msg = Clock(clock=ns_to_stamp(sim_ns))

        def sim_time_reached():
            clock_pub.publish(clock_msg)
            return rec.get_clock().now().nanoseconds == sim_ns

        assert g.spin_until(sim_time_reached, timeout=15)
        assert g.spin_until(talker.matched, timeout=15)
        talker.publish_all(n, 0)
        assert g.spin_until(lambda: rec.bag.message_count == n * len(topics.TOPICS), timeout=15)
        g.remove(rec)
    for s in read_series(bag_dir).values():
        np.testing.assert_array_equal(s.recv_ns, sim_ns)  # the frozen simulated time


class TwoPublishers(Node):

    def __init__(self, **kwargs):
        super().__init__('two_publishers', **kwargs)
        self.pubs = [self.create_publisher(msg_type(topics.DEPTH), topics.DEPTH,
                                           STREAM_QOS) for _ in range(2)]


def test_counts_sequence_gaps_and_lost_messages(tmp_path):
    bag_dir = tmp_path / 'bag'
    with graph() as g:
        rec = g.add(Recorder, bag_path=str(bag_dir), topics=[topics.DEPTH])
        data = serialize_message(make_msg(topics.DEPTH, 5 * NS, 1.0))

        def receive(*seqs):
            # the subscription callback, with the message info rclpy would pass
            for seq in seqs:
                rec._on_message(topics.DEPTH, data, {'publication_sequence_number': seq})

        receive(4, 5, 6, 9, 10, 12)  # 7, 8 and 11 missed; starting at 4 is not a loss
        assert rec.sequence_gaps[topics.DEPTH] == 3
        receive(1, 2)                # a restarted publisher numbers from 1 again
        assert rec.sequence_gaps[topics.DEPTH] == 3
        receive(None, 7)             # an rmw without sequence numbers, then with again
        assert rec.sequence_gaps[topics.DEPTH] == 3
        g.add(TwoPublishers)
        sub = rec._subs[topics.DEPTH]
        assert g.spin_until(lambda: sub.get_publisher_count() == 2, timeout=15)
        receive(3, 1, 20)            # two publishers: a jump is not attributable
        assert rec.sequence_gaps[topics.DEPTH] == 3
        # A message the middleware lost is a sequence gap too: the larger count, not the sum.
        rec._on_message_lost(topics.DEPTH, SimpleNamespace(total_count_change=2))
        assert rec.missed == 3
        rec._on_message_lost(topics.DEPTH, SimpleNamespace(total_count_change=3))
        assert rec.missed == 5
        g.remove(rec)
    info = read_info(bag_dir)
    assert info.counts == {topics.DEPTH: 13}
    assert info.custom_data[CUSTOM_PREFIX + 'missed_messages'] == '5'
    assert json.loads(info.custom_data[CUSTOM_PREFIX + 'sequence_gaps']) == {topics.DEPTH: 3}
    assert json.loads(info.custom_data[CUSTOM_PREFIX + 'message_lost_events']) == \
        {topics.DEPTH: 5}
    depth = json.loads(info.custom_data[LOSSES_KEY])[topics.DEPTH]
    assert (depth['received'], depth['written'], depth['sequence_gaps'],
            depth['middleware_lost']) == (13, 13, 3, 5)


def test_close_takes_what_is_still_queued(tmp_path):
    # The executor never dispatches the subscriptions: what the middleware queued
    # since the last drain is taken when the bag is closed.
    n, t0 = 30, 7 * NS
    bag_dir = tmp_path / 'bag'
    with graph() as g:
        rec = g.add(Recorder, bag_path=str(bag_dir), drain_period=1.0)
        talker = g.add(Talker)
        assert g.spin_until(talker.matched, timeout=15), 'recorder did not match the publishers'
        assert all(not g.executor.can_execute(sub) for sub in rec._subs.values())
        talker.publish_all(n, t0)
        assert talker.all_acked(), 'the reliable subscriptions did not acknowledge'
        assert rec.bag.message_count == 0  # not spun since: nothing taken yet
        g.remove(rec)
    check_bag(bag_dir, n, t0)


def _on_disk(mcap_path):
    """Messages per channel id already flushed to the (still open) file."""
    counts = {}
    if mcap_path.exists():
        for record in scan_mcap(mcap_path, ScanResult()):
            if isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
    return counts


def _env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')


def _default_signals():
    # The test runner may have been started with SIGINT ignored (a background job).
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_executable_finalizes_the_bag_on_a_signal(tmp_path, sig):
    n, t0 = 40, 3 * NS
    bag_dir = tmp_path / 'bag'
    with domain_coordinator.domain_id() as domain:
        proc = subprocess.Popen(
            [RECORDER, '--ros-args', '-p', f'bag_path:={bag_dir}', '-p', 'flush_interval:=0.1'],
            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=_default_signals)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        talker = Talker(context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(talker)

        def spin_until(condition, timeout):
            deadline = time.monotonic() + timeout
            while not condition() and time.monotonic() < deadline and proc.poll() is None:
                executor.spin_once(timeout_sec=0.05)
            return condition()

        try:
            assert spin_until(talker.matched, 30), 'the recorder did not subscribe'
            talker.publish_all(n, t0)
            mcap = bag_dir / f'{bag_dir.name}_0.mcap'
            # Received and flushed (the file grows every 0.1 s) before the signal.
            assert spin_until(lambda: sum(_on_disk(mcap).values()) == n * len(topics.TOPICS),
                              20), _on_disk(mcap)
            proc.send_signal(sig)
            out, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
            executor.shutdown()
            talker.destroy_node()
            rclpy.try_shutdown(context=ctx)
    assert proc.returncode == 0, err
    assert f'closed {bag_dir}: {n * len(topics.TOPICS)} messages, 0 missed' in err
    assert 'Traceback' not in err
    check_bag(bag_dir, n, t0)


def _cpu_seconds(pid):
    """Return utime + stime of a process (all its threads) [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


# The cheapest subscriber rclpy's executor dispatches: raw bytes, STREAM_QOS as the
# recorder's, a callback that only counts. On SIGINT it prints how many messages it
# took and the process's CPU time (all threads, as /proc counts the recorder's) from
# the first to the last of them.
DISPATCHING_SUBSCRIBER = """
import json, time
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rov_depth_control import topics
from rov_depth_control.ros.messages import msg_type
from rov_depth_control.ros.qos import STREAM_QOS
rclpy.init()
node = rclpy.create_node('dispatching_subscriber')
seen = []
for t in topics.TOPICS:
    node.create_subscription(msg_type(t), t, lambda _m: seen.append(time.process_time()),
                             STREAM_QOS, raw=True)
executor = SingleThreadedExecutor()
executor.add_node(node)
try:
    executor.spin()
except (KeyboardInterrupt, ExternalShutdownException):
    pass
print(json.dumps({'messages': len(seen), 'cpu_s': seen[-1] - seen[0] if seen else 0.0}))
"""


# Reliable and never overwriting a message not yet acknowledged.
LOSSLESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


def test_executable_loses_nothing_at_the_graph_rates(tmp_path):
    seconds = 3.0
    bag_dir = tmp_path / 'bag'
    with domain_coordinator.domain_id() as domain:
        proc = subprocess.Popen(
            [RECORDER, '--ros-args', '-p', f'bag_path:={bag_dir}'],
            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=_default_signals)
        base = subprocess.Popen(
            [sys.executable, '-c', DISPATCHING_SUBSCRIBER],
            env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=_default_signals)
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        # The talker's writers keep every message until it is acknowledged: one the
        # transport drops is resent at the next heartbeat (3 s by default), which
        # STREAM_QOS's 4 s of the 500 Hz stream may not outlast (the graph's runs use
        # a 20 ms heartbeat). The recorder's queues (STREAM_QOS, 2000) hold more than
        # a topic gets here (1500: the talker skips ticks, never bursts), so nothing
        # can be missed but by the recorder itself, however loaded the machine.
        talker = Talker(context=ctx, qos=LOSSLESS_QOS)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(talker)
        try:
            deadline = time.monotonic() + 30
            while (not talker.matched(2) and time.monotonic() < deadline
                   and proc.poll() is None and base.poll() is None):
                executor.spin_once(timeout_sec=0.05)
            assert talker.matched(2), \
                'the recorder or the dispatching subscriber did not subscribe'
            cpu0 = _cpu_seconds(proc.pid)
            stamps = talker.publish_at_graph_rates(seconds)
            # Several heartbeats: time for resends.
            assert talker.all_acked(timeout=30), 'the recorder did not acknowledge everything'
            cpu = _cpu_seconds(proc.pid) - cpu0
            proc.send_signal(signal.SIGINT)  # what is still queued is taken on the way out
            base.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
            base_out, base_err = base.communicate(timeout=30)
        finally:
            for p in (proc, base):
                if p.poll() is None:
                    p.kill()
                    p.communicate()
            executor.shutdown()
            talker.destroy_node()
            rclpy.try_shutdown(context=ctx)
    # What the talker published (its own count, not the nominal rate's), all of it.
    published = sum(len(v) for v in stamps.values())
    assert proc.returncode == 0, err
    assert f'closed {bag_dir}: {published} messages, 0 missed' in err, err[-2000:]
    info = read_info(bag_dir)
    assert info.counts == {t: len(v) for t, v in stamps.items()}
    assert info.custom_data[CUSTOM_PREFIX + 'missed_messages'] == '0'
    for topic, series in read_series(bag_dir).items():
        np.testing.assert_array_equal(series.stamp_ns, stamps[topic])
    for topic, seqs in bag_sequences(bag_dir).items():
        assert np.all(np.diff(seqs) == 1), f'{topic}: publisher sequence numbers not contiguous'
    # The recorder takes the same raw messages as the dispatching subscriber, beside
    # it on the same machine at the same time, and writes them too: it costs less
    # per message only because it drains its queues instead of having each message
    # dispatched. A ratio, not a time: both pay the machine's load alike.
    assert base.returncode == 0, base_err[-2000:]
    took = json.loads(base_out.strip().splitlines()[-1])
    assert took['messages'] > 1
    base_us = 1e6 * took['cpu_s'] / (took['messages'] - 1)
    rec_us = 1e6 * cpu / published
    print(f'CPU per message: recorder {rec_us:.0f} us, dispatching subscriber {base_us:.0f} us')
    assert rec_us < base_us, \
        f'recorder {rec_us:.0f} us per message, dispatching subscriber {base_us:.0f} us'


# Publishes the controller's status as the controller does (STATUS_QOS) beside a stream
# (STREAM_QOS) into the recorder whose pid it is given, and stalls that recorder
# (SIGSTOP, as a starved process) while it changes the status CHANGES times in N
# messages of the stream: more than the recorder's transport holds, so it drops some
# of both and the writers must resend them. Then two late joiners subscribe: a
# KEEP_LAST 1 one and `ros2 topic echo`'s (sensor_data, depth 5, made reliable and
# transient local as it does for latched publishers). Prints JSON.
STALLED_STATUS_TALKER = """
import json, os, signal, sys, time
import rclpy
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile
from rclpy.qos import ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from rov_depth_control import topics
from rov_depth_control.ros.messages import make_msg, msg_type
from rov_depth_control.ros.qos import STATUS_QOS, STREAM_QOS
from rov_depth_control.ros.rclpy_private import take_raw
recorder, changes, n = map(int, sys.argv[1:])
rclpy.init()
node = rclpy.create_node('status_talker')
status = node.create_publisher(String, topics.CONTROLLER_STATUS, STATUS_QOS)
stream = node.create_publisher(msg_type(topics.DEPTH), topics.DEPTH, STREAM_QOS)
deadline = time.monotonic() + 30
while not (status.get_subscription_count() and stream.get_subscription_count()):
    if time.monotonic() > deadline:
        sys.exit('the recorder did not subscribe')
    time.sleep(0.02)
texts = ['safe: no reference'] + [f'fallback: estimate stale {k}' if k % 2 else 'ok'
                                  for k in range(changes)]
status.publish(String(data=texts[0]))
assert status.wait_for_all_acked(Duration(seconds=10))
os.kill(recorder, signal.SIGSTOP)
try:
    every = n // changes
    for i in range(n):
        stream.publish(make_msg(topics.DEPTH, 10 ** 9 + 2_000_000 * i, 0.001 * i))
        if i % every == every - 1 and i // every < changes:
            status.publish(String(data=texts[1 + i // every]))
    time.sleep(0.1)
finally:
    os.kill(recorder, signal.SIGCONT)
acked = (status.wait_for_all_acked(Duration(seconds=20))
         and stream.wait_for_all_acked(Duration(seconds=20)))
echo = QoSProfile(history=qos_profile_sensor_data.history, depth=qos_profile_sensor_data.depth,
                  reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.TRANSIENT_LOCAL)
late = {'keep_last_1': QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                  durability=DurabilityPolicy.TRANSIENT_LOCAL),
        'echo': echo}
subs = {k: node.create_subscription(String, topics.CONTROLLER_STATUS, lambda _m: None, q,
                                    raw=True) for k, q in late.items()}
deadline = time.monotonic() + 10
while status.get_subscription_count() < 3 and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(0.5)  # the history is sent on matching
seen = {k: [deserialize_message(d, String).data for d, _ in take_raw(s)]
        for k, s in subs.items()}
print(json.dumps({'acked': acked, 'published': texts, 'stream': n, 'late': seen}))
"""


def test_every_status_change_is_recorded_through_a_stalled_recorder(tmp_path):
    # A reliable writer keeping one status (STATUS_QOS was KEEP_LAST 1) drops a change
    # not yet acknowledged when the next one is published: the soak lost 1 and 18
    # status changes in 2 of 20 runs, the stamped streams none; here 16 of 21.
    changes, n = 20, 1500
    bag_dir = tmp_path / 'bag'
    with domain_coordinator.domain_id() as domain:
        # The graph's transport under `rov-depth sil`: loopback UDP, a 20 ms heartbeat.
        env = dict(_env(domain), **loopback_environment())
        proc = subprocess.Popen(
            [RECORDER, '--ros-args', '-p', f'bag_path:={bag_dir}',
             '-p', f'topics:=[{topics.CONTROLLER_STATUS},{topics.DEPTH}]'],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            preexec_fn=_default_signals)
        try:
            talker = subprocess.run(
                [sys.executable, '-c', STALLED_STATUS_TALKER, str(proc.pid), str(changes),
                 str(n)], env=env, capture_output=True, text=True, timeout=120)
            proc.send_signal(signal.SIGINT)
            _out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.communicate()
    assert talker.returncode == 0, talker.stderr[-2000:]
    doc = json.loads(talker.stdout.strip().splitlines()[-1])
    assert doc['acked'] and proc.returncode == 0, err[-2000:]
    published = doc['published']
    info = read_info(bag_dir)
    losses = topic_losses({}, recorder_losses(info.custom_data))
    status = losses[topics.CONTROLLER_STATUS]
    # Whatever the bag lacks, the recorder counted (analysis/losses.py) ...
    assert len(published) - info.counts[topics.CONTROLLER_STATUS] == status['lost']
    # ... and it lacks nothing: every change, in order, and the stream whole.
    assert loss_phrases(losses) == [], loss_phrases(losses)
    assert [text for _, text in read_statuses(bag_dir)] == published
    assert info.counts == {topics.CONTROLLER_STATUS: len(published), topics.DEPTH: n}
    # A late joiner: KEEP_LAST 1 keeps the current status; `ros2 topic echo` gets the
    # last five changes, the current one last.
    assert doc['late'] == {'keep_last_1': published[-1:], 'echo': published[-5:]}, doc['late']


@pytest.mark.parametrize('value', ['0.0', '5.0'])
def test_executable_refuses_a_bad_drain_period_in_one_line(tmp_path, value):
    with domain_coordinator.domain_id() as domain:
        proc = subprocess.run([RECORDER, '--ros-args', '-p', f'bag_path:={tmp_path / "bag"}',
                               '-p', f'drain_period:={value}'],
                              env=_env(domain), capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2
    assert len(lines) == 1 and lines[0].startswith('recorder: error: ') and \
        'drain_period' in lines[0], proc.stderr


@pytest.mark.parametrize('case', ['under_a_file', 'not_empty', 'empty_path', 'no_path'])
def test_executable_refuses_a_bad_bag_path_in_one_line(tmp_path, case):
    (tmp_path / 'a_file').write_text('x')
    (tmp_path / 'used').mkdir()
    (tmp_path / 'used' / 'other.txt').write_text('keep')
    bag_path, code, text = {
        'under_a_file': (tmp_path / 'a_file' / 'bag', 1, 'cannot create bag directory'),
        'not_empty': (tmp_path / 'used', 1, 'already exists and is not empty'),
        'empty_path': ("''", 2, "parameter 'bag_path' is required"),
        'no_path': (None, 2, "parameter 'bag_path' is required"),
    }[case]
    args = [] if bag_path is None else ['--ros-args', '-p', f'bag_path:={bag_path}']
    with domain_coordinator.domain_id() as domain:
        proc = subprocess.run([RECORDER, *args],
                              env=_env(domain), capture_output=True, text=True, timeout=60)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == code
    assert len(lines) == 1 and lines[0].startswith('recorder: error: ') and text in lines[0], \
        proc.stderr
    assert (tmp_path / 'used' / 'other.txt').read_text() == 'keep'


def test_a_stop_signal_during_a_drain_loses_no_message(tmp_path):
    # The node's life cycle turns SIGINT into KeyboardInterrupt, which Python raises
    # wherever it runs. Raised inside a drain between a take and its write, it lost the
    # message taken: already acknowledged, counted nowhere, and the final drain took the
    # rest (one message missing in the middle of the stream; 11 of 12 recorder processes
    # stopped so with a backlog lost one). Held, it ends the drain that is running first.
    import threading
    n, t0, rounds = 1500, 11 * NS, 3
    per_round = n * len(topics.TOPICS)
    received = []

    def as_the_life_cycle(signum, frame):  # what lifecycle.run installs
        received.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, as_the_life_cycle)
    bag_dir = tmp_path / 'bag'
    try:
        with graph() as g:
            rec = g.add(Recorder, bag_path=str(bag_dir), drain_period=1.0)
            talker = g.add(Talker)
            assert g.spin_until(talker.matched, timeout=15), 'recorder did not match'
            for k in range(rounds):
                talker.publish_all(n, t0 + k * n * 2_000_000)
                assert talker.all_acked(), 'the reliable subscriptions did not acknowledge'
                goal = k * per_round + per_round // 3

                def interrupt():
                    while rec.bag.message_count < goal:
                        time.sleep(0.0002)
                    os.kill(os.getpid(), signal.SIGINT)  # a third into the drain

                thread = threading.Thread(target=interrupt)
                thread.start()
                try:
                    with pytest.raises(KeyboardInterrupt):
                        while True:
                            rec.drain()
                finally:
                    thread.join()
                while rec.drain():  # what the final drain takes after a signal
                    pass
            g.remove(rec)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert received == [signal.SIGINT] * rounds
    info = read_info(bag_dir)
    assert info.counts == {t: rounds * n for t in topics.TOPICS}
    for i, s in enumerate(read_series(bag_dir).values()):
        np.testing.assert_array_equal(s.stamp_ns, [stamp(t0, k, i) for k in range(rounds * n)])
