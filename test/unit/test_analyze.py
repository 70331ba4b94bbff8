"""`rov-depth analyze` on bags: equal to the in-process table; clear answers to bad bags."""

import json
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from rov_depth_control import topics
from rov_depth_control.analysis.series import from_simulation, Series
from rov_depth_control.analysis.table1 import table1_cell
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


# -- what analyze says about each bag: scenario coverage, controller modes, diagnosis

T0 = 10 * 1_000_000_000  # stamps of the written bags start here (log times are unsigned)


def _shifted(series, cut_s=None):
    """Return the series with stamps from T0, cut at ``cut_s`` seconds (None: whole)."""
    out = {}
    for topic, s in series.items():
        st = s.stamp_ns + T0
        keep = np.ones(st.size, bool) if cut_s is None else st < T0 + int(cut_s * 1e9)
        out[topic] = Series(st[keep], s.value[keep])
    return out


def _string_cdr(text):
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    msg = ts.types['std_msgs/msg/String'](data=text)
    return bytes(ts.serialize_cdr(msg, 'std_msgs/msg/String'))


def _write_bag(path, series, statuses=(), custom=None, flush_at_ns=None, plant_statuses=()):
    """
    Write a bag as the recorder writes it (log time = stamp), in time order.

    The bag holds the controller's status messages too and is flushed once at
    ``flush_at_ns`` if given. Return the file size after that flush (None without).
    """
    from rov_depth_control import cdr
    from rov_depth_control.bag.writer import BagWriter
    msgs = [(int(t), topic, cdr.encode(topic, int(t), float(v)))
            for topic, s in series.items() for t, v in zip(s.stamp_ns, s.value)]
    msgs += [(t, topics.CONTROLLER_STATUS, _string_cdr(text)) for t, text in statuses]
    msgs += [(t, topics.PLANT_STATUS, _string_cdr(text)) for t, text in plant_statuses]
    msgs.sort(key=lambda m: m[0])
    flushed = None
    with BagWriter(path, flush_interval=None, fsync=False) as bag:
        for topic in series:
            bag.add_topic(topic, topics.GRAPH_TOPICS[topic][0])
        if statuses:
            bag.add_topic(topics.CONTROLLER_STATUS, topics.CONTROLLER_STATUS_TYPE)
        if plant_statuses:
            bag.add_topic(topics.PLANT_STATUS, topics.PLANT_STATUS_TYPE)
        for key, value in (custom or {}).items():
            bag.set_custom_data(key, value)
        for t, topic, data in msgs:
            if flush_at_ns is not None and flushed is None and t >= flush_at_ns:
                bag.flush()
                flushed = next(path.glob('*.mcap')).stat().st_size
            bag.write(topic, data, t)
    return flushed


@pytest.fixture(scope='module')
def sim3():
    from rov_depth_control.core.params import load_scenario
    return from_simulation(simulation.simulate(dict(load_scenario(), duration=3.0), 'none'))


def test_random_bytes_are_not_mcap_for_both_verbs(tmp_path, sim_bags):
    junk = np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    bare = tmp_path / 'bare'  # no metadata.yaml
    bare.mkdir()
    (bare / 'bare_0.mcap').write_bytes(junk)
    listed = tmp_path / 'listed'  # a bag's metadata.yaml over a file of random bytes
    shutil.copytree(sim_bags / 'bags' / 'none', listed)
    for f in listed.glob('*.mcap'):
        f.write_bytes(junk)
    for bag in (bare, listed):
        mcap = next(bag.glob('*.mcap'))
        want = f'{mcap} is not an MCAP file (bad magic)'
        r = rov_depth('analyze', bag, '--out', tmp_path / 'o')
        _one_line_error(r, want)
        assert 'truncated' not in r.stderr and 'bag-repair' not in r.stderr
        r = rov_depth('bag-repair', bag)
        _one_line_error(r, want)
        assert mcap.read_bytes() == junk  # nothing was "repaired"


def test_a_bag_repaired_after_a_crash_is_partial(tmp_path, sim3):
    # The layout of `rov-depth sil`: out/<case> and out/logs/scenario.yaml.
    from rov_depth_control.sil.config import write_params_file
    out = tmp_path / 'run'
    write_params_file(out / 'logs' / 'scenario.yaml', {'duration': 3.0})
    bag = out / 'none'
    size = _write_bag(bag, _shifted(sim3), flush_at_ns=T0 + int(1.2e9))
    # What SIGKILL leaves: the chunks flushed so far, a torn one, no metadata.yaml.
    (bag / 'metadata.yaml').unlink()
    mcap = next(bag.glob('*.mcap'))
    with open(mcap, 'r+b') as f:
        f.truncate(size + 100)
    _one_line_error(rov_depth('analyze', bag, '--out', tmp_path / 'o'), 'bag-repair')
    r = rov_depth('bag-repair', bag)
    assert r.returncode == 0, r.stderr

    r = rov_depth('analyze', bag, '--out', tmp_path / 'o')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    case = doc['bags']['none']
    assert case['duration_from'].endswith('logs/scenario.yaml')
    cov = case['coverage']
    assert cov['duration_s'] == 3.0 and cov['partial'] is True
    assert cov['covered_s'] == pytest.approx(1.2, abs=0.01)
    assert doc['case_status']['none'] == 'partial: covers 1.2 of 3 s'
    md = (tmp_path / 'o' / 'table1.md').read_text()
    assert '† Conventional FL: partial: covers 1.2 of 3 s' in md
    assert '**partial: covers 1.2 of 3 s**' in md
    assert md in r.stdout  # printed as written
    assert 'warning: none' in r.stderr and 'partial: covers 1.2 of 3 s' in r.stderr
    # The Table 1 of what it holds: the first 1.2 s of the run.
    expected = table1_cell(_shifted(sim3, cut_s=1.2))
    assert doc['cases']['none']['u_mse'] == pytest.approx(expected['u_mse'], rel=1e-12)

    # The window asked for is what the bag holds: not partial.
    r = rov_depth('analyze', bag, '--out', tmp_path / 'o2', '--duration', '1.2')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o2' / 'table1.json').read_text())
    assert doc['bags']['none']['coverage']['partial'] is False
    assert doc['bags']['none']['duration_from'] == '--duration'
    assert 'partial' not in (tmp_path / 'o2' / 'table1.md').read_text()


def test_window_from_the_bags_metadata_cuts_a_longer_run(tmp_path, sim3):
    from rov_depth_control.bag.reader import SCENARIO_KEY
    bag = tmp_path / 'none'
    _write_bag(bag, _shifted(sim3), custom={SCENARIO_KEY: json.dumps({'duration': 2.0})})
    r = rov_depth('analyze', bag, '--out', tmp_path / 'o')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    case = doc['bags']['none']
    assert case['duration_from'] == "the bag's metadata"
    assert case['coverage'] == {'start_ns': T0, 'duration_s': 2.0, 'covered_s': 2.0,
                                'from_s': 0.0, 'to_s': 2.0, 'partial': False,
                                'late_start': False, 't0_from': 'first reference'}
    assert doc['cases']['none'] == table1_cell(_shifted(sim3), 2.0)
    assert doc['scenario']['duration'] == 2.0
    assert 'window: 2 s from the first reference sample' in r.stdout
    assert case['controller_modes'] is None  # no status topic in this bag
    assert 'controller modes: not recorded' in r.stdout


def test_controller_mode_episodes_are_reported(tmp_path, sim3):
    s = 1_000_000_000
    statuses = [(T0 - s // 2, 'safe: no reference'),
                (T0 + s // 100, 'fallback: no estimate'),
                (T0 + s // 50, 'ok'),
                (T0 + s, 'fallback: estimate stale'),
                (T0 + s + s // 4, 'ok'),
                (T0 + 2 * s, 'hold: reference stale')]
    bag = tmp_path / 'perceptron'
    _write_bag(bag, _shifted(sim3), statuses=statuses)
    r = rov_depth('analyze', bag, '--out', tmp_path / 'o', '--duration', '3')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    modes = doc['bags']['perceptron']['controller_modes']
    assert [(m['status'], round(m['start_s'], 6), round(m['duration_s'], 6), m['until_end'])
            for m in modes] == [('safe: no reference', -0.5, 0.51, False),
                                ('fallback: no estimate', 0.01, 0.01, False),
                                ('fallback: estimate stale', 1.0, 0.25, False),
                                ('hold: reference stale', 2.0, 1.0, True)]
    md = (tmp_path / 'o' / 'table1.md').read_text()
    assert "### Rosenblatt's perceptron (perceptron)" in md
    assert '| fallback: estimate stale | 1.000 | 0.250 |' in md
    assert '| hold: reference stale | 2.000 | 1.000 (to the end) |' in md
    assert '| safe: no reference | -0.500 | 0.510 |' in md
    assert md in r.stdout
    assert doc['case_status'] == {'perceptron': 'ok'}


@pytest.mark.parametrize('t0_ns, where', [
    (T0, 'the first reference sample'),
    (T0 - 3_000_000, '-3.0 ms from the first reference sample'),
])
def test_the_world_start_is_reported_from_the_plant_status(tmp_path, sim3, t0_ns, where):
    s = 1_000_000_000
    running = (f'running: t = 0 at stamp {t0_ns // s}.{t0_ns % s:09d} s (reference start), '
               'held 2.125 s')
    bag = tmp_path / 'pid'
    _write_bag(bag, _shifted(sim3), plant_statuses=[(T0 - 2 * s, 'holding'),
                                                    (T0 + s // 100, running)])
    r = rov_depth('analyze', bag, '--out', tmp_path / 'o', '--duration', '3')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    world = doc['bags']['pid']['world_start']
    assert (world['t0_ns'], world['held_s']) == (t0_ns, 2.125)
    assert world['offset_s'] == pytest.approx((t0_ns - T0) / s, abs=1e-12)
    assert (f'- world start: t = 0 at stamp {t0_ns // s}.{t0_ns % s:09d} s ({where}), '
            'held 2.125 s before') in r.stdout
    # A bag without the simulated plant's status (a real vehicle) says so.
    other = tmp_path / 'vehicle'
    _write_bag(other, _shifted(sim3))
    r = rov_depth('analyze', other, '--out', tmp_path / 'o2', '--duration', '3')
    assert r.returncode == 0 and '- world start: not recorded' in r.stdout


def test_status_reader_and_episodes(tmp_path, sim3):
    from rov_depth_control.bag.reader import read_statuses
    from rov_depth_control.commands.analyze_bags import mode_episodes
    bag = tmp_path / 'b'
    _write_bag(bag, _shifted(sim3, cut_s=0.5), statuses=[(T0, 'ok'), (T0 + 10, 'ok'),
                                                         (T0 + 20, 'safe: no state')])
    got = read_statuses(bag)
    assert got == [(T0, 'ok'), (T0 + 10, 'ok'), (T0 + 20, 'safe: no state')]
    assert mode_episodes(got, T0, T0 + 100) == [
        {'status': 'safe: no state', 'start_s': 20e-9, 'duration_s': 80e-9, 'until_end': True}]
    # Episodes outside the window are not reported; repeated texts are one episode.
    assert mode_episodes([(T0 - 50, 'safe: no state'), (T0 - 40, 'safe: no state'),
                          (T0 - 10, 'ok'), (T0 + 200, 'hold: reference stale')],
                         T0, T0 + 100) == []


def test_a_stream_gap_beyond_the_budget_marks_the_case_degraded(tmp_path, sim3):
    # The thrust stream loses 0.3 s at t = 1 s (a stalled controller); the rest is whole.
    from rov_depth_control.bag.reader import SCENARIO_KEY
    lost = _shifted(sim3)
    th = lost[topics.THRUST]
    keep = (th.stamp_ns < T0 + 1_000_000_000) | (th.stamp_ns >= T0 + 1_300_000_000)
    lost[topics.THRUST] = Series(th.stamp_ns[keep], th.value[keep])
    for name, series in (('whole', _shifted(sim3)), ('lost', lost)):
        _write_bag(tmp_path / name, series, custom={SCENARIO_KEY: json.dumps({'duration': 3.0})})
    r = rov_depth('analyze', tmp_path / 'whole', tmp_path / 'lost', '--out', tmp_path / 'o')
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'o' / 'table1.json').read_text())
    assert doc['case_status']['whole'] == 'ok'
    assert doc['bags']['whole']['stream_gaps'][topics.THRUST]['periods'] == 1.0
    gap = doc['bags']['lost']['stream_gaps'][topics.THRUST]
    assert gap['gap_s'] == pytest.approx(0.305) and gap['at_s'] == pytest.approx(0.995)
    assert doc['case_status']['lost'] == 'degraded: /rov/thrust lost 0.305 s at t = 0.99 s'
    assert 'lost: degraded: /rov/thrust lost 0.305 s' in r.stdout
    # The 60 samples of the stalled controller's ticks are missing from the thrust's grid,
    # named with their time (no recorder counts in this bag: not called a loss).
    assert doc['bags']['lost']['losses'][topics.THRUST]['grid']['gaps'] == [
        {'at_s': 1.0, 'missing': 60}]
    assert '- losses: /rov/thrust misses 60 grid samples at t = 1.000 s (60)' in r.stdout
    assert 'degraded' in r.stderr
