"""
Ways of losing data on the real graph, tried as a user meets them.

A full disk under ``rov-depth sil`` and a recorder killed and restarted in the
middle of a run.
"""

import contextlib
import json
import os
from pathlib import Path
import subprocess
import sys
import time

import pytest

from rov_depth_control.analysis.losses import LOSSES_KEY
from rov_depth_control.bag import read_info
from rov_depth_control.bag.reader import mcap_is_complete
from small_disk import mcap_counts, small_filesystem

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
KIB = 1024


def analyzed(out, *bags):
    """Run ``rov-depth analyze`` of ``bags`` into ``out``; return its table1.json."""
    ana = subprocess.run([str(ROV_DEPTH), 'analyze', *map(str, bags), '--out', str(out)],
                         capture_output=True, text=True, timeout=120)
    assert ana.returncode == 0, ana.stderr
    return json.loads((out / 'table1.json').read_text())


def test_a_full_disk_stops_sil_in_one_line_with_a_finalized_partial_bag(tmp_path):
    with small_filesystem(tmp_path / 'fs', 1024 * KIB) as fs:
        out = fs / 'out'
        proc = subprocess.run([str(ROV_DEPTH), 'sil', '--controllers', 'none', '--duration',
                               '20', '--out', str(out)], capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 1, proc.stderr
        errors = [ln for ln in proc.stderr.splitlines() if not ln.startswith('sil none: ')]
        assert len(errors) == 1, proc.stderr
        bag = out / 'none'
        assert errors[0].startswith("rov-depth sil: error: case 'none' stopped: the recorder's "
                                    f'disk is nearly full (stopped recording {bag}: '), errors
        assert f'`rov-depth analyze {bag}` reads it' in errors[0]
        assert 'Traceback' not in proc.stderr
        # Nothing half-written: no temporary file, the bag complete for both readers.
        assert not [p for p in out.rglob('*') if p.name.endswith('.tmp')]
        assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'none_0.mcap']
        assert mcap_is_complete(bag / 'none_0.mcap')
        counts = read_info(bag).counts
        assert counts == mcap_counts(bag / 'none_0.mcap') and sum(counts.values()) > 1000
        # What came after the stop is counted as lost (received, not written), not hidden.
        losses = json.loads(read_info(bag).custom_data[LOSSES_KEY])
        assert sum(e['received'] - e['written'] for e in losses.values()) >= 1
        assert all(e['written'] == counts.get(t, 0) for t, e in losses.items())
        run = json.loads((out / 'sil_run.json').read_text())
        assert run['status'] == 'failed' and run['cases']['none']['exit_codes']['recorder'] == 4
        # analyze reads it and calls it partial, with its coverage.
        cov = analyzed(tmp_path / 'analysis', bag)['bags']['none']['coverage']
        assert cov['partial'] and 0 < cov['covered_s'] < 20, cov
        assert f"holds {cov['covered_s']:.1f} of the run's 20 s" in errors[0]  # sil agrees


def take_all_space(fs, stop):
    """Take every free block of ``fs``, and any freed later, until ``stop`` is set."""
    with open(fs / 'other', 'wb', buffering=0) as f:
        st = os.statvfs(fs)
        with contextlib.suppress(OSError):
            f.write(bytes(st.f_bavail * st.f_frsize))  # at once: one write, not a slope
        while not stop.is_set():
            try:
                f.write(b'\xa5' * 4096)
            except OSError:
                stop.wait(0.002)


def test_a_disk_another_process_fills_up_still_ends_sil_with_a_finalized_bag(tmp_path):
    # Between two checks of the free space another process takes all of it (and any
    # block freed later): the recorder finalizes the bag in the room it holds.
    import threading

    from rov_depth_control import topics
    from rov_depth_control.sil.bags import recorded_topics

    with small_filesystem(tmp_path / 'fs', 8192 * KIB) as fs:
        out = fs / 'out'
        bag = out / 'none'
        proc = subprocess.Popen([str(ROV_DEPTH), 'sil', '--controllers', 'none', '--duration',
                                 '20', '--out', str(out)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        stop = threading.Event()
        other = threading.Thread(target=take_all_space, args=(fs, stop))
        try:
            deadline = time.monotonic() + 120
            while recorded_topics(bag).get(topics.REF_DEPTH, 0) < 400:  # 2 s of the run
                assert proc.poll() is None and time.monotonic() < deadline, proc.poll()
                time.sleep(0.05)
            other.start()
            _, err = proc.communicate(timeout=120)
        finally:
            stop.set()
            if other.is_alive():
                other.join()
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == 1, err
        errors = [ln for ln in err.splitlines() if not ln.startswith('sil none: ')]
        assert len(errors) == 1, err
        assert errors[0].startswith("rov-depth sil: error: case 'none' stopped: the recorder's "
                                    f'disk is full (stopped recording {bag}: its filesystem '
                                    'filled up between two checks of the free space'), errors
        assert 'Traceback' not in err
        print(errors[0])
        # Nothing half-written: no temporary file (the loop reports and sil_run.json could
        # not be written), the bag complete for both readers.
        assert not [p for p in out.rglob('*') if p.name.endswith('.tmp')]
        assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', 'none_0.mcap']
        assert mcap_is_complete(bag / 'none_0.mcap')
        counts = read_info(bag).counts
        assert counts == mcap_counts(bag / 'none_0.mcap') and counts[topics.REF_DEPTH] >= 400
        cov = analyzed(tmp_path / 'analysis', bag)['bags']['none']['coverage']
        assert cov['partial'] and 2.0 <= cov['covered_s'] < 20, cov
        assert f"holds {cov['covered_s']:.1f} of the run's 20 s" in errors[0]


def test_a_restarted_recorder_writes_a_second_bag_and_analyze_names_the_gap(tmp_path):
    import signal

    import domain_coordinator
    import yaml

    from rov_depth_control import topics
    from rov_depth_control.bag.repair import BACKUP_SUFFIX, repair_bag
    from rov_depth_control.sil.bags import recorded_topics
    from rov_depth_control.sil.case import CaseRun
    from rov_depth_control.sil.config import prepare, write_params_file

    duration, kill_at = 9.0, 2.0  # a restart under load takes up to about 5 s of it
    out = tmp_path / 'out'
    out.mkdir()
    params = out / 'low.yaml'  # low rates: the graph, a restart and the test fit 2 cores
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'plant_rate': 100.0, 'control_rate': 50.0}}}))
    cfg = prepare(out, ['none'], params, {'duration': duration}, timeout=20.0)
    write_params_file(cfg.params_file, cfg.scenario)
    first, second = out / 'none', out / 'none.1'
    with domain_coordinator.domain_id() as dom:
        with CaseRun(cfg, 'none', dom, extra_params={'recorder': {'flush_interval': 0.2}}) as cr:
            cr.start_graph()
            cr.start_trajectory()
            ref = cr.probe.watches[topics.REF_DEPTH]
            cr.probe.wait_for(lambda: ref.last_ns and ref.last_ns - cr.t0_ns > kill_at * 1e9,
                              20.0, f'{kill_at:g} s of the run', cr.sup)
            assert cr.sup.kill('recorder', signal.SIGKILL) == -signal.SIGKILL
            killed_at = (ref.last_ns - cr.t0_ns) / 1e9
            left = (first / 'none_0.mcap').read_bytes()
            cr.start_node('recorder')  # as a supervisor would: the same parameters
            need = (topics.DEPTH, topics.THRUST, topics.REF_DEPTH)
            cr.probe.wait_for(lambda: all(map(recorded_topics(second).get, need)), 20.0,
                              'the restarted recorder recording', cr.sup)
            restarted_at = (ref.last_ns - cr.t0_ns) / 1e9
            cr.run_realtime()
    # The first bag is the killed recorder's, untouched by the second one.
    assert (first / 'none_0.mcap').read_bytes() == left
    repair_bag(first)
    assert (first / f'none_0.mcap{BACKUP_SUFFIX}').read_bytes() == left
    doc = analyzed(tmp_path / 'analysis', first, second)
    a, b = doc['bags']['none']['coverage'], doc['bags']['none.1']['coverage']
    assert a['start_ns'] == b['start_ns'] == cr.t0_ns  # one experiment, one t = 0
    # The first covers t = 0 to the kill, less what was not flushed yet (0.2 s); the
    # second from its restart to the end; between them, the restart's gap only.
    assert a['partial'] and a['from_s'] == 0.0 and killed_at - 0.5 < a['to_s'] <= killed_at, a
    assert b['partial'] and killed_at < b['from_s'] <= restarted_at, (b, restarted_at)
    assert b['to_s'] == pytest.approx(duration, abs=0.02), b
    status = doc['case_status']
    assert status['none'].startswith(f"partial: covers {a['covered_s']:.1f} of {duration:g} s")
    assert status['none.1'].startswith(f"partial: covers t = {b['from_s']:.1f} to "
                                       f'{duration:.1f} s of {duration:g} s')
    # ... and the second bag's streams start with that gap, named at t = 0, their only
    # gap: each stream from when the new recorder matched its publisher. The cover begins
    # with the last of the streams Table 1 needs; one it does not need (conventional FL's
    # d_hat) may be matched later, each publisher being discovered on its own.
    gaps = doc['bags']['none.1']['stream_gaps']
    assert all(g['at_s'] == 0.0 for g in gaps.values()), gaps
    needed = [gaps[t]['gap_s'] for t in topics.REQUIRED_FOR_TABLE1]
    assert max(needed) == pytest.approx(b['from_s'], abs=0.03), (gaps, b)
    assert 'degraded: ' in status['none.1'] and 's at t = 0.00 s' in status['none.1']
    assert 'degraded' not in status['none']
    # The status history the new recorder is sent on joining keeps its send times: no
    # episode of zero length at the restart.
    modes = doc['bags']['none.1']['controller_modes']
    assert modes is not None and all(m['duration_s'] > 0 for m in modes), modes
