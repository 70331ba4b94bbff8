"""
Realistic sensing and actuation (core/sensors.py, core/plant.py) against analytic properties.

Every run here is noise-free with a constant reference z_d = 0 unless said
otherwise, so the error obeys a linear ODE whose steady state or bound is
known in closed form.
"""

import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import plant, sensors, simulation
from rov_depth_control.core.params import load_scenario, ParameterError, scenario_file

BIAS = 0.05  # [m/s^2], 5 mg


def quiet(scenario, **over):
    return dict(scenario, noise_std=0.0, trajectory_amplitude=0.0, **over)


def final_error(values, controller):
    r = simulation.simulate(values, controller)
    j = r.t_ns // r.plant_t_ns[1]
    return r, r.z[j] - r.z_d


@pytest.mark.parametrize('controller, rtol', [
    # f = u - m (z_ddot + b) = d - m b: every estimator of f settles at d_hat = d - m b,
    # and Eq. 4 leaves e'' + 2 lam e' + lam^2 e = -b: e -> -b / lam^2. After 40 s the
    # transient is below 1e-14 of it. rbf_pinv: its regularization phi G_c against
    # 20 rows of G^T G biases the fit by about phi / 20 = 5e-5 relative.
    # The perceptron and rbf_gd stop training once the residual is within
    # sqrt(2 threshold): d_hat keeps up to that much of f, in each run.
    ('perceptron', 1e-9), ('rbf_gd', 1e-9), ('indi', 1e-9), ('indi_naive', 1e-9),
    ('disturbance_observer', 1e-9), ('rbf_pinv', 2e-4),
])
def test_an_accelerometer_bias_shifts_every_estimator_of_u_minus_m_z_ddot(
        scenario, controller, rtol):
    v = quiet(scenario, duration=40.0, accelerometer_bias=BIAS)
    _, e = final_error(v, controller)
    _, e0 = final_error(dict(v, accelerometer_bias=0.0), controller)
    stop = 0.0
    if controller in ('perceptron', 'rbf_gd'):
        stop = 2 * np.sqrt(2 * v['train_threshold']) / (v['mass'] * v['lambda'] ** 2)
    assert_allclose(e[-1] - e0[-1], -BIAS / v['lambda'] ** 2, rtol=rtol, atol=stop)


@pytest.mark.parametrize('controller', ['pid', 'sliding_mode', 'exact_model', 'none'])
def test_an_accelerometer_bias_leaves_laws_without_z_ddot_unaffected(scenario, controller):
    # They never read z_ddot: the same run bit for bit, with the paper's noise.
    a = simulation.simulate(dict(scenario, duration=10.0, accelerometer_bias=BIAS), controller)
    b = simulation.simulate(dict(scenario, duration=10.0), controller)
    assert np.array_equal(a.u, b.u)


def test_an_accelerometer_bias_shifts_ardusub_equal_by_three_b_over_lambda_squared(scenario):
    # Its acceleration loop holds the measured a + b at a_t: in steady state a = 0,
    # so a_t = b = kv kp (-e), e = -b / (kv kp) = -3 b / lam^2 with the defaults.
    v = quiet(scenario, duration=40.0, accelerometer_bias=BIAS)
    _, e = final_error(v, 'ardusub_equal')
    assert_allclose(e[-1], -BIAS / (v['psc_velz_p'] * v['psc_posz_p']), rtol=1e-9)
    assert_allclose(e[-1], -3 * BIAS / v['lambda'] ** 2, rtol=1e-12)


def test_accelerometer_noise_is_its_own_white_stream(scenario):
    v = dict(scenario, accelerometer_noise=0.01)
    sensor = sensors.DepthSensor(v, np.arange(2000))
    got = np.array([sensor.read(j, 0.0, 0.0, 0.0)[2] for j in range(50)])
    # 1e5 samples: the std within 3 of its relative standard error 1/sqrt(2 n) = 0.2 %.
    assert_allclose(got.std(), 0.01, rtol=0.007)
    # Uncorrelated from one sample to the next, and independent of the plant's stream.
    assert abs(np.mean(got[1:] * got[:-1])) < 3 * 0.01 ** 2 / np.sqrt(got[1:].size)
    plant_noise = plant.NoiseSource(np.arange(2000), 0.01)
    first = plant_noise.next()
    assert abs(np.mean(first * got[0])) < 3 * 0.01 ** 2 / np.sqrt(2000)


class TrueDepth:
    """Observer of closed_loop keeping the plant's true depth (not the reported one)."""

    def __init__(self):
        self.z, self.z_d = {}, []

    def sample(self, j, pl, reported):
        self.z[j] = pl.z

    def tick(self, k, ref, u, d_hat):
        self.z_d.append(ref.z)


def true_error(values, controller):
    from rov_depth_control.core import controllers
    obs = TrueDepth()
    simulation.closed_loop(controllers.configure(values, controller), None, obs)
    grid = simulation.Grid(values)
    j = [(k * grid.t_c) // grid.t_p for k in range(grid.n_ticks)]
    return np.array([obs.z[i] for i in j]) - np.array(obs.z_d)


@pytest.mark.parametrize('controller', ['none', 'exact_model'])
def test_a_quantized_depth_keeps_the_error_within_half_a_step_of_the_unquantized_run(
        scenario, controller):
    # The controller sees z_q = z + n, |n| <= q/2. Eq. 4 with a d_hat blind to z
    # (none; exact_model uses z_dot only) makes the difference of the two runs'
    # errors obey D'' + (2 lam + b(t)) D' + lam^2 D = -lam^2 n, b >= 0 the drag's
    # linearization: an impulse response h >= 0 with integral 1/lam^2, so
    # |D| <= lam^2 (q/2) / lam^2 = q/2; the sampling adds ~1.5 lam Tc of it.
    q = 0.002
    v = dict(scenario, noise_std=0.0, duration=40.0)
    e = true_error(v, controller)
    e_q = true_error(dict(v, depth_sensor_resolution=q), controller)
    assert np.all(np.abs(e_q) <= np.abs(e) + q / 2 * (1 + 1.5 * v['lambda'] / v['control_rate']))
    # The quantization did act (the loop averages its fast-changing error: the
    # runs differ by far less than the bound).
    assert np.abs(e_q - e).max() > 1e-6


def test_the_quantizer_rounds_to_the_nearest_step():
    z = np.array([0.0, 0.0014, 0.0016, -0.0014, -0.0016, 1.2344])
    got = sensors.quantize(z, 0.001)
    assert_allclose(got, [0.0, 0.001, 0.002, -0.001, -0.002, 1.234], atol=1e-15)
    assert all(sensors.quantize(float(x), 0.001) == g for x, g in zip(z, got))


@pytest.mark.parametrize('delay_steps', [1, 10])
@pytest.mark.parametrize('name', ['paper', 'pressure_sensor'])
def test_a_delay_of_d_steps_shifts_the_sensor_stream_by_d_samples(name, delay_steps):
    v = dict(load_scenario(scenario_file(name)), accelerometer_noise=0.01,
             depth_sensor_resolution=0.001)
    dt = 1.0 / v['plant_rate']
    late = sensors.DepthSensor(dict(v, measurement_delay=delay_steps * dt), 7)
    now = sensors.DepthSensor(dict(v, measurement_delay=0.0), 7)
    true = [(0.3 * np.sin(0.01 * j), 0.003 * np.cos(0.01 * j), -3e-5 * np.sin(0.01 * j))
            for j in range(600)]
    a = np.array([late.read(j, *x) for j, x in enumerate(true)])
    b = np.array([now.read(j, *x) for j, x in enumerate(true)])
    assert np.array_equal(a[delay_steps:], b[:-delay_steps])
    assert np.array_equal(a[:delay_steps], np.repeat(b[:1], delay_steps, axis=0))


def test_the_dead_zone_is_the_exact_shifted_command(scenario):
    p = plant.PlantParams.from_values(dict(scenario, thruster_deadband=6.25, thrust_limit=80.0))
    u = np.array([-100.0, -10.0, -6.25, -3.0, 0.0, 3.0, 6.25, 10.0, 100.0])
    want = np.clip(np.sign(u) * np.maximum(np.abs(u) - 6.25, 0.0), -80.0, 80.0)
    pl = plant.Plant(p, 0.0, 0.0, 0.002, np.arange(u.size))
    assert np.array_equal(pl.step(u), want)
    for x, w in zip(u, want):  # one vehicle: the same numbers
        assert plant.Plant(p, 0.0, 0.0, 0.002, 0).step(float(x)) == w


@pytest.mark.parametrize('tau', [0.0, 0.05])
def test_the_rate_limit_ramps_the_thrust_then_the_lag_takes_over(scenario, tau):
    # A step to U: the lag's step a (U - u) is limited to r dt, so u ramps at r
    # while a (U - u) > r dt, then approaches U as the lag's exact response.
    r, dt, big = 1000.0, 0.002, 90.0
    p = plant.PlantParams.from_values(dict(scenario, thruster_rate_limit=r,
                                           thruster_time_constant=tau))
    pl = plant.Plant(p, 0.0, 0.0, dt, 0)
    got = np.array([pl.step(big) for _ in range(300)])
    a = plant.thruster_gain(p, dt)
    want, u = [], 0.0
    for _ in range(300):  # the rule, by hand
        step = a * (big - u)
        u = u + min(step, r * dt)
        want.append(u)
    assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    n_ramp = np.flatnonzero(np.diff(got) < r * dt * (1 - 1e-9))[0]
    assert_allclose(got[:n_ramp + 1], r * dt * np.arange(1, n_ramp + 2), rtol=1e-12)
    if tau == 0.0:  # no lag: exactly U once reached
        assert got[-1] == big and n_ramp == int(big / (r * dt)) - 1
    else:  # the ramp ends where a (U - u) = r dt
        assert abs(a * (big - got[n_ramp]) - r * dt) <= a * r * dt


def test_commanded_and_applied_thrust_are_the_same_with_ideal_thrusters(scenario):
    a = simulation.simulate(dict(scenario, duration=5.0), 'perceptron')
    b = simulation.simulate(dict(scenario, duration=5.0, estimator_thrust='commanded'),
                            'perceptron')
    assert np.array_equal(a.d_hat, b.d_hat)


def test_commanded_thrust_is_what_the_estimator_sees_with_real_thrusters(scenario):
    # The naive target's d_hat is its target: with the commanded thrust, d_hat_k =
    # u_cmd(step before sample j) - m z_ddot_j, with u_cmd the tick's own u.
    v = load_scenario(scenario_file('thrusters'),
                      {'duration': 2.0, 'estimator_thrust': 'commanded'})
    r = simulation.simulate(v, 'indi_naive')
    t_p, t_c = r.plant_t_ns[1], r.t_ns[1]
    j = r.t_ns // t_p
    k_cmd = ((j - 1) * t_p) // t_c
    d = r.u[k_cmd] - v['mass'] * r.z_ddot[j]
    assert_allclose(r.d_hat[1:], d[1:], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize('over, message', [
    ({'measurement_delay': 0.003}, 'multiple of the plant period'),
    ({'accelerometer_noise': -0.1}, "'accelerometer_noise' = -0.1 is out of range"),
    ({'depth_sensor_resolution': -1.0}, "'depth_sensor_resolution' = -1.0 is out of range"),
    ({'thruster_deadband': -1.0}, "'thruster_deadband' = -1.0 is out of range"),
    ({'thruster_rate_limit': -5.0}, "'thruster_rate_limit' = -5.0 is out of range"),
    ({'estimator_thrust': 'measured'}, "'estimator_thrust' = 'measured' is not one of"),
    ({'pilot_speed_up': 0.0}, "'pilot_speed_up' = 0.0 is out of range"),
    ({'indi_delay': 0.012}, 'indi_delay 0.012 s must be a multiple of the control period'),
    ({'indi_filter_cutoff': -1.0}, "'indi_filter_cutoff' = -1.0 is out of range"),
    ({'ardusub_nav_time_constant': 0.0}, "'ardusub_nav_time_constant' = 0.0 is out of range"),
    ({'ardusub_accz_filt_hz': -5.0}, "'ardusub_accz_filt_hz' = -5.0 is out of range"),
    ({'ardusub_posz_p': 'x'}, "'ardusub_posz_p' = 'x' is not a number"),
    ({'accelerometer_bias': 'x'}, "'accelerometer_bias' = 'x' is not a number"),
    ({'depth_sensor_delay': 0.001}, 'depth_sensor_delay 0.001 s must be a multiple'),
    ({'command_delay': -0.02}, "'command_delay' = -0.02 is out of range"),
    ({'thruster_reverse_ratio': 0.0}, "'thruster_reverse_ratio' = 0.0 is out of range"),
    ({'thruster_curve': 1.5}, "'thruster_curve' = 1.5 is out of range"),
    ({'depth_sensor_rate': 50.0, 'depth_sensor_conversions': 3},
     'depth_sensor_conversions 3 must divide the 10 plant samples per depth reading'),
    ({'command_delay_spread': 0.01}, "lets 'command_delay' reach -0.01"),
])
def test_bad_values_of_the_new_parameters_are_refused(over, message):
    with pytest.raises(ParameterError, match=message):
        load_scenario(None, over)


@pytest.mark.parametrize('line, message', [
    ('measurement_delay: 0.003', 'multiple of the plant period'),
    ('thruster_reverse_ratio: 1.2', "'thruster_reverse_ratio' = 1.2 is out of range"),
    ("estimator_thrust: 'measured'", "'estimator_thrust' = 'measured' is not one of"),
])
def test_a_bad_value_in_a_params_file_is_one_line_and_exit_2(tmp_path, line, message):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(f'/**:\n  ros__parameters:\n    {line}\n')
    r = subprocess.run([sys.executable, '-m', 'rov_depth_control.cli', 'simulate', '--out',
                        str(tmp_path / 'out'), '--params-file', str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
