"""
``rov-depth sil`` and its supervisor (rov_depth_control.sil).

The supervisor is first tested against small dummy child processes (fast, no
ROS); then the real command runs two short cases on the node graph.
"""

import json
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import textwrap

import pytest

from rov_depth_control import cdr, topics
from rov_depth_control.core import schedule
from rov_depth_control.sil.case import CaseRun
from rov_depth_control.sil.checks import grid_check, lockstep_shortfall, stalled_nodes
from rov_depth_control.sil.config import prepare, write_params_file
from rov_depth_control.sil.dds import (child_env, OWN_PROFILE_NAME, PROFILE_ENV,
                                       use_fastdds_profile)
from rov_depth_control.sil.errors import SilError
from rov_depth_control.sil.executables import find_executable
from rov_depth_control.sil.graph import NODES, PUBLISHES, STOP_ORDER
from rov_depth_control.sil.processes import find_run_processes, Supervisor, wait_until

VENV_BIN = Path(sys.executable).parent
ROV_DEPTH = VENV_BIN / 'rov-depth'

# A stand-in for a node: says 'ready' once its handlers are in place, then
# behaves as its mode says when signalled.
DUMMY = textwrap.dedent("""\
    import signal, sys
    mode = sys.argv[1]
    def bye(signum, frame):
        print('got', signal.Signals(signum).name, flush=True)
        sys.exit(0)
    if mode in ('normal', 'stubborn'):
        signal.signal(signal.SIGTERM, bye)
    signal.signal(signal.SIGINT, bye if mode == 'normal' else signal.SIG_IGN)
    if mode == 'deaf':
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if mode == 'crash':
        print('starting', flush=True)
        print('Traceback (most recent call last):', file=sys.stderr, flush=True)
        print('RuntimeError: boom at start', file=sys.stderr, flush=True)
        sys.exit(3)
    print('ready', flush=True)
    while True:
        signal.pause()  # until a signal it does not ignore
""")


@pytest.fixture
def dummy(tmp_path):
    path = tmp_path / 'dummy_node.py'
    path.write_text(DUMMY)
    return lambda mode: [sys.executable, str(path), mode]


def ready(child, timeout=10.0):
    return wait_until(lambda: 'ready' in child.log_path.read_text(), timeout)


def pid_gone(pid):
    """No such process, or a zombie nobody reaped yet (it no longer runs)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(')', 1)[1].split()[0] in ('Z', 'X')


# ---------------------------------------------------------------- supervisor, dummy children


def test_stop_order_and_sigint(tmp_path, dummy):
    sup = Supervisor(tmp_path / 'logs', os.environ)
    with sup:
        for name in ('recorder', 'plant', 'estimator', 'controller', 'trajectory'):
            assert ready(sup.start(name, dummy('normal')))
        sup.check()  # all alive: no error
    ends = {n: c.ended for n, c in sup.children.items()}
    assert all(c.poll() == 0 for c in sup.children.values())
    assert all(c.signals == ['SIGINT'] for c in sup.children.values())
    # Stopped one after the other in STOP_ORDER, the recorder last.
    order = sorted(ends, key=ends.get)
    assert order == list(STOP_ORDER) + ['recorder']
    assert 'got SIGINT' in (tmp_path / 'logs' / 'recorder.log').read_text()
    assert sup.escalations() == {}


def test_escalation_to_sigterm_and_sigkill(tmp_path, dummy):
    sup = Supervisor(tmp_path / 'logs', os.environ, stop_timeout=0.5, kill_timeout=0.5)
    with sup:
        stubborn = sup.start('plant', dummy('stubborn'))
        deaf = sup.start('controller', dummy('deaf'))
        assert ready(stubborn) and ready(deaf)
    assert stubborn.signals == ['SIGINT', 'SIGTERM'] and stubborn.poll() == 0
    assert deaf.signals == ['SIGINT', 'SIGTERM', 'SIGKILL']
    assert deaf.poll() == -signal.SIGKILL
    assert sup.escalations() == {'plant': 'SIGTERM', 'controller': 'SIGKILL'}


def test_unexpected_exit_names_node_and_last_line(tmp_path, dummy):
    with Supervisor(tmp_path / 'logs', os.environ) as sup:
        ok = sup.start('recorder', dummy('normal'))
        bad = sup.start('estimator', dummy('crash'))
        assert ready(ok)
        assert wait_until(lambda: bad.poll() is not None, 10.0)
        with pytest.raises(SilError) as err:
            sup.check()
    msg = str(err.value)
    assert '\n' not in msg
    assert msg == "node 'estimator' exited with code 3: RuntimeError: boom at start"
    assert ok.poll() == 0  # the others were still cleaned up


def test_a_killed_orchestrator_leaves_no_orphan(tmp_path, dummy):
    """SIGKILL of the supervising process: the parent-death signal ends the child."""
    script = tmp_path / 'orchestrator.py'
    script.write_text(textwrap.dedent(f"""\
        import os, signal
        from rov_depth_control.sil.processes import Supervisor, wait_until
        sup = Supervisor({str(tmp_path / 'logs')!r}, os.environ)
        child = sup.start('plant', {dummy('stubborn')!r})
        assert wait_until(lambda: 'ready' in child.log_path.read_text(), 10)
        print(child.pid, flush=True)
        signal.pause()  # until the test kills this process
    """))
    orch = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(orch.stdout.readline())
        assert not pid_gone(pid)
        orch.kill()
        orch.wait(5)
        assert wait_until(lambda: pid_gone(pid), 10.0), 'child outlived the orchestrator'
        assert 'got SIGTERM' in (tmp_path / 'logs' / 'plant.log').read_text()
    finally:
        orch.kill()
        orch.wait(5)


def test_find_executable_is_this_packages_node():
    for name in NODES:
        exe = find_executable(name)
        assert os.access(exe, os.X_OK)
        assert b'rov_depth_control.nodes.' + name.encode() in exe.read_bytes()
    with pytest.raises(SilError, match="'no_such_node' .* not found"):
        find_executable('no_such_node')


def test_stalled_node_diagnosis():
    t_p, t_c = schedule.period_ns(500.0), schedule.period_ns(200.0)
    # Plant at sample 10 (t = 20 ms); the thrust of tick 4 (its step 10 -> 11) is out,
    # so are the estimate and ref 5 that follow from it: the plant did not step.
    # (The trajectory runs LOCKSTEP_REFERENCE_AHEAD = 10 ticks ahead of the thrusts.)
    assert schedule.LOCKSTEP_REFERENCE_AHEAD == 10
    last = {'plant': 10, 'controller': 4, 'estimator': 4, 'trajectory': 15}
    assert stalled_nodes(last, t_p, t_c) == ['plant']
    # Sample 10 for tick 4, ref 4 and estimate 3 are there; the plant waits at
    # sample 11 for tick 4: the controller.
    last = {'plant': 11, 'controller': 3, 'estimator': 4, 'trajectory': 14}
    assert stalled_nodes(last, t_p, t_c) == ['controller']
    # Sample 0 and ref 0 are there, no estimate for tick 0: the others wait for it.
    last = {'plant': 3, 'controller': 0, 'estimator': None, 'trajectory': 11}
    assert stalled_nodes(last, t_p, t_c) == ['estimator']
    # The estimator needs no thrust: sample 5 and ref 2 make its tick 2.
    last = {'plant': 5, 'controller': 1, 'estimator': 1, 'trajectory': 12}
    assert stalled_nodes(last, t_p, t_c) == ['estimator', 'controller']
    # Ref 2 is due (since the start: refs 0 .. 10 need no thrust).
    last = {'plant': 5, 'controller': 1, 'estimator': 1, 'trajectory': 1}
    assert stalled_nodes(last, t_p, t_c) == ['trajectory']
    # Nothing at all: the plant (sample 0) and the trajectory (ref 0) owe the first step.
    assert stalled_nodes(dict.fromkeys(last), t_p, t_c) == ['plant', 'trajectory']


def test_grid_check_finds_gaps_and_duplicates():
    t = [i * 2_000_000 for i in range(100)]
    assert grid_check(t, 2_000_000) == {'count': 100, 'span_samples': 100, 'missing': 0,
                                        'duplicates': 0, 'off_grid': 0}
    gappy = t[:40] + t[43:]
    assert grid_check(gappy, 2_000_000)['missing'] == 3
    two_graphs = sorted(t + [x + 700_000 for x in t])  # a second plant, offset clock
    g = grid_check(two_graphs, 2_000_000)
    assert g['off_grid'] > 0 and g['count'] == 200


@pytest.mark.parametrize('topic', sorted(topics.TOPICS))
@pytest.mark.parametrize('frame', ['', 'w', 'world_ned', 'base_link_frd'])
def test_probe_parses_what_rclpy_serializes(topic, frame):
    from rclpy.serialization import serialize_message

    from rov_depth_control.ros.messages import make_msg
    msg = make_msg(topic, 12 * 10**9 + 345, -0.125)
    msg.header.frame_id = frame
    assert cdr.decode(serialize_message(msg)) == (12 * 10**9 + 345, -0.125)


def test_probe_parses_status_strings():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    for text in ('', 'ok', 'fallback: estimate stale; hold: reference stale'):
        assert cdr.decode_string(serialize_message(String(data=text))) == text


# ---------------------------------------------------------------- rov-depth sil, real nodes

LOW_RATE = {'plant_rate': 100.0, 'control_rate': 50.0}


def write_params(path, values):
    import yaml
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}))
    return path


def run_cli(*args, timeout=240):
    return subprocess.run([str(ROV_DEPTH), 'sil', *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def mcap_sequences(bag_dir):
    """
    Return the publisher sequence number of every message, per topic.

    Read with the mcap library.
    """
    from mcap.reader import make_reader
    seqs = {}
    for path in Path(bag_dir).glob('*.mcap'):
        with open(path, 'rb') as f:
            for _s, channel, message in make_reader(f).iter_messages():
                seqs.setdefault(channel.topic, []).append(message.sequence)
    return seqs


def test_sil_two_cases_real_time(tmp_path):
    """The whole command: bags, Table 1, Figure 3, and bags that miss nothing."""
    import numpy as np

    from rov_depth_control.analysis.table1 import align
    from rov_depth_control.bag import read_series

    out = tmp_path / 'out'
    # --accept-degraded: this test is about the command's mechanics; whether a loaded
    # machine met the deadline budget is the case's status, checked for a reason below.
    proc = run_cli('--out', out, '--estimators', 'none,perceptron', '--duration', 4,
                   '--accept-degraded')
    assert proc.returncode == 0, proc.stderr
    assert 'Traceback' not in proc.stderr
    table = json.loads((out / 'table1.json').read_text())
    assert {'cases', 'paper', 'scenario'} <= set(table)
    assert list(table['cases']) == ['none', 'perceptron']
    for case, cell in table['cases'].items():
        assert {'u_mse', 'z_err_mse'} <= set(cell)
        assert 0 < cell['u_mse'] < 1e6 and 0 < cell['z_err_mse'] < 1.0
        assert set(table['paper'][case]) >= {'u_mse', 'z_err_mse'}
    assert table['scenario']['duration'] == 4.0
    assert (out / 'table1.md').read_text().startswith('Table 1')
    png = (out / 'figure3.png').read_bytes()
    assert png[:8] == b'\x89PNG\r\n\x1a\n' and len(png) > 10_000

    run = json.loads((out / 'sil_run.json').read_text())
    assert run['status'] in ('ok', 'degraded'), run['status']
    for case in ('none', 'perceptron'):
        rec = run['cases'][case]
        # ok, or degraded naming what was late (never a bare word).
        assert rec['status'] == 'ok' or (rec['status'].startswith('degraded: ') and
                                         ' at t = ' in rec['status']), rec['status']
        assert (run['status'] == 'ok') == all(run['cases'][c]['status'] == 'ok'
                                              for c in ('none', 'perceptron'))
        # Every node ended on SIGINT by itself; the recorder finalized its bag.
        assert 'escalations' not in rec and rec['exit_codes']['recorder'] == 0, rec
        series = read_series(out / case)
        seqs = mcap_sequences(out / case)
        t0 = series[topics.REF_DEPTH].stamp_ns[0]
        t_end = t0 + 4 * 10**9 - 5_000_000  # the last control tick of the experiment
        for topic in (topics.DEPTH, topics.THRUST, topics.DISTURBANCE_ESTIMATE):
            st = series[topic].stamp_ns
            n = len(st)
            counts = rec['message_counts'][topic]
            published = counts['published']  # the publisher's last sequence number
            q = seqs[topic]
            assert counts['bag'] == n > 0 and sorted(set(q)) == q
            # From the publisher's first message, or from before t = 0, to its last,
            # or past the experiment's end (what it sent before the recorder had
            # matched it, or while it was being stopped, is not part of the run).
            assert q[0] == 1 or st[0] < t0, (case, topic, counts)
            assert q[-1] == published or st[-1] >= t_end, (case, topic, counts)
            # Whatever is missing in between is exactly what the recorder reported
            # missing (never a silent loss) ...
            assert n + counts['recorder_reported_gaps'] == q[-1] - q[0] + 1, counts
        # ... and on a machine that keeps up, that is nothing: bag == publishers.
        assert rec['recorder_missed'] == 0, (
            f"{case}: recorder missed {rec['recorder_missed']} (machine overloaded? "
            f"CPU shares {rec['cpu_share']})")
        # The loop controlled the vehicle: the error of the last second is well below
        # the initial one (z(0) = 0.5 m, z_d(0) = 0: FL halves it within ~1.7 s).
        al = align(series)
        early, late = np.abs(al.z_err[al.t < 0.1]), np.abs(al.z_err[(al.t > 3) & (al.t < 4)])
        assert np.sqrt(np.mean(late ** 2)) < 0.5 * np.sqrt(np.mean(early ** 2))
    assert find_run_processes(str(out)) == []


@pytest.mark.parametrize('make_args, expect', [
    (lambda d: ['--estimators', 'none,bogus'], "unknown controller 'bogus'"),
    (lambda d: ['--params-file', d / 'missing.yaml'], 'cannot read params file'),
    (lambda d: ['--params-file', d], 'cannot read params file'),
    (lambda d: ['--params-file', write_params(d / 'bad.yaml', {'mass': -1.0})],
     "'mass'"),
    (lambda d: ['--timeout', '-3'], '--timeout'),
    (lambda d: ['--duration', '0'], "'duration'"),
])
def test_bad_input_one_line_exit_2_nothing_started(tmp_path, make_args, expect):
    out = tmp_path / 'out'
    proc = run_cli('--out', out, *make_args(tmp_path), timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('rov-depth sil: error: '), proc.stderr
    assert expect in lines[0]
    assert not out.exists()  # validated before anything was created or started
    assert find_run_processes(str(out)) == []


def test_unwritable_out_and_existing_bag(tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    proc = run_cli('--out', blocker / 'out', timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"rov-depth sil: error: cannot write to --out '{blocker / 'out'}': Not a directory"]
    out = tmp_path / 'out'
    (out / 'none').mkdir(parents=True)
    (out / 'none' / 'metadata.yaml').write_text('an earlier recording')
    proc = run_cli('--out', out, '--estimators', 'none', timeout=60)
    assert proc.returncode == 2
    assert 'exists already' in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == ['none']


def _wait_for_file(path, proc, timeout, containing=''):
    def there():
        return path.exists() and containing in path.read_text(errors='replace')
    return wait_until(lambda: there() or proc.poll() is not None, timeout)


def _start_low_rate_run(tmp_path, out):
    """Start a 60 s low-rate ``rov-depth sil --estimators none`` run into ``out``."""
    params = write_params(tmp_path / 'low.yaml', LOW_RATE)
    # SIGINT at its default in the child: a test run started as a background job
    # inherits SIGINT ignored, and a user's Ctrl-C is what this test is about.
    return subprocess.Popen([str(ROV_DEPTH), 'sil', '--out', str(out), '--estimators', 'none',
                             '--duration', '60', '--params-file', str(params)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def test_ctrl_c_stops_every_child_and_leaves_readable_bags(tmp_path):
    from rov_depth_control.bag import read_series
    out = tmp_path / 'out'
    proc = _start_low_rate_run(tmp_path, out)
    try:
        # The trajectory's log appears when the graph is up and the run has begun; its
        # first line (the loop's cpu_slice request) once the node runs: a SIGINT while
        # its interpreter still starts would end it with Python's own error (exit 1).
        assert _wait_for_file(out / 'logs' / 'none' / 'trajectory.log', proc, 60,
                              containing='[trajectory]:')
        assert proc.poll() is None, proc.communicate()
        children = find_run_processes(str(out))
        assert len(children) == 5
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1] == 'rov-depth sil: interrupted'
    assert find_run_processes(str(out)) == []
    assert all(pid_gone(p) for p in children)
    series = read_series(out / 'none')  # finalized by the recorder, no repair needed
    assert len(series[topics.DEPTH].stamp_ns) > 0
    run = json.loads((out / 'sil_run.json').read_text())
    assert run['status'] == 'interrupted' and run['cases']['none']['status'] == 'interrupted'
    # Each ended on the SIGINT it was sent: by its handler (0), or by Python's default
    # action if it came before the node had started (-SIGINT); none needed more.
    assert set(run['cases']['none']['exit_codes'].values()) <= {0, -signal.SIGINT}
    assert 'escalations' not in run['cases']['none']


def test_a_node_dying_is_one_line_naming_it(tmp_path):
    out = tmp_path / 'out'
    proc = _start_low_rate_run(tmp_path, out)
    try:
        assert _wait_for_file(out / 'logs' / 'none' / 'trajectory.log', proc, 60)
        plant = [p for p in find_run_processes(str(out))
                 if Path(f'/proc/{p}/cmdline').read_bytes().split(b'\0')[1].endswith(b'/plant')]
        assert len(plant) == 1
        os.kill(plant[0], signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1
    line = err.strip().splitlines()[-1]
    assert line.startswith("rov-depth sil: error: node 'plant' was killed by SIGKILL"), err
    assert line.endswith(f"(logs: {out / 'logs'})")
    assert find_run_processes(str(out)) == []
    run = json.loads((out / 'sil_run.json').read_text())
    assert "node 'plant' was killed by SIGKILL" in run['error']


def test_lockstep_stall_is_reported_naming_the_node(tmp_path):
    """A node that stops (SIGSTOP) in lockstep: no deadlock, one line naming it."""
    import domain_coordinator
    out = tmp_path / 'out'
    out.mkdir()
    params = write_params(tmp_path / 'low.yaml', LOW_RATE)
    cfg = prepare(out, ['none'], params, {'duration': 60.0}, lockstep=True, timeout=30.0)
    write_params_file(cfg.params_file, cfg.scenario)
    with domain_coordinator.domain_id() as dom:
        with CaseRun(cfg, 'none', dom) as cr:
            cr.start_graph()
            cr.start_trajectory()
            depth = cr.probe.watches[topics.DEPTH]
            cr.probe.wait_for(lambda: depth.count > 50, 30, 'lockstep running', cr.sup)
            controller = cr.sup.children['controller']
            cr.cfg.timeout = 3.0  # the no-progress timeout
            os.kill(controller.pid, signal.SIGSTOP)
            try:
                with pytest.raises(SilError) as err:
                    cr.run_lockstep()
            finally:
                os.kill(controller.pid, signal.SIGCONT)
    msg = str(err.value)
    # The controller is named; or, when it was stopped right after publishing a thrust
    # that reached the probe but not yet a consumer (a stopped reliable writer cannot
    # resend), a consumer of /rov/thrust that the probe believes has its input: the
    # plant (stepping on it) or the trajectory (publishing ahead of it).
    named = re.match(r"node '(\w+)' stopped progressing \(no progress for 3 s; last outputs: "
                     r'plant (\d+), controller (\d+), estimator (\d+), trajectory (\d+)\)', msg)
    assert named, msg
    node, plant, ctl, est, traj = named.groups()
    counts = {'plant': int(plant), 'controller': int(ctl), 'estimator': int(est),
              'trajectory': int(traj)}
    t_p, t_c = schedule.period_ns(LOW_RATE['plant_rate']), \
        schedule.period_ns(LOW_RATE['control_rate'])
    waits_for = {'plant': schedule.tick_for_step(counts['plant'], t_p, t_c),
                 'trajectory': counts['trajectory'] - schedule.LOCKSTEP_REFERENCE_AHEAD}
    assert node == 'controller' or (node in waits_for
                                    and waits_for[node] == counts['controller']), msg
    assert '\n' not in msg
    assert find_run_processes(str(out)) == []


def test_lockstep_shortfall_names_each_incomplete_topic(tmp_path):
    cfg = prepare(tmp_path, ['none'], None, {'duration': 0.1}, lockstep=True)
    # 0.1 s: 20 control ticks; the last tick (95 ms) uses plant sample 47.
    assert (cfg.n_ticks, cfg.n_samples) == (20, 48)
    complete = dict.fromkeys(topics.TOPICS, 20)
    complete.update(dict.fromkeys(PUBLISHES['plant'], 48))
    assert lockstep_shortfall(cfg, complete) == []
    short = dict(complete, **{topics.REF_DEPTH: 7})
    del short[topics.DISTURBANCE]
    assert lockstep_shortfall(cfg, short) == [
        f'{topics.DISTURBANCE} 0 of 48 messages', f'{topics.REF_DEPTH} 7 of 20 messages']


def test_fastdds_profile_is_written_unless_the_user_has_one(tmp_path, monkeypatch):
    # A private copy of the environment: nothing set here outlives the test.
    monkeypatch.setattr(os, 'environ', {k: v for k, v in os.environ.items()
                                        if k not in PROFILE_ENV})
    path = use_fastdds_profile(tmp_path / 'logs')
    assert path == str((tmp_path / 'logs' / OWN_PROFILE_NAME).absolute())
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == path
    text = Path(path).read_text()
    assert '<heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec>' in text
    # Loopback UDP only: no builtin (shared-memory) transport, every locator on 127.0.0.1.
    assert '<useBuiltinTransports>false</useBuiltinTransports>' in text
    assert '<type>UDPv4</type>' in text and 'SHM' not in text.split('-->')[-1]
    env = child_env(7, 'm')
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == path
    # LOCALHOST would make rmw_fastrtps add shared memory; the profile keeps discovery local.
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    # The user's own file wins, unchanged, under either variable name, with LOCALHOST.
    del os.environ['FASTRTPS_DEFAULT_PROFILES_FILE']
    os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = '/their/own.xml'
    assert use_fastdds_profile(tmp_path / 'other') == '/their/own.xml'
    assert not (tmp_path / 'other').exists()
    assert child_env(7, 'm')['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
