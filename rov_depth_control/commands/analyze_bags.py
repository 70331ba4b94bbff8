"""
What ``rov-depth analyze`` says about each bag besides Table 1.

* The Table 1 window: ``duration`` seconds from the first reference sample,
  the duration taken from ``--duration``, else from the scenario the bag's
  recorder was given (metadata.yaml), else from the params file of the
  ``rov-depth sil`` run the bag belongs to (``<bag>/../logs/scenario.yaml``:
  a crashed recorder leaves no metadata, and bag-repair cannot restore it).
* How much of that window the bag covers: a bag that ends early (a crash, a
  stopped node) is *partial*, never a silent Table 1.
* The controller's modes from /rov/controller/status: every episode that is
  not ``ok``, relative to the scenario start.
* Losses: per stream, the samples its stamps' grid expects in the window
  against those in the bag, each gap named with its time; with this
  package's recorder, also what it received, wrote, the publishers' sequence
  gaps and the middleware's lost count (:mod:`..analysis.losses`).
* The world's start from /rov/plant/status (the simulated plant's): the
  stamp of its t = 0, against the first reference sample, and how long the
  vehicle was held before it.

Everything here is computed from the ``{topic: Series}`` contract and the
status messages; :func:`markdown_sections` renders it for table1.md.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .. import deadlines, topics
from ..analysis.losses import loss_phrases, recorder_losses, topic_losses
from ..analysis.series import by_stamp, Series
from ..analysis.table1 import CASE_TITLES
from ..analysis.world import world_text
from ..bag.reader import BagInfo, read_scenario
from ..core.params import ParameterError
from ..core.params_file import read_params_file

NS = 1_000_000_000
# The params file `rov-depth sil` gives every node, relative to a case's bag.
SIL_PARAMS = Path('..') / 'logs' / 'scenario.yaml'


def scenario_duration(bag_dir: Path, info: BagInfo, given: Optional[float] = None
                      ) -> Tuple[Optional[float], Optional[str]]:
    """
    Return the scenario's duration for a bag and where it comes from.

    Parameters
    ----------
    bag_dir : Path
        The bag directory.
    info : BagInfo
        Its metadata (:func:`~rov_depth_control.bag.reader.read_info`).
    given : float, optional
        ``--duration``: wins over what the bag says.

    Returns
    -------
    (float or None, str or None)
        Duration [s] and its source; (None, None) when nothing says.

    """
    if given is not None:
        return float(given), '--duration'
    value = read_scenario(info).get('duration')
    if _positive(value):
        return float(value), "the bag's metadata"
    params = bag_dir / SIL_PARAMS
    if params.is_file():
        try:
            value = read_params_file(params).get('duration')
        except ParameterError:
            value = None
        if _positive(value):
            return float(value), str(params.resolve())
    return None, None


def _positive(value: Any) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0)


def _period_ns(stamps: np.ndarray) -> int:
    """
    Return the stream's sampling period.

    The median step between distinct stamps (0 if unknown).
    """
    steps = np.diff(np.unique(stamps))
    return int(np.median(steps)) if steps.size else 0


def coverage(series: Mapping[str, Series], duration_s: Optional[float],
             t0_ns: Optional[int] = None) -> Dict[str, Any]:
    """
    How much of the Table 1 window the bag's reference, state and thrust cover.

    The window starts at the first reference sample and lasts ``duration_s``
    (None: unknown, then the bag's own span is reported). It is covered where
    every stream Table 1 needs (``topics.REQUIRED_FOR_TABLE1``) has samples: from
    the latest of their first samples (not before the window) to the earliest of
    their last samples plus one period of that stream. Short of the window by
    more than two sampling periods (a grid's phase, not a loss) is partial.

    Parameters
    ----------
    series : mapping
        topic -> Series of one bag (not yet cut to the window).
    duration_s : float or None
        The scenario's duration [s].
    t0_ns : int, optional
        The experiment's t = 0 (the stamp of /rov/reference/start, latched: a
        recorder that joined late has it too), when the bag has it: the window
        starts there, not at the bag's first reference sample.

    Returns
    -------
    dict
        ``start_ns`` (t = 0, or the first reference stamp; None without
        reference), ``duration_s``, ``covered_s``, ``from_s`` and ``to_s``
        (what is covered, from t = 0), ``t0_from`` ('start' or 'first
        reference') and ``partial`` (None when the duration is unknown).

    """
    ref = series.get(topics.REF_DEPTH)
    out: Dict[str, Any] = {'start_ns': None, 'duration_s': duration_s, 'covered_s': 0.0,
                           'from_s': 0.0, 'to_s': 0.0,
                           'partial': None if duration_s is None else True}
    if ref is None or not len(ref.stamp_ns):
        return out
    t0 = int(by_stamp(ref).stamp_ns[0]) if t0_ns is None else int(t0_ns)
    out['t0_from'] = 'first reference' if t0_ns is None else 'start'
    end = None if duration_s is None else t0 + int(round(duration_s * NS))
    begin, finish, slack = t0, None, 0
    for topic in topics.REQUIRED_FOR_TABLE1:
        s = series.get(topic)
        stamps = np.sort(np.asarray(s.stamp_ns)) if s is not None else np.zeros(0, np.int64)
        if end is not None:
            stamps = stamps[stamps < end]
        if not stamps.size:
            finish = t0
            continue
        period = _period_ns(stamps)
        slack = max(slack, 2 * period)
        begin = max(begin, int(stamps[0]))
        last = int(stamps[-1]) + period
        finish = last if finish is None else min(finish, last)
    covered = max(0, (finish if finish is not None else t0) - begin)
    if end is not None:
        covered = min(covered, end - t0)
    out.update(start_ns=t0, covered_s=covered / NS, from_s=(begin - t0) / NS,
               to_s=(begin - t0 + covered) / NS)
    if duration_s is not None:
        out['partial'] = covered < end - t0 - slack
        out['late_start'] = begin - t0 > slack
    return out


def stream_gaps(series: Mapping[str, Series], cov: Mapping[str, Any],
                duration_s: Optional[float]) -> Dict[str, Dict[str, float]]:
    """
    Largest stamp gap of each analysed stream in the Table 1 window (:mod:`deadlines`).

    Each stream's period is taken from its own stamps (any bag, any rates).
    """
    if cov['start_ns'] is None:
        return {}
    start = cov['start_ns']
    span = cov['to_s'] if duration_s is None or cov['partial'] else duration_s
    periods = {t: _period_ns(np.asarray(s.stamp_ns)) for t, s in series.items()
               if t in topics.TOPICS and len(s.stamp_ns) > 1}
    return deadlines.stream_gaps(series, {t: p for t, p in periods.items() if p > 0}, start,
                                 start + int(round(span * NS)))


def bag_losses(series: Mapping[str, Series], info: BagInfo, cov: Mapping[str, Any],
               duration_s: Optional[float]) -> Dict[str, Dict[str, Any]]:
    """
    Return each stream's losses in the Table 1 window (:func:`.losses.topic_losses`).

    The stamps' grid inside the window (all of the bag without a reference
    sample), gaps from the first reference sample; the recorder's own counts
    where the bag has them (this package's recorder), over the whole bag.
    """
    start = cov['start_ns']
    stamps = {}
    for topic, s in series.items():
        st = np.asarray(s.stamp_ns)
        if start is not None:
            span = cov['to_s'] if duration_s is None or cov['partial'] else duration_s
            st = st[(st >= start) & (st < start + int(round(span * NS)))]
        stamps[topic] = st
    return topic_losses(stamps, recorder_losses(info.custom_data), origin_ns=start)


def _loss_lines(doc: Mapping[str, Any]) -> List[str]:
    losses = doc.get('losses')
    if not losses:
        return []
    counted = any(e['recorder'] for e in losses.values())
    phrases = loss_phrases(losses)
    if not phrases:
        return ["- losses: none (every stream complete on its stamps' grid"
                + (', nothing lost by the recorder)' if counted else
                   '; no recorder counts in the bag)')]
    # A grid sample missing without a loss is a loop's skipped tick (the stamp gaps' budget
    # judges it); a bag without the recorder's counts cannot tell the two apart.
    head = '**losses**' if doc.get('lost') else 'losses'
    lines = [f'- {head}: ' + '; '.join(phrases)
             + ('' if doc.get('lost') or not counted else
                ' (none lost by the recorder: ticks the publishers skipped)'), '',
             '  | topic | expected (grid) | in bag | missing | received | written | '
             'sequence gaps | middleware lost |', '  |---|---|---|---|---|---|---|---|']
    for topic, e in losses.items():
        g, r = e['grid'] or {}, e['recorder'] or {}
        lines.append(f"  | {topic} | {g.get('expected', '-')} | {g.get('in_bag', '-')} | "
                     f"{g.get('missing', '-')} | {r.get('received', '-')} | "
                     f"{r.get('written', '-')} | {r.get('sequence_gaps', '-')} | "
                     f"{r.get('middleware_lost', '-')} |")
    return lines + ['']


def _origin(cov: Mapping[str, Any]) -> str:
    return ('t = 0 of /rov/reference/start' if cov.get('t0_from') == 'start'
            else 'the first reference sample')


def partial_text(cov: Mapping[str, Any]) -> str:
    """
    Say what of the window a partial case covers.

    'partial: covers 18.6 of 40 s', or for a bag that starts after t = 0 (a
    restarted recorder's) 'partial: covers t = 12.3 to 40.0 s of 40 s'.
    """
    if cov.get('late_start'):
        return (f"partial: covers t = {cov['from_s']:.1f} to {cov['to_s']:.1f} s of "
                f"{cov['duration_s']:g} s")
    return f"partial: covers {cov['covered_s']:.1f} of {cov['duration_s']:g} s"


def mode_episodes(statuses: Sequence[Tuple[int, str]], start_ns: int, end_ns: int
                  ) -> List[Dict[str, Any]]:
    """
    Return the controller's episodes that are not ``ok`` and overlap [start, end).

    Parameters
    ----------
    statuses : sequence of (int, str)
        (receive time [ns], text) of each status message, in order
        (:func:`~rov_depth_control.bag.reader.read_statuses`); each starts an
        episode lasting until the next message with another text.
    start_ns, end_ns : int
        The window: the scenario start (first reference sample) and the end of
        what the bag covers.

    Returns
    -------
    list of dict
        ``status`` (its text), ``start_s`` (relative to ``start_ns``, negative
        when it began before), ``duration_s`` and ``until_end`` (still in effect
        at ``end_ns``: its duration is up to there).

    """
    changes: List[Tuple[int, str]] = []
    for t, text in statuses:
        if not changes or text != changes[-1][1]:  # a repeated text is the same episode
            changes.append((int(t), text))
    out = []
    for i, (t, text) in enumerate(changes):
        following = changes[i + 1][0] if i + 1 < len(changes) else None
        stop = end_ns if following is None else following
        if text == topics.STATUS_OK or t >= end_ns or stop <= start_ns:
            continue
        out.append({'status': text, 'start_s': (t - start_ns) / NS,
                    'duration_s': max(0, stop - t) / NS, 'until_end': following is None})
    return out


def _world_line(world: Optional[Mapping[str, Any]]) -> str:
    if world is None:
        return (f'- world start: not recorded ({topics.PLANT_STATUS} is not in the bag: '
                'a real vehicle, or no simulated plant)')
    text = world_text(world)
    return f'- world start: {"**" + text + "**" if world["t0_ns"] is None else text}'


def markdown_sections(result: Mapping[str, Any]) -> str:
    """One short section per case: its bag, the window it covers and the controller's modes."""
    bags = result.get('bags') or {}
    if not bags:
        return ''
    lines = ['', '## Bags']
    for case, doc in bags.items():
        title = CASE_TITLES.get(case, case)
        lines += ['', f'### {title}' + (f' ({case})' if title != case else ''), '',
                  f"- bag: {doc['bag']}"]
        cov = doc['coverage']
        if cov['duration_s'] is None:
            lines.append(f"- window: all of the bag, {cov['covered_s']:.1f} s (no scenario "
                         'duration known: give --duration)')
        elif cov['partial']:
            lines.append(f"- **{partial_text(cov)}** (window: {cov['duration_s']:g} s from "
                         f"{_origin(cov)}, duration from {doc['duration_from']}); "
                         'Table 1 is over what the bag holds')
        else:
            lines.append(f"- window: {cov['duration_s']:g} s from {_origin(cov)} "
                         f"(duration from {doc['duration_from']}), covered")
        gaps = doc.get('stream_gaps') or {}
        if gaps:
            worst = max(gaps.items(), key=lambda kv: kv[1]['periods'])
            lines.append(f"- largest stamp gap: {worst[0]} {worst[1]['gap_s'] * 1e3:.1f} ms "
                         f"({worst[1]['periods']:.1f} periods) at t = {worst[1]['at_s']:.2f} s; "
                         f'budget {deadlines.BUDGET_S * 1e3:g} ms'
                         + ('' if not doc.get('late') else ': **' + '; '.join(doc['late'])
                            + '**'))
        lines += _loss_lines(doc)
        lines.append(_world_line(doc.get('world_start')))
        modes = doc['controller_modes']
        if modes is None:
            lines.append(f'- controller modes: not recorded ({topics.CONTROLLER_STATUS} '
                         'is not in the bag)')
        elif not modes:
            lines.append('- controller modes: ok throughout the window')
        else:
            lines += ['- controller modes other than ok (start from the first reference '
                      'sample):', '', '  | mode | start [s] | duration [s] |',
                      '  |---|---|---|']
            for ep in modes:
                dur = f"{ep['duration_s']:.3f}" + (' (to the end)' if ep['until_end'] else '')
                lines.append(f"  | {ep['status']} | {ep['start_s']:.3f} | {dur} |")
    return '\n'.join(lines) + '\n'
