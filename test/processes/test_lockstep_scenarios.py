"""
Every controller on the node graph in lockstep, each in a scenario of its own.

In lockstep the five nodes compute exactly what the in-process simulation
computes (core/schedule.py), whatever the law, the estimator and the world:
each pair below exercises what its scenario adds (a plant that is not the
model, a payload, setpoint steps, waves, a pressure sensor and its filter,
buoyancy, thruster limits and lag, a BlueROV2-class vehicle's sensing and
thrusters, a seed's own vehicle of a spread fleet) through parameters of the plant, the
trajectory, the controller and the estimator node. Every recorded message is
compared with the in-process run's, bit for bit, and so is Table 1.
"""

import concurrent.futures
import json
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from rov_depth_control import topics
from rov_depth_control.analysis.series import from_simulation, Series
from rov_depth_control.analysis.table1 import table1_cell
from rov_depth_control.bag import read_series
from rov_depth_control.core import controllers, params, params_file, schedule, simulation
from rov_depth_control.sil.processes import find_run_processes
import yaml

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
DURATION = 3.0
PARALLEL = 2  # sil runs at once: each takes about one core, on a domain of its own
RUN_TIMEOUT = 90.0  # [s] one sil run (about 10 s, alone or two at a time)

# controller -> the scenario it flies in: each controller once, each scenario once.
PAIRS = {
    'exact_model': 'model_mismatch',
    'disturbance_observer': 'payload',
    'pid': 'setpoint_steps',
    'sliding_mode': 'waves',
    'perceptron': 'pressure_sensor',
    'rbf_gd': 'positive_buoyancy',
    'rbf_pinv': 'thrusters',
    'none': 'paper',
    'indi_naive': 'realistic',
    'ardusub_equal': 'uncertain_vehicle',
    'indi': 'payload_pickup',
    'ardusub': 'bluerov2_steps',
}
# The test's changes to a scenario's own values. The scenarios last 40 s and put
# their events at 10-28 s (a payload, setpoint steps) or make them slow (an 8 s
# swell); a lockstep run of DURATION s keeps the test short, so the events are
# moved into it: otherwise the run would never see them and the pair would test
# what the paper scenario tests. Every scenario gets DURATION.
SHORTER = {
    'payload': {'payload_pickup_time': 0.5, 'payload_drop_time': 2.0},
    'setpoint_steps': {'setpoint_times': [0.0, 1.0, 2.0]},
    'waves': {'wave_period': 1.0},
    'payload_pickup': {'payload_pickup_time': 0.5, 'payload_drop_time': 2.0},
    'bluerov2_steps': {'setpoint_times': [0.0, 1.0, 2.0]},
}


def write_params_file(path, scenario):
    """Write scenario ``scenario``'s values with the test's changes as a ROS 2 params file."""
    values = params_file.read_params_file(params.scenario_file(scenario))
    values.update(SHORTER.get(scenario, {}), duration=DURATION)
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}, sort_keys=False))
    return path


def sil_argv(controller, params_file, out):
    return [str(ROV_DEPTH), 'sil', '--lockstep', '--controllers', controller,
            '--params-file', str(params_file), '--out', str(out)]


def run_all(jobs, log_dir):
    """
    Run the ``{name: argv}`` jobs, PARALLEL at a time; return ``{name: (rc, stderr)}``.

    Output goes to files (no pipe to fill); a run past RUN_TIMEOUT is killed
    (subprocess.run does it) and fails the test naming it.
    """
    def one(name):
        out, err = log_dir / f'{name}.stdout', log_dir / f'{name}.stderr'
        with open(out, 'w') as o, open(err, 'w') as e:
            try:
                rc = subprocess.run(jobs[name], stdout=o, stderr=e, text=True,
                                    timeout=RUN_TIMEOUT).returncode
            except subprocess.TimeoutExpired:
                rc = f'{name}: sil hangs (killed after {RUN_TIMEOUT:g} s)'
        return name, (rc, err.read_text())

    with concurrent.futures.ThreadPoolExecutor(PARALLEL) as pool:
        return dict(pool.map(one, jobs))


class _AppliedThrust:
    """Observer of core.simulation.closed_loop: the thrust applied over each plant step."""

    def __init__(self):
        self.u = []

    def sample(self, j, pl, reported):
        if j:  # sample j ends the step j-1 -> j, stamped with its start
            self.u.append(pl.thrust)

    def tick(self, k, ref, u, d_hat):
        pass


def in_process(values):
    """Return ``{topic: Series}`` of the in-process run of ``values``, as the graph records it."""
    series = from_simulation(simulation.simulate(values))
    applied = _AppliedThrust()
    simulation.closed_loop(values, None, applied)
    t_p = schedule.period_ns(values['plant_rate'])
    series[topics.THRUST_APPLIED] = Series(np.arange(len(applied.u), dtype=np.int64) * t_p,
                                           np.asarray(applied.u, dtype=float))
    return series


@pytest.mark.timeout(540)  # above the runs' own deadlines: 5 rounds of RUN_TIMEOUT
def test_every_controller_in_its_scenario_is_bit_exact(tmp_path):
    jobs, files = {}, {}
    for controller, scenario in PAIRS.items():
        files[controller] = write_params_file(tmp_path / f'{scenario}.yaml', scenario)
        jobs[controller] = sil_argv(controller, files[controller], tmp_path / controller)
    t0 = time.monotonic()
    results = run_all(jobs, tmp_path)
    print(f'{len(jobs)} lockstep runs, {PARALLEL} at a time: {time.monotonic() - t0:.1f} s')
    for controller, (rc, stderr) in results.items():
        assert rc == 0, f'{controller} x {PAIRS[controller]}: {stderr}'

    for controller, scenario in PAIRS.items():
        out = tmp_path / controller
        what = f'{controller} x {scenario}'
        values = controllers.configure(params.load_scenario(files[controller]), controller)
        for name, value in SHORTER.get(scenario, {}).items():
            assert values[name] == value, what  # the run sees the scenario's events
        sim = in_process(values)

        # Every recorded message equals the in-process message of the same stamp, bit for
        # bit, and from its first one on the bag holds every one (no gap, no repeat).
        bag = read_series(out / controller, topics.GRAPH_TOPICS)
        assert set(bag) == set(sim), what
        same = {}
        for topic, s in bag.items():
            ref = sim[topic]
            idx = np.searchsorted(ref.stamp_ns, s.stamp_ns)
            assert idx.size and idx[-1] == ref.stamp_ns.size - 1, (what, topic)
            assert np.array_equal(idx, np.arange(idx[0], ref.stamp_ns.size)), (what, topic)
            assert np.array_equal(ref.stamp_ns[idx], s.stamp_ns), (what, topic)
            assert np.array_equal(ref.value[idx], s.value), (what, topic)
            same[topic] = Series(ref.stamp_ns[idx], ref.value[idx])

        # Table 1 of the bag is the in-process run's (the whole of it: the bag is complete).
        table = json.loads((out / 'table1.json').read_text())
        expected = table1_cell(same)
        whole = table1_cell(sim, DURATION)
        for key in ('u_mse', 'z_err_mse'):
            assert table['cases'][controller][key] == expected[key] == whole[key], (what, key)
        assert find_run_processes(str(out)) == [], what


@pytest.mark.timeout(60)
@pytest.mark.parametrize('problem', ['unknown controller', 'bad scenario value'])
def test_bad_input_is_refused_before_any_node_starts(tmp_path, problem):
    params_file = write_params_file(tmp_path / 'thrusters.yaml', 'thrusters')
    controller, named = 'lqr', 'lqr'
    if problem == 'bad scenario value':
        doc = yaml.safe_load(params_file.read_text())
        doc['/**']['ros__parameters']['thruster_time_constant'] = -1.0
        params_file.write_text(yaml.safe_dump(doc))
        controller, named = 'pid', 'thruster_time_constant'
    out = tmp_path / 'out'
    proc = subprocess.run(sil_argv(controller, params_file, out), capture_output=True,
                          text=True, timeout=50)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert proc.stdout == ''
    assert not out.exists()  # nothing created, so no node started
    assert find_run_processes(str(out)) == []
