"""
INDI (d_hat = the latest f = u - m z_ddot) and the perceptron: where they agree, and by how much.

The perceptron's inner loop (Alg. 1, core/estimators.py) leaves the residual
q^n r0 with n the first count where (q^n r0)^2 / 2 <= threshold, so its
d_hat = w . x = f - q^n r0 is within r_stop = sqrt(2 threshold) of f at every
sample (0.0447 N for the paper's threshold 1e-3): INDI's d_hat, but for that
last residual. The RBF network trained by gradient descent is the same
(features of norm > 0 are all it needs). In the closed loop the target does
not depend on the thrust (f = u - m z_ddot = c z_dot|z_dot| - F_ext - m w
over the step that produced the sample, w the plant's noise), so two runs
with the same seed differ in f only by the drag at their different
velocities.
"""

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import simulation
from rov_depth_control.core.estimator_base import EstimatorInput
from rov_depth_control.core.estimators import make_estimator
from rov_depth_control.core.params import load_scenario, scenario_file


def r_stop(values):
    return math.sqrt(2.0 * values['train_threshold'])


@pytest.mark.parametrize('kind', ['perceptron', 'rbf_gd'])
def test_on_the_same_samples_d_hat_is_within_r_stop_of_naive_indi(scenario, kind):
    rng = np.random.default_rng(3)
    fitted, indi = make_estimator(kind, scenario), make_estimator('indi_naive', scenario)
    gaps = []
    for t in np.arange(2000) * 0.005:  # a slow force plus the paper's noise m sigma
        f = 5.0 * math.sin(0.3 * t) + 2.0 + scenario['mass'] * 0.02 * rng.standard_normal()
        inp = EstimatorInput(0.1 * math.sin(t), 0.1 * math.cos(t), 0.05 * math.sin(2 * t), f)
        a, b = fitted.step(inp), indi.step(inp)
        assert b == f
        gaps.append(a - b)
    gaps = np.abs(gaps)
    # Rounding: a few ulps of |f| <= 10 N.
    assert gaps.max() <= r_stop(scenario) + 1e-12
    assert gaps.max() > 0.5 * r_stop(scenario)  # they are not the same estimator


@pytest.mark.parametrize('name', ['paper', 'payload', 'waves'])
def test_in_the_closed_loop_indi_and_the_perceptron_differ_by_r_stop_and_the_drag(name):
    v = load_scenario(scenario_file(name))
    p, i = simulation.simulate(v, 'perceptron'), simulation.simulate(v, 'indi')
    j = p.t_ns // p.plant_t_ns[1]
    c = v['drag_coefficient']
    drag_gap = c * np.abs(p.z_dot[j] * np.abs(p.z_dot[j]) - i.z_dot[j] * np.abs(i.z_dot[j]))
    assert np.all(np.abs(p.d_hat - i.d_hat) <= r_stop(v) + drag_gap + 1e-9)
    # A d_hat gap bounded by G moves the error of e'' + 2 lam e' + lam^2 e by at
    # most G / (m lam^2) (critically damped: impulse response >= 0, integral 1/lam^2).
    gap = r_stop(v) + drag_gap.max()
    assert np.abs(p.z - i.z).max() <= gap / (v['mass'] * v['lambda'] ** 2)


def _hold(v, **over):
    # At rest on z_d = 0 under a constant force, no noise: d_hat must become the force.
    return dict(v, noise_std=0.0, trajectory='steps', setpoint_times=[0.0], setpoint_depths=[0.0],
                initial_depth=0.0, external_force=-1.962, drag_coefficient=0.0, duration=20.0,
                **over)


def test_indi_with_no_delay_and_the_applied_thrust_is_the_naive_target_bit_for_bit():
    v = load_scenario()
    a, b = simulation.simulate(v, 'indi'), simulation.simulate(v, 'indi_naive')
    assert np.array_equal(a.u, b.u) and np.array_equal(a.d_hat, b.d_hat)


@pytest.mark.parametrize('delay', [0.0, 0.01, 0.02, 0.04])
def test_time_aligned_indi_holds_a_constant_force_with_no_error_whatever_the_delay(delay):
    # With u delayed as z_ddot is, f = u(t - D) - m z_ddot(t - D) = F exactly in steady
    # state, so d_hat = F and Eq. 4's error decays to 0 for every D below the margin
    # (e'' + 2 lam e' + lam^2 e = 0: after 20 s, e^-20 (1 + 20) of the initial error).
    v = _hold(load_scenario(), measurement_delay=delay, indi_delay=delay)
    r = simulation.simulate(v, 'indi')
    j = r.t_ns // r.plant_t_ns[1]
    e = r.z[j] - r.z_d
    assert abs(e[-1]) < 1e-9
    assert_allclose(r.d_hat[-1], v['external_force'] * -1.0, rtol=1e-9)  # d = -F_ext


def test_the_naive_target_does_not_hold_with_20_ms_of_delay():
    # Pairing the latest u with a z_ddot 10 samples old: the same hold oscillates.
    v = _hold(load_scenario(), measurement_delay=0.02, indi_delay=0.02)
    aligned, naive = simulation.simulate(v, 'indi'), simulation.simulate(v, 'indi_naive')
    tail = slice(len(aligned.u) // 2, None)
    assert np.std(np.diff(aligned.u[tail])) < 1e-6
    assert np.std(np.diff(naive.u[tail])) > 1.0


def test_the_thruster_model_aligns_the_commanded_thrust_with_its_lag():
    # A thruster lag of 50 ms and only the command known: with the model INDI's f is
    # the applied thrust's; its steady hold is exact as with the applied thrust.
    v = _hold(load_scenario(), thruster_time_constant=0.05, estimator_thrust='commanded')
    r = simulation.simulate(v, 'indi')
    j = r.t_ns // r.plant_t_ns[1]
    assert abs((r.z[j] - r.z_d)[-1]) < 1e-9
