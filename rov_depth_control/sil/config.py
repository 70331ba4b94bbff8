"""
What a run is: the validated configuration and the nodes' parameters.

The configuration is :class:`SilConfig` and :func:`prepare`; the parameters are the scenario's
params file and command-line overrides.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import yaml

from .errors import SilError
from .executables import find_executable
from .graph import NODES
from ..core import controllers
from ..core import params as core_params
from ..core import schedule
from ..core.params_file import split_params_file

DEFAULT_TIMEOUT = 30.0


def _param_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    return str(value)


def node_arguments(params_file: Path, overrides: Mapping[str, Any]) -> List[str]:
    """``--ros-args --params-file FILE -p name:=value ...``, as ``ros2 run`` takes them."""
    args = ['--ros-args', '--params-file', str(params_file)]
    for name, value in overrides.items():
        args += ['-p', f'{name}:={_param_text(value)}']
    return args


def write_params_file(path: Path, values: Mapping[str, Any],
                      node_values: Optional[Mapping[str, Mapping[str, Any]]] = None) -> Path:
    """
    Write the resolved scenario as a ROS 2 params file for every node (``/**``).

    ``node_values``: the nodes' own parameters from the user's params file, by
    section (``'/**'`` or a node name), written as such so that ROS gives each
    node its own (the nodes check the values when they declare them).
    """
    node_values = dict(node_values or {})
    doc = {'/**': {'ros__parameters': {**dict(values), **node_values.pop('/**', {})}}}
    for node, own in node_values.items():
        doc[node] = {'ros__parameters': dict(own)}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# Scenario of this rov-depth sil run, resolved (defaults + params file '
                    '+ options).\n' + yaml.safe_dump(doc, sort_keys=False))
    return path


@dataclass
class SilConfig:
    """Everything a run needs, validated before anything starts (see :func:`prepare`)."""

    out: Path
    cases: List[str]
    scenario: Dict[str, Any]
    params_file: Path
    executables: Dict[str, Path]
    lockstep: bool = False
    timeout: float = DEFAULT_TIMEOUT
    source_params_file: Optional[Path] = None
    # The nodes' own parameters of the source params file, by section ('/**' or a node).
    node_values: Dict[str, Dict[str, Any]] = field(default_factory=dict)
    # --live: (host, port) of the live node's WebSocket server; None: no live node.
    live: Optional[Tuple[str, int]] = None

    @property
    def t_p(self) -> int:
        return schedule.period_ns(self.scenario['plant_rate'])

    @property
    def t_c(self) -> int:
        return schedule.period_ns(self.scenario['control_rate'])

    @property
    def n_ticks(self) -> int:
        return schedule.n_ticks(self.scenario['duration'], self.t_c)

    @property
    def n_samples(self) -> int:
        return schedule.sample_for_tick(self.n_ticks - 1, self.t_p, self.t_c) + 1


def prepare(out: Path, cases: Sequence[str], params_file: Optional[Path] = None,
            overrides: Optional[Mapping[str, Any]] = None, lockstep: bool = False,
            timeout: float = DEFAULT_TIMEOUT, live: Optional[str] = None) -> SilConfig:
    """
    Validate the whole run; raises ParameterError/SilError (one line) before any start.

    Nothing is created here. The bags of the cases must not exist yet in
    ``out`` (a run never overwrites a recording). ``live``: ``HOST:PORT`` of the live
    node (:mod:`rov_depth_control.nodes.live`), which must be free.
    """
    scenario = core_params.load_scenario(params_file, overrides)
    node_values = split_params_file(params_file)[1] if params_file else {}
    if not timeout > 0 or not math.isfinite(timeout):
        raise SilError(f'--timeout must be a positive number of seconds, not {timeout:g}')
    for case in cases:
        try:
            controllers.check(case)
        except ValueError as exc:
            raise SilError(str(exc)) from None
        bag = out / case
        if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            raise SilError(f"'{bag}' exists already: choose a new --out (a run never "
                           'overwrites a recording)')
    exes = {name: find_executable(name) for name in NODES}
    address = None
    if live is not None:
        address = _live_address(live)
        exes['live'] = find_executable('live')
    cfg = SilConfig(out=out, cases=list(cases), scenario=scenario,
                    params_file=out / 'logs' / 'scenario.yaml', executables=exes,
                    lockstep=lockstep, timeout=timeout, source_params_file=params_file,
                    node_values=node_values, live=address)
    if cfg.n_ticks < 1:
        raise SilError(f"duration {scenario['duration']:g} s is shorter than one control period")
    return cfg


def _live_address(text: str) -> Tuple[str, int]:
    """Return (host, port) of ``--live HOST:PORT``; refuse an address one cannot listen on."""
    import socket

    from ..live import parse_address
    try:
        host, port = parse_address(text)
    except ValueError as exc:
        raise SilError(f'--live: {exc}') from None
    try:  # a taken port is one line now, not a node failing after the recorder started
        with socket.create_server((host, port)):
            pass
    except OSError as exc:
        raise SilError(f'--live: cannot listen on {host}:{port}: '
                       f'{exc.strerror or exc}') from None
    return host, port
