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

from mcap.reader import make_reader
import pytest

from rov_depth_control.analysis.losses import LOSSES_KEY
from rov_depth_control.bag import read_info
from rov_depth_control.bag.reader import mcap_is_complete

ROV_DEPTH = Path(sys.executable).parent / 'rov-depth'
KIB = 1024


@contextlib.contextmanager
def small_filesystem(path, size):
    """Mount a tmpfs of ``size`` bytes at ``path`` for the block (root only)."""
    if os.geteuid() != 0:
        pytest.skip('mounting a tmpfs needs root')
    path.mkdir()
    proc = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size}', 'tmpfs', str(path)],
                          capture_output=True, text=True)
    if proc.returncode:
        pytest.skip(f'cannot mount a tmpfs: {proc.stderr.strip()}')
    try:
        yield path
    finally:
        subprocess.run(['umount', '-l', str(path)], check=True)


def mcap_counts(mcap):
    """Messages per topic, read with the mcap library (not rosbags)."""
    counts = {}
    with open(mcap, 'rb') as f:
        for _, channel, _ in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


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
        ana = subprocess.run([str(ROV_DEPTH), 'analyze', str(bag), '--out',
                              str(tmp_path / 'analysis')], capture_output=True, text=True,
                             timeout=120)
        assert ana.returncode == 0, ana.stderr
        cov = json.loads((tmp_path / 'analysis' / 'table1.json').read_text())['bags']['none'][
            'coverage']
        assert cov['partial'] and 0 < cov['covered_s'] < 20, cov
        assert f"holds {cov['covered_s']:.1f} of the run's 20 s" in errors[0]  # sil agrees
