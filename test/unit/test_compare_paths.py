"""``rov-depth compare --scenarios PATH``: tables and figures named by the file's stem, unique."""

import json
from pathlib import Path
import subprocess
import sys

import pytest

from rov_depth_control.compare.report import scenario_labels
from rov_depth_control.core import params

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


@pytest.mark.parametrize('scenarios, labels', [
    (['paper', 'waves'], ['paper', 'waves']),
    (['/a/x.yaml'], ['x']),
    (['/a/x.yaml', '/b/x.yaml', 'rel/x.yml'], ['x', 'x_2', 'x_3']),
    # An installed name and a file of that stem; a suffix that is another file's stem.
    (['paper', '/t/paper.yaml'], ['paper', 'paper_2']),
    (['/a/x.yaml', '/b/x.yaml', '/c/x_2.yaml'], ['x', 'x_3', 'x_2']),
])
def test_labels_are_stems_made_unique(scenarios, labels):
    assert list(scenario_labels(scenarios).values()) == labels


def test_compare_takes_scenario_paths_outside_config(tmp_path):
    # a/x.yaml is the paper's scenario, b/x.yaml another one of the same stem.
    for sub, force in (('a', 0.0), ('b', -30.0)):
        (tmp_path / sub).mkdir()
        (tmp_path / sub / 'x.yaml').write_text(
            f'/**:\n  ros__parameters:\n    external_force: {force}\n')
    first, second = str(tmp_path / 'a' / 'x.yaml'), str(tmp_path / 'b' / 'x.yaml')
    out = tmp_path / 'out'
    r = subprocess.run([str(ROV_DEPTH), 'compare', '--out', str(out),
                        '--scenarios', f'paper,{first},{second}', '--controllers', 'none',
                        '--seeds', '2', '--duration', '2', '--workers', '1'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / 'compare.json').read_text())
    assert doc['scenarios'] == ['paper', 'x', 'x_2']
    assert doc['meta']['scenario_files'] == {
        'paper': str(params.scenario_file('paper')), 'x': first, 'x_2': second}
    # Each label carries its own file's cells: a/x.yaml is the paper's scenario, seed for seed.
    assert doc['stats']['x'] == doc['stats']['paper']
    assert doc['stats']['x_2'] != doc['stats']['paper']
    md = (out / 'compare.md').read_text()
    assert '| x |' in md and '| x_2 |' in md and str(tmp_path) not in md
    for name in ('paper', 'x', 'x_2'):
        assert (out / f'scenario_{name}.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name


def test_the_same_file_twice_is_refused(tmp_path):
    r = subprocess.run([str(ROV_DEPTH), 'compare', '--out', str(tmp_path / 'o'), '--scenarios',
                        f"paper,{params.scenario_file('paper')}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == ['rov-depth compare: error: --scenarios names a '
                                             'scenario twice']
