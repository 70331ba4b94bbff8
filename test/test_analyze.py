"""`rov-depth analyze` on bags: equal to the in-process table; clear answers to bad bags."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rov_depth_control import topics
from rov_depth_control.analysis.series import from_simulation
from rov_depth_control.bag.export import write_series_bag
from rov_depth_control.core import simulation

ROV_DEPTH = Path(sys.executable).with_name('rov-depth')


def rov_depth(*args):
    return subprocess.run([str(ROV_DEPTH), *map(str, args)], capture_output=True, text=True,
                          timeout=120)


@pytest.fixture(scope='module')
def sim_bags(tmp_path_factory):
    """`rov-depth simulate --bags` of two short cases."""
    out = tmp_path_factory.mktemp('sim')
    r = rov_depth('simulate', '--out', out, '--estimators', 'none,rbf_gd', '--duration', '3',
                  '--bags')
    assert r.returncode == 0, r.stderr
    return out


def test_analyze_of_simulated_bags_equals_simulate(sim_bags, tmp_path):
    r = rov_depth('analyze', sim_bags / 'bags' / 'none', sim_bags / 'bags' / 'rbf_gd',
                  '--out', tmp_path)
    assert r.returncode == 0, r.stderr
    ours = json.loads((tmp_path / 'table1.json').read_text())['cases']
    ref = json.loads((sim_bags / 'table1.json').read_text())['cases']
    assert ours == ref  # same samples, float64 in the messages: identical numbers
    assert (tmp_path / 'figure3.png').stat().st_size > 20000


def _one_line_error(r, text):
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and text in lines[0], r.stderr
    assert 'Traceback' not in r.stderr


def test_missing_topic_is_named(scenario, tmp_path):
    s = from_simulation(simulation.simulate(dict(scenario, duration=1.0), 'none'))
    del s[topics.THRUST]
    write_series_bag(tmp_path / 'bag', s)
    _one_line_error(rov_depth('analyze', tmp_path / 'bag', '--out', tmp_path / 'o'),
                    'missing or empty topic(s): /rov/thrust')


def test_truncated_bag_points_to_repair(sim_bags, tmp_path):
    bag = tmp_path / 'cut'
    shutil.copytree(sim_bags / 'bags' / 'none', bag)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    _one_line_error(rov_depth('analyze', bag, '--out', tmp_path / 'o'), 'bag-repair')


def test_foreign_and_empty_and_missing_bags(tmp_path):
    (tmp_path / 'empty').mkdir()
    _one_line_error(rov_depth('analyze', tmp_path / 'empty', '--out', tmp_path / 'o'),
                    'metadata.yaml')
    _one_line_error(rov_depth('analyze', tmp_path / 'nope', '--out', tmp_path / 'o'),
                    'nope')
    from rov_depth_control.bag.writer import BagWriter
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    msg = ts.types['std_msgs/msg/String'](data='hello')
    with BagWriter(tmp_path / 'foreign', flush_interval=None) as w:
        w.add_topic('/chatter', 'std_msgs/msg/String')
        w.write('/chatter', bytes(ts.serialize_cdr(msg, 'std_msgs/msg/String')), 1, 1)
    _one_line_error(rov_depth('analyze', tmp_path / 'foreign', '--out', tmp_path / 'o'),
                    "none of this project's topics")
