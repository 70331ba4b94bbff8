"""The estimator and controller nodes with plugins: flown, their parameters checked, contained."""

from __future__ import annotations

import math
from pathlib import Path
import subprocess
import sys
import warnings

from node_harness import graph
import plugin_install
import pytest
from rclpy.parameter import Parameter
from rov_depth_control import topics
from rov_depth_control.core import law
from rov_depth_control.core.estimator_base import EstimatorInput
from rov_depth_control.core.estimators import make_estimator
from rov_depth_control.core.trajectory import Reference
from rov_depth_control.nodes.controller import ControllerNode, SAFE_LAW_FAILED
from rov_depth_control.nodes.estimator import EstimatorNode
from rov_depth_control.ros.qos import STREAM_QOS

RATES = {'plant_rate': 50.0, 'control_rate': 25.0}
T0, TC = 10**9, 40_000_000  # ticks at 25 Hz


@pytest.fixture(scope='module')
def installed(tmp_path_factory):
    site = tmp_path_factory.mktemp('site')
    return (plugin_install.install_example(site / 'example'),
            plugin_install.install_faulty(site / 'faulty'))


@pytest.fixture
def on_path(installed):
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')  # the faulty ones left out: test/unit/test_plugins.py
        with plugin_install.on_path(*installed) as reg:
            yield reg


def _feed(g, probe, est, t_ns, state, ref, u):
    """Play one control tick: sample, reference, the applied thrust before it, then u_k."""
    for topic, value in zip(topics.SAMPLE_TOPICS, state):
        probe.publish(topic, t_ns, value)
    for topic, value in zip(topics.REFERENCE_TOPICS, ref):
        probe.publish(topic, t_ns, value)
    probe.publish(topics.THRUST_APPLIED, t_ns - est.t_p, u)
    assert g.spin_until(lambda: est.driver.drain() >= 0
                        and est.samples.get(t_ns) is not None
                        and est.refs.get(t_ns) is not None
                        and est.thrusts.get(t_ns - est.t_p) is not None, 2.0)
    n = probe.count(topics.DISTURBANCE_ESTIMATE)
    probe.publish(topics.THRUST, t_ns, u)
    assert g.spin_until(lambda: probe.count(topics.DISTURBANCE_ESTIMATE) > n, 2.0)
    stamp, d_hat, _ = probe.data[topics.DISTURBANCE_ESTIMATE][-1]
    assert stamp == t_ns
    return d_hat


def _ticks(n):
    return [((0.5 + 0.01 * i, 0.1, 0.2 - 0.05 * i), (0.4, 0.05, 0.0), 30.0 + i)
            for i in range(n)]


def test_the_estimator_node_flies_the_example_as_the_core_does(on_path):
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE,))
        est = g.add(EstimatorNode, estimator='lowpass_observer', lowpass_order=3, **RATES)
        assert est.params['lowpass_cutoff'] == 20.0  # the plugin's default
        v = est.params.values
        core = make_estimator('lowpass_observer', v)
        for i, (state, ref, u) in enumerate(_ticks(6)):
            e, e_dot = law.tracking_error(state[0], state[1], Reference(*ref))
            want = core.step(EstimatorInput(state[0], state[1],
                                            law.sliding_variable(e, e_dot, v['lambda']),
                                            u - v['mass'] * state[2], u))
            assert _feed(g, probe, est, T0 + i * TC, state, ref, u) == want
        # Its parameter out of its declared range is refused, as a built-in one is.
        result = est.set_parameters([Parameter('lowpass_order', value=9)])[0]
        assert not result.successful and 'Min: 1, Max: 8' in result.reason  # rclpy's words


def test_a_plugin_that_raises_or_returns_nan_gets_the_nodes_fallback(on_path):
    with graph() as g:
        probe = g.probe(STREAM_QOS, (topics.DISTURBANCE_ESTIMATE,))
        est = g.add(EstimatorNode, estimator='raises_after', raise_after=2, **RATES)
        got = [_feed(g, probe, est, T0 + i * TC, *tick) for i, tick in enumerate(_ticks(5))]
        # Two steps, a raise (NaN: the controller's fallback) that restarts it, two steps.
        assert got[:2] == [0.0, 0.0] and math.isnan(got[2]) and got[3:] == [0.0, 0.0]
        assert est.failures == 1
        assert est.set_parameters([Parameter('estimator', value='nan_estimate')])[0].successful
        assert math.isnan(_feed(g, probe, est, T0 + 5 * TC, *_ticks(1)[0]))


def test_a_law_plugin_that_raises_gives_zero_thrust(on_path):
    with graph() as g:
        ctl = g.add(ControllerNode, law='raising_law', **RATES)
        t = ctl.get_clock().now().nanoseconds
        ctl.states.put(t, 'z', 0.1)
        ctl.states.put(t, 'z_dot', 0.0)
        for field in ('z', 'z_dot', 'z_ddot'):
            ctl.refs.put(t, field, 0.0)
        ctl._tick(t)
        assert ctl.status == SAFE_LAW_FAILED and ctl.law_failures == 1


EXE = Path(sys.executable).with_name('estimator')


# A plugin left out is refused by the same validate() (test/unit/test_plugins.py).
@pytest.mark.parametrize('args, line', [
    (['-p', 'lowpass_order:=0'],
     "estimator: error: parameter 'lowpass_order' = 0 is out of range [1, 8]"),
    (['-p', 'estimator:=refuses_values'],
     "estimator: error: estimator plugin 'refuses_values' (distribution rov-faulty-plugins "
     '0.0.1) cannot be built: ValueError: this vehicle is too heavy for me'),
])
def test_the_executable_refuses_in_one_line(installed, args, line):
    r = subprocess.run([str(EXE), '--ros-args', '-p', 'estimator:=lowpass_observer'] + args,
                       capture_output=True, text=True, timeout=60,
                       env=dict(plugin_install.env(*installed), PYTHONWARNINGS='ignore'))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [line]
