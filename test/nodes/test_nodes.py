"""The four control-loop nodes in one process: closed loop, estimator swap, lockstep = simulate."""

from __future__ import annotations

import time

from node_harness import graph
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from rov_depth_control import topics
from rov_depth_control.core import params, simulation
from rov_depth_control.core.schedule import NS, period_ns
from rov_depth_control.nodes.controller import ControllerNode
from rov_depth_control.nodes.estimator import EstimatorNode
from rov_depth_control.nodes.plant import PlantNode
from rov_depth_control.nodes.trajectory import TrajectoryNode
from rov_depth_control.ros.messages import make_msg, msg_type, stamp_to_ns
from rov_depth_control.ros.qos import CLOCK_QOS, LOCKSTEP_LATCHED_QOS, STREAM_QOS

# Real-time runs share one Python executor between all nodes: rates below the
# paper's 500/200 Hz keep it ahead of the wall clock on a loaded 2-core machine.
# lambda = 2 and a 20 N unmodelled force make convergence and estimation
# visible within seconds (the FL error decays like (1 + lam t) exp(-lam t)).
# Watchdogs 3x their defaults: a starved executor (other test suites on the same
# two cores) must not flap the status of a healthy loop; the fault tests measure them.
TIMEOUTS = {'state_timeout': 0.3, 'estimate_timeout': 0.3}
REALTIME = {'plant_rate': 50.0, 'control_rate': 25.0, 'lambda': 2.0, 'external_force': 20.0}


def _start_loop(g, kind='perceptron', **extra):
    sc = dict(REALTIME, **extra)

    def pick(*names):
        return {n: sc[n] for n in names if n in sc}

    plant = g.add(PlantNode, **pick('plant_rate', 'control_rate', 'external_force',
                                    'thrust_limit'))
    g.add(TrajectoryNode, **pick('control_rate'))
    ctl = g.add(ControllerNode, **pick('plant_rate', 'control_rate', 'lambda'), **TIMEOUTS)
    est = g.add(EstimatorNode, estimator=kind, state_timeout=TIMEOUTS['state_timeout'],
                **pick('plant_rate', 'control_rate', 'lambda'))
    return plant, ctl, est


def _span(probe, topic):
    """Time covered by the stamps received on ``topic`` [s]."""
    rows = probe.data[topic]
    return (rows[-1][0] - rows[0][0]) / 1e9 if rows else 0.0


def _tracking_error(probe, since=None):
    ts, z = probe.series(topics.DEPTH, since)
    tr, zr = probe.series(topics.REF_DEPTH)
    return ts, z - np.interp(ts, tr, zr)


def test_closed_loop_tracks_and_learns_the_disturbance():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DEPTH, topics.REF_DEPTH, topics.DISTURBANCE,
                                     topics.DISTURBANCE_ESTIMATE))
        probe.listen_status()
        plant, ctl, est = _start_loop(g)
        assert g.spin_until(lambda: _span(probe, topics.DEPTH) >= 3.0, 10.0)  # 3 s of loop

        ts, e = _tracking_error(probe)
        e0 = params.defaults()['initial_depth']  # z(0) - z_d(0), z_d(0) = 0
        assert e[0] == pytest.approx(e0, abs=1e-3)
        last = ts >= ts[-1] - int(0.5e9)
        # Exponential convergence from 0.5 m: at t = 2.5 s, (1 + lam t) exp(-lam t) e0
        # is 0.02 m (0.02 m in core.simulation over the same window, 0.018 m measured
        # here on an idle machine); 0.3 e0 leaves room for a CPU-starved executor
        # (0.05-0.13 m measured with two busy loops added to a load average of 7).
        assert np.abs(e[last]).max() < 0.3 * e0

        # d_hat (stamped t_k) against the true d at the same instant.
        td, d = probe.series(topics.DISTURBANCE)
        th, d_hat = probe.series(topics.DISTURBANCE_ESTIMATE)
        half = th >= th[0] + (th[-1] - th[0]) // 2
        d_at = np.interp(th[half], td, d)
        rms_err = np.sqrt(np.mean((d_hat[half] - d_at) ** 2))
        rms_d = np.sqrt(np.mean(d_at ** 2))
        assert rms_d > 10.0  # the 20 N force dominates d: a real signal to follow
        # Measured 0.06 rms_d (idle machine), 0.06-0.54 rms_d (the starved case above);
        # conventional FL (d_hat = 0) gives exactly rms_d.
        assert rms_err < 0.5 * rms_d
        assert probe.last_status() == 'ok'
        assert np.isfinite(d_hat).all()


def _graph_shape(node):
    """Nodes, topics with types, and publisher/subscriber counts per topic, seen by ``node``."""
    names = sorted(node.get_node_names())
    shape = {}
    for name, types in node.get_topic_names_and_types():
        if name.startswith('/rov/'):
            shape[name] = (tuple(types), node.count_publishers(name),
                           node.count_subscribers(name))
    return names, shape


def test_swapping_the_estimator_kind_changes_only_d_hat():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE, topics.THRUST))
        probe.listen_status()
        plant, _, est = _start_loop(g, 'perceptron')
        assert g.spin_until(
            lambda: probe.count(topics.THRUST) >= 100 and probe.last_status() == 'ok', 8.0)
        before = _graph_shape(probe)
        _, d_before = probe.series(topics.DISTURBANCE_ESTIMATE)
        assert np.abs(d_before[-20:]).min() > 1.0  # it learnt the 20 N force

        result = est.set_parameters([Parameter('estimator', value='none')])[0]
        assert result.successful, result.reason
        swap = time.monotonic()
        statuses = len(probe.status)
        n = probe.count(topics.DISTURBANCE_ESTIMATE)
        assert g.spin_until(lambda: probe.count(topics.DISTURBANCE_ESTIMATE) >= n + 30, 5.0)
        _, d_after = probe.series(topics.DISTURBANCE_ESTIMATE, swap + 0.05)
        assert est.est.kind == 'none'
        assert (d_after == 0.0).all()

        result = est.set_parameters([Parameter('estimator', value='rbf_pinv')])[0]
        assert result.successful, result.reason
        swap = time.monotonic()
        n = probe.count(topics.DISTURBANCE_ESTIMATE)
        assert g.spin_until(lambda: probe.count(topics.DISTURBANCE_ESTIMATE) >= n + 50, 5.0)
        _, d_rbf = probe.series(topics.DISTURBANCE_ESTIMATE, swap + 0.05)
        assert est.est.kind == 'rbf_pinv' and np.abs(d_rbf[-10:]).min() > 1.0

        # Nothing else changed: same nodes, topics, types, endpoints; the controller
        # never saw a missing or invalid estimate (no status change at all).
        assert _graph_shape(probe) == before
        assert len(probe.status) == statuses and probe.last_status() == 'ok'
        # An unknown kind is refused and leaves the running estimator alone.
        result = est.set_parameters([Parameter('estimator', value='bogus')])[0]
        assert not result.successful and 'estimator' in result.reason
        assert est.est.kind == 'rbf_pinv'


@pytest.mark.parametrize('kind,limit', [('none', None), ('perceptron', None),
                                        ('rbf_gd', None), ('rbf_pinv', None),
                                        ('perceptron', 30.0)])
def test_lockstep_equals_the_in_process_simulation(kind, limit):
    duration = 0.4
    sc = {'duration': duration, 'external_force': 20.0, 'estimator': kind}
    plant_extra = {}
    if limit is not None:
        # Saturating: the estimator must learn from the applied thrust, not the command.
        sc['thrust_limit'] = plant_extra['thrust_limit'] = limit
    expected = simulation.simulate(params.load_scenario(overrides=sc), kind)
    if limit is not None:
        assert np.abs(expected.u).max() > limit  # the scenario does saturate
    n_samples, n_ticks = len(expected.plant_t_ns), len(expected.t_ns)
    with graph() as g:
        probe = g.probe(LOCKSTEP_LATCHED_QOS, (topics.DEPTH, topics.THRUST,
                                               topics.DISTURBANCE_ESTIMATE))
        clock = []
        probe.create_subscription(Clock, topics.CLOCK,
                                  lambda m: clock.append(stamp_to_ns(m.clock)), CLOCK_QOS)
        # Plant and trajectory first: their first messages precede the controller and
        # estimator, which must still receive them (startup is loss-free).
        plant = g.add(PlantNode, lockstep=True, duration=duration, external_force=20.0,
                      **plant_extra)
        g.add(TrajectoryNode, lockstep=True, duration=duration)
        assert g.spin_until(lambda: probe.count(topics.DEPTH) >= 1, 5.0)
        g.add(ControllerNode, lockstep=True, duration=duration)
        g.add(EstimatorNode, lockstep=True, duration=duration, estimator=kind)
        assert g.spin_until(
            lambda: (probe.count(topics.DISTURBANCE_ESTIMATE) >= n_ticks
                     and probe.count(topics.DEPTH) >= n_samples), 30.0)
        assert plant.driver.done and plant.j == n_samples - 1
        g.spin_until(lambda: clock and clock[-1] == expected.plant_t_ns[-1], 2.0)

        for topic, stamps, values in (
                (topics.DEPTH, expected.plant_t_ns, expected.z),
                (topics.THRUST, expected.t_ns, expected.u),
                (topics.DISTURBANCE_ESTIMATE, expected.t_ns, expected.d_hat)):
            t, v = probe.series(topic)
            order = np.argsort(t, kind='stable')
            # Stamps are index * period exactly; every step arrives once.
            np.testing.assert_array_equal(t[order], stamps)
            np.testing.assert_allclose(v[order], values, rtol=1e-9,
                                       atol=1e-12 * max(1.0, np.abs(values).max()))
        # /clock: every clock_period (0.02 s, a multiple of Tp) of simulated time, and the
        # last sample. CLOCK_QOS is reliable with depth 10: the probe may miss none.
        clock_period = int(0.02 * NS)
        want = [t for t in expected.plant_t_ns if t % clock_period == 0]
        if want[-1] != expected.plant_t_ns[-1]:
            want.append(expected.plant_t_ns[-1])
        assert clock == want


@pytest.mark.parametrize('lockstep', [False, True])
def test_trajectory_waits_for_its_subscribers_and_loses_no_sample(lockstep):
    ref_topics = topics.REFERENCE_TOPICS
    with graph() as g:
        traj = g.add(TrajectoryNode, control_rate=25.0, wait_for_subscribers=1,
                     lockstep=lockstep, duration=1.0)
        g.spin_for(0.3)  # 7 timer periods with nobody listening
        assert traj.driver.k == 0 if lockstep else traj.t0_ns is None
        # Volatile like the recorder: only what is published after matching arrives.
        probe = g.probe(STREAM_QOS, ref_topics)
        want = 1 if lockstep else 3  # lockstep: ref(t_0), then it waits for thrust
        assert g.spin_until(lambda: all(probe.count(t) >= want for t in ref_topics), 2.0)
        for topic in ref_topics:
            stamps, _ = probe.series(topic)
            # t = 0 came after every topic matched: its first sample reached the probe.
            assert stamps[0] == (0 if lockstep else traj.t0_ns)
        assert probe.series(topics.REF_DEPTH)[1][0] == 0.0  # z_d(0) = A (1 - cos 0)


def test_lockstep_controller_ticks_whichever_input_comes_last():
    # d_hat is the controller's one dispatched input in lockstep; state and reference
    # are drained. Both orders must complete a tick: d_hat last (the usual case) and
    # d_hat first (it raced ahead of the plant sample).
    t_p, t_c = period_ns(500.0), period_ns(200.0)
    with graph() as g:
        probe = g.probe(LOCKSTEP_LATCHED_QOS, (topics.THRUST,))
        pubs = {t: probe.create_publisher(msg_type(t), t, LOCKSTEP_LATCHED_QOS)
                for t in (*topics.STATE_TOPICS, *topics.REFERENCE_TOPICS,
                          topics.DISTURBANCE_ESTIMATE)}
        ctl = g.add(ControllerNode, lockstep=True, duration=0.1, plant_rate=500.0,
                    control_rate=200.0)

        def inputs(k):
            t_k, t_j = k * t_c, (k * t_c // t_p) * t_p
            for topic, value in ((topics.DEPTH, 0.5), (topics.VELOCITY, 0.1)):
                pubs[topic].publish(make_msg(topic, t_j, value))
            for topic, value in ((topics.REF_DEPTH, 0.4), (topics.REF_VELOCITY, 0.0),
                                 (topics.REF_ACCELERATION, 0.0)):
                pubs[topic].publish(make_msg(topic, t_k, value))

        def d_hat(k):
            pubs[topics.DISTURBANCE_ESTIMATE].publish(
                make_msg(topics.DISTURBANCE_ESTIMATE, (k - 1) * t_c, 1.0))

        inputs(0)  # tick 0 needs no d_hat
        assert g.spin_until(lambda: probe.count(topics.THRUST) == 1, 2.0)
        inputs(1)
        g.spin_for(0.1)
        assert probe.count(topics.THRUST) == 1  # waits for d_hat of tick 0
        d_hat(1)
        assert g.spin_until(lambda: probe.count(topics.THRUST) == 2, 2.0)
        d_hat(2)
        g.spin_for(0.1)
        assert probe.count(topics.THRUST) == 2  # waits for the sample and reference
        inputs(2)
        assert g.spin_until(lambda: probe.count(topics.THRUST) == 3, 2.0)
        stamps, u = probe.series(topics.THRUST)
        assert list(stamps) == [0, t_c, 2 * t_c]
        # d_hat enters Eq. 4 additively: ticks 1 and 2 differ from tick 0 by exactly it.
        assert u[1] == pytest.approx(u[0] + 1.0) and u[2] == pytest.approx(u[0] + 1.0)
        assert ctl.driver.k == 3
