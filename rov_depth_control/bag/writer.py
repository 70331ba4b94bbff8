"""Write rosbag2 (Jazzy) bags with MCAP storage from serialized CDR messages.

The layout is the one ``ros2 bag record -s mcap`` produces: a directory with
``<dir>_0.mcap`` (profile ``ros2``, ``cdr`` messages, ``ros2msg`` schemas holding
the concatenated ``.msg`` definitions, ``offered_qos_profiles`` and
``topic_type_hash`` in the channel metadata) and ``metadata.yaml``
(``rosbag2_bagfile_information`` version 9) written on close.

Messages are stored as the bytes that arrived (no decode/re-encode). A
background thread closes the current chunk and flushes (and fsyncs) the file
every ``flush_interval`` seconds, so a recorder killed by SIGKILL or a power
loss leaves everything older than one interval on disk, recoverable by
:func:`rov_depth_control.bag.repair.repair_bag`. No ROS import here.
"""

from __future__ import annotations

import functools
import json
import os
import re
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import yaml
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from . import BagWriteError

ROS_DISTRO = 'jazzy'
METADATA_VERSION = 9
STORAGE_IDENTIFIER = 'mcap'
PROFILE = 'ros2'
MESSAGE_ENCODING = 'cdr'
METADATA_FILE = 'metadata.yaml'
DEFAULT_FLUSH_INTERVAL = 0.5  # [s]
# rosbag2's default chunk size; the flush thread closes chunks long before at this graph's rates.
CHUNK_SIZE = 1024 * 1024  # [bytes]
DEFINITION_DELIMITER = '=' * 80
INFINITE_NS = 2 ** 63 - 1  # rmw's "infinite" duration, shown by rosbag2 as sec 9223372036

_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}

PathLike = Union[str, os.PathLike]


# --- QoS as rosbag2 v9 serializes it -------------------------------------------------------------

def _duration(ns: int) -> Dict[str, int]:
    return {'sec': int(ns) // 1_000_000_000, 'nsec': int(ns) % 1_000_000_000}


def qos_dict(*, history: str = 'unknown', depth: int = 0, reliability: str = 'reliable',
             durability: str = 'volatile', deadline_ns: int = INFINITE_NS,
             lifespan_ns: int = INFINITE_NS, liveliness: str = 'automatic',
             liveliness_lease_duration_ns: int = INFINITE_NS,
             avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile in rosbag2's metadata version 9 form (enum names, sec/nsec).

    The defaults are what rmw reports for a reliable volatile publisher
    (history is not propagated by discovery, hence ``unknown`` / depth 0).
    """
    return {
        'history': history.lower(),
        'depth': int(depth),
        'reliability': reliability.lower(),
        'durability': durability.lower(),
        'deadline': _duration(deadline_ns),
        'lifespan': _duration(lifespan_ns),
        'liveliness': liveliness.lower(),
        'liveliness_lease_duration': _duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: Sequence[Mapping]) -> str:
    """The ``offered_qos_profiles`` string of an MCAP channel (a YAML list, as rosbag2 writes)."""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False).rstrip('\n')


def load_qos_profiles(text: str) -> List[dict]:
    """Inverse of :func:`dump_qos_profiles`; an unparsable string gives no profiles."""
    try:
        value = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    return [dict(p) for p in value if isinstance(p, dict)] if isinstance(value, list) else []


# --- message definitions as rosbag2's LocalMessageDefinitionSource builds them -------------------

# Field types of a .msg text ("pkg/Type" in "pkg/Type[] name"), the same rule rosbag2 applies.
_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_PRIMITIVES = frozenset({'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
                         'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string'})


def _split_type(name: str) -> Tuple[str, str, str]:
    parts = name.split('/')
    if len(parts) == 2:
        return parts[0], 'msg', parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f'message type {name!r} is not of the form pkg/msg/Type')


def _share_dirs() -> List[Path]:
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen: List[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / 'share'
        if share not in seen:
            seen.append(share)
    return seen


def _msg_text(name: str) -> Tuple[str, List[str]]:
    """The verbatim .msg text of a type and its dependencies (sorted, as a std::set)."""
    pkg, namespace, type_name = _split_type(name)
    for share in _share_dirs():
        path = share / pkg / namespace / f'{type_name}.msg'
        if path.is_file():
            text = path.read_text(encoding='utf-8')
            break
    else:
        raise FileNotFoundError(name)
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        dep = match.group(1)
        if dep in _PRIMITIVES:
            continue
        deps.add(dep if '/' in dep else f'{pkg}/{dep}')
    return text, sorted(deps)


def _definition_from_share(root: str) -> str:
    seen = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f'message definition of {root} nests too deeply')
        text, deps = _msg_text(name)
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                text += f'\n{DEFINITION_DELIMITER}\nMSG: {dep}\n' + append(dep, depth - 1)
        return text

    return append(root, 50)


@functools.lru_cache(maxsize=None)
def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def message_definition(msgtype: str) -> Tuple[str, str]:
    """``(schema encoding, text)`` of a type's complete definition.

    Built like rosbag2 does from the installed ``share/<pkg>/msg/*.msg`` files
    (verbatim text, then each dependency after an 80-``=`` line and ``MSG: pkg/Type``);
    rosbags' Jazzy typestore generates an equivalent text when the files are absent.
    """
    try:
        return 'ros2msg', _definition_from_share(msgtype)
    except (FileNotFoundError, ValueError):
        pass
    try:
        text, _ = _typestore().generate_msgdef(msgtype, ros_version=2)
    except Exception:  # an unknown type: rosbag2 stores an empty definition too
        return '', ''
    return 'ros2msg', text


def rihs01_hash(msgtype: str) -> str:
    """RIHS01 hash of a type from rosbags' Jazzy typestore, '' for an unknown type."""
    try:
        return _typestore().hash_rihs01(msgtype)
    except Exception:
        return ''


def _is_header_stamped(definition: str) -> bool:
    """Whether the main type's first field is ``std_msgs/Header header``."""
    for line in definition.splitlines():
        if line.startswith(DEFINITION_DELIMITER):
            return False
        words = line.split('#', 1)[0].split()
        if words:
            return (len(words) >= 2 and words[1] == 'header'
                    and words[0] in ('std_msgs/Header', 'std_msgs/msg/Header', 'Header'))
    return False


def header_stamp_ns(data: bytes) -> Optional[int]:
    """``header.stamp`` [ns] of a serialized stamped message, None if not parsable.

    CDR: a 4-byte encapsulation header (its second byte is odd for little
    endian), then ``int32 sec`` and ``uint32 nanosec`` at offsets 4 and 8.
    """
    if len(data) < 12 or data[0] != 0:
        return None
    sec, nanosec = struct.unpack_from('<iI' if data[1] & 1 else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


# --- metadata.yaml ------------------------------------------------------------------------------

@dataclass
class TopicSummary:
    """One entry of ``topics_with_message_count``."""

    name: str
    type: str
    offered_qos_profiles: List[dict] = field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileSummary:
    """One entry of ``files``: log-time span [ns] and message count of a storage file."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


def metadata_dict(files: Sequence[FileSummary], topics: Sequence[TopicSummary],
                  custom_data: Optional[Mapping[str, str]] = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (version 9) of a bag."""
    spans = [(f.starting_time_ns, f.starting_time_ns + f.duration_ns)
             for f in files if f.message_count]
    start = min(s for s, _ in spans) if spans else 0
    end = max(e for _, e in spans) if spans else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': STORAGE_IDENTIFIER,
        'duration': {'nanoseconds': end - start},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(f.message_count for f in files),
        'topics_with_message_count': [
            {'topic_metadata': {'name': t.name,
                                'type': t.type,
                                'serialization_format': MESSAGE_ENCODING,
                                'offered_qos_profiles': [dict(q) for q in t.offered_qos_profiles],
                                'type_description_hash': t.type_description_hash},
             'message_count': t.message_count}
            for t in topics],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f.path for f in files],
        'files': [{'path': f.path,
                   'starting_time': {'nanoseconds_since_epoch': f.starting_time_ns},
                   'duration': {'nanoseconds': f.duration_ns},
                   'message_count': f.message_count} for f in files],
        'custom_data': {str(k): str(v) for k, v in custom_data.items()} if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }


def _dump(value) -> str:
    return yaml.safe_dump(value, sort_keys=False, default_flow_style=False)


# The writer's own record of what its last flush put on disk (removed on a clean
# close, where metadata.yaml says it all); JSON {topic: messages}.
FLUSH_RECORD = 'flushed_before_crash.json'


def _write_flush_record(bag_dir: Path, counts: Mapping[str, int]) -> None:
    tmp = bag_dir / (FLUSH_RECORD + '.tmp')
    try:
        tmp.write_text(json.dumps(dict(counts)))
        tmp.replace(bag_dir / FLUSH_RECORD)
    except OSError:  # a record, not the data: the bag itself is what counts
        pass


def read_flush_record(bag_dir: PathLike) -> Optional[Dict[str, int]]:
    """Messages per topic the writer had flushed when it last recorded it, or None."""
    try:
        return json.loads((Path(bag_dir) / FLUSH_RECORD).read_text())
    except (OSError, ValueError):
        return None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_metadata(bag_dir: PathLike, info: dict) -> Path:
    """Write ``metadata.yaml`` atomically (temporary file, fsync, rename)."""
    bag_dir = Path(bag_dir)
    path = bag_dir / METADATA_FILE
    tmp = bag_dir / f'{METADATA_FILE}.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(_dump({'rosbag2_bagfile_information': info}))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _fsync_dir(bag_dir)
    except OSError as exc:
        raise BagWriteError(f'cannot write {path}: {exc.strerror or exc}') from None
    return path


def _prepare_directory(path: Path) -> None:
    try:
        if path.exists():
            if not path.is_dir():
                raise BagWriteError(f'bag path {path} exists and is not a directory')
            if any(path.iterdir()):
                raise BagWriteError(f'bag directory {path} already exists and is not empty; '
                                    'choose a new bag path')
        else:
            path.mkdir(parents=True)
    except OSError as exc:
        raise BagWriteError(f'cannot create bag directory {path}: {exc.strerror or exc}') from None


# --- the writer ------------------------------------------------------------------------------

@dataclass
class _Topic:
    summary: TopicSummary
    channel_id: int
    stamped: bool


class BagWriter:
    """A rosbag2 bag directory being recorded; thread-safe.

    Parameters
    ----------
    bag_dir : path
        Output directory; created, and refused if it exists and is not empty.
    flush_interval : float or None
        [s] Period of the background flush (chunk closed, file flushed and
        fsynced). None disables the thread (flush on close or :meth:`flush`).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression (rosbag2's MCAP default is zstd).
    fsync : bool
        fsync after each flush, so that a power loss loses at most one interval.
    file_name : str, optional
        Name of the .mcap file, by default ``<dir name>_0.mcap`` as rosbag2 names it.

    Raises
    ------
    BagWriteError
        The directory is not empty or cannot be created, or the file cannot be written.
    """

    def __init__(self, bag_dir: PathLike, *,
                 flush_interval: Optional[float] = DEFAULT_FLUSH_INTERVAL,
                 compression: str = 'zstd', fsync: bool = True, chunk_size: int = CHUNK_SIZE,
                 file_name: Optional[str] = None):
        if flush_interval is not None and not flush_interval > 0:
            raise ValueError(f'flush_interval must be > 0 s, got {flush_interval}')
        if compression not in _COMPRESSION:
            raise ValueError(f'compression must be one of {sorted(_COMPRESSION)}, '
                             f'got {compression!r}')
        self.path = Path(bag_dir)
        _prepare_directory(self.path)
        self.mcap_path = self.path / (file_name or f'{self.path.resolve().name}_0.mcap')
        self.flush_interval = flush_interval
        self._fsync = fsync
        self._lock = threading.Lock()
        self._topics: Dict[str, _Topic] = {}
        self._schemas: Dict[str, int] = {}
        self._custom_data: Dict[str, str] = {}
        self._first_ns: Optional[int] = None
        self._last_ns: Optional[int] = None
        self._count = 0
        self._unflushed = 0
        self._error: Optional[BagWriteError] = None
        self._closed = False
        try:
            self._file = open(self.mcap_path, 'xb')
        except OSError as exc:
            raise BagWriteError(f'cannot create {self.mcap_path}: {exc.strerror or exc}') from None
        try:
            self._mcap = McapWriter(self._file, chunk_size=chunk_size,
                                    compression=_COMPRESSION[compression])
            self._mcap.start(profile=PROFILE, library=f'rov_depth_control; {LIBRARY_IDENTIFIER}')
            self._sync()
            _fsync_dir(self.path)
        except OSError as exc:
            self._file.close()
            raise BagWriteError(f'cannot write {self.mcap_path}: {exc.strerror or exc}') from None
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        if flush_interval is not None:
            self._thread = threading.Thread(target=self._flush_loop, name='bag-flush', daemon=True)
            self._thread.start()

    # -- recording --

    def add_topic(self, name: str, msgtype: str, *, offered_qos_profiles: Sequence[Mapping] = (),
                  type_description_hash: Optional[str] = None,
                  definition: Optional[Tuple[str, str]] = None) -> None:
        """Register a topic (schema and channel) before its first :meth:`write`.

        ``definition`` is ``(encoding, text)``; by default :func:`message_definition`.
        ``type_description_hash`` defaults to rosbags' RIHS01 of the type.
        """
        if name in self._topics:
            if self._topics[name].summary.type != msgtype:
                raise ValueError(f'topic {name} already added with type '
                                 f'{self._topics[name].summary.type}, not {msgtype}')
            return
        encoding, text = definition if definition is not None else message_definition(msgtype)
        if type_description_hash is None:
            type_description_hash = rihs01_hash(msgtype)
        profiles = [dict(q) for q in offered_qos_profiles]
        metadata = {'offered_qos_profiles': dump_qos_profiles(profiles)}
        if type_description_hash:
            metadata['topic_type_hash'] = type_description_hash
        with self._lock:
            self._check_open()
            try:
                schema_id = self._schemas.get(msgtype)
                if schema_id is None:
                    schema_id = self._mcap.register_schema(msgtype, encoding, text.encode('utf-8'))
                    self._schemas[msgtype] = schema_id
                channel_id = self._mcap.register_channel(name, MESSAGE_ENCODING, schema_id,
                                                         metadata)
            except OSError as exc:
                self._fail(exc)
            self._topics[name] = _Topic(
                TopicSummary(name, msgtype, profiles, type_description_hash), channel_id,
                _is_header_stamped(text))

    def has_topic(self, name: str) -> bool:
        """Whether :meth:`add_topic` registered ``name``."""
        return name in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None, sequence: Optional[int] = None) -> None:
        """Append one serialized message.

        ``log_time_ns`` is the receive time; ``publish_time_ns`` defaults to the
        header stamp for stamped types (the log time otherwise).
        """
        entry = self._topics.get(topic)
        if entry is None:
            raise ValueError(f'topic {topic} was not added to the bag')
        if publish_time_ns is None:
            publish_time_ns = header_stamp_ns(data) if entry.stamped else None
            if publish_time_ns is None or publish_time_ns < 0:
                publish_time_ns = log_time_ns
        summary = entry.summary
        if sequence is None:
            sequence = summary.message_count + 1
        with self._lock:
            self._check_open()
            try:
                self._mcap.add_message(entry.channel_id, int(log_time_ns), bytes(data),
                                       int(publish_time_ns), int(sequence) & 0xFFFFFFFF)
            except OSError as exc:
                self._fail(exc)
            summary.message_count += 1
            self._count += 1
            self._unflushed += 1
            if self._first_ns is None or log_time_ns < self._first_ns:
                self._first_ns = int(log_time_ns)
            if self._last_ns is None or log_time_ns > self._last_ns:
                self._last_ns = int(log_time_ns)

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (string to string, as rosbag2)."""
        self._custom_data[str(key)] = str(value)

    def flush(self) -> None:
        """Close the current chunk, write it out and fsync (if enabled).

        Then :data:`FLUSH_RECORD` in the bag directory says how many messages per
        topic are on disk: what a repair after a crash must recover at least.
        """
        with self._lock:
            self._check_open()
            if not self._unflushed:
                return
            try:
                self._mcap.flush()
            except OSError as exc:
                self._fail(exc)
            self._unflushed = 0
            on_disk = self.counts
        if self._fsync:  # outside the lock: writers go on while the disk syncs
            try:
                os.fsync(self._file.fileno())
            except (OSError, ValueError) as exc:
                with self._lock:
                    if not self._closed:
                        self._fail(exc)
                return
        _write_flush_record(self.path, on_disk)

    def _flush_loop(self) -> None:
        # Deadlines on the monotonic clock: the period stays flush_interval however long
        # a flush (and its fsync) takes, so no message waits longer than one interval.
        deadline = time.monotonic() + self.flush_interval
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            deadline += self.flush_interval
            try:
                self.flush()
            except BagWriteError:
                return  # the error is kept; the next write or close raises it
            now = time.monotonic()
            if deadline < now:  # fell behind (a stalled process): do not burst
                deadline = now + self.flush_interval

    # -- state --

    @property
    def counts(self) -> Dict[str, int]:
        """Messages written per topic."""
        return {name: t.summary.message_count for name, t in self._topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written in total."""
        return self._count

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has run."""
        return self._closed

    @property
    def error(self) -> Optional[BagWriteError]:
        """The write error that stopped the bag, if any."""
        return self._error

    def summary(self) -> Tuple[FileSummary, List[TopicSummary]]:
        """The file and topic entries of metadata.yaml for what was written so far."""
        first = self._first_ns or 0
        file_summary = FileSummary(self.mcap_path.name, first,
                                   (self._last_ns - first) if self._count else 0, self._count)
        return file_summary, [TopicSummary(**vars(t.summary)) for t in self._topics.values()]

    def metadata(self) -> dict:
        """The ``rosbag2_bagfile_information`` mapping of the bag as it stands."""
        file_summary, topics = self.summary()
        return metadata_dict([file_summary], topics, self._custom_data)

    # -- closing --

    def close(self, write_metadata_file: bool = True) -> None:
        """Finish the MCAP file (summary, footer) and write metadata.yaml; idempotent.

        Raises
        ------
        BagWriteError
            A write failed now or earlier (the .mcap is then left for ``bag-repair``).
        """
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            self._closed = True
            try:
                if self._error is None:
                    info = self.metadata()
                    # rosbag2 keeps a copy of metadata.yaml inside the MCAP file too.
                    self._mcap.add_metadata('rosbag2',
                                            {'serialized_metadata': _dump(info).strip()})
                    self._mcap.finish()
                    self._sync()
            except OSError as exc:
                self._error = self._error_for(exc)
            finally:
                try:
                    self._file.close()
                except OSError as exc:
                    self._error = self._error or self._error_for(exc)
            if self._error is not None:
                raise self._error
        if write_metadata_file:
            write_metadata(self.path, info)
        (self.path / FLUSH_RECORD).unlink(missing_ok=True)

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    # -- internals --

    def _sync(self) -> None:
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def _check_open(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise BagWriteError(f'bag {self.path} is already closed')

    def _error_for(self, exc: BaseException) -> BagWriteError:
        reason = getattr(exc, 'strerror', None) or str(exc)
        return BagWriteError(f'cannot write bag {self.path}: {reason}')

    def _fail(self, exc: BaseException) -> None:
        self._error = self._error_for(exc)
        raise self._error from None

