"""`rov-depth simulate` outputs and its answers to bad input (a subprocess, as a user runs it)."""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


def rov_depth(*args, cwd=None):
    return subprocess.run([str(ROV_DEPTH), *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def test_simulate_writes_table_figure_and_schema(tmp_path):
    r = rov_depth('simulate', '--out', tmp_path, '--duration', '4', '--seed', '3')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'table1.json').read_text())
    assert set(doc) >= {'cases', 'paper', 'scenario'}
    assert set(doc['cases']) == {'none', 'perceptron', 'rbf_gd', 'rbf_pinv'}
    for case, cell in doc['cases'].items():
        assert cell['u_mse'] > 0 and cell['z_err_mse'] > 0
        assert set(doc['paper'][case]) == {'u_mse', 'z_err_mse'}
    assert doc['scenario']['duration'] == 4.0 and doc['scenario']['seed'] == 3
    assert doc['scenario']['mass'] == 50.0
    md = (tmp_path / 'table1.md').read_text()
    assert 'Control signal' in md and 'paper 13.72732' in md
    png = (tmp_path / 'figure3.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 20000


def test_params_file_drives_the_scenario(tmp_path):
    pf = tmp_path / 'p.yaml'
    pf.write_text('/**:\n  ros__parameters:\n    lambda: 2.0\n    duration: 2.0\n')
    r = rov_depth('simulate', '--out', tmp_path / 'o', '--params-file', pf,
                  '--estimators', 'none')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    assert doc['scenario']['lambda'] == 2.0 and list(doc['cases']) == ['none']


def _yaml(tmp_path, body):
    p = tmp_path / 'bad.yaml'
    p.write_text(body)
    return p


@pytest.mark.parametrize('make_args, message', [
    (lambda t: ['--estimators', 'none,mlp'], "unknown controller 'mlp'"),
    (lambda t: ['--params-file', _yaml(t, '/**:\n  ros__parameters:\n    mass: -5.0\n')],
     "'mass' = -5.0 is out of range"),
    (lambda t: ['--params-file', _yaml(t, '/**:\n  ros__parameters:\n    plant_rate: -1.0\n')],
     "'plant_rate' = -1.0 is out of range"),
    (lambda t: ['--params-file', _yaml(t, '/**:\n  ros__parameters:\n    mass: [1, 2\n')],
     'is not valid YAML'),
    (lambda t: ['--params-file', _yaml(t, '/**:\n  ros__parameters:\n    masss: 5.0\n')],
     "unknown parameter 'masss'"),
    (lambda t: ['--params-file', t / 'missing.yaml'], 'cannot read params file'),
    (lambda t: ['--duration', '-3'], "'duration' = -3.0 is out of range"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, make_args, message):
    r = rov_depth('simulate', '--out', tmp_path / 'out', *make_args(tmp_path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert 'Traceback' not in r.stderr
    assert not (tmp_path / 'out' / 'table1.json').exists()


def test_run_as_a_module_it_answers_bad_input_the_same(tmp_path):
    r = subprocess.run([sys.executable, '-m', 'rov_depth_control.cli', 'simulate', '--out',
                        str(tmp_path), '--estimators', 'none,mlp'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown controller 'mlp'" in lines[0], r.stderr


def test_unwritable_out_is_refused(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('x')
    r = rov_depth('simulate', '--out', blocker / 'sub', '--estimators', 'none')
    assert r.returncode == 2 and 'cannot write to --out' in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    if os.geteuid() != 0:  # root may write anywhere; the file case above covers it
        ro = tmp_path / 'ro'
        ro.mkdir(mode=0o500)
        assert rov_depth('simulate', '--out', ro, '--estimators', 'none').returncode == 2
