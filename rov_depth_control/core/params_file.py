"""
ROS 2 parameters files, read as ``ros2 run --ros-args --params-file`` reads them.

One file drives the nodes and ``rov-depth``: the scenario's names (any
section; validated by :mod:`.params`) and each node's own parameters
(:data:`NODE_PARAMETERS`, under ``/**`` or the node's section).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict, FrozenSet, Tuple

import yaml

from .params import ParameterError, SPECS, validate
from ..graph import node_parameters


def read_params_document(path: Path | str) -> Dict[str, Dict[str, Any]]:
    """
    Return the node sections ``{node: {name: value}}`` of a ROS 2 parameters YAML.

    Only the structure is checked (readable, YAML, ``<node>: {ros__parameters: {...}}``).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"cannot read params file '{path}': {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        raise ParameterError(f"params file '{path}' is not valid YAML{where}") from None
    if not isinstance(doc, dict) or not doc:
        raise ParameterError(f"params file '{path}' is not a ROS 2 parameters file "
                             "(expected '<node>: {ros__parameters: {...}}')")
    sections = {}
    for node, section in doc.items():
        if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
            raise ParameterError(f"params file '{path}': section '{node}' has no "
                                 "'ros__parameters' mapping")
        sections[node] = section['ros__parameters']
    return sections


# Parameters the nodes declare besides the scenario's (and rclpy's use_sim_time), by
# node (rov_depth_control/graph.py): a params file may set them under ``/**`` (every node
# that declares one takes it, as ROS 2 does) or in the node's own section.
# test/nodes/test_node_parameters.py checks them against what each node declares.
NODE_PARAMETERS: Dict[str, FrozenSet[str]] = node_parameters()
EVERY_NODE = '/**'


def section_node(key: str) -> str:
    """
    Return the node a params-file section is for: ``/**`` or a node of the graph.

    ``controller``, ``/controller``, ``/ns/controller`` and ``/**/controller`` all
    name the controller (rcl matches the node's name; a namespace is the user's).
    """
    key = str(key)
    if key in ('/**', '**'):
        return EVERY_NODE
    name = key.rstrip('/').rsplit('/', 1)[-1]
    if name not in NODE_PARAMETERS:
        raise ParameterError(f"params file section '{key}' names no node of the graph "
                             f"({', '.join(NODE_PARAMETERS)}) and is not '/**'")
    return name


def split_params_file(path: Path | str) -> Tuple[Dict[str, Any], Dict[str, Dict[str, Any]]]:
    """
    Read a ROS 2 parameters YAML as ``ros2 run --ros-args --params-file`` would.

    Returns ``(scenario, node_values)``: the scenario's names, validated, from
    every section (merged, later ones winning: every node of the graph reads the
    same scenario), and the nodes' own parameters by section (``'/**'`` or a
    node name), their values left for the node to check when it declares them.
    A name no node declares is refused, naming the section.
    """
    scenario: Dict[str, Any] = {}
    node_values: Dict[str, Dict[str, Any]] = {}
    any_node = frozenset().union(*NODE_PARAMETERS.values())
    for key, section in read_params_document(path).items():
        node = section_node(key)
        own = any_node if node == EVERY_NODE else NODE_PARAMETERS[node]
        for name, value in section.items():
            if name in SPECS:
                scenario[name] = validate(name, value)
            elif name in own:
                node_values.setdefault(node, {})[name] = value
            else:
                where = 'any node' if node == EVERY_NODE else f"node '{node}'"
                raise ParameterError(f"unknown parameter '{name}' for {where} in section "
                                     f"'{key}' of '{path}'")
    return scenario, node_values


def read_params_file(path: Path | str) -> Dict[str, Any]:
    """
    Read the scenario of a ROS 2 parameters YAML into a flat ``{name: value}`` dict.

    The scenario's names of all sections (``/**``, ``plant``, ``/rov/controller``
    ...) are merged, later ones winning, as every node of the graph reads the same
    names; the nodes' own parameters are checked by name and left out (see
    :func:`split_params_file`).
    """
    return split_params_file(path)[0]
