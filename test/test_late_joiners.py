"""Late joiners do not stall the real-time graph (separate processes, real time).

During a real-time ``rov-depth sil`` case, processes join its domain one after
another and leave again: default-QoS subscribers of the graph's topics, a
second recorder, a parameter client, a subscriber that comes and goes. Each
uses Fast DDS as a user's shell would (shared memory included). The case must
stay within its deadline budget: the bag's largest stamp gap of every analysed
stream and every loop's own largest lateness at most ``deadlines.BUDGET_S``
(a stall, by contrast, is 0.2-0.35 s: 40-70 control periods), no time skipped,
status "ok". And, by construction, the graph's processes never map a Fast DDS
shared-memory segment: the stall's mechanism (a joiner's shared-memory port
opened under a writer's lock) cannot occur.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rov_depth_control import deadlines, sil

VENV_BIN = Path(sys.executable).parent
JOINER = Path(__file__).parent / 'late_joiner.py'
DURATION = 16.0


def _joiner_env(domain: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in sil.PROFILE_ENV}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return env


def _shared_memory_maps(pids):
    """{pid: number of Fast DDS shared-memory segments mapped} of the live ones."""
    out = {}
    for pid in pids:
        try:
            maps = Path(f'/proc/{pid}/maps').read_text()
        except OSError:
            continue
        out[pid] = sum('/dev/shm/fastrtps' in line for line in maps.splitlines())
    return out


@pytest.mark.timeout(180)
def test_joiners_do_not_stall_the_real_time_graph(tmp_path):
    out = tmp_path / 'run'
    proc = subprocess.Popen(
        [str(VENV_BIN / 'rov-depth'), 'sil', '--estimators', 'none', '--duration',
         str(DURATION), '--out', str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, domain = [], None
    try:
        for line in proc.stdout:
            lines.append(line)
            if 'starting on ROS_DOMAIN_ID' in line:
                domain = int(line.split()[-1])
            if domain is not None and '/' in line and ' s' in line:  # progress: running
                break
        assert domain is not None, ''.join(lines)
        env = _joiner_env(domain)
        marker = str(out.absolute())
        joined, shm = [], {}
        for kind in ('subscriber', 'recorder', 'params', 'blink', 'subscriber'):
            t0 = time.monotonic()
            if kind == 'recorder':
                rec = subprocess.Popen(
                    [str(VENV_BIN / 'recorder'), '--ros-args', '-p',
                     f'bag_path:={tmp_path / "second_bag"}'], env=env,
                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                time.sleep(2.0)
                shm.update(_shared_memory_maps(sil.find_run_processes(marker)))
                rec.send_signal(signal.SIGINT)
                joined.append((kind, rec.communicate(timeout=20)[0].strip()[-200:]))
            else:
                j = subprocess.run([sys.executable, str(JOINER), kind, str(domain), '1.5'],
                                   env=env, capture_output=True, text=True, timeout=60)
                assert j.returncode == 0, j.stderr[-2000:]
                joined.append((kind, j.stdout.strip()))
                shm.update(_shared_memory_maps(sil.find_run_processes(marker)))
            assert time.monotonic() - t0 < 20
        rest, _ = proc.communicate(timeout=120)
        lines.append(rest)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=60)
    text = ''.join(lines)
    assert proc.returncode == 0, text
    # The joiners were there: the subscribers received the graph's messages.
    assert all(int(what.split()[1]) > 0 for kind, what in joined
               if kind in ('subscriber', 'blink', 'params')), joined
    assert shm and not any(shm.values()), shm

    case = json.loads((out / 'sil_run.json').read_text())['cases']['none']
    evidence = case['deadlines']
    assert case['status'] == 'ok', case['status']
    budget = deadlines.BUDGET_S
    for topic, gap in evidence['streams'].items():
        assert gap['gap_s'] <= budget, (topic, gap)
    for node, rec in evidence['loops'].items():
        assert rec is not None, node
        assert rec['largest_late_ns'] <= budget * deadlines.NS, (node, rec)
        assert rec['skipped_ns'] == 0, (node, rec)
    # Reported for the record (pytest -s): the figures of this run.
    print({t: round(g['periods'], 2) for t, g in evidence['streams'].items()})
    print({n: (r['largest_late_ns'] / 1e6, r['late_ticks'], r['ticks'])
           for n, r in evidence['loops'].items()})
