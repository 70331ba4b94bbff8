"""
Messages lost, per topic, counted where a user looks (ROS-free).

Two kinds of evidence, both per topic:

* **the stamps' grid** (any bag of stamped streams, foreign ones included): a
  stream published on a fixed period has ``(last - first) / period + 1``
  samples; every stamp of that grid the bag lacks is *missing*, and each run
  of missing stamps is a gap named with its time. A loop that skipped a tick
  leaves a missing stamp too (the deadline accounting says why), so missing is
  what the data lacks, not necessarily what the middleware lost.
* **the recorder's own counts** (this package's recorder, in the bag's
  ``custom_data``): messages received from the middleware, written to the
  bag, the jumps in the publisher's sequence numbers, and the middleware's
  own lost-sample count. *Lost* = the larger of the sequence gaps and the
  middleware's count (a lost message is usually both) plus what was received
  but not written: messages a publisher sent that are not in the bag.

:class:`StampTally` keeps the grid count of a stream online (the recorder's,
in bounded memory); :func:`grid_losses` computes it from the stamps of a bag.
"""

from __future__ import annotations

from collections import deque
import json
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

NS = 1_000_000_000
# custom_data key of the recorder's per-topic counts (JSON {topic: counts}).
LOSSES_KEY = 'rov_depth_control.recorder.losses'
# Gaps listed per topic, largest first; the counts cover them all.
LISTED_GAPS = 10
# A step is a gap when it spans at least 1.5 periods: jitter of half a period is not a loss.
GAP_STEPS = 1.5
# Samples on each side of a long step that tell a late tick from a missing one.
_SIDE = 16
# Samples the period is estimated over (updated every so many), and the span of the
# steps it is the median of: a span between two samples on time is that many periods
# whatever the lateness between them, and a median of spans ignores a gap.
_PERIOD_STEPS = 64
_SPAN = 8


def _period(stamps) -> int:
    """Return the period of the recent stamps: the median of their spans of :data:`_SPAN`."""
    st = np.asarray(stamps, dtype=np.int64)
    span = min(_SPAN, st.size - 1)
    if span < 1:
        return 0
    return int(round(float(np.median(st[span:] - st[:-span])) / span))


def _grid(first: int, last: int, distinct: int, period: int, gaps: List[tuple],
          origin_ns: Optional[int]) -> Dict[str, Any]:
    missing = sum(n for _, n in gaps)
    origin = first if origin_ns is None else origin_ns
    listed = sorted(gaps, key=lambda g: (-g[1], g[0]))[:LISTED_GAPS]
    return {'first_ns': first, 'period_s': period / NS, 'expected': distinct + missing,
            'in_bag': distinct, 'missing': missing,
            'gaps': [{'at_s': round((t - origin) / NS, 6), 'missing': n}
                     for t, n in sorted(listed)]}


def grid_losses(stamp_ns, origin_ns: Optional[int] = None) -> Dict[str, Any]:
    """
    Count a stamped stream's samples against its grid (:class:`StampTally`).

    Parameters
    ----------
    stamp_ns : array of int
        The header stamps of the stream [ns], in any order (repeats count once).
    origin_ns : int, optional
        The time gaps are given from (the experiment's t = 0); by default the
        first stamp.

    Returns
    -------
    dict
        ``first_ns`` (the first stamp), ``period_s`` (the period at the end),
        ``expected`` (``in_bag`` plus ``missing``), ``in_bag`` (distinct
        stamps), ``missing`` and ``gaps`` (up to :data:`LISTED_GAPS`, the
        largest, in time order: ``at_s`` the first missing sample's time from
        the origin, ``missing`` how many in a row).

    """
    st = np.unique(np.asarray(stamp_ns, dtype=np.int64))
    d = np.diff(st)
    if d.size and d.max() < 1.2 * d.min():
        # Steps all within 20 %: no step is 1.5 periods, so the tally would find no gap
        # (it costs ~4 us a stamp; a bag of the graph holds millions).
        return _grid(int(st[0]), int(st[-1]), int(st.size),
                     _period(st[-(_PERIOD_STEPS + _SPAN):]), [], origin_ns)
    tally = StampTally()
    for t in st.tolist():
        tally.add(t)
    return tally.result(origin_ns)


class StampTally:
    """
    The grid count of one stamped stream, online, in bounded memory.

    A stream stamped on a grid (the plant's samples) or when published (a
    loop's ticks, on a steady schedule but each late by its own jitter) has
    steps of one period (the median of recent spans of :data:`_SPAN` steps).
    A step of 1.5 periods or more is a gap only if the samples after it keep
    the delay: a late tick is followed by early ones (the schedule catches
    up), so the least lateness over
    :data:`_SIDE` samples on each side tells a late tick (no sample missing)
    from a skipped or lost one (the first samples' steps are judged with the
    period of the first ones alone). Stamps come in the order received
    (a reliable stream's is the publisher's); repeats and older stamps (a
    second publisher) are not on the grid and counted apart.
    """

    def __init__(self) -> None:
        self.count = 0
        self.first: Optional[int] = None
        self.last: Optional[int] = None
        self.repeats = 0
        self._recent: deque = deque(maxlen=2 * _SIDE + 1)
        self._stamps: deque = deque(maxlen=_PERIOD_STEPS + _SPAN)
        self.period = 0
        self._since_period = 0
        self._after = -(2 ** 63)  # the stamp after the last gap found
        self._gaps: List[tuple] = []  # (time of the first missing sample, how many)

    def add(self, stamp_ns: int) -> None:
        """Count one sample stamped ``stamp_ns``."""
        last = self.last
        self.count += 1
        if last is not None and stamp_ns <= last:
            self.repeats += 1
            self.first = min(self.first, stamp_ns)
            return
        if last is None:
            self.first = stamp_ns
            self._stamps.append(stamp_ns)
        else:
            self._stamps.append(stamp_ns)
            self._since_period += 1
            if len(self._stamps) < self._stamps.maxlen or self._since_period >= _PERIOD_STEPS:
                self._since_period = 0
                self.period = _period(self._stamps)
        self.last = stamp_ns
        self._recent.append(stamp_ns)
        if len(self._recent) == self._recent.maxlen:
            # Once full, the middle sample's step; when it fills, the first ones' too.
            first = 1 if self.count - self.repeats == len(self._recent) else _SIDE
            self._gaps += [g for g in map(self._judge, range(first, _SIDE + 1)) if g]

    def _judge(self, i: int) -> Optional[tuple]:
        """Return the gap before ``self._recent[i]`` as (first missing time, count), or None."""
        r, period = self._recent, self.period
        if i < 1 or not period or r[i] - r[i - 1] < GAP_STEPS * period:
            return None
        # Each sample's time less its index's on the grid: its lateness plus the offset
        # of the schedule, plus a period per sample missing before it. Lateness is never
        # negative and some sample of each side is nearly on time, so the sides' minima
        # differ by the missing samples' periods (the left side from the last gap on).
        left = [r[j] - j * period for j in range(i) if r[j] >= self._after]
        right = [r[j] - j * period for j in range(i, len(r))]
        if not left:
            return None
        n = int(round((min(right) - min(left)) / period))
        if n <= 0:
            return None
        self._after = r[i]
        return (r[i - 1] + period, n)

    def result(self, origin_ns: Optional[int] = None) -> Dict[str, Any]:
        """Return the counts as :func:`grid_losses` gives them."""
        if self.first is None:
            return _grid(0, 0, 0, 0, [], origin_ns)
        r = self._recent
        # The steps not judged yet: those of the last samples (with the right side they
        # have), or all of a stream shorter than the window.
        start = _SIDE + 1 if len(r) == r.maxlen else 1
        gaps = self._gaps + [g for g in map(self._judge, range(start, len(r))) if g]
        return _grid(self.first, self.last, self.count - self.repeats, self.period, gaps,
                     origin_ns)


def lost(counts: Mapping[str, Any]) -> int:
    """
    Return the messages a publisher sent that are not in the bag, from the recorder's counts.

    The larger of the sequence gaps and the middleware's lost count, plus what
    was received and not written.
    """
    return (max(int(counts.get('sequence_gaps') or 0), int(counts.get('middleware_lost') or 0))
            + max(0, int(counts.get('received') or 0) - int(counts.get('written') or 0)))


def recorder_losses(custom_data: Mapping[str, str]) -> Optional[Dict[str, Dict[str, Any]]]:
    """Return the recorder's per-topic counts of a bag (``LOSSES_KEY``), or None if it has none."""
    text = custom_data.get(LOSSES_KEY)
    if not text:
        return None
    try:
        doc = json.loads(text)
    except ValueError:
        return None
    return doc if isinstance(doc, dict) else None


def topic_losses(stamps: Mapping[str, Any], recorder: Optional[Mapping[str, Mapping]] = None,
                 origin_ns: Optional[int] = None) -> Dict[str, Dict[str, Any]]:
    """
    Return per topic the grid counts of the bag and, where it said, the recorder's counts.

    Parameters
    ----------
    stamps : mapping
        topic -> header stamps [ns] of the messages in the bag.
    recorder : mapping, optional
        The recorder's counts (:func:`recorder_losses`).
    origin_ns : int, optional
        The time gaps are given from.

    Returns
    -------
    dict
        topic -> ``{'grid': grid_losses(...), 'recorder': counts or None,
        'lost': messages lost (None without the recorder's counts)}``; the
        recorder's topics without stamps too (``grid`` None).

    """
    out: Dict[str, Dict[str, Any]] = {}
    for topic in list(stamps) + [t for t in (recorder or {}) if t not in stamps]:
        rec = (recorder or {}).get(topic)
        out[topic] = {'grid': grid_losses(stamps[topic], origin_ns) if topic in stamps else None,
                      'recorder': rec, 'lost': lost(rec) if rec is not None else None}
    return out


def loss_phrases(losses: Mapping[str, Mapping[str, Any]], grid: bool = True) -> List[str]:
    """
    Return one phrase per topic that lost messages or misses grid samples; empty: none.

    e.g. "/rov/reference/velocity lost 1 message (sequence gaps 1) and misses 1 grid
    sample at t = 2.985 s". ``grid`` False: the messages lost only (a real-time loop
    that skipped a tick misses a grid sample that was never sent).
    """
    out = []
    for topic, entry in losses.items():
        parts = []
        n = entry.get('lost')
        if n:
            rec = entry['recorder']
            why = [f'{k.replace("_", " ")} {rec[k]}' for k in ('sequence_gaps', 'middleware_lost')
                   if rec.get(k)]
            if rec.get('received', 0) > rec.get('written', 0):
                why.append(f"{rec['received'] - rec['written']} received and not written")
            parts.append(f'lost {n} message{"s" if n != 1 else ""} ({", ".join(why)})')
        counts = entry.get('grid') if grid else None
        if counts and counts['missing']:
            at = ', '.join(f"{g['at_s']:.3f} s" + (f" ({g['missing']})" * (g['missing'] > 1))
                           for g in counts['gaps'])
            more = ', ...' if len(counts['gaps']) < _gap_runs(counts) else ''
            parts.append(f"misses {counts['missing']} grid sample"
                         f"{'s' if counts['missing'] != 1 else ''} at t = {at}{more}")
        if parts:
            out.append(f'{topic} ' + ' and '.join(parts))
    return out


def _gap_runs(grid: Mapping[str, Any]) -> int:
    # More runs than listed when the listed ones do not add up to the missing count.
    listed = sum(g['missing'] for g in grid['gaps'])
    return len(grid['gaps']) + (1 if listed < grid['missing'] else 0)
