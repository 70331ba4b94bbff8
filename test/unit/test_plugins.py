"""Estimators and laws of other packages, by entry point: found, checked, flown, contained."""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import warnings

import numpy as np
import plugin_install
import pytest

from rov_depth_control import cli
from rov_depth_control.commands import compare as compare_command
from rov_depth_control.commands.common import controller_list
from rov_depth_control.compare.tasks import ChunkTask
from rov_depth_control.core import controllers, estimators, params, plugins
from rov_depth_control.core.params_file import read_params_file
from rov_depth_control.core.simulation import simulate

ROV_DEPTH = [str(Path(sys.executable).with_name('rov-depth'))]
FL = controllers.FL


@pytest.fixture(scope='module')
def example_dir(tmp_path_factory):
    return plugin_install.install_example(tmp_path_factory.mktemp('site') / 'lib')


@pytest.fixture(scope='module')
def faulty_dir(tmp_path_factory):
    return plugin_install.install_faulty(tmp_path_factory.mktemp('faulty'))


@pytest.fixture
def example(example_dir):
    with plugin_install.on_path(example_dir) as reg:
        yield reg


@pytest.fixture
def faulty(faulty_dir):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        with plugin_install.on_path(faulty_dir) as reg:
            yield reg, [str(w.message) for w in caught if w.category is plugins.PluginWarning]


def test_the_example_is_found_everywhere_a_built_in_is(example):
    plugin = example.estimators['lowpass_observer']
    assert plugin.distribution == 'distribution rov-lowpass-observer 0.1.0'
    assert 'lowpass_observer' in params.SPECS['estimator'].choices
    assert controllers.CONTROLLERS['lowpass_observer'] == (FL, 'lowpass_observer')
    assert controllers.TITLES['lowpass_observer'] == 'FL, low-pass observer (example plugin)'
    assert controller_list('none,lowpass_observer') == ['none', 'lowpass_observer']
    assert estimators.parameters('lowpass_observer') == (
        'weight_limit', 'control_rate', 'lowpass_cutoff', 'lowpass_order')
    assert {'lowpass_cutoff', 'lowpass_order'} <= set(estimators.all_parameters())
    # Its parameters: defaults from the plugin (config/default.yaml does not know them).
    values = params.defaults()
    assert (values['lowpass_cutoff'], values['lowpass_order']) == (20.0, 2)
    assert set(values) == set(params.SPECS)


def test_the_example_parameters_are_checked_as_built_in_ones(example, tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    estimator: lowpass_observer\n'
                 '    lowpass_order: 3\n')
    assert read_params_file(f) == {'estimator': 'lowpass_observer', 'lowpass_order': 3}
    with pytest.raises(params.ParameterError,
                       match=r"^parameter 'lowpass_order' = 9 is out of range \[1, 8\]$"):
        params.load_scenario(None, {'lowpass_order': 9})
    with pytest.raises(params.ParameterError, match=r"'lowpass_cutoff' = 0.0 is out of range"):
        params.validate('lowpass_cutoff', 0.0)


def test_unknown_names_are_refused_listing_the_installed_ones(example):
    with pytest.raises(ValueError, match=r"^unknown estimator 'kalman' \(known: none, .*"
                                         r'indi_naive, lowpass_observer\)$'):
        estimators.make_estimator('kalman', params.load_scenario())
    with pytest.raises(cli.UsageError, match=r"unknown controller 'kalman' .*lowpass_observer"):
        controller_list('kalman')
    with pytest.raises(params.ParameterError, match=r"'estimator' = 'kalman' is not one of "
                                                    r'none, .*, lowpass_observer$'):
        params.validate('estimator', 'kalman')


def test_without_the_plugin_only_the_built_ins_remain(example_dir):
    with plugin_install.on_path(example_dir):
        assert 'lowpass_observer' in controllers.CONTROLLERS
    assert list(controllers.CONTROLLERS) == list(controllers.BUILTIN_CONTROLLERS)
    assert params.SPECS is not None and 'lowpass_cutoff' not in params.SPECS
    assert set(params.defaults()) == set(params.BUILTIN_SPECS)


def test_order_one_flies_the_closed_loop_as_the_built_in_observer_bit_for_bit(example):
    # Its order 1 repeats disturbance_observer's operations: the whole run, batch too.
    values = params.load_scenario(None, {'duration': 2.0, 'lowpass_order': 1,
                                         'lowpass_cutoff': 20.0, 'observer_cutoff': 20.0})
    seeds = np.array([1, 2])
    ours = simulate(values, 'lowpass_observer', seeds=seeds)
    theirs = simulate(values, 'disturbance_observer', seeds=seeds)
    assert ours.kind == 'lowpass_observer'
    np.testing.assert_array_equal(ours.d_hat, theirs.d_hat)
    np.testing.assert_array_equal(ours.u, theirs.u)
    # Order 2 is another filter: a different estimate.
    second = simulate(dict(values, lowpass_order=2), 'lowpass_observer')
    assert not np.array_equal(second.d_hat, ours.d_hat[:, 0])


def test_simulate_and_compare_fly_the_installed_example(example_dir, tmp_path):
    env = plugin_install.env(example_dir)
    r = subprocess.run(ROV_DEPTH + ['simulate', '--out', str(tmp_path / 's'), '--duration', '2',
                                    '--controllers', 'none,lowpass_observer'],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    assert '| FL, low-pass observer (example plugin) |' in r.stdout
    out = tmp_path / 'c'
    r = subprocess.run(ROV_DEPTH + ['compare', '--out', str(out), '--scenarios', 'paper',
                                    '--controllers', 'lowpass_observer', '--reference', 'none',
                                    '--seeds', '2', '--duration', '2', '--workers', '1'],
                       capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stderr.splitlines() if x.startswith('lowpass_observer: '))
    # Its step is in the compiled subset (COMPILED): the kernels run it.
    assert line.startswith('lowpass_observer: compiled in 1 of 1 scenarios, ')
    assert line.endswith(" s per cell (estimator plugin 'lowpass_observer' (distribution "
                         'rov-lowpass-observer 0.1.0))')
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['meta']['plugins']['lowpass_observer']['compiled_cells'] == 1
    assert doc['stats']['paper']['lowpass_observer']['z_err_mse']['n'] == 2


_COMPILED_EQUALS_NUMPY = """
import numpy as np
from rov_depth_control.compare import compiled, engine
from rov_depth_control.compare.tasks import ChunkTask
for order in (1, 3):
    task = ChunkTask('realistic', 'lowpass_observer', tuple(range(1, 12)), True,
                     (('duration', 1.0), ('lowpass_order', order)))
    values = engine.chunk_values(task)
    assert compiled.supported(values)
    a = engine.run_chunk(task)
    metrics, trace, _ = compiled.fly(values, np.asarray(task.seeds), True)
    assert all(np.array_equal(a.metrics[m], metrics[m], equal_nan=True) for m in a.metrics)
    assert np.array_equal(a.trace['d_hat'], trace['d_hat'])
    assert np.any(trace['d_hat'] != 0.0)
print('equal')
"""


def test_the_example_flies_compiled_as_the_numpy_engine_flies_it_bit_for_bit(example_dir):
    # Its own step traced into the kernels' vector code: 11 seeds, two groups of 8.
    r = subprocess.run([sys.executable, '-c', _COMPILED_EQUALS_NUMPY], capture_output=True,
                       text=True, timeout=300, env=plugin_install.env(example_dir))
    assert r.returncode == 0 and r.stdout.strip() == 'equal', r.stdout + r.stderr


def test_the_example_passes_its_own_tests(example_dir):
    r = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
                        str(plugin_install.EXAMPLE / 'test')], capture_output=True, text=True,
                       timeout=120, env=plugin_install.env(example_dir),
                       cwd=plugin_install.EXAMPLE)
    assert r.returncode == 0, r.stdout + r.stderr
    assert ' passed' in r.stdout.splitlines()[-1]


def test_faulty_plugins_are_left_out_with_one_line_each(faulty):
    reg, warned = faulty
    dist = 'distribution rov-faulty-plugins 0.0.1'
    expected = {
        'perceptron': f"estimator plugin 'perceptron' ({dist}) is refused: perceptron is a "
                      'built-in name',
        'bad_default': f"estimator plugin 'bad_default' ({dist}): its default is refused: "
                       "parameter 'bad_gain' = -1.0 is out of range [0.0, 10.0]",
        'reads_unknown': f"estimator plugin 'reads_unknown' ({dist}) reads "
                         "'no_such_parameter', which is neither a scenario parameter nor one "
                         'of its NEW_PARAMETERS',
        'wrong_kind': f"estimator plugin 'wrong_kind' ({dist}): its class's kind is "
                      "'something_else', not 'wrong_kind'",
        'not_importable': f"estimator plugin 'not_importable' ({dist}) cannot be loaded from "
                          "'no_such_module:Estimator': ModuleNotFoundError: No module named "
                          "'no_such_module'",
        'not_a_class': f"estimator plugin 'not_a_class' ({dist}): 'faulty_plugins:math' is "
                       'not a subclass of rov_depth_control.core.estimator_base.Estimator',
    }
    assert {n: reg.problem('estimator', n) for n in expected} == expected
    assert sorted(warned) == sorted(expected.values())
    assert sorted(reg.estimators) == ['claims_compiled', 'nan_estimate', 'raises_after',
                                      'refuses_values']
    assert sorted(reg.laws) == ['raising_law']
    # The built-in keeps its name; asking for a plugin left out gives its reason.
    assert estimators.registry()['perceptron'] is estimators.ESTIMATORS['perceptron']
    values = params.load_scenario()
    for ask in (lambda: estimators.make_estimator('wrong_kind', values),
                lambda: params.validate('estimator', 'wrong_kind'),
                lambda: controller_list('wrong_kind')):
        with pytest.raises((ValueError, cli.UsageError)) as info:
            ask()
        assert str(info.value) == expected['wrong_kind']


def test_a_plugin_that_refuses_its_values_is_one_line_naming_it(faulty):
    with pytest.raises(plugins.PluginError) as info:
        estimators.make_estimator('refuses_values', params.load_scenario())
    assert str(info.value) == ("estimator plugin 'refuses_values' (distribution "
                               'rov-faulty-plugins 0.0.1) cannot be built: ValueError: this '
                               'vehicle is too heavy for me')


def test_a_plugin_returning_nan_gets_the_fallback_of_conventional_fl(faulty):
    values = params.load_scenario(None, {'duration': 1.0})
    nan = simulate(values, 'nan_estimate')
    none = simulate(values, 'none')
    # A non-finite d_hat is never applied: Eq. 4 with d_hat = 0, conventional FL's thrust.
    np.testing.assert_array_equal(nan.u, none.u)
    assert (nan.d_hat == 0.0).all()  # the estimate applied


def test_compare_names_a_plugin_that_raises(faulty, tmp_path, capsys):
    task = ChunkTask('paper', 'raises_after', (1, 2), False, (('duration', 1.0),))
    with pytest.raises(plugins.PluginFailure) as info:
        compare_command.fly_chunk(task)
    assert str(info.value) == (
        "controller 'raises_after': estimator plugin 'raises_after' (distribution "
        "rov-faulty-plugins 0.0.1) failed in scenario 'paper': ZeroDivisionError: the "
        'estimate divided by zero')
    # A built-in's failure is not dressed up as a plugin's.
    with pytest.raises(ZeroDivisionError):
        with plugins.failures_named('none'):
            raise ZeroDivisionError('a bug of the package')
    # simulate: the same line, exit 1 (it is not bad input).
    code = cli.main(['simulate', '--out', str(tmp_path), '--duration', '1',
                     '--controllers', 'none,raises_after'])
    assert code == 1
    assert capsys.readouterr().err.splitlines()[-1] == (
        "rov-depth simulate: error: controller 'raises_after': estimator plugin 'raises_after' "
        '(distribution rov-faulty-plugins 0.0.1) failed: ZeroDivisionError: the estimate '
        'divided by zero')


def test_a_plugin_claiming_the_compiled_subset_wrongly_flies_the_numpy_engine(faulty):
    # Its step calls numpy on the values: a dry run on stand-ins finds it before the
    # kernels compile (a compile error would stop every cell), with one line naming it.
    from rov_depth_control.compare import subset
    reg, _ = faulty
    why = subset.refusal(reg.estimators['claims_compiled'].cls)
    assert why is not None and 'numpy' in why
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        assert 'claims_compiled' not in subset.compiled_plugins()
    lines = [str(w.message) for w in caught if w.category is plugins.PluginWarning]
    assert lines == ["estimator plugin 'claims_compiled' (distribution rov-faulty-plugins "
                     '0.0.1) sets COMPILED but its step is not in the compiled subset '
                     f'({why}): it flies the numpy engine']
    assert 'claims_compiled' not in subset.compiled_kinds()


def test_the_built_in_compiled_estimators_and_the_example_pass_the_dry_run(example):
    from rov_depth_control.compare import subset
    compiled = [k for k, cls in estimators.registry().items() if cls.COMPILED]
    assert 'lowpass_observer' in compiled and 'indi' in compiled
    assert {k: subset.refusal(estimators.registry()[k]) for k in compiled} == \
        dict.fromkeys(compiled)

    class ListedHistory(estimators.ESTIMATORS['indi']):
        """INDI whose state after a step is a list: not rows the kernel can keep."""

        def step(self, inp):
            d_hat = super().step(inp)
            self.history = list(self.history)
            return d_hat

    # The dry run steps a stateful estimator twice (its first step and one after).
    why = subset.refusal(ListedHistory)
    assert why is not None and 'TypeError' in why
