"""
The baseline controllers and the scenarios' physics, each against an analytic property.

Most tests fly the closed loop without noise and with a constant reference
(amplitude 0), so the error obeys a linear ODE with a closed-form solution.
The tolerances come from the discretization: the law runs at Tc = 5 ms with a
zero-order hold and d_hat is one tick old, a delay of about 1.5 Tc in a loop
of bandwidth lambda, which moves the error by about 1.5 lambda Tc of its size.
"""

import math

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import controllers, law, plant, sensors, simulation, trajectory
from rov_depth_control.core.params import load_scenario, ParameterError, scenario_file
from rov_depth_control.core.trajectory import Reference

E0 = 0.5  # initial error [m]: initial_depth 0.5 m, reference 0


def quiet(scenario, **over):
    """Return a noise-free copy of the scenario with a constant reference z_d = 0."""
    return dict(scenario, noise_std=0.0, trajectory_amplitude=0.0, **over)


def fly(values, controller):
    r = simulation.simulate(values, controller)
    t = r.t_ns / 1e9
    j = [int(k * r.t_ns[1] // r.plant_t_ns[1]) for k in range(len(t))]
    return t, r.z[j] - r.z_d, r


def delay_tolerance(values, size):
    return 1.5 * values['lambda'] / values['control_rate'] * size


def test_exact_model_leaves_only_the_initial_transient(scenario):
    # d_hat = c z_dot|z_dot| cancels the drag: e'' + 2 lam e' + lam^2 e = 0,
    # e = e0 (1 + lam t) e^(-lam t), i.e. e^2 = e0^2 (1 + lam t)^2 e^(-2 lam t).
    v = quiet(scenario, duration=10.0)
    t, e, _ = fly(v, 'exact_model')
    lam = v['lambda']
    assert_allclose(e, E0 * (1 + lam * t) * np.exp(-lam * t), rtol=0,
                    atol=delay_tolerance(v, E0))
    # Without the model the drag leaves more: the oracle is the better bound.
    _, e_fl, _ = fly(v, 'none')
    assert np.mean(e_fl ** 2) > np.mean(e ** 2)


@pytest.mark.parametrize('controller', ['disturbance_observer', 'indi', 'pid', 'ardusub'])
def test_observer_and_pid_remove_a_constant_offset(scenario, controller):
    # A constant force F: conventional FL settles at F / (m lam^2) off the
    # reference; the observer's and INDI's d_hat -> -F, the PID's integral and
    # ArduSub's acceleration integral remove it.
    force = 10.0
    v = quiet(scenario, external_force=force, duration=40.0)
    t, e, r = fly(v, controller)
    _, e_fl, _ = fly(v, 'none')
    offset = force / (v['mass'] * v['lambda'] ** 2)
    assert_allclose(e_fl[-1], offset, rtol=1e-3)
    # After 40 s the slowest pole (lambda = 1/s, at most triple) has decayed by
    # e^-40 (1 + 40 + 40^2 / 2) < 1e-14: only rounding remains.
    assert abs(e[-1]) < 1e-6 * offset
    if controller in ('disturbance_observer', 'indi'):
        assert_allclose(r.d_hat[-1], -force, rtol=1e-6)


def test_pid_gains_follow_the_tuning_rule_and_the_integral_does_not_wind_up(scenario):
    pid = law.Pid(dict(scenario, thrust_limit=10.0))
    w, m = scenario['pid_bandwidth'], scenario['mass']
    assert (pid.kd, pid.kp, pid.ki) == (3 * m * w, 3 * m * w ** 2, m * w ** 3)
    ref = Reference(0.0, 0.0, 0.0)
    u = pid.control(1.0, 0.0, ref, 0.0)  # far below the reference: |u| beyond the limit
    assert abs(u) > 10.0 and pid.integral == 0.0  # clamped: the integral stays
    pid.control(0.0, 0.0, ref, 0.0)  # on the reference: nothing to integrate
    assert pid.integral == 0.0
    u = pid.control(1e-4, 0.0, ref, 0.0)  # within the limit: it integrates
    assert pid.integral == pytest.approx(pid.ki * pid.dt * 1e-4, rel=1e-12)


def test_sliding_mode_settles_inside_its_boundary_layer(scenario):
    # In the layer, m sigma' = F - K sigma / phi: sigma -> F phi / K, e -> sigma / lam.
    force = -1.962
    v = quiet(scenario, external_force=force, duration=30.0)
    t, e, _ = fly(v, 'sliding_mode')
    phi, k, lam = v['smc_boundary'], v['smc_gain'], v['lambda']
    assert_allclose(e[-1], force * phi / (k * lam), rtol=1e-3)
    # With the paper's noise and trajectory: sigma stays within the layer once reached.
    r = simulation.simulate(dict(scenario, external_force=force), 'sliding_mode')
    j = r.t_ns // r.plant_t_ns[1]
    sigma = r.z_dot[j] - r.z_dot_d + lam * (r.z[j] - r.z_d)
    inside = np.flatnonzero(np.abs(sigma) < phi)
    assert inside.size and np.all(np.abs(sigma[inside[0]:]) < phi)


def test_model_mismatch_gives_the_underdamped_response_of_the_true_mass(scenario):
    # No drag: the true m' = s m makes m' e'' = -m (2 lam e' + lam^2 e), so
    # wn = lam / sqrt(s), zeta = 1 / sqrt(s).
    s = load_scenario(scenario_file('model_mismatch'))['plant_mass_scale']
    v = quiet(scenario, drag_coefficient=0.0, plant_mass_scale=s, duration=15.0)
    t, e, _ = fly(v, 'none')
    wn, zeta = v['lambda'] / math.sqrt(s), 1.0 / math.sqrt(s)
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    want = E0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta ** 2)
                                          * np.sin(wd * t))
    assert_allclose(e, want, rtol=0, atol=delay_tolerance(v, E0))
    assert plant.PlantParams.from_values(v).mass == s * v['mass']


def test_payload_shifts_conventional_fl_while_carried(scenario):
    # The difference delta of the runs with and without the payload obeys
    # delta'' + (2 lam + 2 c |z_dot| / m) delta' + lam^2 delta = F / m (the drag
    # linearized about the same trajectory adds damping): it settles at
    # F / (m lam^2), no slower than its slowest pole p for the largest |z_dot|.
    pay = load_scenario(scenario_file('payload'))
    with_payload = dict(scenario, **{k: pay[k] for k in (
        'payload_force', 'payload_pickup_time', 'payload_drop_time')})
    t, e0, _ = fly(scenario, 'none')
    _, e1, _ = fly(with_payload, 'none')
    m, lam, c = scenario['mass'], scenario['lambda'], scenario['drag_coefficient']
    shift = pay['payload_force'] / (m * lam ** 2)
    z_dot_max = 2 * math.pi * scenario['trajectory_amplitude'] / scenario['trajectory_period']
    b = 2 * lam + 2 * c * 1.1 * z_dot_max / m  # 10 %: the error's own velocity
    p = (b - math.sqrt(b * b - 4 * lam ** 2)) / 2
    t_on, t_off = pay['payload_pickup_time'], pay['payload_drop_time']
    carried = (t > t_on + 5.0) & (t < t_off)
    dropped = t > t_off + 5.0
    assert carried.any() and dropped.any()
    delta = e1 - e0
    assert np.all(np.abs(delta[carried] - shift) <= shift * np.exp(-p * (t[carried] - t_on)))
    assert np.all(np.abs(delta[dropped]) <= shift * np.exp(-p * (t[dropped] - t_off)))
    assert_allclose(delta[carried][-1], shift, rtol=0.02)  # it did get there


def test_waves_are_filtered_by_the_error_dynamics(scenario):
    # No drag, no noise: e'' + 2 lam e' + lam^2 e = A sin(w t) / m, whose steady
    # response has amplitude A / (m (lam^2 + w^2)).
    w_s = load_scenario(scenario_file('waves'))
    a, w = w_s['wave_force_amplitude'], 2 * math.pi / w_s['wave_period']
    v = quiet(scenario, drag_coefficient=0.0, initial_depth=0.0, wave_force_amplitude=a,
              wave_period=w_s['wave_period'], duration=40.0)
    t, e, _ = fly(v, 'none')
    late = t > 20.0  # the transient e^(-lam t) (1 + lam t) is below 1e-7 of it
    amplitude = a / (v['mass'] * (v['lambda'] ** 2 + w ** 2))
    assert_allclose(np.max(np.abs(e[late])), amplitude, rtol=1.5 * w / v['control_rate'] + 1e-3)


def test_thrusters_saturate_then_lag_with_their_time_constant(scenario):
    th = load_scenario(scenario_file('thrusters'))
    p = plant.PlantParams.from_values(th)
    pl = plant.Plant(p, 0.0, 0.0, 0.002, 0)
    applied = [pl.step(1e4) for _ in range(500)]  # far beyond the limit, for 1 s
    n = np.arange(1, 501)
    # The exact step response of the first-order lag, sampled per step.
    assert_allclose(applied, p.thrust_limit * (1 - np.exp(-n * 0.002 / p.thruster_time_constant)),
                    rtol=1e-12)
    assert max(applied) <= p.thrust_limit


def test_pressure_sensor_filter_is_unbiased_on_a_parabola():
    # A critically damped g-h-k filter tracks a constant acceleration without
    # steady-state error: on noise-free readings of z = a t^2 / 2 it converges
    # to (z, a t, a).
    v = dict(load_scenario(scenario_file('pressure_sensor')), depth_sensor_noise=0.0)
    sensor = sensors.DepthSensor(v, 0)
    a, dt = 0.3, 1.0 / v['plant_rate']
    for j in range(0, 5001):
        t = j * dt
        reported = sensor.read(j, 0.5 * a * t * t, a * t, -1.0)
    assert_allclose(sensor.estimate, (0.5 * a * t * t, a * t, a), rtol=1e-9)
    # What the vehicle reports: the filter's z and z_dot, the IMU's z_ddot.
    assert reported == (sensor.estimate[0], sensor.estimate[1], -1.0)
    assert sensor.every == 10  # 50 Hz readings of a 500 Hz plant


def test_pressure_sensor_noise_is_the_stated_noise():
    v = load_scenario(scenario_file('pressure_sensor'))
    sensor = sensors.DepthSensor(dict(v, depth_filter_theta=1e-12), np.arange(2000))
    # theta -> 0: g = 1, the filter passes the reading: its noise is the sensor's.
    readings = np.array([sensor.read(j * sensor.every, 0.0, 0.0, 0.0)[0] for j in range(50)])
    assert_allclose(readings.std(), v['depth_sensor_noise'], rtol=0.02)  # 1e5 samples: ~0.3 %


def test_setpoint_steps_follow_the_reference_model():
    v = load_scenario(scenario_file('setpoint_steps'))
    tp = trajectory.TrajectoryParams.from_values(v)
    w = tp.bandwidth
    for t in np.linspace(0.05, 39.95, 97):
        r = trajectory.reference(float(t), tp)
        target = [d for ti, d in zip(tp.setpoint_times, tp.setpoint_depths) if ti <= t][-1]
        # z_d'' = w^2 (r - z_d) - 2 w z_d' of the critically damped model.
        assert r.z_ddot == pytest.approx(w * w * (target - r.z) - 2 * w * r.z_dot, abs=1e-12)
    end = trajectory.reference(1e3, tp)
    assert_allclose(end, (tp.setpoint_depths[-1], 0.0, 0.0), atol=1e-12)
    assert tp.events() == (0.0, 15.0, 28.0)


def test_every_controller_is_a_known_law_with_a_known_estimator(scenario):
    from rov_depth_control.core.estimators import ESTIMATORS
    for name, (law_name, estimator) in controllers.BUILTIN_CONTROLLERS.items():
        assert law_name in law.LAWS and estimator in ESTIMATORS, name
        v = controllers.configure(scenario, name)
        assert controllers.name_of(v) == name
    with pytest.raises(ValueError, match="unknown controller 'lqr'"):
        controllers.configure(scenario, 'lqr')
    with pytest.raises(ValueError, match="unknown law 'lqr'"):
        law.make_law(dict(scenario, law='lqr'))


@pytest.mark.parametrize('over,message', [
    ({'setpoint_times': [0.0, 5.0], 'setpoint_depths': [1.0]}, 'one depth per time'),
    ({'setpoint_times': [5.0, 1.0], 'setpoint_depths': [1.0, 2.0]}, 'increasing'),
    ({'depth_sensor_rate': 30.0}, 'must divide plant_rate'),
    ({'payload_pickup_time': 9.0, 'payload_drop_time': 1.0}, 'payload_drop_time'),
    ({'plant_mass_scale': 0.0}, "'plant_mass_scale' = 0.0 is out of range"),
])
def test_inconsistent_scenarios_are_refused(over, message):
    with pytest.raises(ParameterError, match=message):
        load_scenario(None, over)


def test_batch_equals_single_runs_in_every_scenario():
    # The core's one-source promise, on every scenario and controller: a batch
    # of seeds is its single runs, bit for bit.
    for name in ('payload', 'waves', 'model_mismatch', 'thrusters', 'pressure_sensor',
                 'setpoint_steps', 'realistic'):
        v = dict(load_scenario(scenario_file(name)), duration=1.0)
        for c in controllers.BUILTIN_CONTROLLERS:
            batch = simulation.simulate(v, c, seeds=np.array([3, 4]))
            for i, seed in enumerate((3, 4)):
                single = simulation.simulate(dict(v, seed=seed), c)
                for f in ('z', 'z_dot', 'u', 'd_hat', 'd'):
                    assert np.array_equal(getattr(batch, f)[:, i], getattr(single, f)), (
                        name, c, f)


def test_the_sliding_modes_switching_gain_sets_its_steady_error(scenario):
    # sigma -> F phi / K at a fixed layer phi: doubling K halves the error it keeps.
    v = quiet(scenario, external_force=-1.962, duration=30.0)
    e1 = fly(v, 'sliding_mode')[1][-1]
    e2 = fly(dict(v, smc_gain=2 * v['smc_gain']), 'sliding_mode')[1][-1]
    assert_allclose(e2, e1 / 2, rtol=1e-3)
