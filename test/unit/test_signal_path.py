"""
A BlueROV2's signal path (core/sensors.py, core/plant.py): each term against what it must be.

Averaged conversions, the depth's own latency, the command's latency, the
thrusters' curve and asymmetry, and each of them drawn per seed
(core/variations.py): a batch flies every seed as its own single run does.
"""

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.core import plant, sensors, simulation, variations
from rov_depth_control.core.params import load_scenario, scenario_file

RATE = 500.0  # the default plant rate [Hz]


def follower(**over):
    """Return a depth sensor whose filter follows each reading (theta -> 0: g = 1)."""
    v = dict(load_scenario(), depth_sensor_rate=50.0, depth_filter_theta=1e-12, **over)
    return v


def test_a_reading_is_the_mean_of_its_conversions():
    # z_j = a j, no noise: the mean of the n conversions at j - (n-1) s, ..., j
    # (s = 10 / n samples apart) is a (j - (n-1) s / 2), the reading's half-window lag.
    a = 1e-3
    for n in (1, 2, 5, 10):
        v = follower(depth_sensor_conversions=n)
        s = 10 // n
        sensor = sensors.DepthSensor(v, 0)
        z = np.array([sensor.read(j, a * j, 0.0, 0.0)[0] for j in range(200)])
        readings = np.arange(10, 200, 10)
        assert_allclose(z[readings], a * (readings - (n - 1) * s / 2.0), rtol=1e-9, atol=1e-15)


def test_averaged_conversions_divide_the_noise_by_the_square_root_of_their_number():
    sigma, n = 0.005, 10
    v = follower(depth_sensor_conversions=n, depth_sensor_noise=sigma)
    sensor = sensors.DepthSensor(v, np.arange(4000))
    z = np.array([sensor.read(j, 0.0, 0.0, 0.0)[0] for j in range(60)])[10::10]
    # 2e4 readings: the std within 3 relative standard errors 1/sqrt(2 x 2e4) of sigma/sqrt(n).
    assert_allclose(z.std(), sigma / np.sqrt(n), rtol=3 / np.sqrt(2 * z.size))


def test_the_depth_is_late_by_its_own_delay_the_imu_by_the_common_one():
    d_m, d_z = 3, 7
    v = dict(load_scenario(scenario_file('pressure_sensor')), accelerometer_noise=0.01)
    late = sensors.DepthSensor(dict(v, measurement_delay=d_m / RATE,
                                    depth_sensor_delay=d_z / RATE), 7)
    now = sensors.DepthSensor(dict(v, measurement_delay=0.0), 7)
    true = [(0.3 * np.sin(0.01 * j), 0.003 * np.cos(0.01 * j), -3e-5 * np.sin(0.01 * j))
            for j in range(400)]
    a = np.array([late.read(j, *x) for j, x in enumerate(true)])
    b = np.array([now.read(j, *x) for j, x in enumerate(true)])
    assert np.array_equal(a[d_m + d_z:, :2], b[:-(d_m + d_z), :2])
    assert np.array_equal(a[d_m:, 2], b[:-d_m, 2])


def test_the_command_reaches_the_thrusters_its_delay_later():
    c = 6
    p = plant.PlantParams(50.0, 10.0, thrust_limit=100.0, command_delay=c / RATE)
    p0 = plant.PlantParams(50.0, 10.0, thrust_limit=100.0)
    late, now = plant.Plant(p, 0.0, 0.0, 1 / RATE, 0), plant.Plant(p0, 0.0, 0.0, 1 / RATE, 0)
    u = 40.0 * np.sin(0.05 * np.arange(300))
    got = [late.step(float(x)) for x in u]
    want = [now.step(float(x)) for x in np.concatenate([np.zeros(c), u[:-c]])]
    assert got == want and late.z == now.z


@pytest.mark.parametrize('q, r', [(0.0, 0.78), (0.43, 1.0), (0.43, 0.78)])
def test_the_thrust_curve(q, r):
    lim = 100.0
    u = np.array([-100.0, -50.0, 0.0, 25.0, 50.0, 100.0])
    x = np.abs(u) / lim
    want = np.sign(u) * lim * ((1 - q) * x + q * x * x) * np.where(u < 0, r, 1.0)
    assert_allclose(plant.thrust_curve(u, q, r, lim), want, rtol=1e-15)
    assert ([plant.thrust_curve(float(w), q, r, lim) for w in u]
            == list(plant.thrust_curve(u, q, r, lim)))
    # Full command both ways: the limit down, r times it up.
    assert plant.thrust_curve(100.0, q, r, lim) == lim
    assert plant.thrust_curve(-100.0, q, r, lim) == -r * lim


SPREADS = {'accelerometer_bias_spread': 0.03, 'measurement_delay_spread': 0.01,
           'depth_sensor_delay_spread': 0.02, 'command_delay_spread': 0.02,
           'thruster_reverse_ratio_spread': 0.1}


def test_each_seed_of_a_batch_flies_its_own_draw_as_its_single_run_does():
    base = load_scenario(scenario_file('hold_light'), {
        'duration': 3.0, 'measurement_delay': 0.02, 'depth_sensor_delay': 0.03,
        'command_delay': 0.03, 'thruster_reverse_ratio': 0.8, **SPREADS})
    seeds = np.array([3, 11, 12, 40])
    draws = variations.vehicle(base, seeds)
    # The draws differ per seed and stay within their boxes.
    for name in ('accelerometer_bias', 'measurement_delay', 'command_delay'):
        assert len(set(np.round(draws[name], 12))) == len(seeds)
        assert np.all(np.abs(draws[name] - base[name]) <= SPREADS[f'{name}_spread'])
    batch = simulation.simulate(base, 'ardusub', seeds=seeds)
    for i, s in enumerate(seeds):
        one = simulation.simulate(dict(base, seed=int(s)), 'ardusub')
        assert_allclose(batch.z[:, i], one.z, rtol=0, atol=1e-12)
        assert_allclose(batch.u[:, i], one.u, rtol=0, atol=1e-9)
