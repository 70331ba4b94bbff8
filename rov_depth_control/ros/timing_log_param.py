"""
The nodes' ``timing_log`` parameter: event times for ``rov-depth bench``.

The log itself is ROS-free (:mod:`rov_depth_control.timing_log`, which
documents the rows); the nodes only record times.
"""

from __future__ import annotations

from typing import Optional

from rcl_interfaces.msg import ParameterDescriptor, ParameterType

from ..core.params import ParameterError
from ..timing_log import TimingLog


def timing_log(node) -> Optional[TimingLog]:
    """
    Declare the node's ``timing_log`` parameter; the open log, or None when off ('').

    Raises
    ------
    ParameterError
        The file cannot be written.

    """
    path = node.declare_parameter('timing_log', '', ParameterDescriptor(
        type=ParameterType.PARAMETER_STRING, read_only=True,
        description="rov-depth bench: file to write event times to ('' = off)")).value
    if not path:
        return None
    try:
        return TimingLog(path)
    except OSError as exc:
        raise ParameterError(f"parameter 'timing_log': cannot write '{path}': "
                             f'{exc.strerror}') from None
