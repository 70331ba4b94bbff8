"""Experiments on the node graph as separate processes: start, watch, stop, record, report.

What ``rov-depth sil`` (and ``scripts/rov_depth_sil``) runs. For each estimator
case, on a private ``ROS_DOMAIN_ID`` held for the whole case:

1. the recorder, then the plant, the estimator and the controller are started as
   separate processes, the same executables ``ros2 run rov_depth_control <name>``
   runs (:func:`find_executable`);
2. an observer node in this process (:class:`GraphProbe`) waits, with a deadline,
   until every node's endpoints are in the graph, depth samples flow and (real
   time) the recorder's bag holds some;
3. the trajectory node is started: its start is t = 0 of the experiment;
4. the run lasts ``duration`` seconds of the reference (real time), or, in
   lockstep, until the plant has published its last sample;
5. the nodes are stopped with SIGINT in :data:`STOP_ORDER`, the recorder last so
   that it records until the end; SIGTERM, then SIGKILL, if one does not exit.

A child that dies, or a graph that does not come up or stops progressing, ends
the run with one line (:class:`SilError`) naming the node and its last log line;
every child is stopped on every path out (exceptions, Ctrl-C, SIGTERM), and a
child outlives a killed orchestrator by no more than its own shutdown: it is
started with a parent-death signal.

Nothing here imports a node module: the nodes are only ever separate processes.
rclpy is imported lazily, so bad input fails fast and without ROS.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence

import yaml

from . import cdr, deadlines, topics
from .core import params as core_params
from .core import schedule

PACKAGE = 'rov_depth_control'
NODES = ('recorder', 'plant', 'estimator', 'controller', 'trajectory')
# Started before t = 0, in this order: the recorder first so that it misses nothing.
GRAPH_NODES = ('recorder', 'plant', 'estimator', 'controller')
# SIGINT order at the end; the recorder comes after all of these.
STOP_ORDER = ('trajectory', 'controller', 'estimator', 'plant')
STATUS_TOPIC = topics.CONTROLLER_STATUS
THRUST_APPLIED_TOPIC = topics.THRUST_APPLIED
# Who publishes what (the graph is up when these endpoints are visible).
PUBLISHES = {
    'plant': (topics.DEPTH, topics.VELOCITY, topics.ACCELERATION, topics.DISTURBANCE),
    'controller': (topics.THRUST,),
    'estimator': (topics.DISTURBANCE_ESTIMATE,),
    'trajectory': (topics.REF_DEPTH, topics.REF_VELOCITY, topics.REF_ACCELERATION),
}
# Environment marker on every child: tells a run's processes apart (tests look for orphans).
RUN_MARKER_ENV = 'ROV_DEPTH_SIL_RUN'
# Real-time nodes that write a deadline record (the estimator: d_hat before the next tick).
LOOP_NODES = ('plant', 'controller', 'trajectory', 'estimator')

DEFAULT_TIMEOUT = 30.0
STOP_TIMEOUT = 5.0          # per node, after SIGINT, before SIGTERM
RECORDER_STOP_TIMEOUT = 20.0  # the recorder finalizes the bag on SIGINT
KILL_TIMEOUT = 3.0          # after SIGTERM before SIGKILL, and after SIGKILL

# Run in the child between fork and exec of the node: ask the kernel for SIGTERM
# when the orchestrator dies (even by SIGKILL), so no child is ever orphaned.
# A separate interpreter (-S: no site, ~20 ms) because preexec_fn is unsafe with
# the DDS threads of this process.
_GUARD = (
    'import ctypes, os, sys\n'
    'if sys.platform.startswith("linux"):\n'
    '    ctypes.CDLL(None, use_errno=True).prctl(1, 15)  # PR_SET_PDEATHSIG, SIGTERM\n'
    '    if os.getppid() != int(sys.argv[1]):\n'
    '        os._exit(70)  # the orchestrator is already gone\n'
    'os.execv(sys.argv[2], sys.argv[2:])\n'
)


class SilError(RuntimeError):
    """A run failed; the message is one line naming what and where."""


class UnavailableError(SilError):
    """A requested mode does not exist in the installed nodes."""


# ---------------------------------------------------------------- executables


def executable_dirs() -> List[Path]:
    """Where node executables are looked for, in order.

    The install prefix of this very package first (a colcon install puts them in
    ``<prefix>/lib/rov_depth_control``), then the running interpreter's directory
    (a venv's ``bin/``), then ``<prefix>/lib/rov_depth_control`` of every
    ``AMENT_PREFIX_PATH`` entry.
    """
    here = Path(__file__).absolute().parent  # not resolved: symlink installs point to src
    dirs = [p / 'lib' / PACKAGE for p in list(here.parents)[:6]]
    dirs.append(Path(sys.executable).absolute().parent)
    dirs += [Path(p) / 'lib' / PACKAGE
             for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    out: List[Path] = []
    for d in dirs:
        if d not in out and d.is_dir():
            out.append(d)
    return out


def _is_our_script(path: Path) -> bool:
    """A bin/ directory is shared with everything: check the script is this package's."""
    try:
        with open(path, 'rb') as f:
            head = f.read(4096)
    except OSError:
        return False
    return PACKAGE.encode() in head


def find_executable(name: str) -> Path:
    """The executable ``ros2 run rov_depth_control <name>`` would run."""
    looked = []
    for d in executable_dirs():
        cand = d / name
        looked.append(str(d))
        if not (cand.is_file() and os.access(cand, os.X_OK)):
            continue
        if d.name == PACKAGE or _is_our_script(cand):
            return cand
    raise SilError(f"node executable '{name}' of {PACKAGE} not found "
                   f"(looked in: {', '.join(looked) or 'nothing'}); is the package installed?")


def find_run_processes(marker: str) -> List[int]:
    """Live processes (not zombies) whose environment carries ``marker`` (Linux /proc):
    the children of the run started with that marker, e.g. to prove none is left."""
    needle = f'{RUN_MARKER_ENV}={marker}'.encode()
    found = []
    for p in Path('/proc').iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            env = (p / 'environ').read_bytes()
            state = (p / 'stat').read_text().rsplit(')', 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if needle in env.split(b'\0') and state not in ('Z', 'X'):
            found.append(int(p.name))
    return found


# The Fast DDS profile of the run's processes (loopback UDP, no shared memory, a
# 20 ms heartbeat); the file says why. One copy is written into the run's logs.
FASTDDS_PROFILE = (Path(__file__).parent / 'data' / 'fastdds_loopback_udp.xml').read_text()
OWN_PROFILE_NAME = 'rov_depth_control_fastdds.xml'
PROFILE_ENV = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def use_fastdds_profile(log_dir: Path) -> str:
    """Make :data:`FASTDDS_PROFILE` the Fast DDS profile of this process and its children.

    Unless the user's environment names a profiles file already (then that one
    is used, unchanged). Returns the path in effect. Must run before this
    process creates its first DDS participant (Fast DDS reads the file once).
    """
    for name in PROFILE_ENV:
        if os.environ.get(name):
            return os.environ[name]
    path = Path(log_dir) / OWN_PROFILE_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.exists():
        path.write_text(FASTDDS_PROFILE)
    os.environ[PROFILE_ENV[0]] = str(path.absolute())
    return os.environ[PROFILE_ENV[0]]


def discovery_range(environ: Optional[Mapping[str, str]] = None) -> str:
    """ROS_AUTOMATIC_DISCOVERY_RANGE for the run's processes.

    Under our own profile SUBNET: the profile's locators already keep discovery
    and data on 127.0.0.1, and LOCALHOST would make rmw_fastrtps add the shared
    memory transport the profile leaves out. Under a user's profile, LOCALHOST.
    """
    environ = os.environ if environ is None else environ
    ours = [environ.get(name, '').endswith(OWN_PROFILE_NAME) for name in PROFILE_ENV]
    return 'SUBNET' if any(ours) else 'LOCALHOST'


def child_env(domain_id: int, marker: str, base: Optional[Mapping[str, str]] = None
              ) -> Dict[str, str]:
    """Environment of a case's children: private domain, loopback discovery, plain logs."""
    env = dict(os.environ if base is None else base)
    env.update({
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': discovery_range(env),
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_COLORIZED_OUTPUT': '0',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
        RUN_MARKER_ENV: marker,
    })
    env.pop('ROS_STATIC_PEERS', None)
    return env


# ---------------------------------------------------------------- supervision


def wait_until(condition: Callable[[], bool], timeout: float, poll: float = 0.02) -> bool:
    """Poll ``condition`` until true (returns True) or ``timeout`` s passed (False)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll)
    return True


def last_line(path: Path, limit: int = 240) -> str:
    """Last non-empty line of a log file, shortened (``''`` if none)."""
    try:
        with open(path, 'rb') as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 16384))
            tail = f.read().decode('utf-8', 'replace')
    except OSError:
        return ''
    for line in reversed(tail.splitlines()):
        line = line.strip()
        if line:
            return line if len(line) <= limit else line[:limit - 3] + '...'
    return ''


def _describe_exit(code: Optional[int]) -> str:
    if code is None:
        return 'is running'
    if code < 0:
        try:
            return f'was killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'was killed by signal {-code}'
    return f'exited with code {code}'


@dataclass
class Child:
    """One node process, its log file, and how it ended."""

    name: str
    argv: List[str]
    log_path: Path
    popen: Optional[subprocess.Popen] = None
    started: float = 0.0
    ended: Optional[float] = None
    signals: List[str] = field(default_factory=list)  # what the supervisor sent, in order
    expected_exit: bool = False  # a stop was asked (or the run accepts its exit)

    @property
    def pid(self) -> int:
        return self.popen.pid if self.popen else -1

    def poll(self) -> Optional[int]:
        if self.popen is None:
            return None
        code = self.popen.poll()
        if code is not None and self.ended is None:
            self.ended = time.monotonic()
        return code

    def alive(self) -> bool:
        return self.popen is not None and self.poll() is None

    def send(self, sig: int) -> None:
        """Signal the child's process group (it leads its own session)."""
        if not self.alive():
            return
        self.signals.append(signal.Signals(sig).name)
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def wait(self, timeout: float) -> Optional[int]:
        try:
            self.popen.wait(timeout=max(0.0, timeout))
        except subprocess.TimeoutExpired:
            pass
        return self.poll()

    def last_line(self) -> str:
        return last_line(self.log_path)

    def cpu_seconds(self) -> Optional[float]:
        """User + system CPU time so far (Linux /proc; None once reaped or elsewhere)."""
        try:
            fields = Path(f'/proc/{self.pid}/stat').read_text().rsplit(')', 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')
        except (OSError, ValueError, IndexError):
            return None

    def failure(self) -> str:
        """One line: which node, how it ended, its last log line."""
        line = self.last_line()
        tail = f': {line}' if line else ' (no output)'
        return f"node '{self.name}' {_describe_exit(self.poll())}{tail}"

    def escalated(self) -> Optional[str]:
        """The strongest signal it needed beyond SIGINT, if any."""
        for sig in ('SIGKILL', 'SIGTERM'):
            if sig in self.signals:
                return sig
        return None


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT/SIGTERM while children are being stopped (a second Ctrl-C must
    not leave orphans); yields a list that records what arrived."""
    pending: List[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, lambda s, _f: pending.append(s))
    try:
        yield pending
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


class Supervisor:
    """Owns the processes of one graph; on exit, every one of them is stopped.

    Parameters
    ----------
    log_dir
        Each child's stdout and stderr go to ``log_dir/<name>.log``.
    env
        Environment of the children (see :func:`child_env`).
    stop_timeout, recorder_stop_timeout, kill_timeout
        Seconds to wait after SIGINT (nodes / the recorder), then after SIGTERM
        and SIGKILL.
    """

    def __init__(self, log_dir: Path, env: Mapping[str, str], stop_timeout: float = STOP_TIMEOUT,
                 recorder_stop_timeout: float = RECORDER_STOP_TIMEOUT,
                 kill_timeout: float = KILL_TIMEOUT):
        self.log_dir = Path(log_dir)
        self.env = dict(env)
        self.stop_timeout = stop_timeout
        self.recorder_stop_timeout = recorder_stop_timeout
        self.kill_timeout = kill_timeout
        self.children: Dict[str, Child] = {}
        self.retired: List[Child] = []  # replaced by a restart, kept for the record
        # Called every few tens of ms while waiting for a child (the probe drains its queues).
        self.idle: Optional[Callable[[], None]] = None
        self.recorder_drain_s: Optional[float] = None  # how long the recorder needed to catch up

    def __enter__(self) -> 'Supervisor':
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()

    def start(self, name: str, argv: Sequence[str]) -> Child:
        """Start ``argv`` as child ``name`` (in its own session, parent-death guarded)."""
        old = self.children.get(name)
        if old is not None:
            if old.alive():
                raise SilError(f"node '{name}' is already running")
            self.retired.append(old)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f'{name}.log'
        child = Child(name, list(argv), log_path)
        # Ctrl-C between fork and bookkeeping would leave a child nobody stops: held.
        with _signals_deferred() as pending, open(log_path, 'ab') as log:
            if old is not None:
                log.write(b'--- restarted by the supervisor ---\n')
                log.flush()
            child.popen = subprocess.Popen(
                [sys.executable, '-S', '-c', _GUARD, str(os.getpid()), *child.argv],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                env=self.env, start_new_session=True, close_fds=True)
            child.started = time.monotonic()
            self.children[name] = child
        if pending:
            raise KeyboardInterrupt
        return child

    def check(self) -> None:
        """Raise :class:`SilError` for the first child that ended without being asked to."""
        for child in self.children.values():
            if not child.expected_exit and child.poll() is not None:
                raise SilError(child.failure())

    def stop(self, name: str, timeout: Optional[float] = None) -> Optional[int]:
        """SIGINT, wait; then SIGTERM and SIGKILL if needed. Returns the exit code."""
        child = self.children.get(name)
        if child is None:
            return None
        child.expected_exit = True
        if not child.alive():
            return child.poll()
        if timeout is None:
            timeout = self.recorder_stop_timeout if name == 'recorder' else self.stop_timeout
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, self.kill_timeout),
                          (signal.SIGKILL, self.kill_timeout)):
            child.send(sig)
            if self._wait(child, wait) is not None:
                break
        return child.poll()

    def _wait(self, child: Child, timeout: float) -> Optional[int]:
        if self.idle is None:
            return child.wait(timeout)
        deadline = time.monotonic() + timeout
        while True:
            code = child.wait(min(0.05, max(0.0, deadline - time.monotonic())))
            self.idle()
            if code is not None or time.monotonic() >= deadline:
                return code

    def wait_idle(self, name: str, timeout: float, window: float = 0.4, share: float = 0.05
                  ) -> Optional[float]:
        """Wait until child ``name`` uses less than ``share`` of a core over ``window`` s.

        Used before stopping the recorder: once its publishers are gone, an idle
        recorder has taken every message its queues held (on a loaded machine it
        lags by seconds, and what is still queued at SIGINT would be lost).
        Returns the seconds waited, or None if it never went idle (or no /proc).
        """
        child = self.children.get(name)
        if child is None or not child.alive() or child.cpu_seconds() is None:
            return None
        t0 = time.monotonic()
        history = [(t0, child.cpu_seconds())]
        while time.monotonic() - t0 < timeout and child.alive():
            if self.idle is not None:
                self.idle()
            time.sleep(0.05)
            now, cpu = time.monotonic(), child.cpu_seconds()
            if cpu is None:
                return None
            history.append((now, cpu))
            while len(history) > 2 and now - history[1][0] >= window:
                history.pop(0)
            t_old, c_old = history[0]
            if now - t_old >= window and cpu - c_old <= share * (now - t_old):
                return now - t0
        return None

    def kill(self, name: str, sig: int = signal.SIGKILL, timeout: Optional[float] = None
             ) -> Optional[int]:
        """Fault injection: send ``sig`` now and (for SIGKILL) reap it. Not a failure."""
        child = self.children[name]
        child.expected_exit = True
        child.send(sig)
        return self._wait(child, self.kill_timeout if timeout is None else timeout)

    def stop_all(self) -> None:
        """Stop every child: nodes in :data:`STOP_ORDER` (others after), the recorder last.

        SIGINT/SIGTERM sent to this process meanwhile are held; once they arrive,
        the remaining waits are shortened (a second Ctrl-C means hurry).
        """
        order = [n for n in STOP_ORDER if n in self.children]
        order += [n for n in self.children if n not in order and n != 'recorder']
        if 'recorder' in self.children:
            order.append('recorder')
        with _signals_deferred() as pending:
            for name in order:
                timeout = None if not pending else min(1.0, self.stop_timeout)
                if name == 'recorder' and not pending:
                    self.recorder_drain_s = self.wait_idle(name, self.recorder_stop_timeout)
                self.stop(name, timeout)
        if pending and sys.exc_info()[0] is None:
            raise KeyboardInterrupt

    def exit_codes(self) -> Dict[str, Optional[int]]:
        return {n: c.poll() for n, c in self.children.items()}

    def escalations(self) -> Dict[str, str]:
        out = {}
        for c in self.children.values():
            e = c.escalated()
            if e:
                out[c.name] = e
        return out


# ---------------------------------------------------------------- observer node


def _message_class(type_name: str):
    import importlib
    pkg, kind, cls = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), cls)


def parse_string(data: bytes) -> str:
    """The text of a serialized std_msgs/String."""
    e = '<' if data[1] == 1 else '>'
    n = struct.unpack_from(e + 'I', data, 4)[0]
    return data[8:8 + max(0, n - 1)].decode('utf-8', 'replace')


class TopicWatch:
    """What the probe received on one topic: header stamps, the publishers' sequence
    numbers (``publication_sequence_number``: how many messages the publisher had
    sent), the last value and when it arrived."""

    def __init__(self):
        self.stamps: List[int] = []
        self.values: List[float] = []
        self.walls: List[float] = []  # time.monotonic() when taken
        self.seqs: List[Optional[int]] = []
        self.last_value: Optional[float] = None
        self.last_wall: Optional[float] = None
        self.nonfinite = 0

    @property
    def count(self) -> int:
        return len(self.stamps)

    @property
    def first_ns(self) -> Optional[int]:
        return self.stamps[0] if self.stamps else None

    @property
    def last_ns(self) -> Optional[int]:
        return self.stamps[-1] if self.stamps else None

    def add(self, stamp_ns: int, value: float, seq: Optional[int] = None) -> None:
        self.last_wall = time.monotonic()
        self.stamps.append(stamp_ns)
        self.values.append(value)
        self.walls.append(self.last_wall)
        self.seqs.append(seq)
        self.last_value = value
        if not math.isfinite(value):
            self.nonfinite += 1


class GraphProbe:
    """An observer node in this process, on the case's domain.

    It sees the graph (node names, endpoints) and watches a few topics: header
    stamps, values and publication sequence numbers of stamped topics, and
    status strings. It never publishes. Subscriptions are raw and drained by
    :meth:`poll` without an executor (rclpy's per-message dispatch would cost
    a third of a core at these rates on a 2-core machine; this costs ~3 %).
    They are reliable with a deep queue and, with ``latched`` (lockstep,
    whose publishers are transient-local), also receive what was published
    before they matched.
    """

    def __init__(self, domain_id: int, watch: Iterable[str] = (topics.DEPTH, topics.REF_DEPTH,
                                                                  topics.THRUST,
                                                                  topics.DISTURBANCE_ESTIMATE),
                 status_topics: Iterable[str] = (STATUS_TOPIC,), name: str = 'sil_probe',
                 latched: bool = False):
        # LOCALHOST here, whatever the children get: this process's Fast DDS may have
        # read its profiles before ours was set (one read per process), and SUBNET
        # without our profile's locators would discover over multicast.
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import QoSProfile
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String

        from .nodes.qos import LOCKSTEP_LATCHED_QOS, RECORD_QOS, STATUS_QOS

        self.domain_id = domain_id
        self.context = Context()
        # No rclpy signal handlers: Ctrl-C must reach the orchestrator as KeyboardInterrupt.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context, enable_rosout=False,
                                      start_parameter_services=False)
        self.watches: Dict[str, TopicWatch] = {}
        self.statuses: Dict[str, List[tuple]] = {}
        self._subs: List[tuple] = []  # (subscription, handler of (bytes, info))
        qos = LOCKSTEP_LATCHED_QOS if latched else RECORD_QOS
        for topic in watch:
            self.add_watch(topic, qos)
        # Latched like the publisher, but a deep queue: no status change is missed
        # between two polls.
        status_qos = QoSProfile(history=STATUS_QOS.history, depth=100,
                                reliability=STATUS_QOS.reliability,
                                durability=STATUS_QOS.durability)
        for topic in status_topics:
            log = self.statuses[topic] = []
            sub = self.node.create_subscription(String, topic, _never_called, status_qos,
                                                raw=True)
            self._subs.append((sub, lambda data, _info, log=log:
                               log.append((time.monotonic(), parse_string(data)))))

    def add_watch(self, topic: str, qos=None) -> TopicWatch:
        from .nodes.qos import RECORD_QOS
        type_name = topics.TOPICS[topic][0] if topic in topics.TOPICS else \
            'geometry_msgs/msg/WrenchStamped'
        w = self.watches[topic] = TopicWatch()
        sub = self.node.create_subscription(_message_class(type_name), topic, _never_called,
                                            qos or RECORD_QOS, raw=True)

        def handle(data, info, w=w):
            stamp, value = cdr.decode(data)
            w.add(stamp, value, info.get('publication_sequence_number'))
        self._subs.append((sub, handle))
        return w

    def poll(self) -> int:
        """Take every message waiting on every subscription; returns how many."""
        n = 0
        for sub, handle in self._subs:
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                handle(*got)
                n += 1
        return n

    def spin(self, timeout: float = 0.05) -> None:
        """Poll, then wait ``timeout`` s (the queues hold seconds of every stream)."""
        self.poll()
        if timeout > 0:
            time.sleep(timeout)

    def close(self) -> None:
        import rclpy
        try:
            self.poll()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> 'GraphProbe':
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def node_names(self) -> set:
        return {n for n, _ns in self.node.get_node_names_and_namespaces()}

    def endpoints(self, node_name: str, namespace: str = '/') -> tuple:
        """(published topics, subscribed topics) of a node, as the graph knows them."""
        try:
            pubs = self.node.get_publisher_names_and_types_by_node(node_name, namespace)
            subs = self.node.get_subscriber_names_and_types_by_node(node_name, namespace)
        except Exception:  # NodeNameNonExistentError until discovered
            return set(), set()
        return {t for t, _ in pubs}, {t for t, _ in subs}

    def subscriber_nodes(self, topic: str) -> List[str]:
        return [i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)]

    def wait_for(self, condition: Callable[[], bool], timeout: float, what: str,
                 supervisor: Optional[Supervisor] = None,
                 on_timeout: Optional[Callable[[], str]] = None, poll: float = 0.02) -> float:
        """Poll until ``condition()``; raise :class:`SilError` at the deadline or if a
        supervised child dies. Returns the seconds it took."""
        t0 = time.monotonic()
        deadline = t0 + timeout
        self.poll()
        while not condition():
            if supervisor is not None:
                supervisor.check()
            now = time.monotonic()
            if now >= deadline:
                detail = on_timeout() if on_timeout else ''
                raise SilError(f'{what} not reached within {timeout:g} s'
                               + (f': {detail}' if detail else ''))
            self.spin(min(poll, deadline - now))
        return time.monotonic() - t0

    def get_parameter(self, node_name: str, name: str, timeout: float = 5.0):
        """Value of a node's parameter through its parameter service (None if undeclared)."""
        import rclpy
        from rcl_interfaces.msg import ParameterType
        from rcl_interfaces.srv import GetParameters
        from rclpy.executors import SingleThreadedExecutor

        node = rclpy.create_node('sil_probe_client', context=self.context,
                                 enable_rosout=False, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(node)
        try:
            client = node.create_client(GetParameters, f'/{node_name}/get_parameters')
            deadline = time.monotonic() + timeout
            while not client.service_is_ready():
                if time.monotonic() > deadline:
                    raise SilError(f"parameter service of node '{node_name}' not ready within "
                                   f'{timeout:g} s')
                self.spin(0.02)
            future = client.call_async(GetParameters.Request(names=[name]))
            while not future.done():
                if time.monotonic() > deadline:
                    raise SilError(f"node '{node_name}' did not answer for parameter "
                                   f"'{name}' within {timeout:g} s")
                executor.spin_once(timeout_sec=0.02)
                self.poll()
            values = future.result().values
        finally:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
            return None
        v = values[0]
        return {ParameterType.PARAMETER_BOOL: v.bool_value,
                ParameterType.PARAMETER_INTEGER: v.integer_value,
                ParameterType.PARAMETER_DOUBLE: v.double_value,
                ParameterType.PARAMETER_STRING: v.string_value}.get(v.type)


def _never_called(_msg) -> None:
    """Probe subscriptions are drained by GraphProbe.poll, not by an executor."""


# ---------------------------------------------------------------- lockstep diagnosis


def stalled_nodes(last: Mapping[str, Optional[int]], t_p: int, t_c: int) -> List[str]:
    """Lockstep: the nodes that have every input of their next output but did not produce it.

    ``last`` maps 'plant', 'controller', 'estimator', 'trajectory' to the index
    of their last output seen (plant sample j, control tick k; None: none yet).
    The inputs are those of the lockstep nodes (:mod:`.core.schedule`): the
    plant's step j -> j+1 applies the thrust of ``tick_for_step(j)`` (sample 0
    needs nothing); tick k of the controller uses sample ``sample_for_tick(k)``,
    ref k and the estimate of tick k - 1; the estimator runs for tick k on that
    sample and ref k; the trajectory publishes refs up to
    ``LOCKSTEP_REFERENCE_AHEAD`` at start and up to k + 1 + that on the thrust
    of tick k.
    """
    def have(node, idx):
        return idx < 0 or (last.get(node) is not None and last[node] >= idx)

    def nxt(node):
        return 0 if last.get(node) is None else last[node] + 1

    out = []
    j = nxt('plant')
    if j == 0 or have('controller', schedule.tick_for_step(j - 1, t_p, t_c)):
        out.append('plant')
    k = nxt('estimator')
    if have('plant', schedule.sample_for_tick(k, t_p, t_c)) and have('trajectory', k):
        out.append('estimator')
    k = nxt('controller')
    if (have('plant', schedule.sample_for_tick(k, t_p, t_c)) and have('trajectory', k)
            and have('estimator', k - 1)):
        out.append('controller')
    if have('controller', nxt('trajectory') - 1 - schedule.LOCKSTEP_REFERENCE_AHEAD):
        out.append('trajectory')
    return out


# ---------------------------------------------------------------- progress display


class Progress:
    """Progress on stderr: a one-line bar on a terminal, else a line every ``every`` s."""

    def __init__(self, stream=None, every: float = 10.0):
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self.every = every
        self._last = 0.0
        self._shown = False

    def update(self, case: str, done: float, total: float, unit: str = 's') -> None:
        now = time.monotonic()
        if now - self._last < (0.2 if self.tty else self.every):
            return
        self._last = now
        frac = min(1.0, done / total) if total > 0 else 0.0
        if self.tty:
            bar = '#' * int(30 * frac)
            self.stream.write(f'\r{case:>10} [{bar:<30}] {done:7.1f}/{total:g} {unit}')
            self._shown = True
        else:
            self.stream.write(f'sil {case}: {done:.1f}/{total:g} {unit}\n')
        self.stream.flush()

    def line(self, text: str) -> None:
        self.clear()
        self.stream.write(text + '\n')
        self.stream.flush()

    def clear(self) -> None:
        if self._shown:
            self.stream.write('\r' + ' ' * 60 + '\r')
            self._shown = False
        self._last = 0.0


# ---------------------------------------------------------------- one experiment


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


def write_params_file(path: Path, values: Mapping[str, Any]) -> Path:
    """The resolved scenario as a ROS 2 params file for every node (``/**``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# Scenario of this rov-depth sil run, resolved (defaults + params file '
                    '+ options).\n' + yaml.safe_dump({'/**': {'ros__parameters': dict(values)}},
                                                    sort_keys=False))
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

    @property
    def t_p(self) -> int:
        return schedule.period_ns(self.scenario['plant_rate'])

    @property
    def t_c(self) -> int:
        return schedule.period_ns(self.scenario['control_rate'])

    @property
    def n_ticks(self) -> int:
        return int(round(self.scenario['duration'] * schedule.NS)) // self.t_c

    @property
    def n_samples(self) -> int:
        return schedule.sample_for_tick(self.n_ticks - 1, self.t_p, self.t_c) + 1


def prepare(out: Path, cases: Sequence[str], params_file: Optional[Path] = None,
            overrides: Optional[Mapping[str, Any]] = None, lockstep: bool = False,
            timeout: float = DEFAULT_TIMEOUT) -> SilConfig:
    """Validate the whole run; raises ParameterError/SilError (one line) before any start.

    Nothing is created here. The bags of the cases must not exist yet in
    ``out`` (a run never overwrites a recording).
    """
    scenario = core_params.load_scenario(params_file, overrides)
    if not timeout > 0 or not math.isfinite(timeout):
        raise SilError(f'--timeout must be a positive number of seconds, not {timeout:g}')
    for case in cases:
        core_params.validate('estimator', case)
        bag = out / case
        if bag.exists() and (not bag.is_dir() or any(bag.iterdir())):
            raise SilError(f"'{bag}' exists already: choose a new --out (a run never "
                           'overwrites a recording)')
    exes = {name: find_executable(name) for name in NODES}
    cfg = SilConfig(out=out, cases=list(cases), scenario=scenario,
                    params_file=out / 'logs' / 'scenario.yaml', executables=exes,
                    lockstep=lockstep, timeout=timeout, source_params_file=params_file)
    if cfg.n_ticks < 1:
        raise SilError(f"duration {scenario['duration']:g} s is shorter than one control period")
    return cfg


class CaseRun:
    """One estimator case on one private domain: start, connect, run, stop.

    Usable alone (tests drive it step by step: :meth:`start_graph`,
    :meth:`start_trajectory`, ...), or through :meth:`run`.
    """

    def __init__(self, cfg: SilConfig, case: str, domain_id: int,
                 progress: Optional[Progress] = None, marker: Optional[str] = None,
                 extra_params: Optional[Mapping[str, Mapping[str, Any]]] = None):
        self.cfg = cfg
        self.case = case
        self.domain_id = domain_id
        self.bag_dir = cfg.out / case
        self.log_dir = cfg.out / 'logs' / case
        self.progress = progress or Progress(open(os.devnull, 'w'))
        self.fastdds_profile = use_fastdds_profile(cfg.out / 'logs')
        self.env = child_env(domain_id, marker or str(cfg.out.absolute()))
        self.extra_params = extra_params or {}
        self.sup = Supervisor(self.log_dir, self.env)
        self.probe: Optional[GraphProbe] = None
        self.times: Dict[str, float] = {}
        self.t0_ns: Optional[int] = None
        self.observed: Dict[str, TopicWatch] = {}  # what the probe received, per topic
        self._last_bag_scan, self._bag_lacks = 0.0, [topics.DEPTH]

    # -- pieces

    def overrides(self, name: str) -> Dict[str, Any]:
        over: Dict[str, Any] = {}
        if name == 'recorder':
            over['bag_path'] = str(self.bag_dir)
        else:
            over['estimator'] = self.case
        if self.cfg.lockstep:
            over['lockstep'] = True
            over['use_sim_time'] = True
            if name == 'recorder':  # lockstep publishers are transient local
                over['latched'] = True
        if name in LOOP_NODES and not self.cfg.lockstep:
            over['loop_report'] = str(self.log_dir / f'{name}.loop.json')
        if name == 'plant' and not self.cfg.lockstep:
            # The recorder (started first) hears the very first sample.
            over['wait_for_subscribers'] = 1
        if name == 'controller' and not self.cfg.lockstep:
            # ... and the first command: plant, estimator, recorder and this probe
            # subscribe to /rov/thrust before the controller starts.
            over['wait_for_subscribers'] = 4
        if name == 'trajectory':
            # t = 0 only once controller, estimator and recorder hear every reference
            # topic (a sample sent before they match would be lost to them).
            over['wait_for_subscribers'] = 3
        over.update(self.extra_params.get(name, {}))
        return over

    def argv(self, name: str) -> List[str]:
        return [str(self.cfg.executables[name]),
                *node_arguments(self.cfg.params_file, self.overrides(name))]

    def start_node(self, name: str) -> Child:
        return self.sup.start(name, self.argv(name))

    def open(self) -> 'CaseRun':
        self.probe = GraphProbe(self.domain_id, latched=self.cfg.lockstep)
        self.sup.idle = self.probe.poll
        return self

    def close(self) -> None:
        """Stop every child (recorder last), then the probe. Safe to call twice."""
        try:
            self.sup.stop_all()
        finally:
            self.sup.idle = None
            if self.probe is not None:
                self.probe.poll()
                self.observed = dict(self.probe.watches)
                self.probe.close()
                self.probe = None

    def __enter__(self) -> 'CaseRun':
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def _recorder_report(self, wanted: Iterable[str]) -> str:
        _, subs = self.probe.endpoints('recorder')
        missing = [t for t in wanted if t not in subs]
        return ('recorder does not subscribe ' + ', '.join(missing)) if missing else ''

    def _graph_report(self, names: Iterable[str]) -> str:
        """What is missing from the graph, one line ('' when nothing)."""
        names = list(names)
        seen = self.probe.node_names()
        missing = [n for n in names if n not in seen]
        if missing:
            return 'not in the graph: ' + ', '.join(missing)
        gaps = []
        for node in names:
            have, _ = self.probe.endpoints(node)
            gaps += [f'{node} -> {t}' for t in PUBLISHES.get(node, ()) if t not in have]
        if gaps:
            return 'publishers not seen: ' + ', '.join(gaps)
        if 'recorder' in names:
            rec = self._recorder_report(t for n in names for t in PUBLISHES.get(n, ()))
            if rec:
                return rec
        if 'plant' in names and not self.probe.watches[topics.DEPTH].count:
            return f'no {topics.DEPTH} sample received'
        if 'recorder' in names and 'plant' in names and not self.cfg.lockstep:
            # The recorder's side of each match of what flows before t = 0: its bag
            # holds the plant's samples and, once the controller runs, its (zero)
            # commands. A publisher's wait for subscribers sees only its own side,
            # which discovery can tell seconds earlier; a bag that began later would
            # lack the first seconds of that topic. Not in lockstep: there the plant
            # publishes sample 0 once and waits.
            wanted = [topics.DEPTH, topics.THRUST_APPLIED] + (
                [topics.THRUST] if 'controller' in names else [])
            now = time.monotonic()
            if now - self._last_bag_scan > 0.2:
                self._last_bag_scan = now
                have = recorded_topics(self.bag_dir)
                self._bag_lacks = [t for t in wanted if not have.get(t)]
            if self._bag_lacks:
                return 'no ' + ', '.join(self._bag_lacks) + ' message in the bag yet'
        return ''

    def graph_ready(self, names: Sequence[str]) -> bool:
        return self._graph_report(names) == ''

    def wait_graph(self, names: Sequence[str] = GRAPH_NODES, timeout: Optional[float] = None
                   ) -> float:
        """Wait until the named nodes, their publishers, the recorder's subscriptions
        and depth samples are seen; raise :class:`SilError` naming what is missing."""
        timeout = self.cfg.timeout if timeout is None else timeout
        return self.probe.wait_for(lambda: self.graph_ready(names), timeout,
                                   'graph connected', self.sup,
                                   lambda: self._graph_report(names))

    def start_graph(self) -> float:
        """Recorder, then plant, estimator, controller; returns the seconds until connected."""
        t0 = time.monotonic()
        self.start_node('recorder')
        # Its subscriptions exist before any publisher starts: the bag misses nothing.
        recorded = list(topics.RECORDED_TOPICS)
        self.probe.wait_for(lambda: not self._recorder_report(recorded), self.cfg.timeout,
                            'recorder subscribed', self.sup,
                            lambda: self._recorder_report(recorded))
        for name in GRAPH_NODES[1:]:
            self.start_node(name)
        self.wait_graph(GRAPH_NODES)
        if self.cfg.lockstep:
            self.check_lockstep()
        self.times['startup_s'] = time.monotonic() - t0
        return self.times['startup_s']

    def check_lockstep(self) -> None:
        for name in GRAPH_NODES[1:]:
            if self.probe.get_parameter(name, 'lockstep') is None:
                raise UnavailableError(f"--lockstep is not available: node '{name}' has no "
                                       "'lockstep' parameter")

    def start_trajectory(self) -> None:
        """t = 0 of the experiment; returns once the first reference sample is seen."""
        self.start_node('trajectory')
        self.times['trajectory_start'] = time.monotonic()
        ref = self.probe.watches[topics.REF_DEPTH]
        self.probe.wait_for(lambda: ref.count > 0, self.cfg.timeout,
                            f'first {topics.REF_DEPTH} sample', self.sup)
        self.t0_ns = ref.first_ns

    # -- the run

    def _reached(self, topic: str, t_ns: int) -> bool:
        w = self.probe.watches[topic]
        return w.last_ns is not None and w.last_ns >= t_ns

    def run_realtime(self) -> None:
        """Until the reference, the thrust and the depth reach the last control tick."""
        cfg = self.cfg
        last_tick = self.t0_ns + (cfg.n_ticks - 1) * cfg.t_c
        duration = cfg.scenario['duration']
        deadline = self.times['trajectory_start'] + duration + cfg.timeout
        traj = self.sup.children['trajectory']
        ref = self.probe.watches[topics.REF_DEPTH]
        while not all(self._reached(t, last_tick)
                      for t in (topics.REF_DEPTH, topics.THRUST, topics.DEPTH)):
            if traj.poll() == 0 and self._reached(topics.REF_DEPTH, last_tick):
                traj.expected_exit = True  # it ended by itself after the last tick
            self.sup.check()
            now = time.monotonic()
            if now > deadline:
                raise SilError(self._stall_message(f'{duration:g} s of reference not reached '
                                                   f'{cfg.timeout:g} s after the end'))
            if ref.last_wall is not None and now - ref.last_wall > cfg.timeout:
                raise SilError(f"node 'trajectory' stopped publishing {topics.REF_DEPTH} "
                               f'for {cfg.timeout:g} s: {traj.last_line() or "no output"}')
            self.probe.spin(0.05)
            if ref.last_ns is not None:
                self.progress.update(self.case, (ref.last_ns - self.t0_ns) / schedule.NS,
                                     duration)

    def _last_indices(self) -> Dict[str, Optional[int]]:
        origin = self.t0_ns or 0
        out: Dict[str, Optional[int]] = {}
        for node, topic, period in (('plant', topics.DEPTH, self.cfg.t_p),
                                    ('controller', topics.THRUST, self.cfg.t_c),
                                    ('estimator', topics.DISTURBANCE_ESTIMATE, self.cfg.t_c),
                                    ('trajectory', topics.REF_DEPTH, self.cfg.t_c)):
            w = self.probe.watches[topic]
            out[node] = None if w.last_ns is None else int(round((w.last_ns - origin) / period))
        return out

    def _stall_message(self, what: str) -> str:
        last = self._last_indices()
        stalled = stalled_nodes(last, self.cfg.t_p, self.cfg.t_c) if self.cfg.lockstep else []
        pos = ', '.join(f'{n} {"-" if i is None else i}' for n, i in last.items())
        if stalled:
            name = stalled[0]
            line = self.sup.children[name].last_line() if name in self.sup.children else ''
            return (f"node '{name}' stopped progressing ({what}; last outputs: {pos})"
                    + (f': {line}' if line else ''))
        return f'{what} (last outputs: {pos})'

    def run_lockstep(self) -> None:
        """Until the plant has published its last sample; no progress for --timeout is an error."""
        cfg = self.cfg
        depth = self.probe.watches[topics.DEPTH]
        origin = self.t0_ns or 0
        last_sample = origin + (cfg.n_samples - 1) * cfg.t_p
        last_tick = origin + (cfg.n_ticks - 1) * cfg.t_c
        progress_at, seen = time.monotonic(), None
        while not (self._reached(topics.DEPTH, last_sample)
                   and self._reached(topics.THRUST, last_tick)):
            self.sup.check()
            stamps = tuple(w.last_ns for w in self.probe.watches.values())
            now = time.monotonic()
            if stamps != seen:
                seen, progress_at = stamps, now
            elif now - progress_at > cfg.timeout:
                raise SilError(self._stall_message(f'no progress for {cfg.timeout:g} s'))
            self.probe.spin(0.05)
            if depth.last_ns is not None:
                self.progress.update(self.case, (depth.last_ns - origin) / schedule.NS,
                                     cfg.scenario['duration'], 's simulated')

    def run(self) -> Dict[str, Any]:
        """The whole case; returns its record for sil_run.json (also on failure: raises
        :class:`SilError` after filling ``self.record``)."""
        t_start = time.monotonic()
        self.record: Dict[str, Any] = {'domain_id': self.domain_id, 'bag': str(self.bag_dir),
                                       'logs': str(self.log_dir), 'status': 'running'}
        try:
            with self:
                self.start_graph()
                self.start_trajectory()
                cpu0 = {n: c.cpu_seconds() for n, c in self.sup.children.items()}
                wall0, own0 = time.monotonic(), time.process_time()
                (self.run_lockstep if self.cfg.lockstep else self.run_realtime)()
                self.times['run_s'] = time.monotonic() - self.times['trajectory_start']
                # CPU share of each process over the run (1.0 = one core): where time went.
                span = time.monotonic() - wall0
                load = {n: (c.cpu_seconds() - cpu0[n]) / span for n, c in self.sup.children.items()
                        if cpu0.get(n) is not None and c.cpu_seconds() is not None}
                load['orchestrator'] = (time.process_time() - own0) / span
                self.record['cpu_share'] = {n: round(v, 3) for n, v in load.items()}
                if self.cfg.lockstep:
                    # The loop alone (without process start-up): first to last thrust,
                    # as the probe took them (to within its 50 ms poll).
                    thrust = self.probe.watches[topics.THRUST]
                    if thrust.count > 1:
                        loop_s = thrust.walls[-1] - thrust.walls[0]
                        span_s = (thrust.stamps[-1] - thrust.stamps[0]) / schedule.NS
                        self.record['loop_s'] = round(loop_s, 3)
                        if loop_s > 0:
                            self.record['loop_speed_vs_real_time'] = round(span_s / loop_s, 2)
                    # Every publisher is done but still there: a message the recorder's
                    # transport dropped is resent now (next heartbeat), not lost with
                    # its writer when the nodes stop. Idle = it has taken everything.
                    settle = self.sup.wait_idle('recorder', RECORDER_STOP_TIMEOUT)
                    if settle is not None:
                        self.record['recorder_settle_s'] = round(settle, 3)
                self.progress.clear()
            self.record['status'] = 'ok'
        except BaseException as exc:
            self.record['status'] = 'interrupted' if isinstance(exc, KeyboardInterrupt) \
                else 'failed'
            self.record['error'] = str(exc) or type(exc).__name__
            raise
        finally:
            self.progress.clear()
            self.record['wall_time_s'] = round(time.monotonic() - t_start, 3)
            self.record.update({k: round(v, 3) for k, v in self.times.items()
                                if k != 'trajectory_start'})
            self.record['exit_codes'] = self.sup.exit_codes()
            if self.sup.recorder_drain_s is not None:
                self.record['recorder_drain_s'] = round(self.sup.recorder_drain_s, 3)
            esc = self.sup.escalations()
            if esc:
                self.record['escalations'] = esc
        return self.record


# ---------------------------------------------------------------- counts and the whole run


def grid_check(stamp_ns, period_ns: int) -> Dict[str, int]:
    """Samples on a fixed grid: how many the span holds vs. how many there are.

    A missed message shows as a gap; a second publisher (cross-talk) as
    duplicates or off-grid stamps.
    """
    import numpy as np
    s = np.asarray(stamp_ns, dtype=np.int64)
    if s.size == 0:
        return {'count': 0, 'span_samples': 0, 'missing': 0, 'duplicates': 0, 'off_grid': 0}
    d = np.diff(s)
    steps = np.rint(d / period_ns).astype(np.int64)
    return {'count': int(s.size), 'span_samples': int(round((s[-1] - s[0]) / period_ns)) + 1,
            'missing': int(np.clip(steps - 1, 0, None).sum()),
            'duplicates': int((d <= 0).sum()),
            'off_grid': int((np.abs(d - steps * period_ns) > period_ns // 100).sum())}


def stop_warnings(case: str, sup: Supervisor) -> List[str]:
    """A line per node that needed more than SIGINT, or ended with an error, when stopped."""
    out = []
    for name, child in sup.children.items():
        code, esc = child.poll(), child.escalated()
        if esc:
            out.append(f"sil {case}: warning: node '{name}' needed {esc} to stop")
        elif code not in (0, None, -signal.SIGINT):  # -SIGINT: stopped while starting
            line = child.last_line()
            out.append(f"sil {case}: warning: node '{name}' {_describe_exit(code)} when "
                       'stopped' + (f': {line}' if line else ''))
    return out


def realtime_warnings(cfg: SilConfig, run_doc: Mapping[str, Any]) -> List[str]:
    """One line per case whose loops ran more than 5 % below their rates (CPU-bound)."""
    out = []
    for case, rec in run_doc['cases'].items():
        counts = rec.get('message_counts', {})
        slow = []
        for topic, rate in ((topics.DEPTH, cfg.scenario['plant_rate']),
                            (topics.THRUST, cfg.scenario['control_rate'])):
            got = counts.get(topic, {}).get('rate_hz')
            if got is not None and got < 0.95 * rate:
                slow.append(f'{topic} at {got:g} Hz of {rate:g}')
        if slow:
            out.append(f'sil {case}: warning: not real time ({", ".join(slow)}; CPU shares in '
                       'sil_run.json): Table 1 differs from `rov-depth simulate`; --lockstep '
                       'is exact')
    return out


def _write_json(path: Path, doc: Mapping[str, Any]) -> None:
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(doc, indent=2, default=str) + '\n')
    os.replace(tmp, path)


def run_sil(cfg: SilConfig, progress: Optional[Progress] = None,
            domain_id_source: Optional[Callable] = None) -> Dict[str, Any]:
    """All cases, sequentially, then Table 1 / Figure 3 from the bags.

    Writes ``DIR/sil_run.json`` after every case (a failed run leaves its record)
    and ``DIR/table1.json``, ``table1.md``, ``figure3.png``. Returns the table.
    """
    import domain_coordinator

    progress = progress or Progress()
    domain_id_source = domain_id_source or domain_coordinator.domain_id
    write_params_file(cfg.params_file, cfg.scenario)
    run_doc: Dict[str, Any] = {
        'status': 'running', 'lockstep': cfg.lockstep, 'duration': cfg.scenario['duration'],
        'estimators': cfg.cases, 'params_file': str(cfg.params_file),
        'source_params_file': str(cfg.source_params_file) if cfg.source_params_file else None,
        'executables': {n: str(p) for n, p in cfg.executables.items()},
        'fastdds_profile': use_fastdds_profile(cfg.out / 'logs'), 'cases': {}}
    run_json = cfg.out / 'sil_run.json'
    observed: Dict[str, Dict[str, TopicWatch]] = {}
    try:
        for case in cfg.cases:
            with domain_id_source() as dom:
                progress.line(f'sil {case}: starting on ROS_DOMAIN_ID {dom}')
                cr = CaseRun(cfg, case, dom, progress)
                run_doc['cases'][case] = cr.record = {'domain_id': dom, 'status': 'running'}
                try:
                    rec = cr.run()
                finally:
                    run_doc['cases'][case] = cr.record
                    observed[case] = cr.observed
                    _write_json(run_json, run_doc)
            for line in stop_warnings(case, cr.sup):
                progress.line(line)
            speed = rec.get('loop_speed_vs_real_time')
            progress.line(f"sil {case}: done in {rec['wall_time_s']:.1f} s"
                          + (f' (loop {speed:g}x real time)' if speed else ''))
        table = finish(cfg, run_doc, observed)
        if not cfg.lockstep:
            run_doc.setdefault('warnings', []).extend(realtime_warnings(cfg, run_doc))
            summary = deadline_summary(run_doc)
            for line in summary:
                progress.line(line)
            with open(cfg.out / 'table1.md', 'a') as md:
                md.write('\nDeadlines (budget '
                         f'{deadlines.BUDGET_S * 1e3:g} ms; the largest stamp gap of any '
                         'analysed stream in the window, the latest tick of any loop):\n\n'
                         + ''.join(f'- {line}\n' for line in summary))
        degraded = {c: r['status'] for c, r in run_doc['cases'].items()
                    if r.get('status', 'ok') != 'ok'}
        for case, text in degraded.items():
            run_doc.setdefault('warnings', []).append(f'sil {case}: {text}')
        for line in run_doc.get('warnings', []):
            progress.line(line)
        run_doc['status'] = 'degraded' if degraded else 'ok'
        return table
    except BaseException as exc:
        run_doc['status'] = 'interrupted' if isinstance(exc, KeyboardInterrupt) else 'failed'
        run_doc['error'] = str(exc) or type(exc).__name__
        raise
    finally:
        _write_json(run_json, run_doc)


def trim(series: Mapping[str, Any], start_ns: int, end_ns: int) -> Dict[str, Any]:
    """The experiment's window [start, end) of every series, plus the latest sample
    at or before ``start`` (the depth the first control tick used)."""
    import numpy as np
    from .analysis.series import Series

    out = {}
    for topic, s in series.items():
        st = np.asarray(s.stamp_ns)
        i0 = max(0, int(np.searchsorted(st, start_ns, side='right')) - 1)
        if i0 < st.size and st[i0] < start_ns and topic in (topics.REF_DEPTH,
                                                              topics.REF_VELOCITY,
                                                              topics.REF_ACCELERATION):
            i0 += 1  # the reference defines the window: nothing of it before t = 0
        i1 = int(np.searchsorted(st, end_ns, side='left'))
        out[topic] = Series(st[i0:i1], np.asarray(s.value)[i0:i1],
                            None if s.recv_ns is None else np.asarray(s.recv_ns)[i0:i1])
    return out


def recorded_topics(bag_dir: Path) -> Dict[str, int]:
    """Messages per topic already on disk in a bag being recorded (its flushed chunks).

    Reads the growing .mcap with the repair module's tolerant scanner: it stops
    at the first incomplete record, which is where the recorder is writing.
    """
    from mcap.records import Channel, Message

    from .bag.repair import ScanResult, scan_mcap
    counts: Dict[str, int] = {}
    channels: Dict[int, str] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        try:
            for rec in scan_mcap(path, ScanResult()):
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    topic = channels[rec.channel_id]
                    counts[topic] = counts.get(topic, 0) + 1
        except Exception:  # not written yet, or half a header: nothing on disk so far
            continue
    return counts


def bag_sequences(bag_dir: Path) -> Dict[str, List[int]]:
    """The publishers' sequence numbers the recorder stored with each message, per topic."""
    from mcap.reader import make_reader
    out: Dict[str, List[int]] = {}
    for path in sorted(Path(bag_dir).glob('*.mcap')):
        with open(path, 'rb') as f:
            for _schema, channel, message in make_reader(f).iter_messages():
                out.setdefault(channel.topic, []).append(message.sequence)
    return out


def sequence_check(seqs: Sequence[int]) -> Dict[str, Any]:
    """First/last sequence number and the numbers missing in between (0 = nothing missed;
    a number seen twice means two publishers, i.e. cross-talk or a restart)."""
    import numpy as np
    q = np.asarray(seqs, dtype=np.int64)
    if q.size == 0:
        return {'first_seq': None, 'last_seq': None, 'seq_gaps': 0, 'seq_repeats': 0}
    d = np.diff(q)
    return {'first_seq': int(q[0]), 'last_seq': int(q[-1]),
            'seq_gaps': int(np.clip(d - 1, 0, None).sum()), 'seq_repeats': int((d <= 0).sum())}


def recorder_report(custom_data: Mapping[str, str]) -> Dict[str, Any]:
    """What the recorder itself counted as missed (the bag's custom_data), if it said:
    ``{'missed': total, 'sequence_gaps': {topic: n}}``."""
    prefix = 'rov_depth_control.recorder.'
    missed = custom_data.get(prefix + 'missed_messages')
    gaps = custom_data.get(prefix + 'sequence_gaps')
    return {'missed': None if missed is None else int(missed),
            'sequence_gaps': json.loads(gaps) if gaps else {}}


def lockstep_shortfall(cfg: SilConfig, counts: Mapping[str, int]) -> List[str]:
    """'topic: n of N messages' for each analysed topic a lockstep bag lacks messages of.

    A lockstep run publishes exactly one message per plant sample on the plant's
    topics and one per control tick on the others. The other recorded topics
    have no fixed count (the status: one per change of mode) and are not checked.
    """
    want = {t: cfg.n_ticks for t in topics.TOPICS}
    want.update({t: cfg.n_samples for t in PUBLISHES['plant'] if t in topics.TOPICS})
    return [f'{t} {counts.get(t, 0)} of {n} messages' for t, n in want.items()
            if counts.get(t, 0) != n]


def finish(cfg: SilConfig, run_doc: Dict[str, Any],
           observed: Optional[Mapping[str, Mapping[str, TopicWatch]]] = None) -> Dict[str, Any]:
    """Read every bag, add the counts to ``run_doc``, write Table 1 and Figure 3.

    Table 1 is computed over the experiment's window: ``duration`` seconds from
    the first reference sample of the bag (the real-time trajectory runs on
    until it is stopped). Per topic, ``published`` is the publisher's own count
    (the last ``publication_sequence_number`` the probe received), ``bag`` the
    bag's, with the sequence numbers the recorder stored.
    """
    from .analysis.report import write_report
    from .bag import BagError, read_info, read_series

    periods = {topics.DEPTH: cfg.t_p, topics.THRUST: cfg.t_c,
               topics.DISTURBANCE_ESTIMATE: cfg.t_c, topics.REF_DEPTH: cfg.t_c}
    windows = {}
    for case in cfg.cases:
        bag = cfg.out / case
        try:
            full = read_series(bag)
            info = read_info(bag)
            seqs = bag_sequences(bag)
            reported = recorder_report(info.custom_data)
        except (BagError, OSError, ValueError) as exc:
            raise SilError(f"bag of case '{case}' ({bag}) unreadable: {exc}") from None
        ref = full.get(topics.REF_DEPTH)
        if ref is None or len(ref.stamp_ns) == 0:
            raise SilError(f"bag of case '{case}' ({bag}) holds no {topics.REF_DEPTH} sample")
        start = int(ref.stamp_ns[0])
        win = windows[case] = trim(full, start, start + cfg.n_ticks * cfg.t_c)
        rec = run_doc['cases'][case]
        duration = cfg.scenario['duration']
        counts = {}
        for topic, period in periods.items():
            watch = (observed or {}).get(case, {}).get(topic)
            entry: Dict[str, Any] = {
                'bag': info.counts.get(topic, 0),
                'published': watch.seqs[-1] if watch is not None and watch.seqs else None,
                **sequence_check(seqs.get(topic, [])),
                'recorder_reported_gaps': reported['sequence_gaps'].get(topic),
                'window': int(len(win[topic].stamp_ns)) if topic in win else 0}
            entry['rate_hz'] = round(entry['window'] / duration, 1)
            if cfg.lockstep and topic in full:
                entry['grid'] = grid_check(full[topic].stamp_ns, period)
            counts[topic] = entry
        rec['message_counts'] = counts
        rec['recorder_missed'] = reported['missed']
        if cfg.lockstep:
            short = lockstep_shortfall(cfg, info.counts)
            if short:
                raise SilError(f"lockstep bag of case '{case}' ({bag}) is incomplete: "
                               + ', '.join(short) + ': its Table 1 would not be the '
                               'in-process one (recorder log: '
                               f"{cfg.out / 'logs' / case / 'recorder.log'})")
        late = {t: e['first_seq'] - 1 for t, e in counts.items() if (e['first_seq'] or 1) > 1
                and (cfg.lockstep or t == topics.REF_DEPTH)}
        if late:
            run_doc.setdefault('warnings', []).append(
                f'sil {case}: warning: the bag lacks the first messages of the experiment ('
                + ', '.join(f'{n} of {t}' for t, n in late.items())
                + '): the recorder matched their publisher after it had published them; '
                'Table 1 uses what the bag holds')
        if reported['missed']:
            run_doc.setdefault('warnings', []).append(
                f"sil {case}: warning: the recorder missed {reported['missed']} messages "
                '(overloaded machine? see its log)')
        rec['window_start_ns'] = start
        if not cfg.lockstep:
            rec['deadlines'] = deadline_check(cfg, case, full, start)
            late = rec['deadlines']['late']
            rec['status'] = 'degraded: ' + '; '.join(late) if late else 'ok'
    status = {c: run_doc['cases'][c].get('status', 'ok') for c in cfg.cases}
    return write_report(cfg.out, windows, dict(cfg.scenario, estimator=None), source='sil',
                        extra={'case_status': status} if not cfg.lockstep else None)


def deadline_summary(run_doc: Mapping[str, Any]) -> List[str]:
    """One line per real-time case: its largest stream gap and its latest loop tick."""
    out = []
    for case, rec in run_doc['cases'].items():
        d = rec.get('deadlines')
        if not d:
            continue
        topic, gap = max(d['streams'].items(), key=lambda kv: kv[1]['gap_s'])
        loops = {n: r for n, r in d.get('loops_in_window', d['loops']).items() if r}
        text = (f"sil {case}: largest gap {topic} {gap['gap_s'] * 1e3:.1f} ms "
                f"({gap['periods']:.1f} periods) at t = {gap['at_s']:.2f} s")
        if loops:
            node, r = max(loops.items(), key=lambda kv: kv[1]['largest_late_ns'])
            text += (f", latest tick {node} {r['largest_late_ns'] / 1e6:.1f} ms late"
                     if r['largest_late_ns'] else ', no tick later than one period')
        out.append(text + ('' if rec.get('status') == 'ok' else ' - ' + rec['status']))
    return out


def deadline_check(cfg: SilConfig, case: str, series: Mapping[str, Any], start_ns: int
                   ) -> Dict[str, Any]:
    """The case's deadline evidence: the loops' own records and each analysed stream's
    largest stamp gap in the Table 1 window; ``late`` lists what exceeded the budget."""
    periods = {t: (cfg.t_p if t in PUBLISHES['plant'] else cfg.t_c) for t in topics.TOPICS}
    gaps = deadlines.stream_gaps(series, periods, start_ns, start_ns + cfg.n_ticks * cfg.t_c)
    log_dir = cfg.out / 'logs' / case
    end_ns = start_ns + cfg.n_ticks * cfg.t_c
    loops = {n: deadlines.read_loop_report(log_dir / f'{n}.loop.json') for n in LOOP_NODES}
    window = {n: deadlines.in_window(r, start_ns, end_ns) if r is not None else None
              for n, r in loops.items()}
    late = deadlines.verdict(gaps, window, start_ns)
    # No record means no evidence that the loop kept its deadlines.
    late += [f'{n} wrote no deadline record' for n, r in loops.items() if r is None]
    for rec in loops.values():
        if rec is not None:
            rec.pop('late', None)  # kept in the node's own file; the window's is below
    return {'budget_s': deadlines.BUDGET_S, 'streams': gaps, 'loops': loops,
            'loops_in_window': window, 'late': late}
