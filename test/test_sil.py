"""``rov-depth sil`` and its supervisor (rov_depth_control.sil).

The supervisor is first tested against small dummy child processes (fast, no
ROS); then the real command runs two short cases on the node graph.
"""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rov_depth_control import sil, topics

VENV_BIN = Path(sys.executable).parent
ROV_DEPTH = VENV_BIN / 'rov-depth'

# A stand-in for a node: says 'ready' once its handlers are in place, then
# behaves as its mode says when signalled.
DUMMY = textwrap.dedent('''\
    import signal, sys, time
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
        time.sleep(1)
''')


@pytest.fixture
def dummy(tmp_path):
    path = tmp_path / 'dummy_node.py'
    path.write_text(DUMMY)
    return lambda mode: [sys.executable, str(path), mode]


def ready(child, timeout=10.0):
    return sil.wait_until(lambda: 'ready' in child.log_path.read_text(), timeout)


def pid_gone(pid):
    """No such process, or a zombie nobody reaped yet (it no longer runs)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except FileNotFoundError:
        return True
    return stat.rsplit(')', 1)[1].split()[0] in ('Z', 'X')


def processes_with_marker(marker):
    """Pids whose environment carries this run's marker (children of a sil run)."""
    found = []
    needle = f'{sil.RUN_MARKER_ENV}={marker}'.encode()
    for p in Path('/proc').iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            env = (p / 'environ').read_bytes()
        except OSError:
            continue
        if needle in env.split(b'\0') and not pid_gone(int(p.name)):
            found.append(int(p.name))
    return found


# ---------------------------------------------------------------- supervisor, dummy children


def test_stop_order_and_sigint(tmp_path, dummy):
    sup = sil.Supervisor(tmp_path / 'logs', os.environ)
    with sup:
        for name in ('recorder', 'plant', 'estimator', 'controller', 'trajectory'):
            assert ready(sup.start(name, dummy('normal')))
        sup.check()  # all alive: no error
    ends = {n: c.ended for n, c in sup.children.items()}
    assert all(c.poll() == 0 for c in sup.children.values())
    assert all(c.signals == ['SIGINT'] for c in sup.children.values())
    # Stopped one after the other in STOP_ORDER, the recorder last.
    order = sorted(ends, key=ends.get)
    assert order == list(sil.STOP_ORDER) + ['recorder']
    assert 'got SIGINT' in (tmp_path / 'logs' / 'recorder.log').read_text()
    assert sup.escalations() == {}


def test_escalation_to_sigterm_and_sigkill(tmp_path, dummy):
    sup = sil.Supervisor(tmp_path / 'logs', os.environ, stop_timeout=0.5, kill_timeout=0.5)
    with sup:
        stubborn = sup.start('plant', dummy('stubborn'))
        deaf = sup.start('controller', dummy('deaf'))
        assert ready(stubborn) and ready(deaf)
    assert stubborn.signals == ['SIGINT', 'SIGTERM'] and stubborn.poll() == 0
    assert deaf.signals == ['SIGINT', 'SIGTERM', 'SIGKILL']
    assert deaf.poll() == -signal.SIGKILL
    assert sup.escalations() == {'plant': 'SIGTERM', 'controller': 'SIGKILL'}


def test_unexpected_exit_names_node_and_last_line(tmp_path, dummy):
    with sil.Supervisor(tmp_path / 'logs', os.environ) as sup:
        ok = sup.start('recorder', dummy('normal'))
        bad = sup.start('estimator', dummy('crash'))
        assert ready(ok)
        assert sil.wait_until(lambda: bad.poll() is not None, 10.0)
        with pytest.raises(sil.SilError) as err:
            sup.check()
    msg = str(err.value)
    assert '\n' not in msg
    assert msg == "node 'estimator' exited with code 3: RuntimeError: boom at start"
    assert ok.poll() == 0  # the others were still cleaned up


def test_a_killed_orchestrator_leaves_no_orphan(tmp_path, dummy):
    """SIGKILL of the supervising process: the parent-death signal ends the child."""
    script = tmp_path / 'orchestrator.py'
    script.write_text(textwrap.dedent(f'''\
        import os, sys, time
        from rov_depth_control import sil
        sup = sil.Supervisor({str(tmp_path / 'logs')!r}, os.environ)
        child = sup.start('plant', {dummy('stubborn')!r})
        assert sil.wait_until(lambda: 'ready' in child.log_path.read_text(), 10)
        print(child.pid, flush=True)
        time.sleep(60)
    '''))
    orch = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(orch.stdout.readline())
        assert not pid_gone(pid)
        orch.kill()
        orch.wait(5)
        assert sil.wait_until(lambda: pid_gone(pid), 10.0), 'child outlived the orchestrator'
        assert 'got SIGTERM' in (tmp_path / 'logs' / 'plant.log').read_text()
    finally:
        orch.kill()
        orch.wait(5)


def test_find_executable_is_this_packages_node():
    for name in sil.NODES:
        exe = sil.find_executable(name)
        assert os.access(exe, os.X_OK)
        assert b'rov_depth_control.nodes.' + name.encode() in exe.read_bytes()
    with pytest.raises(sil.SilError, match="'no_such_node' .* not found"):
        sil.find_executable('no_such_node')


def test_stalled_node_diagnosis():
    t_p, t_c = sil.schedule.period_ns(500.0), sil.schedule.period_ns(200.0)
    # Plant published sample 10 (t = 20 ms) and the controller its tick for it: the
    # plant has its input (tick 4 for step 10 -> 11) and did not step.
    last = {'plant': 10, 'controller': 4, 'estimator': 4, 'trajectory': 4}
    assert sil.stalled_nodes(last, t_p, t_c) == ['plant']
    # Sample 10 (t = 20 ms) for tick 4, reference 4 and estimate 3 are there, the
    # plant waits at sample 11 for tick 4: the controller.
    last = {'plant': 11, 'controller': 3, 'estimator': 4, 'trajectory': 4}
    assert sil.stalled_nodes(last, t_p, t_c) == ['controller']
    # No estimate for tick 0 although sample 0 and reference 0 exist; the others wait.
    last = {'plant': 5, 'controller': 0, 'estimator': None, 'trajectory': 2}
    assert sil.stalled_nodes(last, t_p, t_c) == ['estimator']
    # Nothing at all: the plant (the clock) is first to blame.
    assert sil.stalled_nodes(dict.fromkeys(last), t_p, t_c)[0] == 'plant'


def test_grid_check_finds_gaps_and_duplicates():
    t = [i * 2_000_000 for i in range(100)]
    assert sil.grid_check(t, 2_000_000) == {'count': 100, 'span_samples': 100, 'missing': 0,
                                            'duplicates': 0, 'off_grid': 0}
    gappy = t[:40] + t[43:]
    assert sil.grid_check(gappy, 2_000_000)['missing'] == 3
    two_graphs = sorted(t + [x + 700_000 for x in t])  # a second plant, offset clock
    g = sil.grid_check(two_graphs, 2_000_000)
    assert g['off_grid'] > 0 and g['count'] == 200


@pytest.mark.parametrize('topic', sorted(topics.TOPICS))
@pytest.mark.parametrize('frame', ['', 'w', 'world_ned', 'base_link_frd'])
def test_probe_parses_what_rclpy_serializes(topic, frame):
    from rclpy.serialization import serialize_message

    from rov_depth_control.nodes import common
    msg = common.make_msg(topic, 12 * 10**9 + 345, -0.125)
    msg.header.frame_id = frame
    assert sil.parse_stamped(serialize_message(msg)) == (12 * 10**9 + 345, -0.125)


def test_probe_parses_status_strings():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    for text in ('', 'ok', 'fallback: estimate stale; hold: reference stale'):
        assert sil.parse_string(serialize_message(String(data=text))) == text
