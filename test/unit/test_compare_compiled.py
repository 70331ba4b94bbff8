"""
The compiled engine (compare/compiled.py) against the numpy engine and the single run.

Bit for bit, no tolerance: the kernel performs the core's operations in the
core's order (correctly rounded IEEE-754 operations, no fused multiply-add,
exp from core.fpmath), so any difference is a defect of the kernel, on any CPU.
"""

import numpy as np
import pytest

from rov_depth_control.compare import compiled, engine
from rov_depth_control.compare.tasks import ChunkTask
from rov_depth_control.core import controllers, params
from rov_depth_control.core.simulation import simulate

SEEDS = (1, 2, 3)
# The controllers the kernel flies; the others fly on the numpy engine (run_chunk's fallback).
KERNEL = [c for c in controllers.BUILTIN_CONTROLLERS
          if compiled.supported(controllers.configure(params.load_scenario(), c))]


# Every scenario, the BlueROV2's signal path included (averaged conversions, latencies
# and the thrusters' curve, drawn per seed).
KERNEL_SCENARIOS = params.scenario_names()


def test_every_built_in_controller_flies_the_kernel():
    assert sorted(set(controllers.BUILTIN_CONTROLLERS) - set(KERNEL)) == []


def test_no_scenario_falls_back_to_the_numpy_engine():
    refused = [s for s in params.scenario_names()
               if not compiled.supported(params.load_scenario(params.scenario_file(s)))]
    assert refused == []


def _overrides(scenario: str):
    # 3 s, with every event the metrics score inside it: the payload's pickup and
    # drop, the pilot's setpoint steps.
    values = params.load_scenario(params.scenario_file(scenario))
    out = [('duration', 3.0)]
    if values['payload_force']:
        out += [('payload_pickup_time', 1.0), ('payload_drop_time', 2.0)]
    if values['trajectory'] == 'steps' and len(values['setpoint_times']) == 3:
        out += [('setpoint_times', (0.0, 1.0, 2.0))]
    return tuple(out)


def _flown(task: ChunkTask):
    """compiled.run_chunk's metrics and trace, from the kernel itself (no fallback)."""
    values = engine.chunk_values(task)
    assert compiled.supported(values), task
    metrics, trace, steps = compiled.fly(values, np.asarray(task.seeds), task.trace)
    assert metrics is not None, f'{task.controller}: the kernel gave up (the numpy fallback)'
    return metrics, trace, steps


@pytest.mark.parametrize('scenario', KERNEL_SCENARIOS)
def test_compiled_chunks_equal_the_numpy_engine_in_every_cell(scenario):
    for c in KERNEL:
        task = ChunkTask(scenario, c, SEEDS, True, _overrides(scenario))
        a = engine.run_chunk(task)
        metrics, trace, steps = _flown(task)
        assert a.steps == steps
        for m in a.metrics:
            assert np.array_equal(a.metrics[m], metrics[m], equal_nan=True), (c, m)
        for f in a.trace:
            assert np.array_equal(a.trace[f], trace[f]), (c, f)


@pytest.mark.parametrize('scenario', ['paper', 'realistic', 'uncertain_vehicle'])
@pytest.mark.parametrize('controller', list(controllers.BUILTIN_CONTROLLERS))
def test_compiled_trace_is_the_single_run_of_its_first_seed(scenario, controller):
    # The single run on floats is the path of rov-depth simulate and of the nodes.
    task = ChunkTask(scenario, controller, (5, 6), True, (('duration', 2.0),))
    values = dict(engine.chunk_values(task), seed=5)
    res = simulate(values)
    # The path compare takes: the kernel, or the numpy engine's fallback.
    trace = _flown(task)[1] if controller in KERNEL else compiled.run_chunk(task).trace
    assert np.array_equal(trace['u'], res.u)
    assert np.array_equal(trace['d_hat'], res.d_hat)
    assert np.array_equal(trace['z_d'], res.z_d)


def test_a_chunk_is_the_same_whatever_its_other_seeds_and_blocks(monkeypatch):
    task = ChunkTask('realistic', 'rbf_pinv', (7, 8, 9), False, (('duration', 3.0),))
    whole = _flown(task)[0]
    # Blocks of 37 ticks end inside the pseudoinverse's window of 20 (its running
    # sums carry over from one block to the next).
    monkeypatch.setattr(compiled, 'BLOCK_TICKS', 37)
    parts = [_flown(task._replace(seeds=(s,)))[0] for s in task.seeds]
    for m in whole:
        joined = np.concatenate([p[m] for p in parts])
        assert np.array_equal(whole[m], joined, equal_nan=True), m


@pytest.mark.parametrize('controller', ['rbf_gd', 'rbf_pinv'])
def test_the_rbf_cells_in_groups_of_seeds_equal_the_numpy_engine(controller):
    # 19 seeds: three groups of lanes.WIDTH = 8 (the whole step in registers), the
    # last padded. 1.5 s at 200 Hz is 15 wraps of the pseudoinverse's window of 20.
    _assert_groups_equal(ChunkTask('realistic', controller, tuple(range(1, 20)), True,
                                   (('duration', 1.5),)))


def _assert_groups_equal(task: ChunkTask) -> None:
    """Assert the kernel's metrics and d_hat equal the numpy engine's, d_hat not all 0."""
    a = engine.run_chunk(task)
    metrics, trace, _ = _flown(task)
    for m in a.metrics:
        assert np.array_equal(a.metrics[m], metrics[m], equal_nan=True), m
    assert np.array_equal(a.trace['d_hat'], trace['d_hat'])
    assert np.any(trace['d_hat'] != 0.0)


@pytest.mark.parametrize('controller', ['rbf_gd', 'rbf_pinv'])
def test_a_network_larger_than_the_vector_code_flies_the_numpy_engine(controller):
    from rov_depth_control.compare import lanes
    centers = tuple(np.linspace(-1.5, 1.5, lanes.MAX_UNKNOWNS + 1))
    task = ChunkTask('realistic', controller, (1, 2), True,
                     (('duration', 0.5), ('rbf_centers', centers)))
    assert not compiled.supported(engine.chunk_values(task))
    out = compiled.run_chunk(task)
    assert np.array_equal(out.trace['d_hat'], engine.run_chunk(task).trace['d_hat'])
    assert np.any(out.trace['d_hat'] != 0.0)


@pytest.mark.parametrize('overrides', [
    # The filter on both (its first sample unfiltered), the delay line's longest length.
    (('indi_filter_cutoff', 5.0), ('indi_delay', 0.1), ('measurement_delay', 0.1)),
    # Applied thrust (no thrusters' model), no delay: the paper's target, filtered.
    (('indi_filter_cutoff', 20.0), ('estimator_thrust', 'applied'), ('indi_delay', 0.0)),
])
def test_indi_in_groups_of_seeds_equals_the_numpy_engine(overrides):
    from rov_depth_control.compare import lanes
    assert lanes.MAX_LENGTH == round(0.1 * 200.0)  # the first case is the longest emitted
    _assert_groups_equal(ChunkTask('realistic', 'indi', tuple(range(1, 12)), True,
                                   (('duration', 1.5), *overrides)))


def test_an_indi_delay_longer_than_the_vector_code_flies_the_numpy_engine():
    from rov_depth_control.compare import lanes
    delay = (lanes.MAX_LENGTH + 2) / 200.0  # whole plant periods (500 Hz) too
    task = ChunkTask('realistic', 'indi', (1, 2), True,
                     (('duration', 0.5), ('indi_delay', delay), ('measurement_delay', delay)))
    assert not compiled.supported(engine.chunk_values(task))
    out = compiled.run_chunk(task)
    assert np.array_equal(out.trace['d_hat'], engine.run_chunk(task).trace['d_hat'])
    assert np.any(out.trace['d_hat'] != 0.0)


@pytest.mark.filterwarnings('ignore:overflow:RuntimeWarning',
                            'ignore:invalid value:RuntimeWarning')
@pytest.mark.parametrize('controller', ['perceptron', 'rbf_gd', 'rbf_pinv'])
def test_samples_that_are_not_finite_are_rejected_as_the_numpy_engine_rejects_them(controller):
    # A vehicle of 1e-300 kg: z_ddot overflows at once, every sample is rejected
    # (trained on as a zero sample, d_hat 0) and the metrics are NaN.
    task = ChunkTask('paper', controller, tuple(range(1, 12)), True,
                     (('duration', 0.5), ('mass', 1e-300)))
    a = engine.run_chunk(task)
    metrics, trace, _ = _flown(task)
    assert np.isnan(a.metrics['u_mse']).all()
    for m in a.metrics:
        assert np.array_equal(a.metrics[m], metrics[m], equal_nan=True), m
    assert np.array_equal(a.trace['d_hat'], trace['d_hat'])


def test_a_failed_solve_falls_back_to_the_numpy_engine(monkeypatch):
    # A non-finite Cholesky solution needs the numpy engine's minimum-norm fallback.
    task = ChunkTask('paper', 'rbf_pinv', (1, 2), False, (('duration', 0.5),))
    monkeypatch.setattr(compiled, 'fly', lambda *a: (None, None, 0))
    calls = []
    run = engine.run_chunk
    monkeypatch.setattr(engine, 'run_chunk', lambda t: calls.append(t) or run(t))
    out = compiled.run_chunk(task)
    assert calls == [task]
    assert np.array_equal(out.metrics['u_mse'], run(task).metrics['u_mse'])


def test_the_kernels_cache_is_named_by_the_sources_not_by_where_they_are(tmp_path):
    # numba's own locator names the cache by the file's directory: a fresh clone would
    # compile again. Ours: NUMBA_CACHE_DIR/<hash of the sources>, for this package only.
    import os
    from numba.core import config
    from rov_depth_control.compare import jit, kernels
    kernels.fly_block  # noqa: B018 (compiled or loaded on first use; the locator is set)
    expected = os.path.join(config.CACHE_DIR, jit._sources_digest())
    locator = kernels.fly_block._cache._impl._locator  # numba's (pinned) cache internals
    assert isinstance(locator, jit.SourcesLocator)
    assert locator.get_cache_path() == expected
    elsewhere = tmp_path / 'kernels.py'  # the same function's file in another directory
    elsewhere.write_text('')
    assert jit.SourcesLocator(kernels.fly_block.py_func, str(elsewhere)).get_cache_path() == \
        expected
    # A file outside the package is left to numba's own locators.
    assert jit.SourcesLocator.from_function(kernels.fly_block.py_func, str(elsewhere)) is None
