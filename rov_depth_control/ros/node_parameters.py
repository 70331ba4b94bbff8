"""
A node's parameters: declared with descriptors, validated, kept, changed at run time.

Scenario parameters (mass, rates, ...) have their specs and checks in the
ROS-free :mod:`rov_depth_control.core.params` and their defaults in
config/default.yaml; each node's own are in :mod:`rov_depth_control.graph`, with
the node's endpoints.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Iterable, List, Optional, Tuple

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter

from .rclpy_private import parameter_overrides
from ..core import params as core_params, plugins
from ..core.params import ParameterError, ParamSpec


def _descriptor(spec: ParamSpec, read_only: bool) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=read_only)
    if spec.type != 'bool':
        d.additional_constraints = spec.range_text()
    if spec.low is not None and spec.high is not None:
        # rclpy enforces closed ranges; an open lower bound is checked by validate().
        if spec.type == 'float':
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
        elif spec.type == 'int':
            d.integer_range = [IntegerRange(
                from_value=int(spec.low), to_value=int(spec.high), step=1)]
    return d


def _validate(spec: ParamSpec, value: Any) -> Any:
    """core.params.validate for scenario names; the same checks for node-specific ones."""
    if spec.name in core_params.SPECS:
        return core_params.validate(spec.name, value)
    if spec.type == 'bool':
        if not isinstance(value, bool):
            raise ParameterError(f"parameter '{spec.name}' = {value!r} is not true or false")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"parameter '{spec.name}' = {value!r} is not a number")
    value = float(value) if spec.type == 'float' else int(value)
    if not math.isfinite(value):
        raise ParameterError(f"parameter '{spec.name}' = {value!r} is not finite")
    below = spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low)
    if below or (spec.high is not None and value > spec.high):
        raise ParameterError(
            f"parameter '{spec.name}' = {value!r} is out of range {spec.range_text()}")
    return value


# Read-only in every node that declares them: they fix the schedule (rates, duration,
# lockstep, start-up), the noise streams and the sensors' queues (seed, noise, sensors,
# initial state), or what a node subscribes to (law, estimator_thrust).
READ_ONLY = frozenset({
    'plant_rate', 'control_rate', 'duration', 'lockstep', 'stall_warning',
    'wait_for_subscribers', 'subscriber_wait_timeout', 'wait_for_start_subscribers',
    'cpu_slice', 'clock_period',
    'hold_until_reference', 'noise_std', 'initial_depth', 'initial_velocity', 'seed',
    'depth_sensor_rate', 'depth_sensor_noise', 'depth_filter_theta', 'accelerometer_noise',
    'accelerometer_bias', 'measurement_delay', 'depth_sensor_resolution', 'law',
    'depth_sensor_delay', 'depth_sensor_conversions', 'command_delay',
    # the sensors and the command line are built once, with the seed's draws
    'accelerometer_bias_spread', 'measurement_delay_spread', 'depth_sensor_delay_spread',
    'command_delay_spread',
    'estimator_thrust'})

_DEFAULTS: Optional[Tuple[Any, Dict[str, Any]]] = None  # (the plugins read, the defaults)


def scenario_defaults() -> Dict[str, Any]:
    """config/default.yaml and the installed plugins' defaults, read once per process."""
    global _DEFAULTS
    found = plugins.registry()  # a new one after plugins.refresh()
    if _DEFAULTS is None or _DEFAULTS[0] is not found:
        _DEFAULTS = (found, core_params.defaults())
    return dict(_DEFAULTS[1])


class NodeParameters:
    """
    Declares a node's parameters with descriptors and keeps their validated values.

    Parameters
    ----------
    node : rclpy.node.Node
    scenario : names of core/params.py SPECS the node uses (defaults from config/default.yaml)
    extra : (ParamSpec, default) pairs of node-specific parameters
    on_change : called with {name: value} after an accepted runtime change

    Raises
    ------
    ParameterError
        One line naming the parameter and its allowed range, if a value given by
        ``-p``, a params file or the constructor is refused.

    """

    def __init__(self, node, scenario: Iterable[str],
                 extra: Iterable[Tuple[ParamSpec, Any]] = (),
                 on_change: Optional[Callable[[Dict[str, Any]], None]] = None):
        self._node = node
        defaults = scenario_defaults()
        self.specs: Dict[str, ParamSpec] = {}
        wanted: List[Tuple[ParamSpec, Any]] = [(core_params.SPECS[n], defaults[n])
                                               for n in scenario]
        wanted += list(extra)
        self.values: Dict[str, Any] = {}
        for spec, default in wanted:
            self.specs[spec.name] = spec
            self.values[spec.name] = self._declare(spec, default, spec.name in READ_ONLY)
        if 'plant_rate' in self.values and 'control_rate' in self.values:
            core_params.check_consistency(self.values)
        self._on_change = on_change
        node.add_on_set_parameters_callback(self._check_change)
        node.add_post_set_parameters_callback(self._apply_change)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _declare(self, spec: ParamSpec, default: Any, read_only: bool) -> Any:
        node = self._node
        override = parameter_overrides(node).get(spec.name)
        given = override.value if override is not None else default
        value, ignore_override = default, False
        # `-p mass:=50` arrives as an INTEGER: accept whole numbers for a double
        # (and integer lists for a double array) instead of a type error.
        if override is not None and spec.type in ('float', 'float_array'):
            if override.type_ == Parameter.Type.INTEGER:
                value, ignore_override = float(given), True
            elif override.type_ == Parameter.Type.INTEGER_ARRAY:
                value, ignore_override = [float(v) for v in given], True
        try:
            param = node.declare_parameter(spec.name, value, _descriptor(spec, read_only),
                                           ignore_override=ignore_override)
        except (InvalidParameterTypeException, InvalidParameterValueException):
            try:
                _validate(spec, given)
            except ParameterError as exc:
                raise ParameterError(str(exc)) from None
            raise ParameterError(f"parameter '{spec.name}' = {given!r} is not "
                                 f'{_type_text(spec)} in {spec.range_text()}') from None
        value = param.value
        if spec.type == 'float_array':
            value = list(value)
        return _validate(spec, value)

    def _check_change(self, params: List[Parameter]) -> SetParametersResult:
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            try:
                _validate(spec, list(p.value) if spec.type == 'float_array' else p.value)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_change(self, params: List[Parameter]) -> None:
        changed = {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                continue
            value = _validate(spec, list(p.value) if spec.type == 'float_array' else p.value)
            if self.values.get(p.name) != value:
                changed[p.name] = self.values[p.name] = value
        if changed and self._on_change is not None:
            self._on_change(changed)


def _type_text(spec: ParamSpec) -> str:
    return {'float': 'a floating-point number', 'int': 'an integer', 'str': 'a string',
            'float_array': 'a list of numbers', 'bool': 'true or false'}.get(spec.type, spec.type)
