"""
ArduSub's depth hold (core/ardusub.py): both cascades against their analytic properties.

The equal-tuned cascade against its limits and its linear loop; ArduSub as
flown against its bias estimate.

Without drag and noise, and while PILOT_ACCEL_Z does not bind, the velocity
loop with the acceleration loop a pure integrator (kpa = kda = 0, the
defaults) is linear: a' = kia (a_t - a), a_t = kv (z_dot_t - z_dot), i.e.
z_dot'' + kia z_dot' + kia kv z_dot = kia kv z_dot_t, of natural frequency
w = sqrt(kia kv) and damping zeta = kia / (2 w). A setpoint far away holds
z_dot_t at a pilot limit from the first tick (the feed-forward dropped), so
the climb or descent rate is this loop's step response: it exceeds the limit
by at most the step overshoot exp(-pi zeta / sqrt(1 - zeta^2)) of it, plus
the loop's sampling (ZOH and the one-tick-old acceleration, about 1.5 Tc of
delay in a loop of bandwidth w: 1.5 w Tc of the step).
"""

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import ardusub, simulation
from rov_depth_control.core.trajectory import Reference

UP, DN = 0.5, 0.3  # pilot limits of the test [m/s]


@pytest.fixture
def steps(scenario):
    # 5 m down at t = 0, back to the surface at t = 40 s; the reference model at
    # 50 rad/s makes each a near step, so z_dot_d + kp (z_d - z) is far beyond
    # the limits at once.
    return dict(scenario, noise_std=0.0, drag_coefficient=0.0, initial_depth=0.0,
                trajectory='steps', setpoint_times=[0.0, 40.0], setpoint_depths=[5.0, 0.0],
                reference_bandwidth=50.0, pilot_speed_up=UP, pilot_speed_dn=DN, duration=80.0)


def test_climb_and_descent_rates_respect_pilot_speed_up_and_dn(steps):
    law = ardusub.ArduSubCascade(steps)
    assert law.kv * max(UP, DN) <= steps['pilot_accel_z']  # the linear range of the test
    w = math.sqrt(law.kia * law.kv)
    zeta = law.kia / (2 * w)
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    sampling = 1.5 * w / steps['control_rate']
    r = simulation.simulate(steps, 'ardusub_equal')
    down, up = r.t_ns < 40e9, r.t_ns >= 40e9
    j = r.t_ns // r.plant_t_ns[1]
    z_dot = r.z_dot[j]
    assert z_dot[down].max() <= DN * (1 + overshoot + sampling)
    assert -z_dot[up].min() <= UP * (1 + overshoot + sampling)
    # The limits bind: the vehicle does fly at them (within the same margin).
    assert z_dot[down].max() >= DN * (1 - sampling)
    assert -z_dot[up].min() >= UP * (1 - sampling)
    # And it arrives: 5 m at 0.3 m/s takes 17 s, the surface at 0.5 m/s 10 s.
    assert abs(r.z[j][r.t_ns < 40e9][-1] - 5.0) < 1e-3 and abs(r.z[j][-1]) < 1e-3


def test_acceleration_demand_respects_pilot_accel_z(scenario):
    law = ardusub.ArduSubCascade(dict(scenario, pilot_accel_z=0.4))
    _, a_t = law.targets(0.0, 0.0, Reference(10.0, 2.0, 3.0))  # far below, speeding down
    assert a_t == 0.4
    _, a_t = law.targets(0.0, 0.0, Reference(-10.0, -2.0, -3.0))  # far above
    assert a_t == -0.4


def test_integrator_is_limited_by_imax(scenario):
    law = ardusub.ArduSubCascade(dict(scenario, psc_accz_imax=0.2, thrust_limit=1e5))
    ref = Reference(0.0, 0.0, 0.0)
    for _ in range(2000):  # a steady demand the vehicle does not follow
        u = law.control(1.0, 0.0, ref, 0.0, 0.0)
    assert law.integral == -0.2 and u == pytest.approx(-0.2 * scenario['mass'], rel=1e-12)


def test_it_needs_the_measured_acceleration(scenario):
    law = ardusub.ArduSubCascade(scenario)
    with pytest.raises(ValueError, match='measured acceleration'):
        law.control(0.0, 0.0, Reference(0.0, 0.0, 0.0), 0.0)
    assert law.needs_acceleration


def test_batch_equals_single_runs(steps):
    v = dict(steps, duration=45.0, noise_std=0.02, drag_coefficient=250.0)
    batch = simulation.simulate(v, 'ardusub_equal', seeds=np.array([5, 6]))
    for i, seed in enumerate((5, 6)):
        single = simulation.simulate(dict(v, seed=seed), 'ardusub_equal')
        assert np.array_equal(batch.u[:, i], single.u)


def _hold(scenario, **over):
    return dict(scenario, noise_std=0.0, drag_coefficient=0.0, initial_depth=0.0,
                trajectory='steps', setpoint_times=[0.0], setpoint_depths=[0.0],
                external_force=-1.962, thrust_limit=100.0, duration=120.0, **over)


def test_ardusub_as_flown_holds_the_same_depth_whatever_the_accelerometer_bias(scenario):
    # Its navigation filter's error polynomial is (s + 1/tau)^3: a constant bias b is
    # matched exactly (b^ -> b), so the loop's steady state does not depend on b; what
    # is left of b is the transient of the loop's slowest mode (the stock acceleration
    # integrator's, about kia = 0.04/s on this 50 kg hull), so the differences decay
    # by e^(-0.04 x 60) ~ 0.09 or faster from 60 s to 120 s.
    runs = [simulation.simulate(_hold(scenario, accelerometer_bias=b), 'ardusub')
            for b in (0.0, 0.03, -0.05)]
    j = runs[0].t_ns // runs[0].plant_t_ns[1]
    half = len(j) // 2
    at_60 = np.array([r.z[j][half - 1] for r in runs])
    at_120 = np.array([r.z[j][-1] for r in runs])
    assert np.abs(at_120 - at_120[0]).max() <= 0.15 * np.abs(at_60 - at_60[0]).max()
    assert np.abs(at_120 - at_120[0]).max() < 1e-9
    assert abs(at_120[0]) < 1e-7  # and the integrator takes the trim: on the setpoint
    # The equal-tuned cascade on the raw IMU keeps 3 b / lam^2 of it (test_sensing).
    biased = simulation.simulate(_hold(scenario, accelerometer_bias=0.03), 'ardusub_equal')
    assert abs(biased.z[j][-1]) > 0.05


def test_ardusub_gains_are_arducopters_units_scaled_by_the_thrust_range(scenario):
    v = dict(scenario, thrust_limit=100.0, mass=50.0)
    law = ardusub.ArduSub(v)
    scale = 0.1 * 2 * 100.0 / 50.0  # 0.1 T / m with T = 2 thrust_limit = 200 N
    assert_allclose([law.kp, law.kv, law.kpa, law.kia, law.kda, law.imax],
                    [3.0, 8.0, 0.5 * scale, 0.1 * scale, 0.0, 0.001 * 200.0 * 100.0 / 50.0],
                    rtol=1e-15)


@pytest.mark.parametrize('f, dt, alpha', [(20.0, 0.005, 0.005 / (0.005 + 1 / (40 * math.pi))),
                                          (0.0, 0.005, 1.0)])
def test_error_filters_are_arduPilots_first_order_low_pass(f, dt, alpha):
    assert_allclose(ardusub.lowpass_alpha(f, dt), alpha, rtol=1e-15)


def test_ardusub_as_flown_batch_equals_single_runs(steps):
    v = dict(steps, duration=20.0, noise_std=0.02, drag_coefficient=250.0,
             accelerometer_bias=0.03, accelerometer_noise=0.01)
    batch = simulation.simulate(v, 'ardusub', seeds=np.array([5, 6]))
    for i, seed in enumerate((5, 6)):
        single = simulation.simulate(dict(v, seed=seed), 'ardusub')
        assert np.array_equal(batch.u[:, i], single.u)
