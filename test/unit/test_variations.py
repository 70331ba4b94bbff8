"""Per-seed vehicles (core/variations.py): a function of the seed, alike for every controller."""

import numpy as np
from numpy.testing import assert_allclose
import pytest

from rov_depth_control.compare import engine
from rov_depth_control.compare.tasks import ChunkTask
from rov_depth_control.core import params, simulation, variations

SPREAD = {'plant_mass_scale_spread': 0.2, 'plant_drag_scale_spread': 0.3,
          'external_force_spread': 2.0}


def _values(**extra):
    return params.load_scenario(None, {**SPREAD, 'duration': 0.1, **extra})


class _Vehicles:
    """Observer keeping the plant's parameters the loop flies (at its first sample)."""

    def __init__(self):
        self.params = None

    def sample(self, j, pl, reported):
        if j == 0:
            self.params = pl.params

    def tick(self, k, ref, u, d_hat):
        pass


def test_the_draws_are_a_pure_function_of_the_seed():
    seeds = np.arange(10, 16)
    whole = variations.unit_draws(seeds)
    parts = np.concatenate([variations.unit_draws(seeds[:2]), variations.unit_draws(seeds[2:])],
                           axis=1)
    assert np.array_equal(whole, parts)
    for i, s in enumerate(seeds):
        assert np.array_equal(whole[:, i], variations.unit_draws(int(s)))
    assert np.all((whole >= -1.0) & (whole < 1.0))
    # Two seeds do not fly the same vehicle.
    assert len({tuple(c) for c in whole.T}) == len(seeds)


@pytest.mark.parametrize('name', sorted(n[:-len('_spread')] for n in SPREAD))
def test_a_seed_flies_its_draw_within_the_spread(name):
    values = _values()
    seeds = np.arange(1, 201)
    drawn = variations.vehicle(values, seeds)[name]
    s = values[variations.spread_name(name)]
    assert np.all(np.abs(drawn - values[name]) <= s)
    # 200 uniform draws cover the box: the extremes are near its ends.
    assert drawn.max() - drawn.min() > 1.9 * s
    single = variations.vehicle(values, 7)[name]
    assert isinstance(single, float) and single == drawn[6]


def test_every_controller_meets_the_same_vehicle_on_the_same_seed():
    values = _values()
    seeds = np.array([3, 4, 5, 6])
    flown = {}
    for c in ('none', 'pid', 'sliding_mode', 'perceptron'):
        obs = _Vehicles()
        simulation.closed_loop(simulation.controllers.configure(values, c), seeds, obs)
        flown[c] = obs.params
    first = flown['none']
    for c, p in flown.items():
        for f in ('mass', 'drag_coefficient', 'external_force'):
            assert np.array_equal(getattr(p, f), getattr(first, f)), (c, f)
    # Chunked differently: the same vehicle per seed.
    obs = _Vehicles()
    simulation.closed_loop(simulation.controllers.configure(values, 'none'), seeds[2:], obs)
    assert np.array_equal(obs.params.mass, first.mass[2:])
    assert_allclose(first.mass, values['mass'] * variations.vehicle(values, seeds)[
        'plant_mass_scale'], rtol=1e-15)


def test_the_drawn_force_gives_conventional_fl_its_offset():
    # Holding z_d = 0 with no noise, conventional FL settles at e = F/(m lambda^2)
    # with the seed's F (the nominal m of the law; the plant's mass only shapes
    # the transient, which after 40/lambda is below 1e-15 of the offset).
    values = _values(duration=40.0, noise_std=0.0, trajectory_amplitude=0.0,
                     initial_depth=0.0, external_force=1.0)
    seeds = np.arange(1, 6)
    r = simulation.simulate(values, 'none', seeds=seeds)
    force = variations.vehicle(values, seeds)['external_force']
    offset = force / (values['mass'] * values['lambda'] ** 2)
    assert_allclose(r.z[-1], offset, rtol=1e-9)
    assert np.ptp(offset) > 0.01  # the seeds differ by more than the tolerance


def test_a_chunk_flies_the_seeds_vehicles_however_chunked(tmp_path):
    path = tmp_path / 'spread.yaml'
    path.write_text('/**:\n  ros__parameters:\n' + ''.join(
        f'    {k}: {v}\n' for k, v in SPREAD.items()))
    over = (('duration', 11.0),)
    whole = engine.run_chunk(ChunkTask(str(path), 'pid', (1, 2, 3, 4), False, over))
    parts = [engine.run_chunk(ChunkTask(str(path), 'pid', s, False, over))
             for s in ((3, 4), (1, 2))]
    nominal = engine.run_chunk(ChunkTask('paper', 'pid', (1, 2, 3, 4), False, over))
    for m, x in whole.metrics.items():
        assert np.array_equal(x, np.concatenate([parts[1].metrics[m], parts[0].metrics[m]]),
                              equal_nan=True), m
    assert not np.array_equal(whole.metrics['u_mse'], nominal.metrics['u_mse'])


@pytest.mark.parametrize('spread,expect', [
    ({'plant_mass_scale_spread': 1.0}, "'plant_mass_scale_spread' = 1.0 lets 'plant_mass_scale' "
                                       'reach 0.0, out of range'),
    ({'plant_drag_scale_spread': -0.1}, "'plant_drag_scale_spread' = -0.1 is out of range"),
    ({'measurement_delay_spread': 0.01}, "'measurement_delay_spread' = 0.01 lets "
                                         "'measurement_delay' reach -0.01, out of range"),
    ({'thruster_reverse_ratio_spread': 0.1}, "lets 'thruster_reverse_ratio' reach 1.1"),
])
def test_a_spread_beyond_the_range_is_refused(spread, expect):
    with pytest.raises(params.ParameterError, match=expect):
        params.load_scenario(None, spread)


@pytest.mark.parametrize('scenario', ['waves', 'payload'])
def test_a_spread_force_with_a_timed_force_flies_each_seed_as_its_single_run(scenario):
    # F_ext(t) = the seed's constant force + the scenario's payload or waves: the batch
    # must not add the timed part into the seeds' array of constants (it did, in place).
    values = params.load_scenario(params.scenario_file(scenario),
                                  {'external_force_spread': 2.0, 'duration': 2.0})
    if scenario == 'payload':
        values = dict(values, payload_pickup_time=0.5)
    seeds = np.array([3, 4])
    batch = simulation.simulate(values, 'none', seeds=seeds)
    for i, s in enumerate(seeds):
        single = simulation.simulate(dict(values, seed=int(s)), 'none')
        assert np.array_equal(batch.z[:, i], single.z)
