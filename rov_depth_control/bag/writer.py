"""
Write rosbag2 (Jazzy) bags with MCAP storage from serialized CDR messages.

The layout is the one ``ros2 bag record -s mcap`` produces: a directory with
``<dir>_0.mcap`` (profile ``ros2``, ``cdr`` messages, ``ros2msg`` schemas holding
the concatenated ``.msg`` definitions (:mod:`.definitions`),
``offered_qos_profiles`` (:mod:`.qos`) and ``topic_type_hash`` in the channel
metadata) and ``metadata.yaml`` (:mod:`.metadata`) written on close.

Messages are stored as the bytes that arrived (no decode/re-encode). A
background thread closes the current chunk and flushes (and fsyncs) the file
every ``flush_interval`` seconds, so a recorder killed by SIGKILL or a power
loss leaves everything older than one interval on disk, recoverable by
:func:`rov_depth_control.bag.repair.repair_bag`. No ROS import here.

The writer watches the free space of its filesystem (at every flush, and
before a chunk's worth of messages accumulates): once what finishing the bag
needs (the open chunk, the summary, the metadata copy and metadata.yaml,
doubled), two flushes' growth and ``keep_free`` no longer fit, it takes no
more messages (:class:`~rov_depth_control.bag.BagFullError`), so that
:meth:`BagWriter.close` still has the room to finalize the bag. A bag stopped
so is complete and readable.

That room is held, not only seen free: another process may fill the disk
between two checks, and then the summary, footer and metadata.yaml would meet
ENOSPC. So at every check (and every ``HOLD_STEP`` of the open chunk) the
writer allocates the room past the end of the .mcap (``fallocate`` with
``FALLOC_FL_KEEP_SIZE``: the file's size and content unchanged, its blocks
taken), and the room for metadata.yaml in its temporary file,
``metadata.yaml.tmp``. Blocks held by a file cannot be taken by another
process, as those of a deleted reserve file could be the moment it is
deleted. A check that cannot hold the room (the disk filled up since the last
one) stops the bag as a nearly full disk does, and closing it writes into
the room held; the room left over is released (truncated) on close. Where
the filesystem cannot allocate ahead (``EOPNOTSUPP``), the free space is only
watched, and a bag that meets a full disk anyway is left for ``bag-repair``.
"""

from __future__ import annotations

import contextlib
import ctypes
from dataclasses import dataclass
import errno
import json
import os
from pathlib import Path
import threading
import time
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from mcap.writer import CompressionType, LIBRARY_IDENTIFIER
from mcap.writer import Writer as McapWriter

from . import BagFullError, BagWriteError
from .definitions import is_header_stamped, message_definition, rihs01_hash
from .metadata import (dump_yaml, FileSummary, fsync_dir, MESSAGE_ENCODING, metadata_dict,
                       METADATA_FILE, PathLike, TopicSummary, write_metadata)
from .qos import dump_qos_profiles, qos_dict  # noqa: F401 (qos_dict: imported from here)
from ..cdr import header_stamp_ns

PROFILE = 'ros2'
DEFAULT_FLUSH_INTERVAL = 0.5  # [s]
# rosbag2's default chunk size; the flush thread closes chunks long before at this graph's rates.
CHUNK_SIZE = 1024 * 1024  # [bytes]

# Room kept free beside what finishing the bag needs: others write on the same
# filesystem (a run's node logs and its record, tens of kB).
DEFAULT_KEEP_FREE = 256 * 1024  # [bytes]
# Bytes a message adds beyond its data: its record (opcode, length, channel, sequence,
# two times) and its entry in the chunk's message index.
_MESSAGE_OVERHEAD = 9 + 2 + 4 + 8 + 8 + 16
# Per chunk in the summary: its index record, with one offset per channel.
_CHUNK_INDEX_BYTES = 96
_CHUNK_INDEX_PER_CHANNEL = 10
# Filesystems allocate whole blocks: what a small file (metadata.yaml, its temporary
# copy, the flush record) or a file's last block can take beyond its size.
_BLOCK = 4096

# The open chunk may grow by this much between two holds of the room past the file's end.
HOLD_STEP = 64 * 1024  # [bytes]
# metadata.yaml's room beside twice its estimate: what close adds (the losses per topic).
_METADATA_SLACK = 32 * 1024  # [bytes]

_COMPRESSION = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4,
                'none': CompressionType.NONE}

# The writer's own record of what its last flush put on disk (removed on a clean
# close, where metadata.yaml says it all); JSON {topic: messages}.
FLUSH_RECORD = 'flushed_before_crash.json'


def _write_flush_record(bag_dir: Path, counts: Mapping[str, int]) -> None:
    tmp = bag_dir / (FLUSH_RECORD + '.tmp')
    try:
        tmp.write_text(json.dumps(dict(counts)))
        tmp.replace(bag_dir / FLUSH_RECORD)
    except OSError:  # a record, not the data: the bag itself is what counts
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)  # a full disk: nothing half-written left


_FALLOC_FL_KEEP_SIZE = 1  # linux/falloc.h


def _fallocate():
    """Return libc's ``fallocate(fd, mode, offset, len)``, or None where there is none."""
    try:
        function = ctypes.CDLL(None, use_errno=True).fallocate
    except (OSError, AttributeError):
        return None
    function.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    function.restype = ctypes.c_int
    return function


class _Room:
    """
    Blocks allocated past the end of an open file, its size unchanged: room to write later.

    :meth:`hold` raises OSError (ENOSPC) when the filesystem has not the room;
    on a filesystem that cannot allocate ahead, ``supported`` turns False and
    nothing is held.
    """

    _call = None

    def __init__(self, fd: int):
        self.fd = fd
        self.end = 0  # the offset up to which blocks are held
        if _Room._call is None:
            _Room._call = _fallocate() or False
        self.supported = bool(_Room._call)

    def hold(self, end: int) -> None:
        """Hold the blocks up to offset ``end`` (those held already stay)."""
        if not self.supported or end <= self.end:
            return
        start = max(self.end, os.fstat(self.fd).st_size)
        if end > start and _Room._call(self.fd, _FALLOC_FL_KEEP_SIZE, start, end - start):
            err = ctypes.get_errno()
            if err in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                self.supported = False
                return
            raise OSError(err, os.strerror(err))
        self.end = end

    def unused(self, position: int) -> int:
        """Return the bytes held past ``position`` (where the file's next write goes)."""
        return max(0, self.end - position)

    def release(self) -> None:
        """Give back what was not written into (truncated at the file's size)."""
        if self.supported and self.end:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, os.fstat(self.fd).st_size)
        self.end = 0


def read_flush_record(bag_dir: PathLike) -> Optional[Dict[str, int]]:
    """Messages per topic the writer had flushed when it last recorded it, or None."""
    try:
        return json.loads((Path(bag_dir) / FLUSH_RECORD).read_text())
    except (OSError, ValueError):
        return None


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


@dataclass
class _Topic:
    summary: TopicSummary
    channel_id: int
    stamped: bool


class BagWriter:
    """
    A rosbag2 bag directory being recorded; thread-safe.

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
    keep_free : int or None
        [bytes] Free space left on the filesystem beside the room finishing the
        bag needs; below it the writer stops taking messages (BagFullError).
        None: the free space is not watched.

    Raises
    ------
    BagWriteError
        The directory is not empty or cannot be created, or the file cannot be written.
    BagFullError
        The filesystem has not even the room to start the bag and keep ``keep_free``.

    """

    def __init__(self, bag_dir: PathLike, *,
                 flush_interval: Optional[float] = DEFAULT_FLUSH_INTERVAL,
                 compression: str = 'zstd', fsync: bool = True, chunk_size: int = CHUNK_SIZE,
                 file_name: Optional[str] = None,
                 keep_free: Optional[int] = DEFAULT_KEEP_FREE):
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
        self.keep_free = keep_free
        self._chunk_size = chunk_size
        self._full: Optional[BagFullError] = None
        self._pending_bytes = 0  # of the open chunk (an upper bound of it compressed)
        self._chunks = 0
        self._definition_bytes = 0  # schemas and channels, repeated in the summary
        self._growth = 0  # the largest growth of the file by one flush
        self._written_bytes = 0  # the file's size at the last flush
        self._yaml_key: Optional[Tuple[int, int]] = None
        self._yaml_bytes = 0
        self._room: Optional[_Room] = None  # held past the end of the .mcap
        self._metadata_file = None  # metadata.yaml.tmp, its room held
        self._metadata_room: Optional[_Room] = None
        self._held_pending = 0  # how much of the open chunk the room held covers
        if keep_free is not None:
            self._check_space()
            if self._full is not None:  # not even the room to start: no file is created
                raise self._full
        try:
            self._file = open(self.mcap_path, 'xb')
        except OSError as exc:
            raise BagWriteError(f'cannot create {self.mcap_path}: {exc.strerror or exc}') from None
        try:
            self._mcap = McapWriter(self._file, chunk_size=chunk_size,
                                    compression=_COMPRESSION[compression])
            self._mcap.start(profile=PROFILE, library=f'rov_depth_control; {LIBRARY_IDENTIFIER}')
            self._sync()
            if keep_free is not None:
                self._room = _Room(self._file.fileno())
                self._metadata_file = open(self.path / f'{METADATA_FILE}.tmp', 'xb')
                self._metadata_room = _Room(self._metadata_file.fileno())
                self._check_space()  # now holding the room
            fsync_dir(self.path)
        except OSError as exc:
            self._abandon()
            raise BagWriteError(f'cannot write {self.mcap_path}: {exc.strerror or exc}') from None
        if self._full is not None:  # the room to finish cannot be held: no file is left
            self._abandon()
            raise self._full
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        if flush_interval is not None:
            self._thread = threading.Thread(target=self._flush_loop, name='bag-flush', daemon=True)
            self._thread.start()

    # -- recording --

    def add_topic(self, name: str, msgtype: str, *, offered_qos_profiles: Sequence[Mapping] = (),
                  type_description_hash: Optional[str] = None,
                  definition: Optional[Tuple[str, str]] = None) -> None:
        """
        Register a topic (schema and channel) before its first :meth:`write`.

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
                    self._definition_bytes += len(text) + len(msgtype) + len(encoding) + 32
                channel_id = self._mcap.register_channel(name, MESSAGE_ENCODING, schema_id,
                                                         metadata)
            except OSError as exc:
                self._fail(exc)
            self._definition_bytes += (len(name) + len(MESSAGE_ENCODING) + 32
                                       + sum(len(k) + len(v) + 8 for k, v in metadata.items()))
            self._topics[name] = _Topic(
                TopicSummary(name, msgtype, profiles, type_description_hash), channel_id,
                is_header_stamped(text))

    def has_topic(self, name: str) -> bool:
        """Whether :meth:`add_topic` registered ``name``."""
        return name in self._topics

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None, sequence: Optional[int] = None,
              send_time_ns: Optional[int] = None) -> Optional[int]:
        """
        Append one serialized message; return its header stamp (None: not a stamped type).

        ``log_time_ns`` is the receive time; ``publish_time_ns`` defaults to the
        header stamp for stamped types, else to ``send_time_ns`` (when the writer
        sent it, as rosbag2 records it: a transient-local history sample keeps
        the time it was first published, not the time a late recorder got it),
        else to the log time.
        """
        entry = self._topics.get(topic)
        if entry is None:
            raise ValueError(f'topic {topic} was not added to the bag')
        stamp = header_stamp_ns(data) if entry.stamped else None
        if publish_time_ns is None:
            publish_time_ns = next((t for t in (stamp, send_time_ns) if t is not None and t > 0),
                                   log_time_ns)
        summary = entry.summary
        if sequence is None:
            sequence = summary.message_count + 1
        with self._lock:
            self._check_open()
            size = len(data) + _MESSAGE_OVERHEAD
            if self.keep_free is not None:
                if self._pending_bytes + size > self._chunk_size:
                    # The mcap writer is about to write a chunk by itself: the space first.
                    self._check_space()
                    self._pending_bytes = 0
                    self._chunks += 1
                    self._held_pending = 0  # the chunk takes room held: counted again next
                elif self._pending_bytes + size > self._held_pending:
                    self._check_space()  # the room for the chunk as it grows
                    self._check_open()  # the filesystem filled up: the chunk fits, not this
            try:
                self._mcap.add_message(entry.channel_id, int(log_time_ns), bytes(data),
                                       int(publish_time_ns), int(sequence) & 0xFFFFFFFF)
            except OSError as exc:
                self._fail(exc)
            summary.message_count += 1
            self._count += 1
            self._unflushed += 1
            self._pending_bytes += size
            if self._first_ns is None or log_time_ns < self._first_ns:
                self._first_ns = int(log_time_ns)
            if self._last_ns is None or log_time_ns > self._last_ns:
                self._last_ns = int(log_time_ns)
        return stamp

    def set_custom_data(self, key: str, value: str) -> None:
        """Set a ``custom_data`` entry of metadata.yaml (string to string, as rosbag2)."""
        self._custom_data[str(key)] = str(value)

    def flush(self) -> None:
        """
        Close the current chunk, write it out and fsync (if enabled).

        Then :data:`FLUSH_RECORD` in the bag directory says how many messages per
        topic are on disk: what a repair after a crash must recover at least.
        """
        with self._lock:
            self._check_open()
            if not self._unflushed:
                return
            if self.keep_free is not None:
                # Before writing: the chunk fits in what the check kept, so a bag stopped
                # here still closes with everything it took.
                self._check_space()
            try:
                self._mcap.flush()
                size = self._file.tell()
            except OSError as exc:
                self._fail(exc)
            self._growth = max(self._growth, size - self._written_bytes)
            self._written_bytes = size
            self._unflushed = 0
            self._pending_bytes = 0
            self._held_pending = 0  # the chunk took room held: counted again at the next write
            self._chunks += 1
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
        """Return the write error that stopped the bag, if any."""
        return self._error

    @property
    def full(self) -> Optional[BagFullError]:
        """Return why the writer stopped taking messages for lack of space, if it did."""
        return self._full

    def free_bytes(self) -> int:
        """Return the free space of the bag's filesystem [bytes] (what a non-root user may use)."""
        st = os.statvfs(self.path)
        return st.f_bavail * st.f_frsize

    def finish_bytes(self) -> int:
        """
        Return the room [bytes] finishing the bag needs, the open chunk aside.

        That is the summary (schemas, channels, statistics, one index per chunk),
        the copy of metadata.yaml inside the file and metadata.yaml itself,
        doubled as a margin, and a block per small file.
        """
        n_topics = len(self._topics)
        # metadata.yaml changes only in its counts' digits as messages come: dumped again
        # (~10 ms) only when a topic or custom data is added, with room for the digits.
        key = (n_topics, sum(len(k) + len(v) for k, v in self._custom_data.items()))
        if key != self._yaml_key:
            self._yaml_key = key
            self._yaml_bytes = len(dump_yaml(self.metadata())) + 32 * (n_topics + 4)
        summary = (self._definition_bytes + 1024
                   + (self._chunks + 1) * (_CHUNK_INDEX_BYTES
                                           + _CHUNK_INDEX_PER_CHANNEL * n_topics))
        return 2 * (summary + 2 * self._yaml_bytes) + 3 * _BLOCK

    def summary(self) -> Tuple[FileSummary, List[TopicSummary]]:
        """Return the file and topic entries of metadata.yaml for what was written so far."""
        first = self._first_ns or 0
        file_summary = FileSummary(self.mcap_path.name, first,
                                   (self._last_ns - first) if self._count else 0, self._count)
        return file_summary, [TopicSummary(**vars(t.summary)) for t in self._topics.values()]

    def metadata(self) -> dict:
        """Return the ``rosbag2_bagfile_information`` mapping of the bag as it stands."""
        file_summary, topics = self.summary()
        return metadata_dict([file_summary], topics, self._custom_data)

    # -- closing --

    def close(self, write_metadata_file: bool = True) -> None:
        """
        Finish the MCAP file (summary, footer) and write metadata.yaml; idempotent.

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
                                            {'serialized_metadata': dump_yaml(info).strip()})
                    self._mcap.finish()  # into the room held, if the disk filled up
                    self._file.flush()
                    if self._room is not None:
                        self._room.release()  # what finishing did not take
                    self._sync()
            except OSError as exc:
                self._error = self._error_for(exc)
            finally:
                if self._room is not None:
                    self._room.release()
                try:
                    self._file.close()
                except OSError as exc:
                    self._error = self._error or self._error_for(exc)
            if self._error is not None:
                self._drop_metadata_file()
                raise self._error
        if write_metadata_file:
            reserved, self._metadata_file = self._metadata_file, None
            write_metadata(self.path, info, reserved=reserved)
        else:
            self._drop_metadata_file()
        for name in (FLUSH_RECORD, FLUSH_RECORD + '.tmp'):
            (self.path / name).unlink(missing_ok=True)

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
        if self._full is not None:
            raise self._full
        if self._closed:
            raise BagWriteError(f'bag {self.path} is already closed')

    def _held_bytes(self) -> int:
        """Return the room [bytes] held in the bag's files and not written into yet."""
        held = 0
        if self._room is not None:
            held += self._room.unused(self._file.tell())
        if self._metadata_room is not None:
            held += self._metadata_room.unused(0)
        return held

    def _hold(self, finish: int) -> None:
        """Hold the room for the open chunk, ``HOLD_STEP`` more and finishing (``finish``)."""
        position = self._file.tell()
        self._room.hold(position + self._pending_bytes + HOLD_STEP + finish + 2 * self._growth)
        yaml_room = 2 * self._yaml_bytes + _METADATA_SLACK
        self._metadata_room.hold(-(-yaml_room // _BLOCK) * _BLOCK)
        if self._room.supported:
            # The chunk may grow to this before the room held no longer covers it.
            self._held_pending = self._room.end - position - finish
        else:
            self._held_pending = self._pending_bytes + HOLD_STEP

    def _check_space(self) -> None:
        """
        Stop taking messages (BagFullError) unless the room to go on is free; hold it.

        The room is what finishing needs with the open chunk, two flushes' growth
        (what may come before the next check) and ``keep_free``. Once the file is
        open, the room to finish with the open chunk and ``HOLD_STEP`` more is
        also held in the bag's files (counted as free here: it is the bag's).
        """
        try:
            free = self.free_bytes()
        except OSError:  # no statvfs here: the space cannot be watched
            self._held_pending = self._pending_bytes + HOLD_STEP
            return
        finish = self.finish_bytes()
        need = self._pending_bytes + finish
        held = self._held_bytes() if self._room is not None else 0
        room = need + 2 * self._growth + self.keep_free
        unheld = False
        if free + held >= room:
            if self._room is None:
                return
            try:
                self._hold(finish)
                return
            except OSError as exc:
                if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
                    # Not a full disk: the room cannot be held here; watched only.
                    self._room.supported = self._metadata_room.supported = False
                    self._held_pending = self._pending_bytes + HOLD_STEP
                    return
                unheld = True  # filled up between the look and the hold
        kib = 1024
        what = 'stopped recording' if self._count else 'cannot record'
        if self._room is not None and (unheld or 2 * free < self.keep_free):
            # Far below what the writer keeps free: another process took it.
            self._full = BagFullError(
                f'{what} {self.path}: its filesystem filled up between two checks of the '
                f'free space ({free // kib} KiB free: another process writes to it); the '
                f'writer holds {held // kib} KiB in the bag to finalize it, '
                f'{need // kib} KiB needed', filled_up=True)
        else:
            held_text = f' beside {held // kib} KiB held in the bag' if held else ''
            self._full = BagFullError(
                f'{what} {self.path}: {free // kib} KiB free on its filesystem{held_text}, '
                f'and the writer keeps {self.keep_free // kib} KiB free beside '
                f'{need // kib} KiB to finalize the bag')

    def _abandon(self) -> None:
        """Close and remove the files of a bag that could not start (no file left behind)."""
        for f in (getattr(self, '_file', None), self._metadata_file):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
                with contextlib.suppress(OSError):
                    Path(f.name).unlink(missing_ok=True)
        self._metadata_file = None

    def _drop_metadata_file(self) -> None:
        """Close and remove metadata.yaml.tmp (its room) unwritten."""
        if self._metadata_file is not None:
            with contextlib.suppress(OSError):
                self._metadata_file.close()
            with contextlib.suppress(OSError):
                Path(self._metadata_file.name).unlink(missing_ok=True)
            self._metadata_file = None

    def _error_for(self, exc: BaseException) -> BagWriteError:
        reason = getattr(exc, 'strerror', None) or str(exc)
        return BagWriteError(f'cannot write bag {self.path}: {reason}')

    def _fail(self, exc: BaseException) -> None:
        self._error = self._error_for(exc)
        raise self._error from None
