"""
``rov-depth``: one command line over the core, the node graph and the analysis.

Each verb lives in its own module under :mod:`rov_depth_control.commands` with
``add_arguments(parser)`` and ``run(args) -> int``. Expected failures raise
:class:`UsageError` (or a :class:`~rov_depth_control.core.params.ParameterError`)
and end as one line on stderr with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import List, Optional

from .core.params import ParameterError

# verb -> (module, one-line help)
COMMANDS = {
    'simulate': ('simulate', "run the paper's cases in-process and write Table 1 and Figure 3"),
    'sil': ('sil', 'run the cases on the ROS 2 node graph (separate processes) and record bags'),
    'analyze': ('analyze', 'compute Table 1 and Figure 3 from rosbag2 bags'),
    'bag-repair': ('bag_repair', 'make a bag left by a crashed recorder readable again'),
    'bench': ('bench', 'measure loop timing, latency and CPU of the node graph'),
    'compare': ('compare', 'every scenario x controller over many seeds, with 95% intervals'),
}


class UsageError(Exception):
    """A bad input the user can fix; reported as one line."""


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='rov-depth',
                                     description=__doc__.strip().splitlines()[0].replace('``', ''))
    sub = parser.add_subparsers(dest='verb', metavar='VERB')
    sub.required = True
    for verb, (module, help_text) in COMMANDS.items():
        mod = importlib.import_module(f'{__package__}.commands.{module}')
        # argparse %-formats help (not description): '95% intervals' needs its % doubled.
        p = sub.add_parser(verb, help=help_text.replace('%', '%%'), description=help_text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, ParameterError) as exc:
        print(f'rov-depth {args.verb}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'rov-depth {args.verb}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    # ``python -m rov_depth_control.cli``: this file is then __main__, a second copy of
    # the module, and the commands raise the package module's UsageError, not this copy's.
    from rov_depth_control.cli import main as package_main
    sys.exit(package_main())
