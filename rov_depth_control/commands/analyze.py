"""``rov-depth analyze``: Table 1 and Figure 3 from rosbag2 bags (ours or anyone's)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..analysis.report import write_report
from ..analysis.table1 import MissingData
from ..bag import BagError
from ..bag.reader import read_series
from ..cli import UsageError
from .common import writable_dir


def add_arguments(parser) -> None:
    parser.add_argument('bags', nargs='+', type=Path, metavar='BAG_DIR',
                        help='rosbag2 directories (metadata.yaml + .mcap or .db3); a bag named '
                             'after an estimator kind (none, perceptron, ...) is compared with '
                             'that column of the paper')
    parser.add_argument('--out', required=True, type=Path, metavar='DIR',
                        help='where table1.json, table1.md and figure3.png go')
    parser.add_argument('--labels', metavar='LIST',
                        help='comma-separated case names, one per bag (default: bag directory names)')


def run(args) -> int:
    labels = ([s.strip() for s in args.labels.split(',')] if args.labels
              else [b.resolve().name for b in args.bags])
    if len(labels) != len(args.bags):
        raise UsageError(f'--labels names {len(labels)} cases for {len(args.bags)} bags')
    if len(set(labels)) != len(labels):
        raise UsageError('two bags have the same case name; give --labels')
    cases = {}
    for label, bag in zip(labels, args.bags):
        try:
            cases[label] = read_series(bag)
        except BagError as exc:
            raise UsageError(str(exc)) from None
    out = writable_dir(args.out)
    try:
        write_report(out, cases, {'bags': [str(b) for b in args.bags]}, source='analyze')
    except MissingData as exc:
        raise UsageError(f'cannot compute Table 1: {exc}') from None
    print((out / 'table1.md').read_text(), end='')
    print(f'wrote {out}/table1.json, table1.md, figure3.png', file=sys.stderr)
    return 0
