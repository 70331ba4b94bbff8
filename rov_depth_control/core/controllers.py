"""
The controllers a comparison flies: a law (core/law.py) with an estimator (core/estimators.py).

The paper's four cases are Eq. 4 with each estimator ('none' is conventional
FL); the baselines are FL with the exact drag model (the best an estimator
of the drag can do), FL with INDI as published (u and z_ddot time-aligned)
and with the paper's naive target (the latest u - m z_ddot, nothing
learned), FL with a disturbance observer, a PID and sliding mode tuned to
Eq. 4's bandwidth (core/tuning.py), ArduSub's depth hold at ArduSub's own
defaults (``ardusub``) and its cascade at the equal tuning
(``ardusub_equal``). On
the node graph a controller is the controller node's ``law`` and the
estimator node's ``estimator``; unknown names are refused. An installed
plugin (core/plugins.py) adds its estimator NAME as the controller NAME =
(feedback_linearization, NAME), its law NAME as (NAME, 'none').

Examples
--------
>>> CONTROLLERS['rbf_pinv'], CONTROLLERS['pid']
(('feedback_linearization', 'rbf_pinv'), ('pid', 'none'))
>>> from rov_depth_control.core.params import load_scenario
>>> values = configure(load_scenario(), 'sliding_mode')
>>> values['law'], values['estimator'], name_of(values)
('sliding_mode', 'none', 'sliding_mode')
>>> check('lqr')  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: unknown controller 'lqr' (known: none, perceptron, ...)

"""

from __future__ import annotations

from collections.abc import Mapping as _Mapping
from typing import Any, Dict, Mapping, Tuple

FL = 'feedback_linearization'
# name -> (law, estimator)
BUILTIN_CONTROLLERS: Dict[str, Tuple[str, str]] = {
    'none': (FL, 'none'),
    'perceptron': (FL, 'perceptron'),
    'rbf_gd': (FL, 'rbf_gd'),
    'rbf_pinv': (FL, 'rbf_pinv'),
    'exact_model': (FL, 'exact_model'),
    'disturbance_observer': (FL, 'disturbance_observer'),
    'indi': (FL, 'indi'),
    'indi_naive': (FL, 'indi_naive'),
    'pid': ('pid', 'none'),
    'sliding_mode': ('sliding_mode', 'none'),
    'ardusub': ('ardusub', 'none'),
    'ardusub_equal': ('ardusub_equal', 'none'),
}


def _plugins():
    from . import plugins  # here: plugins imports params, which imports the core's modules
    return plugins.registry()


class _WithPlugins(_Mapping):
    """A built-in table and, after it, what the installed plugins add (read on each access)."""

    def __init__(self, builtin: Mapping[str, Any], added):
        self._builtin, self._added = builtin, added

    def _table(self) -> Mapping[str, Any]:
        added = self._added(_plugins())
        return {**self._builtin, **added} if added else self._builtin

    def __getitem__(self, name):
        return self._table()[name]

    def __contains__(self, name) -> bool:
        return name in self._table()

    def __iter__(self):
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())


# A plugin estimator flies with Eq. 4; a plugin law without an estimator.
CONTROLLERS: Mapping[str, Tuple[str, str]] = _WithPlugins(BUILTIN_CONTROLLERS, lambda reg: {
    **{n: (FL, n) for n in reg.estimators}, **{n: (n, 'none') for n in reg.laws}})
PAPER_CASES = ('none', 'perceptron', 'rbf_gd', 'rbf_pinv')
_TITLES = {'none': 'Conventional FL', 'perceptron': "Rosenblatt's perceptron",
           'rbf_gd': 'RBF - delta rule', 'rbf_pinv': 'RBF - pseudoinverse',
           'exact_model': 'FL, exact drag model', 'disturbance_observer':
           'FL, disturbance observer', 'indi': 'FL, INDI (time-aligned)',
           'indi_naive': "FL, the paper's target (naive INDI)", 'pid': 'PID',
           'sliding_mode': 'Sliding mode', 'ardusub': 'ArduSub depth hold (stock)',
           'ardusub_equal': 'ArduSub cascade, equal tuning'}
# A plugin's title is its class's ``title``, else its name.
TITLES: Mapping[str, str] = _WithPlugins(_TITLES, lambda reg: {
    n: getattr(p.cls, 'title', n) for n, p in {**reg.estimators, **reg.laws}.items()})


def check(name: str) -> str:
    """Return ``name`` if it is a controller, else raise ValueError naming the known ones."""
    if name not in CONTROLLERS:
        why = _plugins().problem('estimator', name) or _plugins().problem('law', name)
        if why:
            raise ValueError(why)  # an installed plugin left out, and why
        raise ValueError(f"unknown controller '{name}' (known: {', '.join(CONTROLLERS)})")
    return name


def configure(values: Mapping[str, Any], name: str) -> Dict[str, Any]:
    """Return the scenario ``values`` with the law and estimator of controller ``name``."""
    law, estimator = CONTROLLERS[check(name)]
    return dict(values, law=law, estimator=estimator)


def name_of(values: Mapping[str, Any]) -> str:
    """Return the controller that ``values``' law and estimator make (or 'law+estimator')."""
    pair = (values['law'], values['estimator'])
    for name, p in CONTROLLERS.items():
        if p == pair:
            return name
    return '+'.join(pair)
