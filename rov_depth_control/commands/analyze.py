"""
``rov-depth analyze``: Table 1 and Figure 3 from rosbag2 bags (ours or anyone's).

Table 1 is over the scenario's window (``--duration``, or the duration the bag
says it was recorded with; see :mod:`.analyze_bags`); for each bag the output
also says how much of that window it covers (a shorter one is marked partial),
the messages each stream lacks on its stamps' grid (and, for this package's
recorder, what it received, wrote and the middleware lost; a loss is never
"ok") and the controller's modes other than ``ok``.
"""

from __future__ import annotations

from pathlib import Path
import sys

from . import analyze_bags
from .common import writable_dir
from .. import deadlines, topics
from ..analysis.losses import loss_phrases
from ..analysis.report import markdown, write_report
from ..analysis.table1 import MissingData, window
from ..analysis.world import world_start
from ..bag import BagError
from ..bag.reader import read_info, read_series, read_statuses
from ..cli import UsageError


def add_arguments(parser) -> None:
    parser.add_argument('bags', nargs='+', type=Path, metavar='BAG_DIR',
                        help='rosbag2 directories (metadata.yaml + .mcap or .db3); a bag named '
                             'after an estimator kind (none, perceptron, ...) is compared with '
                             'that column of the paper')
    parser.add_argument('--out', required=True, type=Path, metavar='DIR',
                        help='where table1.json, table1.md and figure3.png go')
    parser.add_argument('--labels', metavar='LIST',
                        help='comma-separated case names, one per bag '
                             '(default: bag directory names)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='Table 1 window [s] from the first reference sample (default: the '
                             "scenario's, from the bag's metadata or its rov-depth sil run's "
                             'logs/scenario.yaml; unknown: all of the bag)')


def run(args) -> int:
    labels = ([s.strip() for s in args.labels.split(',')] if args.labels
              else [b.resolve().name for b in args.bags])
    if len(labels) != len(args.bags):
        raise UsageError(f'--labels names {len(labels)} cases for {len(args.bags)} bags')
    if len(set(labels)) != len(labels):
        raise UsageError('two bags have the same case name; give --labels')
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f'--duration {args.duration:g} is not a positive number of seconds')
    cases, bags, durations = {}, {}, set()
    for label, bag in zip(labels, args.bags):
        try:
            # The experiment's start in the same pass over the bag (a pass is most of the time).
            series = read_series(bag, dict(topics.TOPICS, **{
                topics.REFERENCE_START: topics.REFERENCE_START_TYPE}))
            start = series.pop(topics.REFERENCE_START, None)
            info = read_info(bag)
            statuses = read_statuses(bag) if topics.CONTROLLER_STATUS in info.counts else None
            plant_statuses = (read_statuses(bag, topics.PLANT_STATUS)
                              if topics.PLANT_STATUS in info.counts else None)
        except BagError as exc:
            raise UsageError(str(exc)) from None
        duration, source = analyze_bags.scenario_duration(bag, info, args.duration)
        durations.add(duration)
        cases[label] = window(series, duration)
        t0 = int(start.stamp_ns.min()) if start is not None and len(start.stamp_ns) else None
        cov = analyze_bags.coverage(series, duration, t0)
        modes = None
        if statuses is not None and cov['start_ns'] is not None:
            # Episodes up to the end of the window, or of what a partial bag covers.
            span = cov['to_s'] if duration is None or cov['partial'] else duration
            modes = analyze_bags.mode_episodes(statuses, cov['start_ns'],
                                               cov['start_ns'] + int(round(span * 1e9)))
        gaps = analyze_bags.stream_gaps(series, cov, duration)
        losses = analyze_bags.bag_losses(series, info, cov, duration)
        world = (None if plant_statuses is None
                 else world_start(plant_statuses, cov['start_ns']))
        bags[label] = {'bag': str(bag), 'duration_from': source, 'coverage': cov,
                       'controller_modes': modes, 'stream_gaps': gaps, 'world_start': world,
                       'losses': losses, 'lost': loss_phrases(losses, grid=False),
                       'late': deadlines.verdict(gaps, {}, cov['start_ns'] or 0)}
    out = writable_dir(args.out)
    # Partial cases are marked in the table itself, not only in their section.
    # ... and so are cases with a stream gap beyond the deadline budget.
    status = {}
    for c, b in bags.items():
        notes = [analyze_bags.partial_text(b['coverage'])] if b['coverage']['partial'] else []
        if b['lost']:
            notes.append('incomplete: ' + '; '.join(b['lost']))
        if b['late']:
            notes.append('degraded: ' + '; '.join(b['late']))
        status[c] = '; '.join(notes) or 'ok'
    # Each case is already cut to its own window; one scenario duration only if they agree.
    scenario = {'bags': [str(b) for b in args.bags],
                'duration': durations.pop() if len(durations) == 1 else None}
    try:
        result = write_report(out, cases, scenario, source='analyze',
                              extra={'case_status': status, 'bags': bags})
    except MissingData as exc:
        raise UsageError(f'cannot compute Table 1: {exc}') from None
    text = markdown(result) + analyze_bags.markdown_sections(result)
    (out / 'table1.md').write_text(text)
    print(text, end='')
    for case, doc in bags.items():
        if doc['coverage']['partial']:
            print(f"rov-depth analyze: warning: {case} ({doc['bag']}) is "
                  f'{status[case]}: its Table 1 is over what the bag holds', file=sys.stderr)
        elif doc['late'] or doc['lost']:
            print(f"rov-depth analyze: warning: {case} ({doc['bag']}) is {status[case]}",
                  file=sys.stderr)
    print(f'wrote {out}/table1.json, table1.md, figure3.png', file=sys.stderr)
    return 0
