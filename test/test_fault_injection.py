"""Process-level faults on the real node graph (separate processes, private domain).

The graph is started by the supervisor library (rov_depth_control.sil) at low
rates (plant 100 Hz, control 50 Hz) so that it runs in real time on a loaded
2-core machine; the faults come from the test process: a foreign publisher on
/rov/thrust, SIGKILL of the estimator and of the recorder, a plant stopped and
started again. Every wait is for a condition with a deadline.
"""

import contextlib
import math
import signal
import time

import domain_coordinator
import numpy as np
import pytest
import yaml

from rov_depth_control import sil, topics
from rov_depth_control.analysis.series import Series
from rov_depth_control.analysis.table1 import align
from rov_depth_control.core import simulation
from rov_depth_control.core.trajectory import TrajectoryParams

# Low rates keep the five nodes well inside 2 cores; lambda = 2 makes the error
# dynamics (double pole at -lambda) settle in a few seconds.
SCENARIO = {'plant_rate': 100.0, 'control_rate': 50.0, 'lambda': 2.0}
FLUSH_INTERVAL = 0.5
STATUS = sil.STATUS_TOPIC
WAIT = 20.0  # deadline of each wait [s]: generous, the machine is shared


@contextlib.contextmanager
def running_graph(out, case, extra_params=None):
    """The five nodes on a private domain, trajectory started (t = 0 behind us)."""
    out.mkdir(parents=True)
    params = out / 'fault.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': SCENARIO}}))
    cfg = sil.prepare(out, [case], params, {'duration': 60.0}, timeout=WAIT)
    sil.write_params_file(cfg.params_file, cfg.scenario)
    with domain_coordinator.domain_id() as dom:
        with sil.CaseRun(cfg, case, dom, extra_params=extra_params) as cr:
            for topic in (topics.VELOCITY, topics.ACCELERATION, sil.THRUST_APPLIED_TOPIC):
                cr.probe.add_watch(topic)
            cr.start_graph()
            cr.start_trajectory()
            yield cr
        assert sil.find_run_processes(str(out.absolute())) == []


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    out = tmp_path_factory.mktemp('faults') / 'out'
    with running_graph(out, 'perceptron',
                       {'recorder': {'flush_interval': FLUSH_INTERVAL}}) as cr:
        yield cr


def statuses_since(cr, n):
    return [s for _, s in cr.probe.statuses[STATUS][n:]]


def first_status_after(cr, n, predicate):
    for wall, text in cr.probe.statuses[STATUS][n:]:
        if predicate(text):
            return wall, text
    return None


@contextlib.contextmanager
def foreign_node(domain_id):
    """An rclpy node of the test process on the graph's domain (private context)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('intruder', context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_nonfinite_thrust_leaves_the_plant_finite(graph):
    from geometry_msgs.msg import WrenchStamped

    from rov_depth_control.nodes.qos import PUBLISH_QOS
    cr = graph
    probe = cr.probe
    watched = [probe.watches[t] for t in (topics.DEPTH, topics.VELOCITY, topics.ACCELERATION,
                                          sil.THRUST_APPLIED_TOPIC)]
    thrust = probe.watches[topics.THRUST]
    bad = [math.nan] * 10 + [math.inf] * 10 + [-math.inf] * 10
    with foreign_node(cr.domain_id) as node:
        pub = node.create_publisher(WrenchStamped, topics.THRUST, PUBLISH_QOS)
        # Every subscription of /rov/thrust (the plant's among them) has matched it.
        probe.wait_for(lambda: 'plant' in probe.subscriber_nodes(topics.THRUST) and
                       pub.get_subscription_count() >= len(probe.subscriber_nodes(topics.THRUST)),
                       WAIT, 'intruder matched by every /rov/thrust subscription', cr.sup)
        n_before = [w.count for w in watched]
        bad_before = thrust.nonfinite
        for value in bad:  # interleaved with the controller's commands, one per ~10 ms
            msg = WrenchStamped()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.wrench.force.z = value
            pub.publish(msg)
            probe.spin(0.01)
        # They were on the topic (the probe saw them) ...
        probe.wait_for(lambda: thrust.nonfinite - bad_before == len(bad), WAIT,
                       'non-finite thrusts seen by the probe', cr.sup)
    # ... the plant said it ignored them, and kept stepping for another second.
    plant_log = cr.sup.children['plant'].log_path
    probe.wait_for(lambda: 'non-finite thrust command' in plant_log.read_text(), WAIT,
                   'plant warning', cr.sup)
    depth = probe.watches[topics.DEPTH]
    probe.wait_for(lambda: depth.count > n_before[0] + 100, WAIT, '100 more samples', cr.sup)
    cr.sup.check()  # no node died of it
    for w, n in zip(watched, n_before):
        assert w.count > n and w.nonfinite == 0
        assert np.isfinite(w.values).all()
    applied = np.array(probe.watches[sil.THRUST_APPLIED_TOPIC].values)
    assert np.all(np.abs(applied) <= cr.cfg.scenario['thrust_limit'])


def test_recorder_sigkill_then_repair_keeps_all_but_the_last_flush(graph):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from rov_depth_control.bag import BagError, read_series
    from rov_depth_control.bag.repair import repair_bag
    cr = graph
    probe = cr.probe
    # Several flush intervals of data on disk already.
    probe.wait_for(lambda: sil.recorded_topics(cr.bag_dir).get(topics.REF_DEPTH, 0) > 150,
                   WAIT, '3 s of reference in the bag', cr.sup)
    t_kill = time.monotonic()
    assert cr.sup.kill('recorder', signal.SIGKILL) == -signal.SIGKILL
    probe.spin(0.0)
    with pytest.raises(BagError, match='bag-repair'):
        read_series(cr.bag_dir)

    report = repair_bag(cr.bag_dir)
    # rosbags (not our reader) opens the repaired bag and decodes every message.
    typestore = get_typestore(Stores.ROS2_JAZZY)
    decoded = {}
    with Reader(cr.bag_dir) as reader:
        for conn, _t, raw in reader.messages():
            typestore.deserialize_cdr(raw, conn.msgtype)
            decoded[conn.topic] = decoded.get(conn.topic, 0) + 1
    assert sum(decoded.values()) == report.message_count > 0
    assert read_series(cr.bag_dir)[topics.DEPTH].stamp_ns.size == decoded[topics.DEPTH]

    recorded = read_series(cr.bag_dir)
    # Every message the probe (an independent subscriber) had received one flush
    # interval before the kill is in the repaired bag (messages told apart by
    # header stamp: /rov/thrust also carries the intruder's). Slack: the flush
    # thread's wake-up and fsync, plus the probe-vs-recorder receive offset, on a
    # loaded machine; 0.25 s is 25 depth samples.
    horizon = t_kill - FLUSH_INTERVAL - 0.25
    for topic in (topics.DEPTH, topics.THRUST, topics.REF_DEPTH):
        w = probe.watches[topic]
        in_bag = set(recorded[topic].stamp_ns.tolist())
        since = min(in_bag)  # what came before, the recorder had not matched yet
        old = {st for st, wall in zip(w.stamps, w.walls) if wall < horizon and st >= since}
        assert len(old) > 100, topic
        assert old <= in_bag, (topic, len(old - in_bag), sorted(old - in_bag)[:3])
    w = probe.watches[topics.DEPTH]
    last = recorded[topics.DEPTH].stamp_ns[-1]
    lost = sum(1 for st, wall in zip(w.stamps, w.walls) if wall < t_kill and st > last)
    print(f'recorder SIGKILL: {report.message_count} messages recovered, {lost} depth '
          'samples received by the probe before the kill are not in the bag')


def test_plant_restart_controller_goes_safe_and_recovers(graph):
    cr = graph
    probe = cr.probe
    thrust = probe.watches[topics.THRUST]
    n = len(probe.statuses[STATUS])
    t_stop = time.monotonic()
    assert cr.sup.stop('plant') == 0  # SIGINT: the node is gone
    probe.wait_for(lambda: first_status_after(cr, n, lambda s: s.startswith('safe')), WAIT,
                   'controller safe', cr.sup)
    wall_safe, text = first_status_after(cr, n, lambda s: s.startswith('safe'))
    assert text == 'safe: state stale'
    # From then on, zero thrust (skipping what was in flight within one poll).
    i0 = thrust.count
    probe.wait_for(lambda: thrust.count >= i0 + 15, WAIT, 'thrust while safe', cr.sup)
    assert thrust.values[i0 + 3:i0 + 15] == [0.0] * 12

    depth = probe.watches[topics.DEPTH]
    n_depth, n = depth.count, len(probe.statuses[STATUS])
    cr.start_node('plant')
    t_start = time.monotonic()
    probe.wait_for(lambda: first_status_after(cr, n, lambda s: not s.startswith('safe')),
                   WAIT, 'controller recovered', cr.sup)
    wall_ok, text = first_status_after(cr, n, lambda s: not s.startswith('safe'))
    assert text in ('ok', 'fallback: estimate stale', 'fallback: no estimate'), text
    i1 = thrust.count
    probe.wait_for(lambda: thrust.count >= i1 + 10, WAIT, 'thrust after recovery', cr.sup)
    assert all(v != 0.0 and math.isfinite(v) for v in thrust.values[i1 + 2:i1 + 10])
    # The new plant (its sequence numbers start again) runs and applies those commands.
    probe.wait_for(lambda: depth.count > n_depth + 10, WAIT, 'samples of the new plant', cr.sup)
    assert depth.seqs[-1] < depth.seqs[n_depth - 1]
    assert np.isfinite(depth.values[n_depth:]).all()
    applied = probe.watches[sil.THRUST_APPLIED_TOPIC]
    probe.wait_for(lambda: applied.values and applied.values[-1] != 0.0, WAIT,
                   'new plant applying thrust', cr.sup)
    print(f'plant SIGINT -> safe {wall_safe - t_stop:.3f} s; restart -> {text!r} '
          f'{wall_ok - t_start:.3f} s')


def _t0_from_reference(ref: Series, traj: TrajectoryParams) -> int:
    """t = 0 of the real-time trajectory, from its samples: z_d = A(1 - cos(2 pi t/T)) is
    invertible on (0, T/2); the stamps are the publication times."""
    z = np.asarray(ref.value)
    ok = (z > 0.05 * traj.amplitude) & (z < 1.95 * traj.amplitude)
    t = traj.period / (2 * np.pi) * np.arccos(1.0 - z[ok] / traj.amplitude)
    return int(np.median(ref.stamp_ns[ok] - t * 1e9))


def test_estimator_killed_controller_falls_back_to_conventional_fl(tmp_path):
    """After SIGKILL of the estimator, the controller is conventional FL (d_hat = 0).

    Its error then obeys the same linear, stable dynamics as FL's, driven by the
    same disturbance d(z_dot): the difference from the in-process FL run is the
    response to the state at the kill, decaying as (1 + lambda t) e^{-lambda t}
    (0.3 % after 4 s at lambda = 2), plus the plant noise (another realization:
    the window's RMS error varies by ~1.5 % between seeds) and the real-time
    sampling: the controller's and the plant's timers have their own phases, so the
    state a tick uses is up to one plant period older than the schedule's and its
    command starts up to one plant period later - at these rates 10-20 ms more loop
    delay than the in-process run, which alone moved the RMS error by -1.2 ... +10.3 %
    over 12 runs (session 2; the nodes' timing is punctual since, the phase is
    random). 15 % bounds these together; the in-process run cannot reproduce the
    phase (a real-time FL reference would).
    """
    with running_graph(tmp_path / 'out', 'perceptron') as cr:
        probe = cr.probe
        ref = probe.watches[topics.REF_DEPTH]
        traj = TrajectoryParams.from_values(cr.cfg.scenario)
        kill_at, window = 2.0, (6.0, 9.0)

        def t_ref():
            return (ref.last_ns - cr.t0_ns) / 1e9 if ref.last_ns else 0.0

        probe.wait_for(lambda: t_ref() >= kill_at and statuses_since(cr, 0)[-1:] == ['ok'],
                       WAIT, f'perceptron in use at t = {kill_at} s', cr.sup)
        probe.poll()
        n = len(probe.statuses[STATUS])
        t_kill = time.monotonic()
        assert cr.sup.kill('estimator', signal.SIGKILL) == -signal.SIGKILL
        fallback = 'fallback: estimate stale'
        log = probe.statuses[STATUS]
        probe.wait_for(lambda: log[n:] and log[-1][1] == fallback, WAIT, 'controller fallback',
                       cr.sup)
        # The last change into fallback (a status published before the kill may
        # still arrive after it).
        i = len(log) - 1
        while i > n and log[i - 1][1] == fallback:
            i -= 1
        latency = log[i][0] - t_kill
        # estimate_timeout (0.1 s) plus a control period and the probe's poll.
        assert latency < 1.0
        probe.wait_for(lambda: t_ref() >= window[1] + 0.1, WAIT, 'end of the window', cr.sup)
        # No valid estimate ever again (messages in flight at the kill aside).
        later = [s for wall, s in log[n:] if wall > t_kill + 0.5]
        assert 'ok' not in later, later

        depth = probe.watches[topics.DEPTH]
        data = {topics.DEPTH: Series(np.array(depth.stamps), np.array(depth.values)),
                topics.REF_DEPTH: Series(np.array(ref.stamps), np.array(ref.values))}
    t0 = _t0_from_reference(data[topics.REF_DEPTH], traj)
    al = align(data)
    t = (data[topics.REF_DEPTH].stamp_ns - t0) / 1e9
    in_window = (t >= window[0]) & (t < window[1])
    rms_sil = np.sqrt(np.mean(al.z_err[in_window] ** 2))

    sim = simulation.simulate(dict(cr.cfg.scenario, duration=window[1] + 0.5), 'none')
    idx = np.searchsorted(sim.plant_t_ns, sim.t_ns, side='right') - 1
    e_fl = sim.z[idx] - sim.z_d
    ts = sim.t_ns / 1e9
    rms_fl = np.sqrt(np.mean(e_fl[(ts >= window[0]) & (ts < window[1])] ** 2))
    print(f'kill -> fallback {latency:.3f} s; RMS error after: sil {rms_sil:.5f} m, '
          f'FL {rms_fl:.5f} m ({100 * (rms_sil / rms_fl - 1):+.1f} %)')
    assert in_window.sum() > 0.8 * (window[1] - window[0]) * cr.cfg.scenario['control_rate']
    assert rms_sil == pytest.approx(rms_fl, rel=0.15)


def test_parameter_services_answer_while_the_loops_run(graph):
    """The nodes tick in their own loops (PeriodicLoop / InputLoop), not in rclpy's
    executor, which only gets the slack: their parameter services still answer."""
    cr = graph
    for node, name, want in (('plant', 'plant_rate', SCENARIO['plant_rate']),
                             ('controller', 'lambda', SCENARIO['lambda']),
                             ('trajectory', 'control_rate', SCENARIO['control_rate']),
                             ('estimator', 'estimator', 'perceptron'),
                             ('plant', 'cpu_slice', 1e-4)):
        assert cr.probe.get_parameter(node, name, timeout=WAIT) == want, (node, name)
