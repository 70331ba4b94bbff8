"""
Progress of a run on stderr: one updating line per case on a terminal, plain lines elsewhere.

On a terminal each case gets a tqdm bar (as ``rov-depth compare`` has) that stays
on the screen when the case ends: how far the experiment is, the controller's
mode and the largest lateness so far. Elsewhere (a log file, a pipe) the same
facts are a plain line every ``every`` seconds.
"""

from __future__ import annotations

import sys
import time
from typing import Optional


def _facts(mode: Optional[str], late_s: Optional[float]) -> str:
    """Return 'mode ok, late max 3.1 ms' (what is known of it)."""
    parts = []
    if mode is not None:
        parts.append(f'mode {mode}')
    if late_s is not None:
        parts.append(f'late max {late_s * 1e3:.1f} ms')
    return ', '.join(parts)


class Progress:
    """Progress on stderr: a tqdm line per case on a terminal, else a line every ``every`` s."""

    def __init__(self, stream=None, every: float = 10.0):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.every = every
        self._last = 0.0
        self._bar = None
        self._case: Optional[str] = None

    def update(self, case: str, done: float, total: float, unit: str = 's',
               mode: Optional[str] = None, late_s: Optional[float] = None) -> None:
        """
        Show how far ``case`` is: ``done`` of ``total`` ``unit``.

        ``mode``: the controller's status; ``late_s``: the largest lateness so far [s].
        """
        if self.tty:
            self._update_bar(case, done, total, unit, _facts(mode, late_s))
            return
        now = time.monotonic()
        if now - self._last < self.every:
            return
        self._last = now
        facts = _facts(mode, late_s)
        self.stream.write(f'sil {case}: {done:.1f}/{total:g} {unit}'
                          + (f', {facts}' if facts else '') + '\n')
        self.stream.flush()

    def _update_bar(self, case: str, done: float, total: float, unit: str, facts: str) -> None:
        from tqdm import tqdm

        if self._bar is None or self._case != case:
            self.clear()
            self._case = case
            self._bar = tqdm(total=total, desc=f'sil {case}', unit=unit, file=self.stream,
                             mininterval=0.2, dynamic_ncols=True, leave=True,
                             bar_format='{desc} {n:.1f}/{total:g} ' + unit
                             + ' |{bar}| {elapsed}{postfix}')
        done = min(max(done, 0.0), total)
        self._bar.set_postfix_str(facts, refresh=False)
        self._bar.update(done - self._bar.n)

    def line(self, text: str) -> None:
        """Write a line of its own (above the bar on a terminal)."""
        if self._bar is not None:
            self._bar.write(text, file=self.stream)
        else:
            self.stream.write(text + '\n')
            self.stream.flush()

    def clear(self) -> None:
        """End the case's line (it stays on the screen); the next update starts a new one."""
        if self._bar is not None:
            self._bar.refresh()
            self._bar.close()
            self._bar = None
        self._case = None
        self._last = 0.0
