"""A shorter CPU time slice of Linux's fair scheduler for a node's loop thread."""

from __future__ import annotations

import os
import struct
import sys

from ..core.schedule import NS


def request_cpu_slice(slice_s: float) -> bool:
    """
    Ask Linux for ``slice_s`` scheduler slices for this thread (SCHED_OTHER kept).

    ``sched_setattr(2)`` with ``sched_runtime`` as the requested slice (EEVDF,
    kernel >= 6.12; older kernels ignore it): a loop whose tick is due then
    preempts a busy core sooner. No privilege needed.

    Returns
    -------
    bool
        False where it is refused or not Linux on x86-64/aarch64.

    """
    import ctypes
    import platform
    number = {'x86_64': 314, 'aarch64': 274}.get(platform.machine())
    if number is None or not sys.platform.startswith('linux'):
        return False
    # struct sched_attr: size, policy, flags, nice, priority, runtime, deadline, period,
    # util_min, util_max
    attr = struct.pack('=IIQiIQQQII', 56, 0, 0, os.nice(0), 0, int(slice_s * NS), 0, 0, 0, 0)
    libc = ctypes.CDLL(None, use_errno=True)
    return libc.syscall(number, 0, ctypes.create_string_buffer(attr, len(attr)), 0) == 0
