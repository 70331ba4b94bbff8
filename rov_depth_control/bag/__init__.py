"""
rosbag2-compatible bags (Jazzy, MCAP storage): writer, reader, crash repair.

A bag is a directory holding ``metadata.yaml`` (``rosbag2_bagfile_information``
version 9) and one ``.mcap`` file, readable by rosbag2, rosbags and the mcap
tools. :func:`read_series` turns any rosbag2 bag (``.mcap`` or ``.db3``) of
this project's topics into the ``{topic: Series}`` contract of the analysis.

Modules: :mod:`.writer` (:class:`BagWriter`), :mod:`.metadata` (metadata.yaml),
:mod:`.qos` (offered QoS profiles), :mod:`.definitions` (schemas: message
definitions, type hashes), :mod:`.reader`, :mod:`.repair` (crashed bags),
:mod:`.export` (series to a bag). The CDR bytes themselves: :mod:`rov_depth_control.cdr`.
"""

from __future__ import annotations


class BagError(Exception):
    """A bag that cannot be read or repaired; the message is one line naming the problem."""


class BagWriteError(BagError):
    """A bag that cannot be written (unwritable directory, full disk, ...)."""


class BagFullError(BagWriteError):
    """
    The bag's filesystem is nearly full: the writer takes no more messages.

    Raised before the space runs out, while there is still room to finalize
    the bag: closing it then gives a complete bag of what it holds. With
    ``filled_up`` another process took the free space between two checks, and
    the bag is finalized in the room the writer held for it.
    """

    def __init__(self, message: str, filled_up: bool = False):
        super().__init__(message)
        self.filled_up = filled_up


# The exit code of a recorder that stopped so, its bag finalized (not 1, a failure).
FULL_EXIT_CODE = 4
# Its bag's metadata.yaml says why (custom_data, JSON {reason, filled_up}).
STOPPED_KEY = 'rov_depth_control.recorder.disk_full'


# The public API, after the exceptions that the submodules import from here.
from .reader import BagInfo, read_info, read_series  # noqa: E402
from .repair import repair_bag, RepairReport  # noqa: E402
from .writer import BagWriter  # noqa: E402

__all__ = ['BagError', 'BagFullError', 'BagInfo', 'BagWriteError', 'BagWriter',
           'FULL_EXIT_CODE', 'RepairReport', 'STOPPED_KEY', 'read_info', 'read_series',
           'repair_bag']
