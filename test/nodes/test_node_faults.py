"""Safety behaviour of the nodes under injected faults (in-process, real-time mode)."""

from __future__ import annotations

import math
import time

from node_harness import graph
import numpy as np
import pytest
from rclpy.parameter import Parameter
from rov_depth_control import topics
from rov_depth_control.core import law
from rov_depth_control.core.estimator_base import EstimatorInput
from rov_depth_control.core.estimators import make_estimator
from rov_depth_control.core.trajectory import Reference
from rov_depth_control.nodes.controller import ControllerNode
from rov_depth_control.nodes.estimator import EstimatorNode
from rov_depth_control.nodes.plant import PlantNode
from rov_depth_control.nodes.trajectory import TrajectoryNode
from rov_depth_control.ros.qos import STREAM_QOS
from std_srvs.srv import Trigger

# Rates below the paper's keep the shared single-threaded executor ahead of the clock.
RATES = {'plant_rate': 50.0, 'control_rate': 25.0}
LOOP = dict(RATES, **{'lambda': 2.0})
# Watchdogs at twice their defaults (0.1 s): a starved executor (other suites on the
# same two cores) must not flap a healthy loop; reactions are checked against these.
TIMEOUTS = {'state_timeout': 0.2, 'estimate_timeout': 0.2}


def _now(node) -> int:
    return node.get_clock().now().nanoseconds


def _logged(probe, node_name, text) -> bool:
    return any(name == node_name and text in msg for name, msg in probe.logs)


def _status_time(probe, status, after=0.0):
    """Monotonic receive time of the first ``status`` after ``after``, or None."""
    return next((t for t, s in probe.status if s == status and t >= after), None)


def test_nonfinite_thrust_is_never_integrated():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DEPTH, topics.VELOCITY, topics.THRUST_APPLIED))
        probe.listen_rosout()
        plant = g.add(PlantNode, thrust_timeout=1.0, hold_until_reference=False, **RATES)
        probe.publish(topics.THRUST, _now(probe), 100.0)
        assert g.spin_until(lambda: probe.count(topics.THRUST_APPLIED)
                            and probe.last(topics.THRUST_APPLIED) == 100.0, 5.0)
        # A burst of non-finite commands from a foreign publisher.
        burst_start = probe.count(topics.THRUST_APPLIED)
        for i, u in enumerate([math.nan, math.inf, -math.inf, math.nan, math.nan], 1):
            probe.publish(topics.THRUST, _now(probe), u)
            assert g.spin_until(lambda: plant.thrust.nonfinite == i, 2.0)
        assert g.spin_until(lambda: probe.count(topics.THRUST_APPLIED) >= burst_start + 5, 2.0)
        during = [v for _, v, _ in probe.data[topics.THRUST_APPLIED][burst_start:]]
        assert during == [100.0] * len(during)  # the last valid command, held

        probe.publish(topics.THRUST, _now(probe), 50.0)
        assert g.spin_until(lambda: probe.last(topics.THRUST_APPLIED) == 50.0, 2.0)
        # The burst is over once valid commands alone have come for a second.
        assert not _logged(probe, 'plant', 'burst over')
        end = time.monotonic() + 1.2
        while time.monotonic() < end:
            probe.publish(topics.THRUST, _now(probe), 50.0)
            g.spin_for(0.05)
        last_valid = time.monotonic()
        assert g.spin_until(lambda: _logged(probe, 'plant', 'burst over: 5 commands ignored'),
                            2.0)
        # One warning at the start of the burst, one summary at its end.
        assert sum(name == 'plant' and 'non-finite' in msg for name, msg in probe.logs) == 2

        # A command that is not renewed expires: zero thrust after thrust_timeout.
        assert g.spin_until(lambda: probe.last(topics.THRUST_APPLIED) == 0.0, 3.0)
        assert time.monotonic() - last_valid >= 1.0 - 2 / RATES['plant_rate']
        assert g.spin_until(lambda: _logged(probe, 'plant', 'applying zero thrust'), 2.0)

        for topic in (topics.DEPTH, topics.VELOCITY, topics.THRUST_APPLIED):
            assert np.isfinite(probe.series(topic)[1]).all()
        assert math.isfinite(plant.plant.z) and math.isfinite(plant.plant.z_dot)


def test_nonfinite_thrust_interleaved_with_valid_commands_is_one_episode():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.THRUST_APPLIED,))
        probe.listen_rosout()
        plant = g.add(PlantNode, hold_until_reference=False, **RATES)
        probe.publish(topics.THRUST, _now(probe), 10.0)
        assert g.spin_until(lambda: probe.last(topics.THRUST_APPLIED) == 10.0, 5.0)
        # A foreign publisher sends NaN at 50 Hz for 2 s while valid commands go on.
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            probe.publish(topics.THRUST, _now(probe), 10.0)
            probe.publish(topics.THRUST, _now(probe), math.nan)
            g.spin_for(0.02)
        during = [msg for name, msg in probe.logs if name == 'plant' and 'non-finite' in msg]
        assert 1 <= len(during) <= 2  # the episode's start (a reminder at most)
        assert 'ignored: holding the last valid command 10.000 N' in during[0]
        assert not any('burst over' in msg for msg in during)  # valid ones do not end it
        n = plant.thrust.nonfinite
        assert n >= 50  # ~100 sent; the best-effort queue may drop a few under load

        # 1 s of valid commands only: the summary, with the episode's count.
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            probe.publish(topics.THRUST, _now(probe), 20.0)
            g.spin_for(0.02)
        assert g.spin_until(lambda: _logged(probe, 'plant', 'burst over'), 2.0)
        lines = [msg for name, msg in probe.logs if name == 'plant' and 'non-finite' in msg]
        assert len(lines) <= 3
        assert f'burst over: {n} commands ignored ({n} since start)' in lines[-1]
        assert plant.thrust.nonfinite == n
        assert np.isfinite(probe.series(topics.THRUST_APPLIED)[1]).all()


def test_thrust_beyond_the_limit_is_saturated_and_visible():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.THRUST_APPLIED, topics.ACCELERATION))
        probe.listen_rosout()
        plant = g.add(PlantNode, thrust_limit=100.0, hold_until_reference=False, **RATES)
        for command, applied in ((5000.0, 100.0), (-5000.0, -100.0), (60.0, 60.0)):
            probe.publish(topics.THRUST, _now(probe), command)
            assert g.spin_until(lambda: probe.last(topics.THRUST_APPLIED) == applied, 3.0)
        assert plant.plant.saturated_steps >= 2
        assert g.spin_until(lambda: _logged(probe, 'plant', 'beyond thrust_limit 100'), 2.0)
        assert np.isfinite(probe.series(topics.ACCELERATION)[1]).all()


def _loop(g, **extra):
    sc = dict(LOOP, **extra)
    rates = {k: sc[k] for k in ('plant_rate', 'control_rate')}
    plant = g.add(PlantNode, **rates, **{k: sc[k] for k in ('external_force',) if k in sc})
    g.add(TrajectoryNode, control_rate=sc['control_rate'])
    ctl = g.add(ControllerNode, **rates, **{'lambda': sc['lambda']}, **TIMEOUTS)
    est = g.add(EstimatorNode, **rates, **{'lambda': sc['lambda']},
                state_timeout=TIMEOUTS['state_timeout'])
    return plant, ctl, est


def test_state_loss_makes_the_controller_safe_until_a_plant_returns():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.THRUST,))
        probe.listen_status()
        plant, ctl, est = _loop(g)
        assert g.spin_until(lambda: probe.last_status() == 'ok', 5.0), probe.status

        killed = time.monotonic()
        g.remove(plant)
        assert g.spin_until(lambda: probe.last_status() == 'safe: state stale', 2.0)
        reaction = _status_time(probe, 'safe: state stale', killed) - killed
        timeout = ctl.params['state_timeout']
        print(f'state watchdog reaction {reaction:.3f} s (state_timeout {timeout} s)')
        # Not before the last sample is state_timeout old; within a few ticks after.
        assert timeout - 2 / RATES['plant_rate'] <= reaction <= timeout + 0.3
        n_safe = probe.count(topics.THRUST)
        assert g.spin_until(lambda: probe.count(topics.THRUST) >= n_safe + 12, 2.0)

        g.add(PlantNode, **RATES)
        returned = time.monotonic()
        n_back = probe.count(topics.THRUST)
        safe_thrust = probe.series(topics.THRUST)[1][n_safe + 1:n_back]
        assert len(safe_thrust) >= 10 and (safe_thrust == 0.0).all()
        assert g.spin_until(lambda: probe.last_status() == 'ok', 3.0)
        recovery = _status_time(probe, 'ok', returned) - returned
        print(f'recovery after a new plant {recovery:.3f} s')
        assert recovery < 1.0
        assert g.spin_until(lambda: probe.last(topics.THRUST) != 0.0, 1.0)


def test_estimator_loss_falls_back_to_conventional_fl_and_keeps_tracking():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DEPTH, topics.REF_DEPTH, topics.THRUST))
        probe.listen_status()
        plant, ctl, est = _loop(g)
        # Converged first: |e| < 0.05 m (it starts at 0.5 m).
        assert g.spin_until(lambda: probe.count(topics.DEPTH) and probe.count(topics.REF_DEPTH)
                            and abs(probe.last(topics.DEPTH) - probe.last(topics.REF_DEPTH))
                            < 0.05 and probe.last_status() == 'ok', 8.0), (
            probe.status, probe.last(topics.DEPTH), probe.last(topics.REF_DEPTH))

        killed = time.monotonic()
        g.remove(est)
        assert g.spin_until(lambda: probe.last_status() == 'fallback: estimate stale', 2.0)
        reaction = _status_time(probe, 'fallback: estimate stale', killed) - killed
        print(f'fallback reaction {reaction:.3f} s')
        assert reaction <= ctl.params['estimate_timeout'] + 0.3

        fallback = time.monotonic()
        g.spin_for(1.0)
        _, e = _error_since(probe, fallback)
        # Conventional FL still tracks: the remaining error is the drag the law no
        # longer compensates, |d| / (m lam^2) ~ 6 N / 200 kg/s^2 = 0.03 m at most.
        print(f'max |e| in fallback {np.abs(e).max():.4f} m')
        assert len(e) >= 0.8 * RATES['plant_rate'] and np.abs(e).max() < 0.1
        thrust = probe.series(topics.THRUST, fallback)[1]
        assert np.isfinite(thrust).all() and (thrust != 0.0).all()
        assert not any(s.startswith('safe') for t, s in probe.status if t >= killed)

        # A new estimator: compensation resumes by itself.
        g.add(EstimatorNode, **RATES, **{'lambda': LOOP['lambda']},
              state_timeout=TIMEOUTS['state_timeout'])
        assert g.spin_until(lambda: probe.last_status() == 'ok', 3.0)


def _error_since(probe, since):
    ts, z = probe.series(topics.DEPTH, since)
    tr, zr = probe.series(topics.REF_DEPTH)
    return ts, z - np.interp(ts, tr, zr)


def test_nonfinite_state_samples_are_never_used():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.THRUST,))
        probe.listen_status()
        ctl = g.add(ControllerNode, **RATES)
        for topic, value in ((topics.REF_DEPTH, 0.0), (topics.REF_VELOCITY, 0.0),
                             (topics.REF_ACCELERATION, 0.0)):
            probe.publish(topic, _now(probe), value)
        # NaN depth with fresh stamps only: never a usable state.
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            t = _now(probe)
            probe.publish(topics.DEPTH, t, math.nan)
            probe.publish(topics.VELOCITY, t, 0.0)
            g.spin_for(0.02)
        assert ctl.nonfinite_states > 10
        thrust = probe.series(topics.THRUST)[1]
        assert len(thrust) > 10 and (thrust == 0.0).all()
        assert probe.last_status() == 'safe: no state'


def _feed(g, probe, est, t_ns, state, ref, u, applied=True):
    """
    Play one control tick to the estimator: sample and reference at t, then thrust at t.

    With ``applied`` the plant's report that ``u`` was applied over the step before
    the sample comes first (/rov/thrust_applied stamped t - Tp).
    """
    for topic, value in zip(topics.SAMPLE_TOPICS, state):
        probe.publish(topic, t_ns, value)
    for topic, value in zip(topics.REFERENCE_TOPICS, ref):
        probe.publish(topic, t_ns, value)
    if applied:
        probe.publish(topics.THRUST_APPLIED, t_ns - est.t_p, u)
    # Real time, the node takes its inputs when the thrust comes: take them here to check.
    assert g.spin_until(lambda: est.driver.drain() >= 0
                        and est.samples.get(t_ns) is not None
                        and est.refs.get(t_ns) is not None
                        and (not applied or est.thrusts.get(t_ns - est.t_p) is not None), 2.0)
    n = probe.count(topics.DISTURBANCE_ESTIMATE)
    probe.publish(topics.THRUST, t_ns, u)
    assert g.spin_until(lambda: probe.count(topics.DISTURBANCE_ESTIMATE) > n, 2.0)
    stamp, d_hat, _ = probe.data[topics.DISTURBANCE_ESTIMATE][-1]
    assert stamp == t_ns
    return d_hat


T0, TC = 10**9, 20_000_000  # synthetic ticks at 50 Hz (the thrust of tick i-1 is the target's u)


def test_estimator_reset_restores_the_initial_weights():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE,))
        est = g.add(EstimatorNode, estimator='perceptron', **RATES)
        initial = np.asarray(make_estimator('perceptron', est.params.values).weights)
        for i in range(8):
            _feed(g, probe, est, T0 + i * TC, (0.5 + 0.01 * i, 0.1, 0.2 - 0.05 * i),
                  (0.4, 0.05, 0.0), 30.0)
        assert not np.allclose(est.est.weights, initial)

        client = probe.create_client(Trigger, '/estimator/reset')
        assert client.wait_for_service(timeout_sec=0.0) or g.spin_until(
            client.service_is_ready, 3.0)
        future = client.call_async(Trigger.Request())
        assert g.spin_until(future.done, 3.0)
        assert future.result().success
        np.testing.assert_array_equal(est.est.weights, initial)

        # The next tick learns exactly as a fresh core estimator would.
        v = est.params.values
        state, ref, u = (0.6, 0.12, 0.1), (0.45, 0.06, 0.0), 30.0
        e, e_dot = law.tracking_error(state[0], state[1], Reference(*ref))
        fresh = make_estimator('perceptron', v)
        expected = fresh.step(EstimatorInput(
            state[0], state[1], law.sliding_variable(e, e_dot, v['lambda']),
            30.0 - v['mass'] * state[2]))  # u of the previous tick (30 N) - m z_ddot
        assert _feed(g, probe, est, T0 + 8 * TC, state, ref, u) == expected

        # Changing the kind re-creates the estimator from its initial weights.
        assert est.set_parameters([Parameter('estimator', value='rbf_gd')])[0].successful
        assert est.est.kind == 'rbf_gd'
        np.testing.assert_array_equal(
            est.est.weights, make_estimator('rbf_gd', est.params.values).weights)


def test_estimator_does_not_learn_without_the_applied_thrust():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE,))
        est = g.add(EstimatorNode, estimator='perceptron', **RATES)
        d_hat = _feed(g, probe, est, T0, (0.5, 0.1, 0.2), (0.4, 0.05, 0.0), 30.0)
        weights = np.array(est.est.weights)
        # A thrust applied at another step (the commanded one is no substitute): no guess.
        probe.publish(topics.THRUST_APPLIED, T0, 30.0)
        again = _feed(g, probe, est, T0 + 2 * TC, (0.6, 0.1, 0.3), (0.4, 0.05, 0.0), 30.0,
                      applied=False)
        assert est.unpaired == 1 and again == d_hat
        np.testing.assert_array_equal(est.est.weights, weights)


def test_rbf_pinv_with_a_rank_deficient_window_stays_finite():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE,))
        # No regularization: with a constant sigma every row of G is the same, so
        # G^T G has rank 1 (Eq. 10) and the plain normal equations are singular.
        est = g.add(EstimatorNode, estimator='rbf_pinv', pinv_regularization=0.0,
                    pinv_window=5, **RATES)
        d_hats = [_feed(g, probe, est, T0 + i * TC, (0.5, 0.1, 0.2), (0.4, 0.05, 0.0), 40.0)
                  for i in range(12)]
        assert np.isfinite(d_hats).all() and np.isfinite(est.est.weights).all()
        # The minimum-norm fit still explains the constant target f = u - m z_ddot.
        target = 40.0 - est.params['mass'] * 0.2
        assert d_hats[-1] == pytest.approx(target, rel=1e-6)


def test_stale_reference_holds_the_last_desired_depth():
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.THRUST,))
        probe.listen_status()
        # A long state_timeout: the state published below stays usable while checking.
        ctl = g.add(ControllerNode, reference_timeout=0.2, state_timeout=5.0, **RATES)
        ref = (0.4, 0.05, 0.01)
        hold = 'hold: reference stale; fallback: no estimate'
        deadline = time.monotonic() + 3.0
        while probe.last_status() != hold and time.monotonic() < deadline:
            t = _now(probe)
            probe.publish(topics.DEPTH, t, 0.5)
            probe.publish(topics.VELOCITY, t, 0.1)
            if ctl.refs.latest() is None:  # the reference once (until it got through)
                for topic, value in zip(topics.REFERENCE_TOPICS, ref):
                    probe.publish(topic, t, value)
            # Then fresh state only: after reference_timeout the law tracks (z_d, 0, 0).
            g.spin_for(0.02)
        assert probe.last_status() == hold, probe.status
        assert g.spin_until(lambda: probe.count(topics.THRUST) >= 3, 1.0)
        expected = ctl.law.control(0.5, 0.1, Reference(ref[0], 0.0, 0.0), 0.0)
        n = probe.count(topics.THRUST)
        assert g.spin_until(lambda: probe.count(topics.THRUST) > n, 1.0)
        assert probe.last(topics.THRUST) == expected
        # Before the hold, the same state was tracked against the full reference.
        assert any(s == 'fallback: no estimate' for _, s in probe.status)
