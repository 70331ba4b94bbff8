"""Argument helpers shared by the rov-depth verbs."""

from __future__ import annotations

import os
from pathlib import Path
import tempfile
from typing import List

from ..cli import UsageError
from ..core.controllers import check, CONTROLLERS, PAPER_CASES


def add_scenario_arguments(parser) -> None:
    parser.add_argument('--out', required=True, type=Path, metavar='DIR',
                        help='output directory (created if needed)')
    parser.add_argument('--params-file', type=Path, metavar='FILE',
                        help='ROS 2 parameters YAML overriding config/default.yaml')
    parser.add_argument('--controllers', '--estimators', dest='controllers',
                        default=','.join(PAPER_CASES), metavar='LIST',
                        help="comma-separated cases: the paper's estimators with Eq. 4, "
                             "baselines or installed plugins' "
                             f"({', '.join(CONTROLLERS)}; default: %(default)s)")
    parser.add_argument('--seed', type=int, metavar='N', help='noise seed (default: from params)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='simulated duration in seconds (default: from params)')


def controller_list(text: str) -> List[str]:
    """Parse ``--controllers`` (core/controllers.py); unknown names are refused."""
    names = [n.strip() for n in text.split(',') if n.strip()]
    if not names:
        raise UsageError('--controllers is empty')
    if names == ['all']:
        return list(CONTROLLERS)
    for name in names:
        try:
            check(name)  # unknown, or an installed plugin left out: one line saying which
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if len(set(names)) != len(names):
        raise UsageError('--controllers names a case twice')
    return names


def writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and prove it writable, before any work starts."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix='.write-test-'):
            pass
    except OSError as exc:
        raise UsageError(f"cannot write to --out '{path}': {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise UsageError(f"cannot write to --out '{path}'")
    return path


def scenario_overrides(args) -> dict:
    over = {}
    if getattr(args, 'seed', None) is not None:
        over['seed'] = args.seed
    if getattr(args, 'duration', None) is not None:
        over['duration'] = args.duration
    return over


def terminate_like_ctrl_c(signum, _frame):
    """Signal handler: SIGTERM/SIGHUP end a run like Ctrl-C (children stopped in order)."""
    raise KeyboardInterrupt
