"""
The process life cycle of every node executable (:func:`run`), the Jazzy pattern.

``rclpy.init``; the node; ``rclpy.spin`` (or the node's own loop); ``except
(KeyboardInterrupt, ExternalShutdownException)``; ``finally`` destroy the
node and ``rclpy.try_shutdown()``. Around it: a refused parameter or params
file is one line on stderr and exit code 2 (no traceback); SIGINT and SIGTERM
end the node alike, with 0.
"""

from __future__ import annotations

import signal
import sys
from typing import Any, Callable, List, Optional, Protocol, Sequence, Tuple, Type, \
    TYPE_CHECKING

from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from ..core.params import ParameterError
from ..core.params_file import read_params_document

if TYPE_CHECKING:
    from .driver import Driver

# What a refused parameter raises: ours (NodeParameters), or rclpy's for a node that
# declares its parameters itself (the recorder).
REFUSED = (ParameterError, InvalidParameterValueException, InvalidParameterTypeException)


class RunNode(Protocol):
    """What :func:`run` needs of a node: every node executable's node declares both."""

    driver: Optional['Driver']  # spun and finished by run(); None: rclpy.spin
    failed: bool           # read after the node's destruction: exit code 1 if true

    def destroy_node(self) -> None:
        ...


def _params_files(argv: Sequence[str]) -> List[str]:
    """Return the ``--params-file`` arguments of the ``--ros-args`` sections of ``argv``."""
    files, in_ros = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files


def check_params_file(path: str) -> None:
    """
    Refuse a params file rcl could not parse, with one line (rcl's error is a traceback).

    Only the structure is checked here; the values are checked when declared.
    """
    read_params_document(path)


def _error(name: str, what: Any) -> None:
    """One line on stderr: the first of ``what``'s."""
    print(f'{name}: error: {(str(what).splitlines() or [""])[0]}', file=sys.stderr)


def _end_on_signals() -> List[int]:
    """SIGINT and SIGTERM raise KeyboardInterrupt; returns the list of those received."""
    received: List[int] = []

    def on_signal(signum, frame):
        # rclpy's own handlers (installed by init) wake the executor, then chain to this.
        received.append(signum)
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    return received


def _spin(node: 'RunNode') -> None:
    if node.driver is None:
        import rclpy
        rclpy.spin(node)
    else:  # the node's own loop (the executor only for housekeeping), or an rclpy timer's
        node.driver.spin()


def _ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM: a second Ctrl-C must not interrupt the finalizing."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def _destroy(node: 'RunNode') -> bool:
    """Finish the node's driver, destroy the node; whether it failed (``node.failed``)."""
    if node.driver is not None:
        node.driver.finish()
    node.destroy_node()
    return node.failed


def run(node_factory: Callable[[], 'RunNode'], args: Optional[List[str]] = None,
        name: str = 'node', fatal: Tuple[Type[BaseException], ...] = ()) -> int:
    """
    Entry point of a node executable: the Jazzy life cycle around ``node_factory``.

    Parameters
    ----------
    node_factory : callable
        Makes the node (after ``rclpy.init``), a :class:`RunNode`: its
        ``driver`` is spun instead of the executor (None: ``rclpy.spin``), a
        true ``failed`` after destruction makes the exit code 1.
    args : list of str, optional
        The command line (default ``sys.argv``).
    name : str
        The executable's name, first word of the error lines.
    fatal : tuple of exception types
        Errors that end the node with one line and exit code 1 (the recorder's bag).

    Returns
    -------
    int
        0 stopped by a signal; 1 a ``fatal`` error or the node failed; 2 refused
        arguments or parameters.

    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    argv = sys.argv if args is None else args
    try:
        for path in _params_files(argv):
            check_params_file(path)
    except ParameterError as exc:
        _error(name, exc)
        return 2
    interrupted = _end_on_signals()
    node, code = None, 0
    try:
        try:
            rclpy.init(args=args)
        except Exception as exc:  # bad --ros-args: RCLError, UnknownROSArgsError ...
            # rcl appends source locations (", at /path/file.c:123"): keep the message.
            _error(name, str(exc).split(', at ')[0])
            return 2
        node = node_factory()
        _spin(node)
    except REFUSED as exc:
        _error(name, exc)
        code = 2
    except fatal as exc:
        _error(name, exc)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A signal shuts the context down at once and raises KeyboardInterrupt wherever
        # Python runs: a callback that was publishing, the executor building its wait
        # set or converting a message (pybind11 reports a RuntimeError) then fails.
        # That is the requested shutdown, not an error.
        if rclpy.ok() and not interrupted:
            raise
    finally:
        # rclpy's handler shuts the context down at once, so a loop may end by itself
        # before the signal's Python handler runs: its KeyboardInterrupt comes here.
        try:
            _ignore_signals()
        except KeyboardInterrupt:
            _ignore_signals()
        if node is not None and _destroy(node):
            code = code or 1
        rclpy.try_shutdown()
    return code
