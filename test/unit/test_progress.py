"""The progress of ``rov-depth sil``: an updating line per case on a terminal, else plain lines."""

import io

from rov_depth_control.sil.progress import Progress


class Terminal(io.StringIO):

    def isatty(self):
        return True


def _run(stream):
    progress = Progress(stream, every=0.0)
    for case in ('none', 'perceptron'):
        progress.line(f'sil {case}: starting')
        for i in range(5):
            progress.update(case, i * 1.0, 4, mode='ok' if i < 3 else 'safe: state stale',
                            late_s=0.002 * i)
        progress.clear()
        progress.line(f'sil {case}: done')
    return stream.getvalue()


def test_plain_lines_when_not_a_terminal():
    lines = _run(io.StringIO()).splitlines()
    assert '\r' not in ''.join(lines)
    assert lines[:3] == ['sil none: starting', 'sil none: 0.0/4 s, mode ok, late max 0.0 ms',
                         'sil none: 1.0/4 s, mode ok, late max 2.0 ms']
    assert 'sil perceptron: 4.0/4 s, mode safe: state stale, late max 8.0 ms' in lines
    assert lines[-1] == 'sil perceptron: done'


def test_one_updating_line_per_case_on_a_terminal():
    text = _run(Terminal())
    # Each case's line is redrawn in place (\r) and ends once, left on the screen.
    finished = [line.rsplit('\r', 1)[-1] for line in text.split('\n') if '\r' in line]
    bars = [line for line in finished if '/4 s |' in line]
    assert len(bars) == 2, finished
    assert bars[0].startswith('sil none 4.0/4 s |') and bars[1].startswith('sil perceptron 4.0')
    assert all(b.endswith('mode safe: state stale, late max 8.0 ms') for b in bars), bars
    assert 'sil none: done' in text and 'sil perceptron: starting' in text
