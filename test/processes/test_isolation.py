"""
Two ``rov-depth sil`` runs at once do not hear each other.

Both run in lockstep, where the node graph computes exactly what the in-process
simulation computes (core/schedule.py): any message of the other graph (a
thrust, a sample, a reference) would change the numbers. Different seeds and
estimators make the two graphs' messages different.
"""

import json
from pathlib import Path
import subprocess
import sys

import numpy as np

from rov_depth_control import topics
from rov_depth_control.analysis.series import from_simulation, Series
from rov_depth_control.analysis.table1 import table1_cell
from rov_depth_control.bag import read_series
from rov_depth_control.core import params, schedule, simulation
from rov_depth_control.sil.processes import find_run_processes

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
DURATION = 3.0
RUNS = {'a': ('none', 1), 'b': ('perceptron', 2)}  # name: (estimator, seed)


def test_two_runs_at_once_stay_apart(tmp_path):
    procs = {}
    for name, (case, seed) in RUNS.items():
        procs[name] = subprocess.Popen(
            [str(ROV_DEPTH), 'sil', '--out', str(tmp_path / name), '--estimators', case,
             '--seed', str(seed), '--duration', str(DURATION), '--lockstep'],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        results = {name: p.communicate(timeout=240) for name, p in procs.items()}
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
    for name, p in procs.items():
        assert p.returncode == 0, results[name][1]

    domains = set()
    for name, (case, seed) in RUNS.items():
        out = tmp_path / name
        run = json.loads((out / 'sil_run.json').read_text())
        rec = run['cases'][case]
        domains.add(rec['domain_id'])
        scenario = params.load_scenario(None, {'seed': seed, 'duration': DURATION})
        t_p = schedule.period_ns(scenario['plant_rate'])
        t_c = schedule.period_ns(scenario['control_rate'])
        n_ticks = schedule.n_ticks(DURATION, t_c)
        n_samples = schedule.sample_for_tick(n_ticks - 1, t_p, t_c) + 1

        # Counts of one graph: each publisher sent exactly what one lockstep run
        # sends, the bag holds one publisher's sequence (no repeats, no gaps).
        c = rec['message_counts']
        assert c[topics.DEPTH]['published'] == n_samples
        for topic in (topics.THRUST, topics.DISTURBANCE_ESTIMATE, topics.REF_DEPTH):
            assert c[topic]['published'] == n_ticks, (name, topic, c[topic])
        for topic, entry in c.items():
            assert entry['seq_repeats'] == 0 and entry['seq_gaps'] == 0, (name, topic, entry)
            assert entry['last_seq'] == entry['published'] and entry['grid']['missing'] == 0
            # (The recorder may match a latched lockstep publisher after its first
            # messages: then the bag starts later, and sil says so.)
            if entry['first_seq'] > 1 and topic == topics.REF_DEPTH:
                assert 'lacks the first messages' in results[name][1]

        # Every recorded message equals the in-process simulation's message of the
        # same stamp, bit for bit, and so does Table 1 over what the bag holds.
        bag = read_series(out / case)
        sim = from_simulation(simulation.simulate(scenario, case))
        same = {}
        for topic, s in bag.items():
            ref = sim[topic]
            idx = np.searchsorted(ref.stamp_ns, s.stamp_ns)
            assert np.array_equal(ref.stamp_ns[idx], s.stamp_ns), (name, topic)
            assert np.array_equal(ref.value[idx], s.value), (name, topic)
            same[topic] = Series(ref.stamp_ns[idx], ref.value[idx])
        expected = table1_cell(same)
        table = json.loads((out / 'table1.json').read_text())
        # The bag is complete (sil refuses one that is not), so this is also the
        # Table 1 of the whole in-process run, `rov-depth simulate`'s: bit for bit.
        whole = table1_cell(sim, DURATION)
        for key in ('u_mse', 'z_err_mse'):
            assert table['cases'][case][key] == expected[key] == whole[key], (name, key)
        assert table['scenario']['seed'] == seed
        assert find_run_processes(str(out)) == []
    assert len(domains) == 2
