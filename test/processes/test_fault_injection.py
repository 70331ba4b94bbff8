"""
Process-level faults on the real node graph (separate processes, private domain).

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
from rov_depth_control import topics
from rov_depth_control.analysis.series import by_stamp, Series
from rov_depth_control.analysis.table1 import align
from rov_depth_control.bag import read_series
from rov_depth_control.core import law, simulation
from rov_depth_control.core.trajectory import Reference, TrajectoryParams
from rov_depth_control.sil.bags import recorded_topics
from rov_depth_control.sil.case import CaseRun
from rov_depth_control.sil.config import prepare, write_params_file
from rov_depth_control.sil.processes import find_run_processes
import yaml

# Low rates keep the five nodes well inside 2 cores; lambda = 2 makes the error
# dynamics (double pole at -lambda) settle in a few seconds.
SCENARIO = {'plant_rate': 100.0, 'control_rate': 50.0, 'lambda': 2.0}
FLUSH_INTERVAL = 0.5
WAIT = 20.0  # deadline of each wait [s]: generous, the machine is shared


@contextlib.contextmanager
def running_graph(out, case, extra_params=None):
    """Run the five nodes on a private domain, trajectory started (t = 0 behind us)."""
    out.mkdir(parents=True)
    params = out / 'fault.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': SCENARIO}}))
    cfg = prepare(out, [case], params, {'duration': 60.0}, timeout=WAIT)
    write_params_file(cfg.params_file, cfg.scenario)
    with domain_coordinator.domain_id() as dom:
        with CaseRun(cfg, case, dom, extra_params=extra_params) as cr:
            for topic in (topics.VELOCITY, topics.ACCELERATION, topics.THRUST_APPLIED):
                cr.probe.add_watch(topic)
            cr.start_graph()
            cr.start_trajectory()
            yield cr
        assert find_run_processes(str(out.absolute())) == []


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    out = tmp_path_factory.mktemp('faults') / 'out'
    with running_graph(out, 'perceptron',
                       {'recorder': {'flush_interval': FLUSH_INTERVAL}}) as cr:
        yield cr


def statuses_since(cr, n):
    return [s for _, s in cr.probe.statuses[topics.CONTROLLER_STATUS][n:]]


def first_status_after(cr, n, predicate):
    for wall, text in cr.probe.statuses[topics.CONTROLLER_STATUS][n:]:
        if predicate(text):
            return wall, text
    return None


@contextlib.contextmanager
def foreign_node(domain_id):
    """Yield an rclpy node of the test process on the graph's domain (private context)."""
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

    from rov_depth_control.ros.qos import STREAM_QOS
    cr = graph
    probe = cr.probe
    watched = [probe.watches[t] for t in (topics.DEPTH, topics.VELOCITY, topics.ACCELERATION,
                                          topics.THRUST_APPLIED)]
    thrust = probe.watches[topics.THRUST]
    bad = [math.nan] * 10 + [math.inf] * 10 + [-math.inf] * 10
    plant_log = cr.sup.children['plant'].log_path
    log_before = len(plant_log.read_text().splitlines())
    with foreign_node(cr.domain_id) as node:
        pub = node.create_publisher(WrenchStamped, topics.THRUST, STREAM_QOS)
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
    probe.wait_for(lambda: 'non-finite thrust command' in plant_log.read_text(), WAIT,
                   'plant warning', cr.sup)
    # One episode (the controller's valid commands in between do not end it): one
    # warning at its start, one summary with its count after 1 s of valid commands.
    probe.wait_for(lambda: 'burst over' in plant_log.read_text(), WAIT, 'plant summary', cr.sup)
    lines = [line for line in plant_log.read_text().splitlines()[log_before:]
             if 'non-finite' in line]
    assert len(lines) == 2 and '[WARN]' in lines[0] and '[WARN]' in lines[1]
    ignored = int(lines[1].split('burst over: ')[1].split(' commands ignored')[0])
    assert 0 < ignored <= len(bad)  # the plant's best-effort queue may drop a few
    depth = probe.watches[topics.DEPTH]
    probe.wait_for(lambda: depth.count > n_before[0] + 100, WAIT, '100 more samples', cr.sup)
    cr.sup.check()  # no node died of it
    for w, n in zip(watched, n_before):
        assert w.count > n and w.nonfinite == 0
        assert np.isfinite(w.values).all()
    applied = np.array(probe.watches[topics.THRUST_APPLIED].values)
    assert np.all(np.abs(applied) <= cr.cfg.scenario['thrust_limit'])


def test_recorder_sigkill_then_repair_keeps_all_but_the_last_flush(graph):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from rov_depth_control.bag import BagError, read_series
    from rov_depth_control.bag.repair import repair_bag
    cr = graph
    probe = cr.probe
    # Several flush intervals of data on disk already.
    probe.wait_for(lambda: recorded_topics(cr.bag_dir).get(topics.REF_DEPTH, 0) > 150,
                   WAIT, '3 s of reference in the bag', cr.sup)
    t_kill = time.monotonic()
    assert cr.sup.kill('recorder', signal.SIGKILL) == -signal.SIGKILL
    probe.spin(0.0)
    with pytest.raises(BagError, match='bag-repair'):
        read_series(cr.bag_dir)

    # The recorder's own record of its last flush: a repair must recover at least that
    # much of every topic (it was written and fsynced before the record was).
    from rov_depth_control.bag.writer import read_flush_record
    flushed = read_flush_record(cr.bag_dir)
    assert flushed and flushed.get(topics.REF_DEPTH, 0) > 150, flushed
    report = repair_bag(cr.bag_dir)
    # rosbags (not our reader) opens the repaired bag and decodes every message.
    typestore = get_typestore(Stores.ROS2_JAZZY)
    decoded = {}
    with Reader(cr.bag_dir) as reader:
        for conn, _t, raw in reader.messages():
            typestore.deserialize_cdr(raw, conn.msgtype)
            decoded[conn.topic] = decoded.get(conn.topic, 0) + 1
    assert sum(decoded.values()) == report.message_count > 0
    for topic, n in flushed.items():
        assert decoded.get(topic, 0) >= n, (topic, decoded.get(topic, 0), n)
    assert read_series(cr.bag_dir)[topics.DEPTH].stamp_ns.size == decoded[topics.DEPTH]
    # The whole graph is recorded by default: the applied thrust, and the latched status
    # (the controller's mode at least from when the recorder matched).
    from rov_depth_control.bag.reader import read_statuses
    assert decoded.get(topics.THRUST_APPLIED, 0) > 100
    modes = [text for _, text in read_statuses(cr.bag_dir)]
    assert modes and 'ok' in modes, modes

    recorded = read_series(cr.bag_dir)
    w = probe.watches[topics.DEPTH]
    last = recorded[topics.DEPTH].stamp_ns[-1]
    lost = sum(1 for st, wall in zip(w.stamps, w.walls) if wall < t_kill and st > last)
    print(f'recorder SIGKILL: {report.message_count} messages recovered, {lost} depth '
          'samples received by the probe before the kill are not in the bag')


def test_plant_restart_controller_goes_safe_and_recovers(graph):
    cr = graph
    probe = cr.probe
    thrust = probe.watches[topics.THRUST]
    n = len(probe.statuses[topics.CONTROLLER_STATUS])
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
    n_depth, n = depth.count, len(probe.statuses[topics.CONTROLLER_STATUS])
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
    applied = probe.watches[topics.THRUST_APPLIED]
    probe.wait_for(lambda: applied.values and applied.values[-1] != 0.0, WAIT,
                   'new plant applying thrust', cr.sup)
    print(f'plant SIGINT -> safe {wall_safe - t_stop:.3f} s; restart -> {text!r} '
          f'{wall_ok - t_start:.3f} s')


def _t0_from_reference(ref: Series, traj: TrajectoryParams) -> int:
    """
    Return t = 0 of the real-time trajectory, from its samples.

    z_d = A(1 - cos(2 pi t/T)) is invertible on (0, T/2); the stamps are the
    publication times.
    """
    z = np.asarray(ref.value)
    ok = (z > 0.05 * traj.amplitude) & (z < 1.95 * traj.amplitude)
    t = traj.period / (2 * np.pi) * np.arccos(1.0 - z[ok] / traj.amplitude)
    return int(np.median(ref.stamp_ns[ok] - t * 1e9))


NS = 1_000_000_000
# The controller's watchdogs, set here because the check below reasons with them.
CONTROLLER_TIMEOUTS = {'state_timeout': 0.1, 'estimate_timeout': 0.1,
                       'reference_timeout': 0.5}


def _records(series, names):
    """
    Return (stamps, values per name) of the stamps every named topic has.

    These are the complete records, as the controller's StampedRecords assembles
    them by header stamp.
    """
    stamps = series[names[0]].stamp_ns
    for name in names[1:]:
        stamps = np.intersect1d(stamps, series[name].stamp_ns)
    columns = []
    for name in names:
        s = by_stamp(series[name])
        columns.append(s.value[np.searchsorted(s.stamp_ns, stamps)])
    return np.asarray(stamps, dtype=np.int64), columns


def _explain_ticks(series, law_params, timeouts):
    """
    Which of the controller's outputs reproduces each recorded thrust exactly.

    Per tick (thrust stamp T = the tick's clock reading, command u), from the
    recorded inputs the controller could hold at T - a state no older than
    state_timeout, a reference (held as (z, 0, 0) beyond reference_timeout), an
    estimate no older than estimate_timeout (the node's own comparisons), each
    stamped at most 0.1 s after T (the tick takes its queued inputs just after
    reading the clock): 'fl' for Eq. 4 with d_hat = 0, 'd_hat' for Eq. 4 with a
    recorded estimate and not with 0, 'safe' for the zero output, None for none.
    Equality is exact: the node evaluates law.control in float64 on the values the
    bag holds, and numpy's elementwise float64 + - * round as Python's do, so the
    inputs it used reproduce u to the bit; other inputs (the state 10 ms apart, the
    estimate of another tick) miss it by far more than an ulp.
    """
    late_ns = NS // 10  # far beyond any preemption between clock reading and drain
    s_t, (z, z_dot) = _records(series, (topics.DEPTH, topics.VELOCITY))
    r_t, (zr, zr_dot, zr_ddot) = _records(series, topics.REFERENCE_TOPICS)
    e_t, (d_hat,) = _records(series, (topics.DISTURBANCE_ESTIMATE,))
    thrust = by_stamp(series[topics.THRUST])

    def near(stamps, t_ns, before_s):
        return slice(*np.searchsorted(stamps, [t_ns - int(before_s * NS) - 1, t_ns + late_ns],
                                      side='right'))

    kinds = []
    for t_ns, u in zip(thrust.stamp_ns.tolist(), thrust.value.tolist()):
        i = near(s_t, t_ns, timeouts['state_timeout'])
        fresh = (t_ns - s_t[i]) / NS <= timeouts['state_timeout']
        zs, zs_dot = z[i][fresh], z_dot[i][fresh]
        i = near(r_t, t_ns, timeouts['reference_timeout'] + 2.0)
        fresh = (t_ns - r_t[i]) / NS <= timeouts['reference_timeout']
        ref = Reference(zr[i], np.where(fresh, zr_dot[i], 0.0), np.where(fresh, zr_ddot[i], 0.0))
        i = near(e_t, t_ns, timeouts['estimate_timeout'])
        d = d_hat[i][((t_ns - e_t[i]) / NS <= timeouts['estimate_timeout'])
                     & np.isfinite(d_hat[i])]
        fl = law.control(zs[:, None], zs_dot[:, None], ref, 0.0, law_params)
        if (fl == u).any():
            kinds.append('fl')
        elif (fl[..., None] + d == u).any():  # law.control adds d_hat last
            kinds.append('d_hat')
        else:
            kinds.append('safe' if u == 0.0 else None)
    return thrust.stamp_ns.tolist(), kinds


def test_estimator_killed_controller_falls_back_to_conventional_fl(tmp_path):
    """
    After SIGKILL of the estimator, the controller is conventional FL (d_hat = 0).

    Checked on the bag, tick by tick: once the newest recorded estimate is older
    than estimate_timeout, every command is Eq. 4 with d_hat = 0 evaluated exactly
    on a state and a reference the controller had (or the zero output of the state
    watchdog), from the first tick past the timeout on. That holds by construction
    whatever the timers' phases and the machine's load; the closed loop's RMS error
    against the in-process FL run (printed) does not: the real-time sampling phase
    adds 10-20 ms of loop delay at these rates that the in-process run has not.
    """
    with running_graph(tmp_path / 'out', 'perceptron',
                       {'controller': CONTROLLER_TIMEOUTS}) as cr:
        probe = cr.probe
        ref = probe.watches[topics.REF_DEPTH]
        traj = TrajectoryParams.from_values(cr.cfg.scenario)
        kill_at, window = 2.0, (6.0, 9.0)

        def t_ref():
            return (ref.last_ns - cr.t0_ns) / 1e9 if ref.last_ns else 0.0

        probe.wait_for(lambda: t_ref() >= kill_at and statuses_since(cr, 0)[-1:] == ['ok'],
                       WAIT, f'perceptron in use at t = {kill_at} s', cr.sup)
        probe.poll()
        n = len(probe.statuses[topics.CONTROLLER_STATUS])
        t_kill = time.monotonic()
        assert cr.sup.kill('estimator', signal.SIGKILL) == -signal.SIGKILL
        kill_ns = time.time_ns()  # the estimator is reaped: it publishes nothing after this
        fallback = 'fallback: estimate stale'
        log = probe.statuses[topics.CONTROLLER_STATUS]
        probe.wait_for(lambda: log[n:] and log[-1][1] == fallback, WAIT, 'controller fallback',
                       cr.sup)
        # The last change into fallback (a status published before the kill may
        # still arrive after it); wall time at the probe, printed only.
        i = len(log) - 1
        while i > n and log[i - 1][1] == fallback:
            i -= 1
        latency_wall = log[i][0] - t_kill
        probe.wait_for(lambda: t_ref() >= window[1] + 0.1, WAIT, 'end of the window', cr.sup)
        # Every node runs until here; later ticks may meet the graph being stopped.
        end_ns = time.time_ns()
    series = read_series(cr.bag_dir)

    ticks = [(t, k) for t, k in zip(*_explain_ticks(
        series, law.LawParams.from_values(cr.cfg.scenario), CONTROLLER_TIMEOUTS)) if t < end_ns]
    stamps, kinds = [t for t, _ in ticks], [k for _, k in ticks]
    unexplained = [t for t, k in zip(stamps, kinds) if k is None]
    assert not unexplained, (f'{len(unexplained)} of {len(kinds)} commands are no output of '
                             f'the controller for its inputs, first at {unexplained[0]} ns')
    # The estimator's last d_hat answers a thrust it received before it died.
    last_ns = int(series[topics.DISTURBANCE_ESTIMATE].stamp_ns.max())
    assert last_ns < kill_ns
    # Before the kill the estimate was applied ('ok' was seen), and the check tells it
    # from d_hat = 0 (the perceptron's d_hat is the drag, several N, never exactly 0).
    assert 'd_hat' in [k for t, k in zip(stamps, kinds) if t < last_ns]
    # From the first tick past estimate_timeout on (the controller's own comparison),
    # no estimate is fresh, and every command is conventional FL or the safe zero:
    # the fallback comes within estimate_timeout plus one tick interval of the last
    # estimate, at the first tick that can see it stale (the latency is printed).
    first = next(j for j, t in enumerate(stamps)
                 if (t - last_ns) / NS > CONTROLLER_TIMEOUTS['estimate_timeout'])
    after = kinds[first:]
    assert set(after) <= {'fl', 'safe'} and 'fl' in after, sorted(set(after), key=str)

    t0 = _t0_from_reference(series[topics.REF_DEPTH], traj)
    al = align(series)
    t = (series[topics.REF_DEPTH].stamp_ns - t0) / 1e9
    in_window = (t >= window[0]) & (t < window[1])
    rms_sil = np.sqrt(np.mean(al.z_err[in_window] ** 2))
    sim = simulation.simulate(dict(cr.cfg.scenario, duration=window[1] + 0.5), 'none')
    idx = np.searchsorted(sim.plant_t_ns, sim.t_ns, side='right') - 1
    e_fl = sim.z[idx] - sim.z_d
    ts = sim.t_ns / 1e9
    rms_fl = np.sqrt(np.mean(e_fl[(ts >= window[0]) & (ts < window[1])] ** 2))
    print(f'kill -> fallback status at the probe {latency_wall:.3f} s; last d_hat -> first '
          f'FL tick {(stamps[first] - last_ns) / 1e6:.1f} ms; {after.count("fl")} FL and '
          f'{after.count("safe")} safe ticks after; RMS error in the window: sil '
          f'{rms_sil:.5f} m, in-process FL {rms_fl:.5f} m ({100 * (rms_sil / rms_fl - 1):+.1f} %)')


def test_parameter_services_answer_while_the_loops_run(graph):
    """
    Check that the nodes' parameter services answer while their loops run.

    The nodes tick in their own loops (ros/real_time.py, ros/lockstep.py), not in rclpy's
    executor, which only gets the slack: their parameter services still answer.
    """
    cr = graph
    for node, name, want in (('plant', 'plant_rate', SCENARIO['plant_rate']),
                             ('controller', 'lambda', SCENARIO['lambda']),
                             ('trajectory', 'control_rate', SCENARIO['control_rate']),
                             ('estimator', 'estimator', 'perceptron'),
                             ('plant', 'cpu_slice', 1e-4)):
        assert cr.probe.get_parameter(node, name, timeout=WAIT) == want, (node, name)
